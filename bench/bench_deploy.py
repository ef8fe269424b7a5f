"""Wall time of the whole ``deployment`` mission, plant alone, 0.01 s communication steps.

    python bench/bench_deploy.py [--t-end 3600] [--h 0.01] [--compare]

The preset's constant ``v_reel = 8 m/s`` (``_v_reel``) through ``PlantFMU.step`` (fmpy
low-level API, like bench/bench_fmu.py), release rule as in the preset; wall and process CPU
time, the time spent below/above 8.3 km (where the automatic step passes 0.01 s), and the
final state's key figures (L, release time, chord angle). Target: <= 30 s wall (docs/mission.md).
``--compare``: also the model alone (``TetherModel.advance``, no FMI) with the stabilised
short-tether steps (RKC2) and without (RK4 at its automatic step, the scheme before), same
process: CPU time and the largest differences of the 1 s samples, and the energy balance.
"""
from __future__ import annotations

import argparse
import sys
import time

from fmu_tether import layout as L
from fmu_tether import params as P
from fmu_tether.host import PlantFMU, ensure_fmu


def compare(t_end: float, h: float, n: int) -> None:
    import numpy as np

    from fmu_tether.model import TetherModel

    values = P.resolve("deployment", None, n)
    v = float(P.SCENARIOS["deployment"]["_v_reel"])
    names = ("L_dep", "r_P", "u_P", "theta_P", "T_S", "E_mech", "W_act", "W_diss", "W_reel", "E_paid")
    res = {}
    for stab in (False, True):
        m = TetherModel(values, n)
        m.stabilised = stab
        rec = []
        every = int(round(1.0 / h))
        c0 = time.process_time()
        for k in range(int(round(t_end / h))):
            if not m.advance(h, 0.0, v_reel=v):
                raise SystemExit(f"step {k} failed")
            if (k + 1) % every == 0:
                o = m.refresh_outputs()
                rec.append([o[L.O[x]] for x in names])
        res[stab] = (np.array(rec), time.process_time() - c0, m.released, m.t_release)
    a, b = res[True][0], res[False][0]
    print(f"model alone, {t_end:.0f} s at {h} s: cpu RK4 {res[False][1]:.2f} s, stabilised {res[True][1]:.2f} s; "
          f"release at {res[False][3]:.2f} s / {res[True][3]:.2f} s")
    for i, nm in enumerate(names[:5]):
        print(f"  {nm}: max |diff| {np.abs(a[:, i] - b[:, i]).max():.3g} (range {np.ptp(b[:, i]):.3g})")
    for stab in (False, True):
        r = res[stab][0]
        B = r[:, 6] - r[:, 7] - r[:, 8] + r[:, 9]
        err = (r[:, 5] - r[0, 5]) - (B - B[0])
        print(f"  {'stabilised' if stab else 'RK4'}: energy balance max |err| {np.abs(err).max():.3g} J "
              f"(E_paid {r[-1, 9]:.4g} J, W_reel {r[-1, 8]:.4g} J)")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--t-end", type=float, default=None, help="default: the preset's (3600 s)")
    ap.add_argument("--h", type=float, default=0.01)
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--compare", action="store_true", help="also the model alone, RK4 vs stabilised")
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
    if args.compare:
        compare(t_end, args.h, args.n)
    return 0


if __name__ == "__main__":
    sys.exit(main())
