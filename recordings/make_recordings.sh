#!/usr/bin/env bash
# Re-make the reference recordings of this directory (see README.md). Run from anywhere with
# the project's environment active; takes about half a minute on one core.
set -u
cd "$(dirname "$0")"
run() { echo "+ tether simulate $*"; tether simulate "$@" --no-progress --overwrite | grep -E "^(run|J_E|J_L|recording)"; }
# Fig. 3: station-keeping, n = 50, 3 orbits, no control; 2 s steps (the FMU sub-steps internally)
run stationkeeping --law passive --step 2 --beads-every 25 -o stationkeeping.mcap
# Fig. 4: 3-D swing, 2 orbits, no control (the preset's small longitudinal vibration, strain_0 = 5e-4)
run swing3d --law passive --step 2 --beads-every 10 -o swing3d.mcap
# Fig. 5: back-swing to the 800 s cut-off at 0.01 s steps, initial and optimised gains (the paper's)
run backswing --k1n 0 --k2n 10 --record-every 10 -o backswing_initial.mcap
run backswing --k1n -0.275 --k2n 101.08 --record-every 10 -o backswing_optimised.mcap
ls -l *.mcap
