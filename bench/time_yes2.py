"""``tether simulate yes2`` timed: the scenario's whole horizon (n = 20, 0.01 s), no recording,
the closed loop's process CPU and wall time (:attr:`cosim.loop.SimResult.cpu`), after a short
warm-up run that loads the plant and its compiled kernel. Runs the default plant engine (the
FMU's model in this process) and, unless ``--model-only``, the FMU through fmpy (``--plant
fmu``) in the same process, as the baseline: prints one JSON line per engine, the ratio, and
whether the two ended with the same outputs (SHA-256 of every output at t_end).

    PYTHONPATH=. python bench/time_yes2.py [--model-only] [--set K=V ...]
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
from dataclasses import replace

from cosim.config import DEPLOYMENT_K1N, DEPLOYMENT_K2N, RunConfig, controller_parameters, parse_overrides
from cosim.loop import run_loop, simulate
from cosim.plants import checkout
from cosim.transport import InProcess


def timed(cfg: RunConfig) -> dict:
    simulate(replace(cfg, t_end=1.0))  # load and compile outside the timing
    load0 = os.getloadavg()[0]
    with checkout(cfg) as plant:
        r = run_loop(cfg, plant, InProcess(controller_parameters(cfg)))
        sha = hashlib.sha256(plant.outputs().tobytes()).hexdigest()
    return {"engine": cfg.plant.engine_used, "status": r.status, "message": r.message, "steps": r.steps,
            "cpu_s": r.cpu, "wall_s": r.wall, "us_per_step_cpu": 1e6 * r.cpu / max(r.steps, 1), "J_E": r.J_E,
            "outputs_sha256": sha, "load": [load0, os.getloadavg()[0]]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="a plant parameter override")
    ap.add_argument("--model-only", action="store_true", help="time only the default engine (no FMU baseline)")
    a = ap.parse_args()
    cfg = RunConfig(scenario="yes2", law="deployment", overrides=parse_overrides(a.set))
    cfg = cfg.with_normalised_gains(DEPLOYMENT_K1N, DEPLOYMENT_K2N).validate()
    runs = [timed(cfg)]
    print(json.dumps(runs[0]), flush=True)
    if not a.model_only:
        runs.append(timed(replace(cfg, engine="fmu")))
        print(json.dumps(runs[1]), flush=True)
        m, f = runs
        print(f"model / fmu CPU: {m['cpu_s']:.2f} / {f['cpu_s']:.2f} s = {m['cpu_s'] / f['cpu_s']:.3f}; "
              f"same outputs at t_end: {m['outputs_sha256'] == f['outputs_sha256']}")


if __name__ == "__main__":
    main()
