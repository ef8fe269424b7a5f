"""Kernel refactor gate and environment cost: the plant of git revision ``951796d`` (loaded
from git into a temporary package, compiled in this process) against today's, same run.

1. Identity: every scenario below is run through both plants (``TetherModel``) with the same
   inputs; every output the old plant has and the state's common blocks must be equal bit for
   bit at every communication point (exit status 1 otherwise).
2. Cost, everything off: the same runs; ratio new / old.
3. Cost of the environment (new plant only): ``gravity = j2`` + ``atmosphere = exponential``
   with drag on the tether and both bodies, and ``atmosphere = msis`` (if pymsis is
   installed), on the stationkeeping and backswing loops; ratio to everything off.

Timing on a shared, loaded machine: the variants of a case run side by side, interleaved in
chunks of a few communication steps (a few ms each); every chunk and every kernel call is the
same work in every repeat, so each one's minimum over the repeats is kept and the minima are
summed. Two figures per variant: ``loop`` (``TetherModel.advance``, the Python around the
kernel included) and ``kernel`` (the time inside the kernel calls ``rk4_try`` /
``rk4_try_sensors`` / ``advance_step`` alone).

    PYTHONPATH=. python bench/bench_kernel.py [--repeats 5] [--quick]
    PYTHONPATH=. python bench/bench_kernel.py --profile   # the bare derivative, term by term
    PYTHONPATH=. python bench/bench_kernel.py --env-only  # part 3 alone
"""
from __future__ import annotations

import argparse
import importlib
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OLD_REV = "951796d"
sys.path.insert(0, str(ROOT))


def load_old(rev: str = OLD_REV):
    """The plant package of git revision ``rev`` as a fresh package ``tether_old_<rev>``."""
    tmp = Path(tempfile.gettempdir()) / f"tether_old_kernel_{rev}"  # fixed: numba's cache persists
    pkg = tmp / f"tether_old_{rev}"
    pkg.mkdir(parents=True, exist_ok=True)
    for f in ("__init__", "dynamics", "layout", "params", "model"):
        src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:fmu_tether/{f}.py"],
                             check=True, capture_output=True, text=True).stdout
        if not (pkg / f"{f}.py").exists() or (pkg / f"{f}.py").read_text() != src:
            (pkg / f"{f}.py").write_text(src)
    sys.path.insert(0, str(tmp))
    return importlib.import_module(f"tether_old_{rev}.model"), importlib.import_module(f"tether_old_{rev}.layout")


#: (name, scenario, overrides, beads, communication step [s], steps, inputs(k) -> (F_act, v_reel))
CASES = [
    ("backswing", "backswing", {}, 20, 0.01, 3000, lambda k: (40.0 * math.sin(0.01 * k), 0.0)),
    ("stationkeeping", "stationkeeping", {}, 50, 2.0, 300, lambda k: (0.0, 0.0)),
    ("swing3d slack", "swing3d", {}, 20, 2.0, 300, lambda k: (0.0, 0.0)),
    ("swing3d bilateral", "swing3d", {"slack": False}, 20, 2.0, 200, lambda k: (0.0, 0.0)),
    ("deployment winch", "deployment", {}, 20, 0.1, 3000, lambda k: (0.0, 8.0)),
    ("deployment brake", "deployment", {"deployer": "brake", "v_eject": 3.0}, 20, 0.1, 3000,
     lambda k: (0.2, 0.0)),
    ("reel-in", "backswing", {"theta_0": 0.0, "strain_0": 0.0}, 20, 0.1, 600, lambda k: (0.0, -2.0)),
    ("static release", "static_release", {}, 20, 0.1, 300, lambda k: (0.0, 0.0)),
]


def run(model_mod, layout_mod, scenario, overrides, n, h, steps, inputs, record=True):
    P = sys.modules[model_mod.__name__.rsplit(".", 1)[0] + ".params"]
    values = P.scenario_values(scenario)
    values.update(overrides)
    m = model_mod.TetherModel(values, n)
    names = layout_mod.output_names(n)
    rows = []
    t0 = time.perf_counter()
    for k in range(steps):
        F, v = inputs(k)
        if not m.advance(h, F, None, v):
            raise RuntimeError(f"{scenario}: diverged at step {k}")
        if record:
            rows.append(m.refresh_outputs().copy())
    dt = time.perf_counter() - t0
    return dt, names, np.array(rows), m


def state_blocks(m, layout_mod):
    n, y = m.n, m.y
    i_int, i_dsc = layout_mod.off_int(n), layout_mod.off_dsc(n)
    return y[:i_int + 6], y[i_dsc:i_dsc + 3]


def identity(old, new, quick):
    ok = True
    for name, sc, ov, n, h, steps, inp in CASES:
        steps = steps // 5 if quick else steps
        _, names_o, ro, mo = run(*old, sc, ov, n, h, steps, inp)
        _, names_n, rn, mn = run(*new, sc, ov, n, h, steps, inp)
        idx = [names_n.index(x) for x in names_o]
        same = np.array_equal(ro, rn[:, idx], equal_nan=True)
        so, sn = state_blocks(mo, old[1]), state_blocks(mn, new[1])
        same_y = all(np.array_equal(a, b) for a, b in zip(so, sn))
        print(f"  {name:20s} {steps:5d} steps  outputs {'identical' if same else 'DIFFER'}  "
              f"state {'identical' if same_y else 'DIFFER'}")
        if not same:
            d = np.abs(ro - rn[:, idx])
            k, j = np.unravel_index(np.nanargmax(d), d.shape)
            print(f"    first max difference: step {k}, {names_o[j]}: {ro[k, j]!r} vs {rn[k, idx][j]!r}")
        ok &= same and same_y
    return ok


class _TimedKernel:
    """The model module's ``dyn`` with the kernel entry points timed: every call's duration
    [s] appended to ``times`` (all other attributes are the module's own)."""

    def __init__(self, mod):
        self.__dict__.update(vars(mod))
        self.times = []
        for name in ("rk4_try", "rk4_try_sensors", "advance_step"):  # advance_step: the model's kernel entry
            if hasattr(mod, name):
                self.__dict__[name] = self._timed(getattr(mod, name))

    def _timed(self, f):
        times, clock = self.times, time.perf_counter

        def call(*args):
            t0 = clock()
            r = f(*args)
            times.append(clock() - t0)
            return r
        return call


def interleaved(variants, n, h, steps, inputs, repeats):
    """{label: (loop [s], kernel [s])} of the variants {label: (model module, layout module,
    scenario, overrides)} run side by side in chunks, minima over the repeats (see above)."""
    chunk = max(1, steps // 60)
    loop = {k: None for k in variants}
    kern = {k: None for k in variants}
    for _ in range(repeats):
        models, timers = {}, {}
        for k, (mm, _lm, sc, ov) in variants.items():
            P = sys.modules[mm.__name__.rsplit(".", 1)[0] + ".params"]
            values = P.scenario_values(sc)
            values.update(ov)
            models[k] = mm.TetherModel(values, n)
            timers[k] = _TimedKernel(mm.dyn)
        chunks = {k: [] for k in variants}
        for k0 in range(0, steps, chunk):
            for k, m in models.items():
                mm = variants[k][0]
                real, mm.dyn = mm.dyn, timers[k]
                try:
                    t0 = time.perf_counter()
                    for i in range(k0, min(steps, k0 + chunk)):
                        F, v = inputs(i)
                        if not m.advance(h, F, None, v):
                            raise RuntimeError(f"{k}: diverged at step {i}")
                    chunks[k].append(time.perf_counter() - t0)
                finally:
                    mm.dyn = real
        for k in variants:
            c, t = np.array(chunks[k]), np.array(timers[k].times)
            loop[k] = c if loop[k] is None else np.minimum(loop[k], c)
            if kern[k] is not None and kern[k].shape != t.shape:
                raise RuntimeError(f"{k}: the kernel calls differ between repeats")
            kern[k] = t if kern[k] is None else np.minimum(kern[k], t)
    return {k: (float(loop[k].sum()), float(kern[k].sum())) for k in variants}


def timing(old, new, repeats, quick):
    cases = [c for c in CASES if c[0] in ("backswing", "stationkeeping", "deployment winch", "swing3d slack")]
    tot = {"old": np.zeros(2), "new": np.zeros(2)}
    for name, sc, ov, n, h, steps, inp in cases:
        steps = steps // 5 if quick else steps
        r = interleaved({"old": (*old, sc, ov), "new": (*new, sc, ov)}, n, h, steps, inp, repeats)
        (lo, ko), (ln, kn) = r["old"], r["new"]
        tot["old"] += r["old"]
        tot["new"] += r["new"]
        print(f"  {name:18s} loop old {lo:7.3f} s new {ln:7.3f} s ratio {ln / lo:.3f}   "
              f"kernel old {ko:7.3f} s new {kn:7.3f} s ratio {kn / ko:.3f}")
    (lo, ko), (ln, kn) = tot["old"], tot["new"]
    print(f"  {'total':18s} loop old {lo:7.3f} s new {ln:7.3f} s ratio {ln / lo:.3f}   "
          f"kernel old {ko:7.3f} s new {kn:7.3f} s ratio {kn / ko:.3f}")
    return ln / lo, kn / ko


ENV = {
    "j2 + exponential": dict(gravity="j2", atmosphere="exponential", CdA_S=20.0, CdA_P=0.5),
    "msis table": dict(gravity="j2", atmosphere="msis", CdA_S=20.0, CdA_P=0.5),
}


def env_timing(new, repeats, quick):
    cases = [c for c in CASES if c[0] in ("backswing", "stationkeeping")]
    envs = {"off": {}, **ENV}
    try:
        import pymsis  # noqa: F401
    except ImportError:
        envs.pop("msis table")
        print("  (pymsis not installed: no msis case)")
    worst = 0.0
    for name, sc, ov, n, h, steps, inp in cases:
        steps = steps // 5 if quick else steps
        variants = {}
        for env, kw in envs.items():
            ov2 = dict(ov, **kw)
            if kw:
                ov2["h_orbit"] = 300.0e3
            variants[env] = (*new, sc, ov2)
        r = interleaved(variants, n, h, steps, inp, repeats)
        lo, ko = r["off"]
        print(f"  {name:18s} off: loop {lo:7.3f} s kernel {ko:7.3f} s")
        for env in envs:
            if env != "off":
                le, ke = r[env]
                worst = max(worst, ke / ko)
                print(f"  {'':18s} {env}: loop {le:7.3f} s ({le / lo:.3f}x)  kernel {ke:7.3f} s ({ke / ko:.3f}x)")
    return worst


def derivative_profile(scenario="stationkeeping", n=50, reps=301, calls=2000):
    """Where the environment's cost goes: the bare derivative (``dynamics.deriv``, MODE_STATE
    and MODE_BILATERAL, the scenario with n beads at 300 km) with everything off, ``j2``,
    ``exponential`` and both, and the environment's passes alone (``dynamics._env_points`` ...);
    ns per call, minimum of ``reps`` runs of ``calls``."""
    import numba as nb

    from fmu_tether import dynamics as dyn
    from fmu_tether import params as P
    from fmu_tether.model import TetherModel

    @nb.njit
    def calls_deriv(N, y, p, u, n, dy, work, reg_out, rec, env):
        """N derivatives: ``reg_out`` an array (MODE_STATE) or None (MODE_BILATERAL), ``env``
        None (everything off) or the parameters (numba compiles each combination apart, as for
        the kernel's literal None)."""
        for _ in range(N):
            dyn.deriv(0.0, y, p, u, n, dy, work, None, reg_out, rec, env)

    @nb.njit
    def calls_pass(N, which, y, p, n, work):
        a = np.zeros(18)
        a[0:3], a[6:9] = y[0:3], y[3 * (n + 1):3 * (n + 2)]
        dyn._env_points(y, n, work, a[0:3], a[3:6], a[6:9], a[9:12])
        dyn._env_density(p, n, work)
        for _ in range(N):
            if which == 0:
                dyn._env_points(y, n, work, a[0:3], a[3:6], a[6:9], a[9:12])
            elif which == 1:
                dyn._env_gravity(p, n, work, -1.5 * p[dyn.L.P_MU] * p[dyn.L.P_J2R2])
            elif which == 2:
                dyn._env_geometry(n, work)
            elif which == 3:
                dyn._env_density(p, n, work)
            else:
                if n >= 36:  # as deriv chooses
                    dyn._env_drag_rows(p, n, work, 1.0, 0, n + 1, a[12:15], a[15:18])
                else:
                    dyn._env_drag_2d(p, n, work, 1.0, 0, n + 1, a[12:15], a[15:18])

    envs = {"off": {}, "j2": dict(gravity="j2"), "exponential": dict(atmosphere="exponential", CdA_S=20.0, CdA_P=0.5),
            "j2 + exponential": dict(gravity="j2", atmosphere="exponential", CdA_S=20.0, CdA_P=0.5)}
    runs = {}
    for k, ov in envs.items():
        values = P.scenario_values(scenario)
        values.update(ov, h_orbit=300.0e3)
        m = TetherModel(values, n)
        y, work, dy, reg = m.y.copy(), dyn.make_buffers(n)[5].copy(), np.zeros_like(m.y), np.zeros(n + 1)
        for label, reg_out in ((k, reg), (k + " (bilateral)", None)):
            runs[label] = (lambda N, a=(y, m.p, m.u, n, dy, work, reg_out, reg[0:0], m.env): calls_deriv(N, *a))
        if k == "j2 + exponential":
            for i, lab in enumerate(("points (positions, velocities by coordinate)", "gravity (J2)",
                                     "segments' geometry", "density", "segments' drag")):
                runs["  pass: " + lab] = (lambda N, a=(i, y, m.p, n, work): calls_pass(N, *a))
    for f in runs.values():
        f(1)
    best = {}
    for _ in range(reps):
        for k, f in runs.items():
            t0 = time.perf_counter()
            f(calls)
            best[k] = min(best.get(k, 1e300), time.perf_counter() - t0)
    off = best["off"]
    for k, b in best.items():
        print(f"  {k:38s} {b / calls * 1e9:8.1f} ns/call  ({b / off:.3f}x off)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="a fifth of the steps (a smoke run)")
    ap.add_argument("--profile", action="store_true",
                    help="only the bare derivative's cost by environment term")
    ap.add_argument("--case", default="stationkeeping", choices=[c[0] for c in CASES[:2]],
                    help="the case of --profile (stationkeeping: n = 50, backswing: n = 20)")
    ap.add_argument("--env-only", action="store_true",
                    help="only the environment's cost (no identity check, no comparison with the old plant)")
    args = ap.parse_args(argv)
    if args.profile:
        c = next(c for c in CASES if c[0] == args.case)
        print(f"bare derivative, {c[1]} n = {c[3]} at 300 km (load average {os.getloadavg()[0]:.2f})")
        derivative_profile(c[1], c[3])
        return 0
    if args.env_only:
        new = (importlib.import_module("fmu_tether.model"), importlib.import_module("fmu_tether.layout"))
        print(f"environment cost (today's plant, h_orbit 300 km), minima of {args.repeats} repeats "
              f"(load average {os.getloadavg()[0]:.2f})")
        worst = env_timing(new, args.repeats, args.quick)
        print(f"load average {os.getloadavg()[0]:.2f}")
        print(f"RESULT environment kernel <= {worst:.3f}x")
        return 0
    old = load_old()
    new = (importlib.import_module("fmu_tether.model"), importlib.import_module("fmu_tether.layout"))
    for mods in (old, new):  # compile outside the timings
        run(*mods, "backswing", {}, 20, 0.01, 2, CASES[0][6])
        run(*mods, "deployment", {"deployer": "brake", "v_eject": 3.0}, 20, 0.1, 2, CASES[5][6])
    print(f"identity: plant of {OLD_REV} vs today's, bit for bit")
    ok = identity(old, new, args.quick)
    print(f"load average {os.getloadavg()[0]:.2f} ({os.cpu_count()} cores)")
    print(f"kernel cost, everything off, minima of {args.repeats} repeats (same process, interleaved chunks)")
    ratio, kratio = timing(old, new, args.repeats, args.quick)
    print(f"environment cost (today's plant, h_orbit 300 km), minima of {args.repeats} repeats")
    worst = env_timing(new, args.repeats, args.quick)
    print(f"load average {os.getloadavg()[0]:.2f}")
    print(f"RESULT identity={'ok' if ok else 'FAILED'} ratio_off loop={ratio:.3f} kernel={kratio:.3f} "
          f"environment kernel <= {worst:.3f}x")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
