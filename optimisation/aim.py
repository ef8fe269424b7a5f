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


# ------------------------------------------------------------------ landing
H_INTERFACE = 120.0e3  # m: a release whose perigee is above this does not enter directly
L_SPAN = 3000.0  # m: the stage-2 end length may move this much from the base's
T_SPAN = 120.0  # s: the release instant may move this much from the base's
LAND_FD = (100.0, 2.0)  # m, s: finite-difference steps of (L_end, t_release)
FORK_MARGIN = 200.0  # m: the common state is taken this far before the earliest stop taper


class AimLanding:
    """``tether optimise SCENARIO --target landing=LAT,LON``: tune the last pay-out stage's end
    length ``L_end`` [m] and the release instant ``t_release`` [s] so that the capsule lands at
    the target, through the entry propagation (:func:`optimisation.mission.fly` with the entry).

    The base run (the case as given, e.g. ``yes2``: the controller's rule ``vertical``) gives
    the start: its ``L_end`` and its release instant; every evaluation then releases by the
    controller's rule ``time`` at ``t_release`` (bounds: ``L_end`` +- :data:`L_SPAN`,
    ``t_release`` +- :data:`T_SPAN`, never before the base run's last stage ended... for the
    start; ``L_end`` at most the tether on the spool). A case whose base release has its perigee
    above the 120 km entry interface cannot land where aimed (a decay, not an entry): refused.

    Method: damped Gauss-Newton on the landing offset ``(down-range, cross-range)`` [m] from the
    target (azimuthal equidistant about it, :func:`optimisation.mission.down_cross_range`) with
    forward differences; the base point and its two perturbed runs of an iteration are one
    executor batch (in parallel on 2 workers). The two variables both move the landing mostly
    along the ground track (the orbit plane is fixed), so the least-squares step lands on the
    point of the track nearest the target; the miss distance is reported.

    Every evaluation after the base run continues from the base run's state before the last
    stage's earliest possible stop taper and release (``fork``, :func:`optimisation.mission.fly`),
    where all candidates are still the same run: the same results as from t = 0, a fraction
    of the cost (yes2: ~750 s of the ~9750 s). ``fork=False``: every evaluation from t = 0."""

    NAMES = ("L_end", "t_release")

    def __init__(self, base: RunConfig, target: tuple[float, float], executor, *, maxiter: int = 10,
                 tol: float = 10.0e3, entry: dict | None = None, progress=None, x0: tuple | None = None,
                 fork: bool = True):
        from control import deployment as D

        if base.law != "deployment":
            raise ValueError(f"a landing target tunes the deployment law's last pay-out; the run's law is {base.law!r}")
        st = list(base.stages())
        if not st or not any(d["kind"] == "payout" for d in st):
            raise ValueError("a landing target needs deployment stages with a pay-out stage (deploy_stages)")
        self.i_last = max(i for i, d in enumerate(st) if d["kind"] == "payout")
        self.base, self.ex, self.D = base, executor, D
        self.lat, self.lon = float(target[0]), float(target[1])
        self.maxiter, self.tol, self.progress = int(maxiter), float(tol), progress
        self.entry = dict(entry or {})
        self.L_max = float(base.plant_values()["L_max"])
        self.history: list[dict] = []
        self.runs = 0
        self.cache: dict = {}
        self.x0 = tuple(x0) if x0 is not None else None
        self.nominal = None
        #: every evaluation continues from a common state of the mission (see :meth:`start`)
        self.use_fork = bool(fork)
        self.fork: dict | None = None

    # ---- configurations
    def stages_with(self, L_end: float) -> str:
        st = [dict(d) for d in self.base.stages()]
        st[self.i_last]["L"] = float(L_end)
        return self.D.stages_text(self.D.stage_rows(st))

    def config(self, L_end: float, t_release: float | None) -> RunConfig:
        dep = dict(self.base.deployment, deploy_stages=self.stages_with(L_end))
        c = replace(self.base, deployment=dep)
        if t_release is not None:
            c = replace(c, release_rule="time", release_time=float(t_release),
                        t_end=max(c.horizon(), math.ceil((t_release + 10.0) / c.step) * c.step))
        return c.validate()

    def _eval(self, xs: list[tuple]) -> list[dict]:
        todo = [x for x in xs if x not in self.cache]
        if todo:
            items = [mission_item(self.config(*x), entry=self.entry, tag=list(x), fork=self.fork) for x in todo]
            for x, r in zip(todo, self.ex.map(run_mission_item, items)):
                self.cache[x] = r
            self.runs += len(todo)
        return [self.cache[x] for x in xs]

    def offset(self, r: dict) -> np.ndarray | None:
        """(down-range, cross-range) [m] of a run's landing from the target (None: no landing)."""
        from optimisation.mission import down_cross_range, landing_heading

        if r["status"] != "ok" or not r["landed"] or r["landing"] is None:
            return None
        la = r["landing"]
        # the reference direction: the flight direction at the landing (down-range along the track)
        return np.array(down_cross_range(la["lat"], la["lon"], self.lat, self.lon, landing_heading(r)))

    def miss(self, r: dict) -> float:
        from optimisation.mission import great_circle

        if r["status"] != "ok" or not r["landed"] or r["landing"] is None:
            return math.inf
        return 6371.0e3 * great_circle(r["landing"]["lat"], r["landing"]["lon"], self.lat, self.lon)[0]

    # ---- solving
    def start(self) -> tuple:
        """Fly the base case (its own release rule): the start point, or ValueError when the
        case cannot reach a landing target (perigee above the entry interface, not released)."""
        from optimisation.mission import fly, fork_point

        d = self.base.stages()[self.i_last]
        L0 = d["L"]
        # the closed loop alone first: a case that cannot enter is refused before any entry flight.
        # It also leaves the fork: the state of the mission before any candidate can differ from
        # it (the last stage's stop taper of the shortest L_end has not begun: L_dep below
        # L0 - L_SPAN - v_pay^2/(2 a_stop), less a margin), where every evaluation starts
        cfg0 = self.config(L0, None)
        dp = cfg0.deployment_params()
        v, a = d.get("v_pay", dp["v_pay"]), d.get("a_stop", dp["a_stop"])
        L_fork = L0 - L_SPAN - v * v / (2.0 * a) - FORK_MARGIN
        every = round(1.0 / cfg0.step) or 1
        h_ns = round(cfg0.step * 1e9)
        fork = {}

        def watch(plant, ctrl):
            if "k" in fork or plant.time_ns % (every * h_ns) or ctrl.deploy.stage != self.i_last:
                return
            if plant.mission_sensors()[7] >= L_fork:
                fork.update(fork_point(plant, ctrl, cfg0.step))

        r = fly(cfg0, entry=False, watch=watch if self.use_fork else None)
        self.runs += 1
        if r["status"] != "ok" or not r["released"]:
            raise ValueError(f"{self.base.scenario}: the base run did not release ({r['message']}); no landing to aim")
        if r["perigee_alt"] > H_INTERFACE:
            raise ValueError(f"{self.base.scenario} cannot reach a landing target: its release perigee "
                             f"{r['perigee_alt'] / 1e3:.1f} km is above the {H_INTERFACE / 1e3:g} km entry interface")
        x0 = (L0, round(r["t_release"] / self.base.step) * self.base.step)
        if fork and fork["k"] * self.base.step < x0[1] - T_SPAN - 1.0:
            self.fork = fork
        self.nominal = self._eval([(L0, None)])[0]
        return x0

    def _clip(self, x) -> tuple:
        (L0, t0), h = self.x0, self.base.step
        L = min(max(x[0], L0 - L_SPAN), min(L0 + L_SPAN, self.L_max))
        t = min(max(x[1], t0 - T_SPAN), t0 + T_SPAN)
        return (round(float(L), 3), round(round(float(t) / h) * h, 9))

    def _fd_point(self, x: tuple, j: int) -> tuple:
        """The finite-difference point of variable j: forward, or backward at an upper bound
        (e.g. ``L_end`` = ``L_max``, yes2's 31.7 km)."""
        for sign in (1.0, -1.0):
            p = list(x)
            p[j] += sign * LAND_FD[j]
            p = self._clip(p)
            if p[j] != x[j]:
                return p
        return x

    def _step(self, J: np.ndarray, f0: np.ndarray, x: tuple, lam: float) -> np.ndarray:
        """The damped Gauss-Newton step [m, s] on the landing offset f0 with the Jacobian J,
        in scaled variables (1 km, 10 s); a variable at a bound that the step would push out of
        it is held there and the step is solved for the other one (both variables move the
        landing mostly along the track: clipping one component of the joint step would leave a
        small remainder of the other)."""
        S = np.diag([1.0e3, 10.0])
        (L0, t0) = self.x0
        lo = (L0 - L_SPAN, t0 - T_SPAN)
        hi = (min(L0 + L_SPAN, self.L_max), t0 + T_SPAN)
        free = [0, 1]
        for _ in range(2):
            Js = (J @ S)[:, free]
            A = Js.T @ Js
            z = -np.linalg.solve(A + lam * np.trace(A) * np.eye(len(free)), Js.T @ f0)
            step = np.zeros(2)
            step[free] = S[free, free] * z
            out = [j for j in free if (x[j] >= hi[j] and step[j] > 0) or (x[j] <= lo[j] and step[j] < 0)]
            if not out or len(free) == 1:
                break
            free = [j for j in free if j not in out]
        return step

    def solve(self) -> dict:
        t_wall = time.perf_counter()
        if self.x0 is None:
            self.x0 = self.start()
        else:
            self.start()
        x = self._clip(self.x0)
        best = None
        lam = 1e-3
        for it in range(self.maxiter):
            pts = [x, self._fd_point(x, 0), self._fd_point(x, 1)]
            res = self._eval(pts)
            f0 = self.offset(res[0])
            miss = self.miss(res[0])
            h = {"iteration": it, "L_end": x[0], "t_release": x[1], "miss": miss,
                 "perigee_alt": res[0]["perigee_alt"], "landing": res[0]["landing"]}
            self.history.append(h)
            if self.progress:
                self.progress(h)
            if best is None or miss < best[1]:
                best = (x, miss)
            if f0 is None or miss <= 1.0e3:
                break
            J = np.zeros((2, 2))
            ok = True
            for j in range(2):
                fj = self.offset(res[j + 1])
                dx = pts[j + 1][j] - x[j]
                if fj is None or dx == 0.0:
                    ok = False
                    break
                J[:, j] = (fj - f0) / dx
            if not ok:
                break
            x_new = self._clip(tuple(np.asarray(x) + self._step(J, f0, x, lam)))
            if x_new == x:
                break
            x = x_new
        x_best, miss = best
        r = self._eval([x_best])[0]
        return {"target": {"lat": self.lat, "lon": self.lon}, "L_end": x_best[0], "t_release": x_best[1],
                "start": {"L_end": self.x0[0], "t_release": self.x0[1], "miss": self.miss(self.nominal),
                          "landing": self.nominal["landing"], "perigee_alt": self.nominal["perigee_alt"]},
                "miss": miss, "hit": miss <= self.tol, "landing": r["landing"], "perigee_alt": r["perigee_alt"],
                "iterations": len(self.history), "runs": self.runs, "history": self.history,
                "variables": list(self.NAMES), "wall": time.perf_counter() - t_wall}


def parse_landing(text: str) -> tuple[float, float]:
    """``landing=LAT,LON`` [deg] -> (lat, lon); ValueError with the reason."""
    k, _, v = str(text).partition("=")
    parts = v.split(",")
    if k.strip() != "landing" or len(parts) != 2:
        raise ValueError(f"--target {text!r}: expected landing=LAT,LON (degrees)")
    try:
        lat, lon = float(parts[0]), float(parts[1])
    except ValueError:
        raise ValueError(f"--target {text!r}: LAT,LON must be numbers of degrees") from None
    if not (math.isfinite(lat) and math.isfinite(lon) and -90.0 <= lat <= 90.0 and -360.0 <= lon <= 360.0):
        raise ValueError(f"--target {text!r}: latitude must be in [-90, 90] deg, longitude in [-360, 360] deg")
    return lat, lon


def format_landing(r: dict) -> str:
    s, la = r["start"], r["landing"] or {}
    return "\n".join([
        f"target landing {r['target']['lat']:.4f}, {r['target']['lon']:.4f} deg: landed at "
        f"{la.get('lat', math.nan):.4f}, {la.get('lon', math.nan):.4f} (miss {r['miss'] / 1e3:.2f} km, "
        f"{'hit' if r['hit'] else 'NOT hit'}) after {r['iterations']} iterations, {r['runs']} missions, {r['wall']:.1f} s",
        f"  L_end {s['L_end']:.6g} -> {r['L_end']:.6g} m, t_release {s['t_release']:.6g} -> {r['t_release']:.6g} s; "
        f"start miss {s['miss'] / 1e3:.1f} km, perigee {s['perigee_alt'] / 1e3:.2f} -> {r['perigee_alt'] / 1e3:.2f} km"])


def parse_target(text: str) -> float:
    """``perigee=ALT_KM`` -> the target perigee altitude [m]; ValueError with the reason."""
    k, _, v = str(text).partition("=")
    if k.strip() != "perigee" or not v:
        raise ValueError(f"--target {text!r}: expected perigee=ALT_KM or landing=LAT,LON")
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
