#!/usr/bin/env bash
# Set up a fresh machine: a virtual environment in .venv with tether-sim and everything it needs
# (ROS 2 Jazzy rclpy wheels, fmpy, pythonfmu, numba, mcap, ...) from the package index, and the
# Python type support of tf2_msgs built from its .msg files (scripts/build_tf2_msgs.sh).
# Idempotent: re-running only reinstalls the project itself.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    "$PY" -m venv .venv
    .venv/bin/python -m pip install -q --upgrade pip
fi
.venv/bin/python -m pip install -q ".[dev,ros-build]" 2>&1 | grep -v -e "^WARNING: Location" -e "^$" || true
.venv/bin/python -c "import orbit, fmu_tether, control, msgs_conv, ros_nodes, cosim, analysis, optimisation, tether_cli.main, tether_sim" \
    || { echo "setup: tether-sim did not install" >&2; exit 1; }
# SETUP_WARM=1 (scripts/test.sh): compile the plant's numba kernels (the FMU's copy and the
# package's own, python -m fmu_tether.warm) while tf2_msgs builds: a cold compile costs about
# 100 s of CPU per copy in the first process that steps a plant, and concurrent ones pay twice.
warm=()
if [ "${SETUP_WARM:-0}" = 1 ]; then
    .venv/bin/python -m fmu_tether.warm --fmu & warm+=($!)
    .venv/bin/python -m fmu_tether.warm --model & warm+=($!)
fi
bash scripts/build_tf2_msgs.sh
for pid in "${warm[@]}"; do
    wait "$pid"
done
