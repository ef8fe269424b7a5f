"""The yes2 stage choices of docs/mission.md ("Stage 2 taut"), as run:

* ``stage2 A_PAY [T_END] [STEP]``: the yes2 plant hanging at 3.5 km (``L_T`` 3500 m, no
  ejection), the scenario's stage 2 with the ramp ``a_pay`` = A_PAY m/s^2 to 31.7 km at 12 m/s,
  no release: slack 1 s samples during the pay-out, the least tension, the largest swing ahead,
  the stop, the first back-swing through the vertical after it;
* ``stage1 KNOT_S EXPONENT STEP [T1]``: stage 1 as a table ``L = 50 + 3450 (1 - (1 - t/T1)^EXPONENT)``
  every KNOT_S seconds, then the 240 s hold: slack samples, the swing's extremes, the swing at
  the end of stage 1 and of the hold, a row every 300 s.

    PYTHONPATH=. python bench/yes2_stage_sweep.py stage2 0.005 5200 0.1
    PYTHONPATH=. python bench/yes2_stage_sweep.py stage1 30 4.7 0.05
"""
from __future__ import annotations

import json
import math
import sys
import time

import numpy as np

from cosim.config import RunConfig
from cosim.loop import simulate

ZERO = {"k1": 0.0, "k2": 0.0, "k3": 0.0, "k4": 0.0, "ks": 0.0}


def stage2(a_pay: float, t_end: float = 5200.0, step: float = 0.05) -> None:
    stages = json.dumps([{"payout": 31700, "v_pay": 12, "a_stop": 0.02, "a_pay": a_pay}])
    cfg = RunConfig(scenario="yes2", law="deployment", t_end=t_end, step=step, gains=ZERO,
                    overrides={"L_T": 3500.0, "v_eject": 0.0},
                    deployment={"deploy_stages": stages, "cut_tether": False}, release_rule="never")
    c0 = time.process_time()
    res = simulate(cfg, sample_every=int(round(1.0 / step)), sampled=("d_SP", "theta_P", "L_dep", "dL_dep", "T_S"))
    s = res.samples
    t, T, th, L, v = s["t"], s["T_S"], s["theta_P"], s["L_dep"], s["dL_dep"]
    pay = v > 0
    sl = pay & (T <= 0)
    print(f"a_pay {a_pay}: {res.message}; cpu {time.process_time() - c0:.1f} s; slack in the pay-out "
          f"{int(sl.sum())}/{int(pay.sum())} (first {t[sl][0] if sl.any() else None}); T_min {T[pay].min():.4g} N; "
          f"theta max {math.degrees(th.max()):.1f} deg at {t[np.argmax(th)]:.0f} s; L {L[-1]:.0f} m")
    if pay.any():
        ts = t[pay][-1]
        m = (t[1:] > ts) & (th[:-1] > 0) & (th[1:] <= 0)
        print(f"  stop at {ts:.0f} s (theta {math.degrees(th[t == ts][0]):.1f} deg), back through the vertical "
              f"at {t[1:][m][0] if m.any() else None} s")


def stage1(knot: float, expo: float, step: float, T1: float = 5400.0) -> None:
    m = int(round(T1 / knot))
    tab = [[knot * i, round(50.0 + 3450.0 * (1.0 - (1.0 - i / m) ** expo), 3)] for i in range(m + 1)]
    stages = json.dumps([{"table": tab}, {"hold": 240.0}])
    cfg = RunConfig(scenario="yes2", law="deployment", t_end=T1 + 240.0, step=step,
                    deployment={"deploy_stages": stages, "cut_tether": False}, release_rule="never")
    cfg = cfg.with_normalised_gains(-0.275, 101.08)
    c0 = time.process_time()
    res = simulate(cfg, sample_every=int(round(1.0 / step)), sampled=("d_SP", "theta_P", "L_dep", "dL_dep", "T_S"))
    s = res.samples
    t, T, th, L = s["t"], s["T_S"], s["theta_P"], s["L_dep"]
    sl = T <= 0
    print(f"knots {knot} s, exponent {expo}, T1 {T1} s, step {step} s: {res.message}; cpu {time.process_time() - c0:.1f} s; "
          f"slack {int(sl.sum())}/{len(t)}; theta max {math.degrees(th.max()):.1f} deg at {t[np.argmax(th)]:.0f} s, "
          f"min {math.degrees(th.min()):.1f} at {t[np.argmin(th)]:.0f} s; at the end of stage 1 "
          f"{math.degrees(th[np.searchsorted(t, T1)]):.1f}, of the hold {math.degrees(th[-1]):.1f} deg")
    for tt in range(0, int(T1) + 241, 300):
        i = min(np.searchsorted(t, tt), len(t) - 1)
        print(f"  t {t[i]:6.0f} s  L {L[i]:7.1f} m  theta {math.degrees(th[i]):6.1f} deg  T_S {T[i]:.4f} N")


if __name__ == "__main__":
    kind, *args = sys.argv[1:]
    {"stage2": stage2, "stage1": stage1}[kind](*map(float, args))
