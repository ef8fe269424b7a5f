"""Plain interpreter exits of processes that ran the FMU (docs/fmu.md, the exit-time abort).

A process that ran TetherPlant.fmu used to abort at exit ("corrupted double-linked list") after
finishing its work: a use-after-free in pythonfmu's runtime library at exit, compensated by
:mod:`fmu_tether.pythonfmu_exit` (docs/fmu.md). These tests run a short FMU script and a short
``fmpy simulate`` RUNS times each with a plain exit and report the number of non-zero exits
(test output and the session's terminal summary). Before the fix ``fmpy simulate`` here aborted
in 8-12 of 20 runs (the rate depends on the heap's history: argv, environment, hash seed).
"""
from __future__ import annotations

import csv
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from fmu_tether.host import ensure_fmu

ROOT = Path(__file__).resolve().parents[1]
#: runs per check: before the fix 8-12 of 20 aborted, so 10 clean runs miss a return of that rate
#: with probability 0.6**10 < 1 %
RUNS = 10
#: allowed non-zero exits in RUNS
MAX_ABORTS = 0

SCRIPT = textwrap.dedent("""
    import sys
    from fmu_tether.host import PlantFMU
    with PlantFMU(sys.argv[1], "backswing") as plant:
        for _ in range(20):
            assert plant.step(1.0, 0.01)
        out = plant.outputs()
    pin = [m for k, m in sys.modules.items() if k.endswith(".pythonfmu_exit")][0]
    assert list(pin._DONE.values()) == [True], pin._DONE  # the compensation is in place
    print("finished", out[0])
""")  # ends like any script


def _fmpy() -> str:
    exe = Path(sys.executable).with_name("fmpy")
    return str(exe) if exe.exists() else shutil.which("fmpy")


def _classify(results):
    """(aborts, other failures) of [(returncode, finished, stderr)]."""
    aborts = [r for r in results if r[0] == -signal.SIGABRT and r[1]]
    other = [r for r in results if r[0] != 0 and r not in aborts or not r[1]]
    return aborts, other


def _report(exit_counts, name, aborts):
    exit_counts[name] = (len(aborts), RUNS)
    print(f"{name}: {len(aborts)} of {RUNS} plain exits non-zero (SIGABRT after finishing)")


@pytest.mark.slow
def test_plain_exits_of_an_fmu_script(exit_counts, tmp_path):
    fmu = ensure_fmu(20)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    results = []
    for _ in range(RUNS):
        p = subprocess.run([sys.executable, "-c", SCRIPT, str(fmu)], capture_output=True, text=True,
                           timeout=120, env=env, cwd=tmp_path)
        results.append((p.returncode, p.stdout.startswith("finished"), p.stderr[-2000:]))
    aborts, other = _classify(results)
    _report(exit_counts, "FMU script", aborts)
    assert not other, other[0]
    assert len(aborts) <= MAX_ABORTS, [r[2] for r in aborts]


@pytest.mark.slow
def test_plain_exits_of_fmpy_simulate(exit_counts, tmp_path):
    fmu = ensure_fmu(20)
    results = []
    for i in range(RUNS):
        out = tmp_path / f"r{i}.csv"
        p = subprocess.run([_fmpy(), "simulate", str(fmu), "--stop-time", "0.2", "--output-interval", "0.01",
                            "--output-variables", "l_S", "T_S", "--output-file", str(out)],
                           capture_output=True, text=True, timeout=120, cwd=tmp_path)
        finished = False
        if out.exists():
            with out.open() as f:
                rows = list(csv.reader(f))
            finished = len(rows) == 22 and float(rows[-1][0]) == pytest.approx(0.2)
        results.append((p.returncode, finished, p.stderr[-2000:]))
    aborts, other = _classify(results)
    _report(exit_counts, "fmpy simulate", aborts)
    assert not other, other[0]
    assert len(aborts) <= MAX_ABORTS, [r[2] for r in aborts]
