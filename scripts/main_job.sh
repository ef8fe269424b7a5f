#!/usr/bin/env bash
# Set up (if needed) and run the main job: the live closed-loop co-simulation of the back-swing
# (bridge + winch controller as two ROS 2 processes over DDS, 800 s at 0.01 s, the paper's
# optimised gains), its MCAP recording, and the analysis of that recording.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. .venv/bin/activate
mkdir -p out
tether build-fmu -o out
tether run backswing --k1n -0.275 --k2n 101.08 -o out/backswing_live.mcap --overwrite
tether analyse out/backswing_live.mcap --plots out/figures
tether analyse out/backswing_live.mcap --json > out/backswing_live.json
echo "main job: recording out/backswing_live.mcap, figures out/figures/, metrics out/backswing_live.json"
