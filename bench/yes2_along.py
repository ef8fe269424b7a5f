"""``tether simulate yes2`` (the whole horizon, n = 20, 0.01 s, no recording) with the process CPU
noted every ``--every`` simulated seconds -- where the time goes along the mission -- and, at the
end, the run's outcome and a SHA-256 of every FMU output at t_end: run it in two trees
(``PYTHONPATH=<tree>``) to check that a speed change left the mission bit for bit as it was.

    PYTHONPATH=. python bench/yes2_along.py [--every 250] [--t-end 1750]
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import time
from dataclasses import replace

from cosim.config import DEPLOYMENT_K1N, DEPLOYMENT_K2N, RunConfig, controller_parameters
from cosim.loop import run_loop, simulate
from cosim.plants import checkout
from cosim.transport import InProcess


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--every", type=float, default=250.0, help="simulated seconds between CPU notes")
    ap.add_argument("--t-end", type=float, default=None, help="end of the run [s] (default: the scenario's)")
    a = ap.parse_args()
    cfg = RunConfig(scenario="yes2", law="deployment").with_normalised_gains(DEPLOYMENT_K1N, DEPLOYMENT_K2N)
    if a.t_end is not None:
        cfg = replace(cfg, t_end=a.t_end)
    cfg = cfg.validate()
    simulate(replace(cfg, t_end=1.0))  # load and compile outside the timing
    every = max(1, round(a.every / cfg.step))
    marks = []
    tr = InProcess(controller_parameters(cfg))
    load0 = os.getloadavg()[0]
    with checkout(cfg, None) as plant:
        c0 = time.process_time()
        r = run_loop(cfg, plant, tr, progress=lambda k: marks.append((k * cfg.step, time.process_time())),
                     progress_every=every)
        out = plant.outputs()
        names = list(plant.output_names)
    t_prev, c_prev = 0.0, c0
    for t, c in marks:
        if t > t_prev:
            print(f"t {t_prev:7.0f} .. {t:7.0f} s  CPU {c - c_prev:6.2f} s  (cumulative {c - c0:6.2f} s)  "
                  f"{1e6 * (c - c_prev) / ((t - t_prev) / cfg.step):7.1f} us/step")
        t_prev, c_prev = t, c
    print(json.dumps({"status": r.status, "cpu_s": r.cpu, "wall_s": r.wall, "t_release": tr.controller.release.t_decided,
                      "perigee_alt_P": float(out[names.index("perigee_alt_P")]), "J_E": r.J_E, "J_L": r.J_L,
                      "outputs_sha256": hashlib.sha256(out.tobytes()).hexdigest(),
                      "load": [load0, os.getloadavg()[0]]}))


if __name__ == "__main__":
    main()
