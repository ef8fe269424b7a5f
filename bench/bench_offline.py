"""Benchmark: the offline closed loop (``tether simulate``) vs the bare plant.

Measured in one process, on one loaded FMU (numba compiled by a warm-up run first):

1. baseline: the bare plant stepping -- ``plant.step(0.0, h)`` 80 000 times, no sensor read,
   no controller (what any loop around this FMU costs at least);
2. :func:`cosim.loop.simulate` of ``backswing`` 800 s at h = 0.01 s with the paper's
   optimised gains, no recording (the optimiser's evaluation); target <= 2 s wall;
3. the same writing the full MCAP recording (every topic every step, as the bridge does);
4. the same with ``record_every=10`` (the reference recordings).

Each is timed ``--repeat`` times, interleaved; medians and minima are printed (the machine is
shared, so the minimum is the less noisy figure) with the ratios to the baseline.

    python bench/bench_offline.py [--t-end 800] [--repeat 3]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--t-end", type=float, default=800.0, help="simulated time [s] (default 800)")
    ap.add_argument("--step", type=float, default=0.01, help="communication step [s] (default 0.01)")
    ap.add_argument("--repeat", type=int, default=3, help="repetitions of each measurement (default 3)")
    args = ap.parse_args(argv)

    from cosim import loop as cosim_loop
    from cosim import plants
    from cosim.config import RunConfig

    cfg = RunConfig(scenario="backswing", n=20, t_end=args.t_end, step=args.step)
    cfg = cfg.with_normalised_gains(-0.275, 101.08).validate()
    N = cfg.n_steps()
    h = cfg.step
    t0 = time.perf_counter()
    plant = plants.load_plant(cfg)
    t_load = time.perf_counter() - t0
    t0 = time.perf_counter()
    cosim_loop.simulate(replace(cfg, t_end=1.0), plant=plant)  # JIT warm-up
    t_warm = time.perf_counter() - t0
    s0 = plants._T0[plant][1]

    def bare() -> float:
        plant.set_state(s0)
        step = plant.step
        t = time.perf_counter()
        for _ in range(N):
            step(0.0, h)
        return time.perf_counter() - t

    tmp = tempfile.mkdtemp(prefix="bench_offline_")

    def closed(record=None, every=1):
        t = time.perf_counter()
        res = cosim_loop.simulate(cfg, plant=plant, record=record, record_every=every)
        wall = time.perf_counter() - t  # includes the recording's close (summary, indexes)
        assert not res.diverged, res.message
        return wall, res

    rows = {"bare plant (baseline)": [], "closed loop": [], "closed loop + recording": [],
            "closed loop + recording every 10th": []}
    sizes = {}
    for i in range(args.repeat):
        rows["bare plant (baseline)"].append(bare())
        w, res = closed()
        rows["closed loop"].append(w)
        p = os.path.join(tmp, f"full{i}.mcap")
        w, _ = closed(p)
        rows["closed loop + recording"].append(w)
        sizes["closed loop + recording"] = os.path.getsize(p)
        p10 = os.path.join(tmp, f"ten{i}.mcap")
        w, _ = closed(p10, 10)
        rows["closed loop + recording every 10th"].append(w)
        sizes["closed loop + recording every 10th"] = os.path.getsize(p10)
        os.remove(p)
        os.remove(p10)
    plant.close()
    os.rmdir(tmp)

    base_min = min(rows["bare plant (baseline)"])
    base_med = statistics.median(rows["bare plant (baseline)"])
    print(f"backswing {args.t_end:g} s at h = {h:g} s: {N} steps, n = {cfg.n} beads, gains (k1/c1, k2/d1) = "
          f"(-0.275, 101.08); FMU load {t_load:.2f} s, JIT warm-up {t_warm:.2f} s; {args.repeat} repeats")
    print(f"{'case':38s} {'median [s]':>10s} {'min [s]':>9s} {'us/step':>8s} {'x bare (min)':>12s}  file")
    for name, v in rows.items():
        med, mn = statistics.median(v), min(v)
        size = f"{sizes[name] / 1e6:.2f} MB" if name in sizes else ""
        print(f"{name:38s} {med:10.3f} {mn:9.3f} {1e6 * mn / N:8.1f} {mn / base_min:12.2f}  {size}")
    cl = min(rows["closed loop"])
    print(f"target: closed loop <= 2 s wall for 800 s -> {'met' if cl * 800.0 / args.t_end <= 2.0 else 'NOT met'} "
          f"({cl * 800.0 / args.t_end:.3f} s for 800 s); controller + sensor read add {1e6 * (cl - base_min) / N:.1f} us/step "
          f"({base_med:.3f} s median baseline)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
