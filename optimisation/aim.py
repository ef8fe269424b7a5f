"""Aim the mission: ``tether optimise SCENARIO --target perigee=ALT_KM``.

Tunes the release's swing and the winch so that the capsule's perigee after the release hits a
target, with the longitudinal vibration criterion kept low. Design variables (scaled for SLSQP):

* ``theta_0`` [rad] -- the in-plane swing the release starts from (the outcome of the
  deployment's pay-out: the swing amplitude stands for the deployment law's pay-out profile,
  which is not tuned here), bounds [0.1, 1.2] rad, scale 1;
* ``k2/d1`` -- the paper's normalised damping gain of the longitudinal law (k1/c1 fixed, default
  the paper's -0.275), bounds [0, 400], scale 100.

For ``deployment`` (law ``deployment``, :class:`AimDeployment`) the design variables are the
deployment law's stages profile instead (the swing at the release is what the pay-out leaves):

* ``v_pay`` [m/s] -- pay-out rate, bounds [4, v_eject] (a pay-out faster than the capsule's
  ejection speed slackens the tether), scale 8; every evaluation's t_end is at least
  ``L_target / v_pay + v_pay / (2 a_stop) + 1800 s`` so that a slow pay-out still reaches the release;
* ``a_stop`` [m/s^2] -- the stop taper's deceleration, bounds [0.005, 0.1], scale 0.02.

The back-swing gains after the stop are the base configuration's (the paper's optimum).

Problem: minimise ``J_L(x) / J_L(x0)`` (J_L up to the release, computed in the FMU) subject to
the equality constraint ``(perigee(x) - target) / 10 km = 0``; SLSQP with forward-difference
gradients, the two perturbed runs and the base run of an iteration in one executor batch (in
parallel on 2 workers). Each evaluation is the closed loop with the controller's rule ``vertical``
up to the release (:func:`optimisation.mission.fly` without the entry).
"""
from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
from scipy.optimize import minimize

from cosim.config import RunConfig
from optimisation.mission import mission_item, run_mission_item

BOUNDS = ((0.1, 1.2), (0.0, 400.0))
SCALE = (1.0, 100.0)
FD_STEP = 5e-3  # in scaled variables
PERIGEE_UNIT = 10.0e3  # m
T_SWING = 1800.0  # s: time allowed after a deployment's stop for the swing to reach the vertical


class Aim:
    """The aiming problem for ``base`` (a release scenario) and a target perigee [m]."""

    NAMES = ("theta_0", "k2n")
    BOUNDS = BOUNDS
    SCALE = SCALE

    def __init__(self, base: RunConfig, target_perigee: float, executor, *, k1n: float = -0.275,
                 x0: tuple | None = None, maxiter: int = 15, tol: float = 100.0, progress=None):
        v = base.plant_values()
        if base.controller_release()[0] != "vertical":
            raise ValueError(f"scenario {base.scenario} does not release at the vertical; aim dynamic_release "
                             "(or give --release-rule vertical)")
        if not (0.0 < target_perigee < v["h_orbit"]):
            raise ValueError(f"target perigee {target_perigee / 1e3:g} km must be between 0 and the station's "
                             f"altitude {v['h_orbit'] / 1e3:g} km")
        self.base, self.target, self.ex = base, float(target_perigee), executor
        self.k1n = float(k1n)
        self.x0 = tuple(float(a) for a in x0) if x0 is not None else self.default_start()
        for n, a, (lo, hi) in zip(self.NAMES, self.x0, self.BOUNDS):
            if not (lo <= a <= hi):
                raise ValueError(f"aim start {n} = {a:g} is outside its bounds [{lo:g}, {hi:g}]")
        self.maxiter, self.tol, self.progress = int(maxiter), float(tol), progress
        self.cache: dict = {}
        self.history: list[dict] = []
        self.runs = 0
        self.J0 = None

    def default_start(self) -> tuple:
        return (self.base.plant_values()["theta_0"], 101.08)

    def config(self, theta_0: float, k2n: float) -> RunConfig:
        c = replace(self.base, law="longitudinal", overrides=dict(self.base.overrides, theta_0=float(theta_0)))
        return c.with_normalised_gains(self.k1n, float(k2n)).validate()

    def _eval(self, xs: list[tuple]) -> list[dict]:
        todo = [x for x in xs if x not in self.cache]
        if todo:
            items = [mission_item(self.config(*x), entry=False, tag=list(x)) for x in todo]
            for x, r in zip(todo, self.ex.map(run_mission_item, items)):
                self.cache[x] = r
            self.runs += len(todo)
        return [self.cache[x] for x in xs]

    def _unscale(self, z) -> tuple:
        return tuple(round(float(a) * s, 12) for a, s in zip(z, self.SCALE))

    def _fc(self, r: dict) -> tuple[float, float]:
        if r["status"] != "ok":
            return 100.0, 10.0  # a run that did not release: far from everything
        return r["J_L"] / self.J0, (r["perigee_alt"] - self.target) / PERIGEE_UNIT

    def _batch(self, z):
        x = self._unscale(z)
        z = np.asarray(z, float)
        # forward differences, backward where the forward point would leave the box (e.g. v_pay at v_eject)
        h = [-FD_STEP if z[i] + FD_STEP > self.BOUNDS[i][1] / self.SCALE[i] + 1e-12 else FD_STEP for i in range(2)]
        pts = [x] + [self._unscale(z + h[i] * np.eye(2)[i]) for i in range(2)]
        res = self._eval(pts)
        if self.J0 is None:
            self.J0 = res[0]["J_L"]
        vals = [self._fc(r) for r in res]
        f0, c0 = vals[0]
        gf = np.array([(vals[i + 1][0] - f0) / h[i] for i in range(2)])
        gc = np.array([(vals[i + 1][1] - c0) / h[i] for i in range(2)])
        return f0, c0, gf, gc, res[0]

    def solve(self) -> dict:
        t0 = time.perf_counter()
        z0 = np.array([a / s for a, s in zip(self.x0, self.SCALE)])
        self._batch(z0)  # J0

        def f(z):
            return self._batch(z)[0]

        def df(z):
            return self._batch(z)[2]

        def c(z):
            return self._batch(z)[1]

        def dc(z):
            return self._batch(z)[3]

        def cb(z):
            f0, c0, _, _, r = self._batch(z)
            x = self._unscale(z)
            h = {**dict(zip(self.NAMES, x)), "perigee_alt": r["perigee_alt"], "J_L": r["J_L"], "t_release": r["t_release"]}
            self.history.append(h)
            if self.progress:
                self.progress(h)

        b = [(lo / s, hi / s) for (lo, hi), s in zip(self.BOUNDS, self.SCALE)]
        res = minimize(f, z0, jac=df, method="SLSQP", bounds=b,
                       constraints=[{"type": "eq", "fun": c, "jac": dc}], callback=cb,
                       options={"maxiter": self.maxiter, "ftol": 1e-4})
        x = self._unscale(res.x)
        r = self._eval([x])[0]
        r0 = self._eval([self.x0])[0]
        return {"target_perigee": self.target, "achieved_perigee": r["perigee_alt"],
                "miss": r["perigee_alt"] - self.target, "hit": abs(r["perigee_alt"] - self.target) <= self.tol,
                **dict(zip(self.NAMES, x)), "variables": list(self.NAMES), "k1n": self.k1n, "J_L": r["J_L"],
                "t_release": r["t_release"],
                "start": {**dict(zip(self.NAMES, self.x0)), "perigee_alt": r0["perigee_alt"], "J_L": r0["J_L"]},
                "J_L_ratio": r["J_L"] / r0["J_L"], "runs": self.runs, "iterations": int(res.nit),
                "message": str(res.message), "success": bool(res.success), "history": self.history,
                "wall": time.perf_counter() - t0}


class AimDeployment(Aim):
    """Aiming ``deployment``: tune the deployment law's pay-out rate ``v_pay`` and stop
    deceleration ``a_stop`` (module docstring); the release is the controller's rule ``vertical``
    after the stop."""

    NAMES = ("v_pay", "a_stop")
    SCALE = (8.0, 0.02)

    def __init__(self, base: RunConfig, target_perigee: float, executor, **kw):
        if base.law != "deployment":
            raise ValueError(f"aiming deployment tunes law deployment's pay-out; the run's law is {base.law!r}")
        if base.deployment_params()["profile_t"]:
            raise ValueError("aiming deployment tunes the stages profile (v_pay, a_stop); drop the (t, L) table")
        v_ej = float(base.plant_values().get("v_eject", 0.0))
        if not v_ej > 4.0:
            raise ValueError(f"aiming deployment needs v_eject > 4 m/s (the v_pay bounds are [4, v_eject]), not {v_ej:g}")
        self.BOUNDS = ((4.0, v_ej), (0.005, 0.1))
        super().__init__(base, target_perigee, executor, **kw)

    def default_start(self) -> tuple:
        d = self.base.deployment_params()
        lo, hi = self.BOUNDS[0]
        return (min(max(float(d["v_pay"]), lo), hi), float(d["a_stop"]))

    def config(self, v_pay: float, a_stop: float) -> RunConfig:
        dep = dict(self.base.deployment, v_pay=float(v_pay), a_stop=float(a_stop))
        c = replace(self.base, deployment=dep)
        # a slower pay-out stops later: leave it time to swing to the vertical (the run ends at the release)
        # (pay-out at v_pay, the stop taper takes v_pay / (2 a_stop) longer than a sudden stop)
        t_end = max(c.horizon(), c.deployment_params()["L_target"] / float(v_pay)
                    + float(v_pay) / (2.0 * float(a_stop)) + T_SWING)
        return replace(c, t_end=round(t_end / c.step) * c.step).validate()


def make_aim(base: RunConfig, target_perigee: float, executor, **kw) -> Aim:
    """The aiming problem for ``base``: :class:`AimDeployment` for law deployment, else :class:`Aim`."""
    cls = AimDeployment if base.law == "deployment" else Aim
    return cls(base, target_perigee, executor, **kw)


def parse_target(text: str) -> float:
    """``perigee=ALT_KM`` -> the target perigee altitude [m]; ValueError with the reason."""
    k, _, v = str(text).partition("=")
    if k.strip() != "perigee" or not v:
        raise ValueError(f"--target {text!r}: expected perigee=ALT_KM (landing targets are not supported yet)")
    try:
        km = float(v)
    except ValueError:
        raise ValueError(f"--target {text!r}: {v!r} is not a number of km") from None
    if not math.isfinite(km):
        raise ValueError(f"--target {text!r}: not a finite altitude")
    return km * 1e3


def format_result(r: dict) -> str:
    s = r["start"]
    return "\n".join([
        f"target perigee {r['target_perigee'] / 1e3:.3f} km: achieved {r['achieved_perigee'] / 1e3:.3f} km "
        f"(miss {r['miss']:.0f} m, {'hit' if r['hit'] else 'NOT hit'}) in {r['iterations']} SLSQP iterations, "
        f"{r['runs']} closed-loop runs, {r['wall']:.1f} s",
        "  " + ", ".join(f"{n} {s[n]:.5g} -> {r[n]:.5g}" for n in r.get("variables", ("theta_0", "k2n")))
        + f"; released at t = {r['t_release']:.6g} s",
        f"  J_L {s['J_L']:.6g} -> {r['J_L']:.6g} J s (ratio {r['J_L_ratio']:.4f}); start perigee "
        f"{s['perigee_alt'] / 1e3:.3f} km",
        f"  SLSQP: {r['message']}"])
