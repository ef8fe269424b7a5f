#!/usr/bin/env bash
# Set up (if needed), lint, and run the test suite.
#   bash scripts/test.sh            the whole suite (what CI runs), in parallel workers
#   bash scripts/test.sh --fast     the pure and in-process tests only (no test that starts a
#                                   process, none marked slow): the edit-test loop
# Further arguments go to pytest (e.g. -k NAME, tests/test_x.py). TEST_WORKERS sets the number of
# pytest-xdist workers (default 2; 0 runs in this process).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/ruff check .
marks=()
if [ "${1:-}" = "--fast" ]; then
    shift
    marks=(-m "not proc and not slow")
fi
exec .venv/bin/python -m pytest -q -ra -n "${TEST_WORKERS:-2}" "${marks[@]}" "$@"
