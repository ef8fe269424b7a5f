"""Fly the yes2 mission (or a variant) to the ground and print its figures: stage times and
lengths, the swing at each stage end, the release, the perigee, the landing; loop wall and CPU
time. ``python bench/run_yes2.py [NAME] [--stages YAML] [--set K=V ...] [--release-time T]`` (NAME
labels the line).

The machine may be loaded: the CPU time of the loop is the figure to compare.
"""
from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from cosim.config import DEPLOYMENT_K1N, DEPLOYMENT_K2N, RunConfig, parse_overrides
from control import deployment as D
from fmu_tether.layout import O
from optimisation.mission import fly


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("name", nargs="?", default="yes2")
    ap.add_argument("--stages", default=None)
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--t-end", type=float, default=None)
    ap.add_argument("--release-time", type=float, default=None,
                    help="release by the controller's rule time at this instant [s] instead of at the vertical")
    a = ap.parse_args()
    dep = {} if a.stages is None else {"deploy_stages": D.stages_text(a.stages)}
    rel = {} if a.release_time is None else {"release_rule": "time", "release_time": a.release_time}
    cfg = RunConfig(scenario="yes2", law="deployment", deployment=dep, overrides=parse_overrides(a.set), t_end=a.t_end,
                    **rel)
    cfg = cfg.with_normalised_gains(DEPLOYMENT_K1N, DEPLOYMENT_K2N)
    samples = []
    k = [0]

    def watch(plant, ctrl):
        k[0] += 1
        if k[0] % 100 == 0:
            sc = plant.scalars()
            samples.append((plant.time, sc[O["L_dep"]], sc[O["theta_P"]], sc[O["T_S"]], sc[O["d_SP"]]))

    c0, t0 = time.process_time(), time.perf_counter()
    holder = {}

    def watch2(plant, ctrl):
        holder["ctrl"] = ctrl
        watch(plant, ctrl)

    r = fly(cfg, entry={}, watch=watch2)
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    ctrl = holder["ctrl"]
    s = np.array(samples)
    ev = ctrl.deploy.events
    stages = []
    for e in ev:
        i = int(np.searchsorted(s[:, 0], e[0])) if len(s) else 0
        i = min(i, len(s) - 1)
        stages.append({"t": e[0], "index": e[1], "kind": e[2], "L": e[3], "theta_deg": math.degrees(s[i, 2])})
    t_rel = r["t_release"]
    taut = s[(s[:, 0] > 5640.0) & (s[:, 0] < t_rel)] if len(s) else s
    out = {"name": a.name, "stages_events": stages, "t_release": t_rel, "perigee_km": r["perigee_alt"] / 1e3,
           "landing": r["landing"], "entry": r["entry"], "status": r["status"], "message": r["message"],
           "theta_max_stage2_deg": float(np.degrees(taut[:, 2].max())) if len(taut) else None,
           "T_min_stage2_N": float(taut[:, 3].min()) if len(taut) else None,
           "slack_samples_stage2": int((taut[:, 3] <= 0).sum()) if len(taut) else None,
           "loop_wall_s": r["wall_loop"], "entry_wall_s": r["wall_entry"], "cpu_s": cpu, "wall_s": wall,
           "steps": int(round(r["t_state"] / cfg.step))}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
