"""Benchmark: the full backswing gain optimisation (800 s at 0.01 s) on 1 and 2 local workers.

Prints, for each worker count: wall time, closed-loop runs, SLSQP iterations and batches, and
the speed-up of 2 workers over 1; as baselines measured in the same run: one closed-loop
evaluation in this process (a loaded plant, rewound), and the ideal wall time runs x that.
The nominal problem has 2 design variables, so one SLSQP iteration is 1 run (criterion) + 2
runs (forward-difference gradient, in parallel): with 2 workers that is 2 rounds instead of 3,
an upper bound of 1.5 for the speed-up whatever the executor. ``--robust`` (8 scenarios:
8 + 16 runs per iteration) is the many-evaluation workload; it is benchmarked on a shorter
horizon (``--robust-t-end``, default 200 s) to keep the benchmark under ~10 minutes.

    python bench/bench_optimise.py                 # nominal 800 s + robust 200 s
    python bench/bench_optimise.py --skip-robust
Worker start-up (spawn, FMU load, JIT) is excluded from the timings and reported separately.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from optimisation import optimise as optim  # noqa: E402
from cosim.loop import simulate  # noqa: E402
from cosim.plants import load_plant  # noqa: E402
from optimisation.executor import make_executor  # noqa: E402
from cosim.config import RunConfig  # noqa: E402


def _burn(n: int = 5_000_000) -> float:
    t0 = time.perf_counter()
    s = 0
    for i in range(n):
        s += i
    return time.perf_counter() - t0


def machine_speedup(repeat: int = 3) -> float:
    """What 2 processes get over 1 on this machine right now (a pure-Python loop, no I/O): the
    ceiling for any 2-worker speed-up while other programs share the cores."""
    import concurrent.futures as cf
    import multiprocessing as mp

    best = 0.0
    with cf.ProcessPoolExecutor(2, mp_context=mp.get_context("spawn")) as pool:
        list(pool.map(_burn, [10_000] * 2))
        for _ in range(repeat):
            t0 = time.perf_counter()
            pool.submit(_burn).result()
            t1 = time.perf_counter() - t0
            t0 = time.perf_counter()
            list(pool.map(_burn, [5_000_000] * 2))
            t2 = time.perf_counter() - t0
            best = max(best, 2 * t1 / t2)
    return best


def single_eval(base: RunConfig, repeat: int = 3) -> float:
    cfg = base.with_normalised_gains(*optim.DEFAULT_START)
    plant = load_plant(cfg)
    simulate(cfg, plant=plant)  # warm
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        simulate(cfg, plant=plant)
        best = min(best, time.perf_counter() - t0)
    plant.close()
    return best


def one(prob: optim.Problem, workers: int) -> dict:
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    ex = make_executor(workers=workers, warm=[c.config(prob.base, *prob.start) for c in prob.cases])
    t_start = time.perf_counter() - t0
    try:
        r = optim.optimise(prob, ex, progress=False)
    finally:
        ex.close()
    return {"workers": workers, "wall": r.wall, "startup": t_start, "runs": r.evaluations,
            "iterations": r.iterations, "k1n": r.k1n, "k2n": r.k2n, "J_opt": r.J_opt, "J_start": r.J_start,
            "ratio": r.ratio, "success": r.success, "message": r.message, "at_bound": r.at_bound,
            "margin": {k: v["rel_increase"] for k, v in r.margin.items()},
            "run_mean": r.run_wall / max(r.evaluations, 1), "batches": r.batches,
            "load": (load0, os.getloadavg()[0])}


def batch_speedup(base: RunConfig, workers: list[int], runs: int = 16, repeat: int = 3) -> dict:
    """One executor batch of ``runs`` independent closed-loop runs (the shape of a robust
    gradient: 2 x 8 scenarios), on each worker count; best of ``repeat``, pools interleaved so
    that a change of the machine's load hits both alike."""
    from optimisation.executor import config_to_item, evaluate_config

    items = [config_to_item(base.with_normalised_gains(-0.1 * (i % 4), 10.0 + 5.0 * i)) for i in range(runs)]
    pools = {w: make_executor(workers=w, warm=base) for w in workers}
    best = {w: math.inf for w in workers}
    try:
        ref = None
        for _ in range(repeat):
            for w, ex in pools.items():
                t0 = time.perf_counter()
                out = ex.map(evaluate_config, items)
                best[w] = min(best[w], time.perf_counter() - t0)
                vals = [r["J_L"] for r in out]
                assert ref is None or vals == ref, "results differ between worker counts"
                ref = vals
    finally:
        for ex in pools.values():
            ex.close()
    print(f"\n== one batch of {runs} runs ({base.horizon():g} s each), best of {repeat}")
    for w in workers:
        print(f"{w:7d} workers: {best[w]:7.2f} s" + (f"   speed-up {best[workers[0]] / best[w]:.2f}x" if w != workers[0] else ""))
    return {"runs": runs, "wall": best, "speedup": best[workers[0]] / best[workers[-1]]}


def report(title: str, rows: list[dict], t1: float) -> dict:
    print(f"\n== {title}")
    print(f"{'workers':>7} {'wall [s]':>9} {'start [s]':>9} {'runs':>5} {'iter':>4} {'batches':>7} {'run [s]':>7} "
          f"{'ideal [s]':>9} {'eff':>5} {'busy':>5} {'load':>9}  result")
    for r in rows:
        ideal = r["runs"] * t1 / r["workers"]
        print(f"{r['workers']:7d} {r['wall']:9.1f} {r['startup']:9.1f} {r['runs']:5d} {r['iterations']:4d} "
              f"{r['batches']:7d} {r['run_mean']:7.3f} {ideal:9.1f} {ideal / r['wall']:5.2f} "
              f"{r['run_mean'] * r['runs'] / (r['workers'] * r['wall']):5.2f} "
              f"{r['load'][0]:4.1f}-{r['load'][1]:<4.1f}  k1/c1 = {r['k1n']:.5g}, k2/d1 = {r['k2n']:.5g}, "
              f"ratio {r['ratio']:.6f}")
    print("(run [s]: mean wall time of one run inside the workers -- it grows when the cores are shared; "
          "ideal: runs x baseline / workers; eff = ideal / wall; busy: fraction of the wall time the workers "
          "spent in runs = runs x run / (workers x wall); load: 1-min load average before-after)")
    same = all((r["k1n"], r["k2n"], r["J_opt"]) == (rows[0]["k1n"], rows[0]["k2n"], rows[0]["J_opt"]) for r in rows)
    out = {"rows": rows, "identical_results": same}
    if len(rows) >= 2:
        s = rows[0]["wall"] / rows[-1]["wall"]
        out["speedup"] = s
        print(f"speed-up {rows[-1]['workers']} workers over {rows[0]['workers']}: {s:.2f}x "
              f"(identical results: {same})")
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--t-end", type=float, default=800.0, help="nominal horizon [s] (default 800)")
    ap.add_argument("--robust-t-end", type=float, default=200.0, help="robust horizon [s] (default 200)")
    ap.add_argument("--skip-robust", action="store_true")
    ap.add_argument("--skip-nominal", action="store_true")
    ap.add_argument("--skip-batch", action="store_true")
    ap.add_argument("--workers", default="1,2", help="worker counts (default 1,2)")
    ap.add_argument("--json", default=None, help="write the figures to this JSON file")
    a = ap.parse_args()
    workers = [int(w) for w in a.workers.split(",")]
    print(f"bench_optimise: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}")
    res = {"machine_before": machine_speedup()}
    print(f"machine: 2 busy processes vs 1 (pure-Python loop) -> {res['machine_before']:.2f}x "
          f"(the ceiling for any 2-worker speed-up right now)")
    if not a.skip_nominal:
        base = RunConfig(scenario="backswing", t_end=a.t_end)
        t1 = single_eval(base)
        print(f"baseline: one closed-loop run backswing {a.t_end:g} s at 0.01 s in this process: {t1:.3f} s")
        rows = [one(optim.Problem(base), w) for w in workers]
        res["nominal"] = report(f"nominal backswing optimisation, {a.t_end:g} s (structural bound on the speed-up: about 1.5)", rows, t1)
        res["nominal"]["single_eval"] = t1
        r = rows[-1]
        print(f"optimum k1/c1 = {r['k1n']:.6g}, k2/d1 = {r['k2n']:.6g}: J_L {r['J_start']:.8g} -> {r['J_opt']:.8g} "
              f"(ratio {r['ratio']:.6f}); {r['message']}; at bound: {r['at_bound'] or 'none'}; "
              f"margin {json.dumps({k: round(v, 6) for k, v in r['margin'].items()})}")
    if not a.skip_batch:
        res["batch"] = batch_speedup(RunConfig(scenario="backswing", t_end=a.robust_t_end), workers)
    if not a.skip_robust:
        base = RunConfig(scenario="backswing", t_end=a.robust_t_end)
        t1 = single_eval(base)
        print(f"\nbaseline: one closed-loop run backswing {a.robust_t_end:g} s in this process: {t1:.3f} s")
        prob = optim.Problem(base, cases=optim.robust_cases(base))
        rows = [one(prob, w) for w in workers]
        res["robust"] = report(f"robust optimisation, 8 scenarios, {a.robust_t_end:g} s", rows, t1)
        res["robust"]["single_eval"] = t1
    res["machine_after"] = machine_speedup()
    print(f"\nmachine: 2 busy processes vs 1 -> {res['machine_after']:.2f}x at the end "
          f"({res['machine_before']:.2f}x at the start)")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
