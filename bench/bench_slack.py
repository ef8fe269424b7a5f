"""Energy-balance error of the slack case and its convergence order, and the cost of event location.

    python bench/bench_slack.py [--orbits 1] [--legacy]

``swing3d`` with D_T = 0 (slack episodes, the capsule tumbles), n = 20, over one orbit at 1 s
communication steps: max over t of |E(t) - E(0) - (W_act - W_diss)| (fixed length: no pay-out
terms) relative to the peak W_T, with the plant's automatic step and at multiples of h0, the automatic step of the taut
tether (default 2 h0, h0, h0/2, h0/4); the
observed order log(err(h1)/err(h2))/log(h1/h2). ``--legacy`` also runs the kernel before event location
(``bench/baseline.py``: the pinned revision's ``kernel_legacy``). The plant model is driven in-process (no FMI: the
integrator is what is measured). Figures go to docs/model.md.
"""
from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from fmu_tether import dynamics as dyn
from fmu_tether import layout as L
from fmu_tether import params as P
from fmu_tether.model import TetherModel


def balance_error(n: int, overrides: dict, orbits: float, step: float, legacy: bool = False,
                  h: float = 1.0) -> dict:
    """Energy-balance error of a fixed-length run at ``step`` times h0 (the automatic internal
    step of the taut tether); ``step = 0``: the plant's automatic step (``max_step = 0``: h0,
    smaller after the first slack snap, see ``dynamics.auto_max_step``)."""
    values = P.resolve("swing3d", overrides, n)
    h0 = dyn.auto_max_step(P.kernel_params(values, n, P.equilibrium(values, n).Omega), n)
    if step > 0.0:
        values = P.resolve("swing3d", dict(overrides, max_step=step * h0), n)
    m = TetherModel(values, n)
    steps = int(round(orbits * P.orbital_period(values, n) / h))
    p, n_ = m.p, n
    ii = L.off_int(n)
    work = np.zeros(128)
    out = np.zeros(L.n_outputs(n))
    E0 = dyn.mechanical_energy_work(m.y, p, n, work)
    err = np.zeros(steps + 1)
    W_T = np.empty(steps + 1)
    W_diss = np.zeros(steps + 1)
    dyn.compute_outputs_work(m.y, p, 0.0, n, m.l_S_eq, out, dyn.OUT_NO_ENERGY, work)
    W_T[0] = out[L.O["W_T"]]
    y, u, buf = m.y.copy(), np.zeros(L.N_INPUT), dyn.make_buffers(n)
    nsub = m.substeps(h)
    if legacy:
        from baseline import legacy_kernel_or_exit

        leg = legacy_kernel_or_exit()
    t0 = time.process_time()
    for k in range(steps):
        if legacy:
            if leg.rk4_advance_legacy(y, p, u, n_, h, nsub, buf, k * h) != 0:
                raise RuntimeError("non-finite state")
        else:
            if not m.advance(h, 0.0):
                raise RuntimeError("non-finite state")
            y = m.y
        E = dyn.mechanical_energy_work(y, p, n, work)
        err[k + 1] = E - E0 - (y[ii + L.INT_W_ACT] - y[ii + L.INT_W_DISS])
        W_diss[k + 1] = y[ii + L.INT_W_DISS]
        dyn.compute_outputs_work(y, p, 0.0, n, m.l_S_eq, out, dyn.OUT_NO_ENERGY, work)
        W_T[k + 1] = out[L.O["W_T"]]
    cpu = time.process_time() - t0
    peak = float(W_T.max())
    return dict(max_step=m.max_step, err=float(np.abs(err).max()), peak_W_T=peak,
                rel=float(np.abs(err).max()) / peak, W_diss_min_incr=float(np.diff(W_diss).min()),
                cpu=cpu)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--orbits", type=float, default=1.0)
    ap.add_argument("--n", type=int, default=20)
    ap.add_argument("--legacy", action="store_true", help="also the kernel before event location")
    ap.add_argument("--D_T", type=float, default=0.0)
    ap.add_argument("--steps", default="0,2,1,0.5,0.25",
                    help="internal steps as multiples of h0 (0: the plant's automatic step)")
    args = ap.parse_args(argv)
    over = {"D_T": args.D_T}
    for legacy in ((False, True) if args.legacy else (False,)):
        print(f"swing3d D_T = {args.D_T:g}, n = {args.n}, {args.orbits:g} orbit(s), "
              f"{'legacy kernel (no event location)' if legacy else 'event location'}:")
        prev = None
        prev_f = None
        for f in (float(x) for x in args.steps.split(",")):
            if f == 0.0 and legacy:
                continue
            r = balance_error(args.n, over, args.orbits, f, legacy)
            order = ("" if prev is None or f == 0.0 or prev_f is None else
                     f"  order {math.log(prev / r['err']) / math.log(prev_f / f):.2f}")
            if f > 0.0:
                prev, prev_f = r["err"], f
            label = "automatic" if f == 0.0 else f"{f:g} h0"
            print(f"  h = {label} ({r['max_step']:.5f} s at the end): max |balance error| {r['err']:.4g} J = "
                  f"{r['rel']:.3g} of peak W_T ({r['peak_W_T']:.4g} J){order}; min dW_diss "
                  f"{r['W_diss_min_incr']:.3g} J; cpu {r['cpu']:.2f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
