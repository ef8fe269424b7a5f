"""Where the suite's time goes: a pytest plugin that records, per test, its worker, its start and
end (wall clock) and its CPU time (this process and its waited children), and a report of the
files by worker and time (which files finish last, how busy each worker is).

    SUITE_TIMELINE=/tmp/tl PYTHONPATH=scripts bash scripts/test.sh -p suite_timeline
    .venv/bin/python scripts/suite_timeline.py /tmp/tl            # files in order of start
    .venv/bin/python scripts/suite_timeline.py /tmp/tl --by-cpu   # costliest first

Each worker appends JSON lines to SUITE_TIMELINE/<worker>.jsonl (remove the folder between runs).
CPU time of a child counts once the child is waited for; processes a test leaves running (or
that are not its children) do not count.
"""
from __future__ import annotations

import glob
import json
import os
import sys
import time

_OUT = os.environ.get("SUITE_TIMELINE")
_WORKER = os.environ.get("PYTEST_XDIST_WORKER", "main")
_file = None

if _OUT:
    import pytest

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item, nextitem):
        global _file
        if _file is None:
            os.makedirs(_OUT, exist_ok=True)
            _file = open(os.path.join(_OUT, f"{_WORKER}.jsonl"), "a", buffering=1)
        t0, c0 = time.time(), os.times()
        yield
        t1, c1 = time.time(), os.times()
        own = (c1.user + c1.system) - (c0.user + c0.system)
        kids = (c1.children_user + c1.children_system) - (c0.children_user + c0.children_system)
        _file.write(json.dumps({"id": item.nodeid, "w": _WORKER, "t0": t0, "t1": t1, "cpu": own + kids}) + "\n")


def report(folder: str, by_cpu: bool = False) -> None:
    rows = [json.loads(line) for f in glob.glob(os.path.join(folder, "*.jsonl")) for line in open(f)]
    if not rows:
        sys.exit(f"{folder}: no timeline (run pytest with -p suite_timeline and SUITE_TIMELINE={folder})")
    T0, T1 = min(r["t0"] for r in rows), max(r["t1"] for r in rows)
    files: dict[str, dict] = {}
    for r in sorted(rows, key=lambda r: r["t0"]):
        e = files.setdefault(r["id"].split("::")[0], {"w": r["w"], "t0": r["t0"], "t1": r["t1"], "cpu": 0.0, "n": 0})
        e["t1"] = max(e["t1"], r["t1"])
        e["cpu"] += r["cpu"]
        e["n"] += 1
    busy: dict[str, float] = {}
    for r in rows:
        busy[r["w"]] = busy.get(r["w"], 0.0) + r["t1"] - r["t0"]
    print(f"first start to last end: {T1 - T0:.0f} s; CPU {sum(e['cpu'] for e in files.values()):.0f} s "
          f"in {len(rows)} tests; busy per worker [s]: " + ", ".join(f"{w} {b:.0f}" for w, b in sorted(busy.items())))
    print(f"{'file':40s} {'worker':6s} {'start':>6s} {'end':>6s} {'cpu':>6s} {'tests':>5s}")
    order = sorted(files.items(), key=(lambda kv: -kv[1]["cpu"]) if by_cpu else (lambda kv: kv[1]["t0"]))
    for name, e in order:
        print(f"{name:40s} {e['w']:6s} {e['t0'] - T0:6.0f} {e['t1'] - T0:6.0f} {e['cpu']:6.1f} {e['n']:5d}")


if __name__ == "__main__":
    import signal

    signal.signal(signal.SIGPIPE, signal.SIG_DFL)  # | head
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    report(sys.argv[1], by_cpu="--by-cpu" in sys.argv[2:])
