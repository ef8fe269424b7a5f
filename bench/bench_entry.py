"""Measurements of docs/entry.md: propagation wall time (steep entry, multi-day decay) and the error
of the ``msis-table`` atmosphere against calling NRLMSIS directly.

    .venv/bin/python bench/bench_entry.py [--skip-direct-decay]

The ISS case: the rigid-rod dynamic release of a 20 km tether after the 0.6 rad back-swing
(orbit.release), default placement/epoch, beta = 100 kg/m^2, J2 on. The steep case: the same
release point with the perigee put 400 km below the ground.
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np

from analysis import entry as E
from orbit import atmosphere, frames
from orbit.constants import MU_EARTH, R_EARTH
from orbit.release import dynamic_release


def iss_state():
    d = dynamic_release(20e3, 0.6)
    return np.array([d.r, 0.0, 0.0]), np.array([0.0, d.v_t, 0.0])


def steep_state():
    ra, rp = R_EARTH + 380e3, R_EARTH - 400e3
    a = 0.5 * (ra + rp)
    return np.array([ra, 0.0, 0.0]), np.array([0.0, math.sqrt(MU_EARTH * (2 / ra - 1 / a)), 0.0])


def line(tag, res, wall):
    rep = res.report
    s = f"{tag:<28} wall {wall:7.2f} s (integration {rep.wall_time:6.2f} s, {rep.n_rhs:8d} evaluations)"
    if rep.entry:
        s += f"  entry t = {rep.entry.t / 86400:7.3f} d"
    if rep.landing:
        s += f"  landing {rep.landing.lat:8.3f} {rep.landing.lon:9.3f} deg"
    print(s)


def table_error(res):
    """Table vs direct NRLMSIS at the trajectory's samples below 500 km."""
    tr, earth = res.trajectory, res.earth
    msis = atmosphere.MsisAtmosphere(earth)
    r0, v0 = tr.r[0], tr.v[0]
    table = atmosphere.msis_track_table(msis, r0, v0, 0.0)
    m = tr.h < 500e3
    direct = msis.density_many(tr.h[m], tr.lat[m], tr.lon[m], tr.t[m])
    tab = table.profile(tr.h[m])
    q = tab / direct
    print(f"table / direct density at {m.sum()} samples below 500 km: median {np.median(q):.3f}, "
          f"5-95 % {np.percentile(q, 5):.3f}-{np.percentile(q, 95):.3f}, min {q.min():.3f}, max {q.max():.3f}")
    lo = tr.h < 200e3
    if lo.any():
        q2 = tab[lo[m]] / direct[lo[m]]
        print(f"  below 200 km ({lo.sum()} samples): median {np.median(q2):.3f}, 5-95 % "
              f"{np.percentile(q2, 5):.3f}-{np.percentile(q2, 95):.3f}")
    def per_call(f, reps, *args):
        best = math.inf
        for _ in range(5):  # minimum of 5 repeats, the two paths interleaved
            w = time.perf_counter()
            for i in range(reps):
                f(80e3, 10.0, 20.0, 100.0 + i)
            best = min(best, (time.perf_counter() - w) / reps)
        return best

    t_fast = per_call(msis.density, 400)  # the single-point path (orbit.atmosphere._FastMsis)
    t_calc = per_call(msis._density_calculate, 400)  # pymsis.calculate for one point
    w = time.perf_counter()
    for _ in range(2000):
        table.density(200e3)
    t2 = (time.perf_counter() - w) / 2000
    print(f"one density call: NRLMSIS single-point path {t_fast * 1e6:.1f} us, pymsis.calculate "
          f"{t_calc * 1e6:.1f} us (ratio {t_fast / t_calc:.2f}), table {t2 * 1e6:.2f} us")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--skip-direct-decay", action="store_true")
    args = ap.parse_args()
    frames.EarthFrame()  # astropy import and IERS tables, once
    r, v = steep_state()
    for atm in ("exponential", "msis-table", "msis"):
        w = time.perf_counter()
        res = E.entry_from_state(r, v, atmosphere=atm, max_days=1)
        line(f"steep, {atm}", res, time.perf_counter() - w)
    r, v = iss_state()
    results = {}
    for atm in ("exponential", "msis-table") + (() if args.skip_direct_decay else ("msis",)):
        w = time.perf_counter()
        results[atm] = res = E.entry_from_state(r, v, atmosphere=atm, max_days=30)
        line(f"ISS decay, {atm}", res, time.perf_counter() - w)
    for md in (0.07, 1.0, 3.0):
        res = E.entry_from_state(r, v, atmosphere="msis-table", max_days=md)
        print(f"orbit-averaged lifetime estimate after {md:g} d propagated: {res.report.lifetime_days:.2f} d")
    table_error(results["msis-table"])


if __name__ == "__main__":
    main()
