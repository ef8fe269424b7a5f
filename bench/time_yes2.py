"""``tether simulate yes2`` timed: the scenario's whole horizon (n = 20, 0.01 s), no recording,
the closed loop's process CPU and wall time (:attr:`cosim.loop.SimResult.cpu`), after a short
warm-up run that loads the FMU and its compiled kernel. Prints one JSON line and the load.

    PYTHONPATH=. python bench/time_yes2.py [--set K=V ...]
"""
from __future__ import annotations

import argparse
import json
import os

from cosim.config import DEPLOYMENT_K1N, DEPLOYMENT_K2N, RunConfig, parse_overrides
from cosim.loop import simulate


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--set", action="append", default=[])
    a = ap.parse_args()
    cfg = RunConfig(scenario="yes2", law="deployment", overrides=parse_overrides(a.set))
    cfg = cfg.with_normalised_gains(DEPLOYMENT_K1N, DEPLOYMENT_K2N)
    from dataclasses import replace
    simulate(replace(cfg, t_end=1.0))  # load and compile outside the timing
    load0 = os.getloadavg()[0]
    r = simulate(cfg)
    print(json.dumps({"status": r.status, "message": r.message, "steps": r.steps, "cpu_s": r.cpu, "wall_s": r.wall,
                      "us_per_step_cpu": 1e6 * r.cpu / max(r.steps, 1), "load": [load0, os.getloadavg()[0]]}))


if __name__ == "__main__":
    main()
