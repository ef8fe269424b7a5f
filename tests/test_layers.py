"""The import direction of DESIGN.md's Layout: no module of fmu_tether, msgs_conv or
ros_nodes imports the analysis, the optimisation or the CLI, and the core (cosim) imports
neither the analysis, the optimisation nor the CLI. Each module is imported in a fresh
interpreter and its sys.modules inspected (the real import graph, function-level imports
that ran at import time included)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
UPPER = ("analysis", "optimisation", "tether_cli", "tether_sim")
LOWER = ("fmu_tether", "msgs_conv", "ros_nodes")

PROBE = r"""
import importlib, json, sys
for name in sys.argv[1:]:
    importlib.import_module(name)
print(json.dumps(sorted(m for m in sys.modules if m.split(".")[0] in %r)))
"""


def _modules(pkg: str) -> list[str]:
    return sorted(f"{pkg}.{p.stem}" for p in (ROOT / pkg).glob("*.py") if p.stem != "__init__")


def _imported(module: str, upper) -> list[str]:
    r = subprocess.run([sys.executable, "-c", PROBE % (tuple(upper),), module], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, f"importing {module} failed:\n{r.stderr[-2000:]}"
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_lower_layers_import_no_analysis_optimisation_or_cli():
    mods = [m for pkg in LOWER for m in _modules(pkg)]
    assert "ros_nodes.bridge" in mods and "msgs_conv.reader" in mods and "fmu_tether.host" in mods
    # one interpreter per package keeps this fast; a hit is then traced to its module
    for pkg in LOWER:
        r = subprocess.run([sys.executable, "-c", PROBE % (UPPER,), *_modules(pkg)], cwd=ROOT,
                           capture_output=True, text=True, timeout=180)
        assert r.returncode == 0, r.stderr[-2000:]
        hits = json.loads(r.stdout.strip().splitlines()[-1])
        if hits:
            culprits = {m: _imported(m, UPPER) for m in _modules(pkg)}
            raise AssertionError(f"{pkg} imports upper layers: " + str({m: h for m, h in culprits.items() if h}))


def test_core_imports_no_analysis_optimisation_or_cli():
    r = subprocess.run([sys.executable, "-c", PROBE % (UPPER,), *_modules("cosim")], cwd=ROOT,
                       capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr[-2000:]
    assert json.loads(r.stdout.strip().splitlines()[-1]) == []


def test_the_probe_sees_an_upward_import():
    """The check can fail: the CLI's simulate command imports the core, and analysis.plots
    imports analysis.report (an import the probe must report)."""
    assert "analysis.report" in _imported("analysis.plots", UPPER)
    assert "cosim.loop" in _imported("tether_cli.cmd_simulate", ("cosim",))


def test_only_the_cli_may_import_the_python_api():
    """tether_sim (the Python API) is the top of the graph, beside the CLI: no library package
    imports it (it may import them all)."""
    for pkg in ("analysis", "optimisation"):
        r = subprocess.run([sys.executable, "-c", PROBE % (("tether_sim",),), *_modules(pkg)], cwd=ROOT,
                           capture_output=True, text=True, timeout=180)
        assert r.returncode == 0, r.stderr[-2000:]
        assert json.loads(r.stdout.strip().splitlines()[-1]) == [], pkg
    assert "tether_sim.api" in _imported("tether_sim", ("tether_sim",))


def test_the_launcher_does_not_load_rclpy():
    """cosim.live (``tether run``) starts the ROS processes; it needs no rclpy itself."""
    assert _imported("cosim.live", ("rclpy",)) == []
