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
# The plant's numba kernels, compiled once and side by side before the workers start (cold, each
# process that first steps a plant pays about a minute of CPU per variant, and concurrent ones pay twice).
.venv/bin/python -m fmu_tether.warm --fmu & warm_fmu=$!
.venv/bin/python -m fmu_tether.warm --model & warm_model=$!
wait "$warm_fmu"
wait "$warm_model"
marks=()
if [ "${1:-}" = "--fast" ]; then
    shift
    marks=(-m "not proc and not slow")
fi
exec .venv/bin/python -m pytest -q -ra -n "${TEST_WORKERS:-2}" "${marks[@]}" "$@"
