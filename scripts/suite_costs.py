"""The suite's cost table, ``tests/file_costs.json``: seconds of each test file (setup, call and
teardown of its tests summed), from the ``--durations=0`` report of one or more full runs.

tests/conftest.py orders the collected files by this table, the costliest first, so that under
``pytest -n 3 --dist loadfile`` (``bash scripts/test.sh``) the long files start at once and the last
work handed out is short (longest-processing-time-first scheduling); a file missing from the table
counts as ``UNKNOWN_FILE_COST`` (tests/conftest.py) seconds.

    bash scripts/test.sh --durations=0 | tee /tmp/run1.txt      # one or more full runs
    .venv/bin/python scripts/suite_costs.py /tmp/run1.txt [/tmp/run2.txt ...] > tests/file_costs.json

With several reports the mean is taken. Only the order matters, so the table needs refreshing
only when a file's cost changes a lot.
"""
from __future__ import annotations

import json
import re
import sys
from collections import defaultdict
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1] / "tests"

_LINE = re.compile(r"^(\d+(?:\.\d+)?)s (?:setup|call|teardown)\s+(tests/[^:]+\.py)::")


def file_seconds(text: str) -> dict[str, float]:
    """{file name: seconds} of one ``--durations`` report."""
    out: dict[str, float] = defaultdict(float)
    for line in text.splitlines():
        m = _LINE.match(line)
        if m:
            out[m.group(2).removeprefix("tests/")] += float(m.group(1))
    return dict(out)


def main(paths: list[str]) -> int:
    if not paths:
        print(__doc__, file=sys.stderr)
        return 2
    runs = []
    for p in paths:
        with open(p) as f:
            runs.append(file_seconds(f.read()))
        if not runs[-1]:
            print(f"{p}: no --durations lines (run pytest with --durations=0)", file=sys.stderr)
            return 1
    # a file of the suite with no line ran all its tests in < 5 ms each: 0 s, not unknown
    names = sorted(set().union(*runs) | {p.name for p in TESTS.glob("test_*.py")})
    mean = {n: sum(r.get(n, 0.0) for r in runs) / len(runs) for n in names}
    table = {n: round(s, 1) for n, s in sorted(mean.items(), key=lambda kv: -kv[1])}
    json.dump(table, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
