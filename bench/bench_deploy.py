"""Wall time of the whole ``deployment`` mission, plant alone, 0.01 s communication steps.

    python bench/bench_deploy.py [--t-end 3600] [--h 0.01]

The preset's constant ``v_reel = 8 m/s`` (``_v_reel``) through ``PlantFMU.step`` (fmpy
low-level API, like bench/bench_fmu.py), release rule as in the preset; wall and process CPU
time, the time spent below/above 8.3 km (where the automatic step passes 0.01 s), and the
final state's key figures (L, release time, chord angle). Issue 10 target: <= 30 s wall.
"""
from __future__ import annotations

import argparse
import sys
import time

from fmu_tether import layout as L
from fmu_tether import params as P
from fmu_tether.host import PlantFMU, ensure_fmu


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--t-end", type=float, default=None, help="default: the preset's (3600 s)")
    ap.add_argument("--h", type=float, default=0.01)
    ap.add_argument("--n", type=int, default=20)
    args = ap.parse_args(argv)
    sc = "deployment"
    meta = P.SCENARIOS[sc]
    t_end = float(meta["_t_end"]) if args.t_end is None else args.t_end
    v = float(meta["_v_reel"])
    steps = int(round(t_end / args.h))
    path = ensure_fmu(args.n)
    with PlantFMU(path, sc) as plant:
        plant.step(0.0, args.h, v)  # warm-up (JIT from the cache)
        t0, c0 = time.perf_counter(), time.process_time()
        t_short = None
        iL = L.O["L_dep"]
        for k in range(steps - 1):
            if not plant.step(0.0, args.h, v):
                raise SystemExit(f"step {k} discarded")
            if t_short is None and k % 100 == 0 and plant.scalars()[iL] >= 8.3e3:
                t_short = time.perf_counter() - t0
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        s = plant.scalars()
        print(f"deployment, n = {args.n}, {steps} steps of {args.h} s ({t_end:.0f} s), v_reel = {v} m/s: "
              f"wall {wall:.2f} s, cpu {cpu:.2f} s (first {t_short if t_short is None else round(t_short, 2)} s "
              f"wall until L >= 8.3 km); end: L = {s[iL]:.1f} m, released {s[L.O['released']]:.0f} "
              f"at {s[L.O['t_release']]:.2f} s, theta_P {s[L.O['theta_P']]:.4f} rad")
    return 0


if __name__ == "__main__":
    sys.exit(main())
