"""The deployment law (law ``deployment``): pay the tether out along a reference profile, stop
at the target length, then hand over to the paper's longitudinal law for the back-swing.

Plain Python, no rclpy: :class:`control.laws.WinchController` calls :meth:`Deployment.step`
for every sample of law ``deployment``, in the ROS node and in the offline loop alike.

Sensors: the deployed unstretched length ``L_dep`` [m] and its rate ``dL_dep`` [m/s] (joint
``spool`` of the joint states), unfiltered (the spool encoder is exact), and the PT1-filtered
winch sensors ``l_S``, ``dl_S`` for the hand-over.

Reference (pay-out phase), rate ``v_ref`` [m/s]:

* stages (default, ``profile_t``/``profile_L`` empty): pay out at ``v_pay`` and stop with the
  constant deceleration ``a_stop``: ``v_ref = min(v_pay, sqrt(2*a_stop*(L_target - L_dep)))``;
* a table (``profile_t`` [s], ``profile_L`` [m], >= 2 points, t increasing, L non-decreasing):
  ``L_ref(t)`` linear in between (held at the ends), ``v_ref = dL_ref/dt + k_L*(L_ref - L_dep)``,
  also limited by the stop taper above and by ``v_pay``.

``v_ref`` is never negative (no reel-in while deploying) and never overshoots: the last step
is ``(L_target - L_dep)/h`` (dead-beat landing). Once ``L_target - L_dep <= tol_L`` the law
latches into the back-swing phase.

Commands by deployer (``deployer``, the plant's deployer):

* ``winch``: pay-out ``v_reel = v_ref``, ``F_act = 0``; after the stop ``v_reel = 0`` and
  ``F_act = k1*(l_S - l_ref) + k2*dl_S`` (the longitudinal law; ``l_ref`` = equilibrium length of
  segment 0 at ``L_target``, computed by :meth:`cosim.config.RunConfig.reference_length`);
* ``brake`` (friction brake, ``F_act`` = brake tension, ``v_reel`` unused = 0): rate feedback
  ``F_act = brake_F0 + k_brake*(dL_dep - v_ref)`` clipped to ``[0, f_max]`` (never negative);
  after the stop the brake holds at ``f_max`` (a brake cannot run the longitudinal law).
"""
from __future__ import annotations

import math

DEPLOYERS = ("winch", "brake")

#: numeric parameters of the law: (lo, hi, unit, description, lo_open); ranges as in control.Range
RANGES = {
    "L_target": (0.0, 1.0e7, "m", "deployment law: target deployed length (pay-out stops there)", True),
    "v_pay": (0.0, 100.0, "m/s", "deployment law: pay-out rate of the stages profile (and limit of the table's)", False),
    "a_stop": (0.0, 10.0, "m/s^2", "deployment law: deceleration of the stop taper before L_target", True),
    "k_L": (0.0, 10.0, "1/s", "deployment law: length-tracking gain of the (t, L) table", False),
    "tol_L": (0.0, 100.0, "m", "deployment law: stop when L_target - L_dep <= tol_L", True),
    "brake_F0": (0.0, 1.0e6, "N", "deployment law, brake: nominal brake tension", False),
    "k_brake": (0.0, 1.0e6, "N s/m", "deployment law, brake: brake tension per m/s of pay-out above v_ref", False),
}
#: array parameters (ROS double arrays): the (t, L) table
ARRAYS = {
    "profile_t": ("s", "deployment law: reference profile times (increasing; empty = stages profile)"),
    "profile_L": ("m", "deployment law: reference deployed lengths at profile_t (non-decreasing)"),
}
STRINGS = {"deployer": DEPLOYERS}
DEFAULTS = dict(deployer="winch", L_target=20.0e3, v_pay=8.0, a_stop=0.02, k_L=0.1, tol_L=1.0e-3,
                brake_F0=0.0, k_brake=50.0, profile_t=(), profile_L=())


def check_array(name: str, value) -> tuple:
    """``value`` as a tuple of finite floats, or ValueError naming the parameter."""
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        raise ValueError(f"{name} must be a list of numbers, not {value!r}")
    out = []
    for v in value:
        if isinstance(v, bool):
            raise ValueError(f"{name} must be a list of numbers, not {value!r}")
        try:
            f = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a list of numbers, not {value!r}") from None
        if not math.isfinite(f):
            raise ValueError(f"{name} has a non-finite entry {v!r}")
        out.append(f)
    return tuple(out)


def check_string(name: str, value) -> str:
    if value not in STRINGS[name]:
        raise ValueError(f"{name} must be one of {', '.join(STRINGS[name])}, not {value!r}")
    return value


def check_consistency(p: dict) -> None:
    """ValueError unless the table is usable: equal lengths, t increasing, L non-decreasing, L > 0."""
    t, L = p["profile_t"], p["profile_L"]
    if len(t) != len(L):
        raise ValueError(f"profile_t and profile_L must have the same length, got {len(t)} and {len(L)}")
    if len(t) == 1:
        raise ValueError("a (t, L) profile needs at least 2 points (or none: the stages profile)")
    if any(b <= a for a, b in zip(t, t[1:])):
        raise ValueError("profile_t must be strictly increasing")
    if any(b < a for a, b in zip(L, L[1:])):
        raise ValueError("profile_L must be non-decreasing (the law pays out only)")
    if L and L[0] <= 0.0:
        raise ValueError("profile_L must be > 0 m")


def profile_length(t: float, ts: tuple, Ls: tuple) -> tuple[float, float]:
    """(L_ref [m], dL_ref/dt [m/s]) of the table at time t [s]: linear in between (the slope of
    [t_i, t_i+1) at t_i, so the first point already has the first interval's rate), held outside."""
    if t < ts[0]:
        return Ls[0], 0.0
    if t >= ts[-1]:
        return Ls[-1], 0.0
    lo, hi = 0, len(ts) - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if ts[mid] <= t:
            lo = mid
        else:
            hi = mid
    rate = (Ls[hi] - Ls[lo]) / (ts[hi] - ts[lo])
    return Ls[lo] + rate * (t - ts[lo]), rate


class Deployment:
    """State of one deployment (phase ``payout`` -> ``backswing``, latched), see the module docstring."""

    __slots__ = ("phase", "t_stop")

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        self.phase = "payout"
        self.t_stop: float | None = None

    def rate(self, p: dict, t: float, h: float | None, L_dep: float) -> float:
        """The reference pay-out rate v_ref [m/s] >= 0 at time t [s] (h [s]: sample interval)."""
        rest = p["L_target"] - L_dep
        if rest <= 0.0:
            return 0.0
        v = min(p["v_pay"], math.sqrt(2.0 * p["a_stop"] * rest))
        ts = p["profile_t"]
        if ts:
            L_ref, dL_ref = profile_length(t, ts, p["profile_L"])
            v = min(v, max(0.0, dL_ref + p["k_L"] * (L_ref - L_dep)))
        if h:  # dead-beat landing: never past L_target within the next interval
            v = min(v, rest / h)
        return v

    def step(self, p: dict, t: float, h: float | None, L_dep: float, dL_dep: float,
             l_S: float, dl_S: float) -> tuple[float, float]:
        """(F_act [N] unsaturated, v_reel [m/s]) for the sample at t [s]."""
        if self.phase == "payout" and p["L_target"] - L_dep <= p["tol_L"]:
            self.phase, self.t_stop = "backswing", t
        brake = p["deployer"] == "brake"
        if self.phase == "backswing":
            if brake:
                return p["f_max"], 0.0
            return p["k1"] * (l_S - p["l_ref"]) + p["k2"] * dl_S, 0.0
        v = self.rate(p, t, h, L_dep)
        if brake:
            F = p["brake_F0"] + p["k_brake"] * (dL_dep - v)
            return (0.0 if F < 0.0 else (p["f_max"] if F > p["f_max"] else F)), 0.0
        return 0.0, v
