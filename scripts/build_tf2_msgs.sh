#!/usr/bin/env bash
# Build the Python type support of tf2_msgs (TFMessage, TF2Error) into .venv from the .msg files
# in ament/tf2_msgs, with the rosidl generators and ament_cmake of the package index (extra
# `ros-build` of pyproject.toml), cmake and a C/C++ compiler. There is no tf2_msgs wheel; with it
# the bridge publishes /tf and /tf_static live, without it they are recorded only.
# Called by scripts/setup.sh. Skips when tf2_msgs already imports (TF2_MSGS_REBUILD=1: build
# anyway, e.g. after editing ament/tf2_msgs). Never fails set-up: where the
# build cannot run (no cmake or compiler, a generator error) it prints one warning line and
# exits 0 (the log stays in .venv/tf2_msgs_build.log).
set -uo pipefail
cd "$(dirname "$0")/.."
V="$PWD/.venv"
PY="$V/bin/python"
SRC="$PWD/ament/tf2_msgs"
LOG="$V/tf2_msgs_build.log"
if [ -z "${TF2_MSGS_REBUILD:-}" ] && "$PY" -c "import tf2_msgs.msg" >/dev/null 2>&1 \
        && cmp -s "$SRC/msg/TFMessage.msg" "$V/share/tf2_msgs/msg/TFMessage.msg"; then
    exit 0
fi
warn() { echo "setup: warning: tf2_msgs not built ($1; see $LOG): /tf and /tf_static are recorded, not published live" >&2; exit 0; }
for tool in cmake cc c++; do
    command -v "$tool" >/dev/null 2>&1 || { : >"$LOG"; warn "no $tool on PATH"; }
done
BUILD=$(mktemp -d "${TMPDIR:-/tmp}/tf2_msgs_build.XXXXXX")
trap 'rm -rf "$BUILD"' EXIT
export PATH="$V/bin:$PATH" AMENT_PREFIX_PATH="$V${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
{
    cmake -S "$SRC" -B "$BUILD" -DCMAKE_PREFIX_PATH="$V" -DCMAKE_INSTALL_PREFIX="$V" \
        -DPython3_EXECUTABLE="$PY" -DBUILD_TESTING=OFF -DCMAKE_BUILD_TYPE=Release &&
    cmake --build "$BUILD" -j "$(nproc 2>/dev/null || echo 2)" &&
    cmake --install "$BUILD"
} >"$LOG" 2>&1 || warn "the cmake build failed"
env -u AMENT_PREFIX_PATH "$PY" -c "from tf2_msgs.msg import TFMessage; TFMessage()" >>"$LOG" 2>&1 \
    || warn "the built package does not import"
