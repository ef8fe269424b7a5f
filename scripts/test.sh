#!/usr/bin/env bash
# Set up (if needed), lint, and run the test suite.
#   bash scripts/test.sh            the whole suite (what CI runs), in parallel workers
#   bash scripts/test.sh --fast     the pure and in-process tests only (no test that starts a
#                                   process, none marked slow): the edit-test loop
# Further arguments go to pytest (e.g. -k NAME, tests/test_x.py). TEST_WORKERS sets the number of
# pytest-xdist workers (default 3 on the 2 cores: with 2 the suite used 172 % of the 2 cores, the
# rest waiting on processes and DDS discovery; 0 runs in this process). --dist loadfile: a test
# file runs in one worker, so its module fixtures (a whole optimisation, two live rigs) run once.
# The files are handed out costliest first (tests/conftest.py, tests/file_costs.json), so the long
# ones start at once and the workers finish together.
set -euo pipefail
cd "$(dirname "$0")/.."
# the set-up also compiles the plant's numba kernels once, before the workers start (SETUP_WARM)
SETUP_WARM=1 bash scripts/setup.sh
.venv/bin/ruff check .
marks=()
if [ "${1:-}" = "--fast" ]; then
    shift
    marks=(-m "not proc and not slow")
fi
exec .venv/bin/python -m pytest -q -ra -n "${TEST_WORKERS:-3}" --dist loadfile "${marks[@]}" "$@"
