#!/usr/bin/env bash
# Set up (if needed) and run the main job.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
. .venv/bin/activate
mkdir -p out
tether build-fmu -o out
fmpy simulate out/TetherPlant.fmu --start-values scenario backswing --output-interval 1 \
    --output-file out/backswing_open_loop.csv
echo "main job: wrote out/backswing_open_loop.csv"
