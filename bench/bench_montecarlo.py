"""Benchmark: ``tether montecarlo`` -- 64 dispersed missions (closed loop to the release + entry
to the ground) on 1 and on 2 local worker processes, in the same process run; prints the wall
times and the speed-up (target >= 1.8).

Per-run workload (default): ``static_release`` from a 250 km station (the capsule lands within an
hour of flight), 12 s of closed loop at 0.01 s (n = 20; every run a new capsule mass, so a new
FMU instance) + the entry with the NRLMSIS table atmosphere and J2 -- about 0.5-1 s per run:
meaningful (the FMU, the loop, the entry all run) and quick (the benchmark takes ~2 min).
``--scenario dynamic_release`` flies the 20 km back-swing instead (~900 s of loop per run).
Worker start-up (spawn, FMU load, JIT, astropy/pymsis imports) is excluded: each pool first flies
two warm-up missions per worker.

    python bench/bench_montecarlo.py [--runs 64] [--scenario static_release]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from cosim.config import RunConfig  # noqa: E402
from optimisation import montecarlo as MC  # noqa: E402
from optimisation.executor import make_executor  # noqa: E402
from optimisation.mission import mission_item, run_mission_item  # noqa: E402


def _burn(n: int = 20_000_000) -> float:
    t0 = time.perf_counter()
    s = 0
    for i in range(n):
        s += i
    return time.perf_counter() - t0


def machine_bound() -> float:
    """The speed-up this machine gives right now to two pure-CPU processes over one (the same
    fixed work, 2 x 1 vs 1 x 1 jobs in spawned processes): the ceiling for any 2-worker pool."""
    import concurrent.futures as cf
    import multiprocessing as mp

    with cf.ProcessPoolExecutor(2, mp_context=mp.get_context("spawn")) as pool:
        list(pool.map(_burn, [1000, 1000]))  # start both
        t0 = time.perf_counter()
        list(pool.map(_burn, [20_000_000]))
        t1 = time.perf_counter() - t0
        t0 = time.perf_counter()
        list(pool.map(_burn, [20_000_000, 20_000_000]))
        t2 = time.perf_counter() - t0
    return 2 * t1 / t2


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=64)
    ap.add_argument("--scenario", default="static_release")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    if args.scenario == "static_release":
        cfg = RunConfig(scenario="static_release", t_end=12.0, law="passive", overrides={"h_orbit": 250e3})
    else:
        cfg = RunConfig(scenario=args.scenario, law="passive")
    cfg.validate()
    out = {}
    print(f"load average at the start: {os.getloadavg()[0]:.2f}; machine bound (2 vs 1 CPU processes): "
          f"{machine_bound():.2f}", flush=True)
    for w in (1, 2):
        t0 = time.perf_counter()
        ex = make_executor(workers=w)
        try:
            ex.map(run_mission_item, [mission_item(cfg, tag="warm")] * (2 * w))
            t_start = time.perf_counter() - t0
            doc = MC.run_montecarlo(cfg, args.runs, ex, seed=args.seed)
        finally:
            ex.close()
        s = doc["summary"]
        out[w] = {"wall_runs": doc["wall_runs"], "startup": t_start, "ok": s["runs_ok"], "landed": s["landed"],
                  "loop": sum(r["wall_loop"] for r in doc["rows"]), "entry": sum(r["wall_entry"] for r in doc["rows"])}
        print(f"{w} worker(s): {args.runs} runs in {doc['wall_runs']:.2f} s "
              f"({doc['wall_runs'] / args.runs:.3f} s/run; in the runs: loop {out[w]['loop']:.1f} s, entry "
              f"{out[w]['entry']:.1f} s), start-up + warm-up {t_start:.1f} s, {s['runs_ok']} ok, {s['landed']} landed",
              flush=True)
    sp = out[1]["wall_runs"] / out[2]["wall_runs"]
    bound = machine_bound()
    print(f"speed-up 2 workers / 1 worker: {sp:.2f} (target >= 1.8); the machine's own bound right now "
          f"(2 pure-CPU processes vs 1): {bound:.2f}; load average {os.getloadavg()[0]:.2f}")
    print(json.dumps({"runs": args.runs, "scenario": args.scenario, "results": out, "speedup": sp,
                      "machine_bound": bound}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
