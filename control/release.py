"""The controller's release decision as plain Python (no rclpy): shared by the ROS controller
node (:mod:`ros_nodes.controller`) and the offline loop (:class:`cosim.transport.InProcess`),
so a live run and an offline run release at the same sample, bit for bit.

Rules (``release_rule``):

* ``never``    the controller does not release by itself (a hand release still works);
* ``time``     release at the first sample with t >= ``release_time`` [s];
* ``vertical`` release at the first sample where the station-capsule chord has crossed the
  local vertical swinging back (chord angle ``theta_P`` [rad], positive ahead, was > 0 at the
  previous sample and is <= 0 now) while pay-out has stopped (``dL_dep == 0`` m/s) and the
  rule is armed: with law ``deployment`` only after the law's last stage has finished (the
  controller passes ``armed``), never during a hold; other laws are always armed.

The inputs come from the joint states: joint ``chord_pitch`` (position ``theta_P`` [rad],
velocity its rate [rad/s]) and joint ``spool`` (position ``L_dep`` [m], velocity ``dL_dep``
[m/s]) -- the plant's outputs of the same names.

The decision is latched: once a sample answered ``release = True`` every later answer does.
A hand release (:meth:`ReleaseDecider.request`, the node's ``std_srvs/srv/Trigger`` service)
makes the next answered sample carry ``release = True``; :attr:`ReleaseDecider.by` then says
``service`` (``rule`` for a release by the rule). The node refuses a hand release before it has
answered its first sample (nothing flies yet: it would release at t = 0).

Timing agrees with the FMU's own rules: the plant's rule ``vertical`` releases at the end of
the step in which the chord crossed (time t_k), the controller's answer to the sample t_k
releases at the start of the next step (also t_k); for ``time`` both release at the first
communication point >= ``release_time`` when ``release_time`` is a multiple of the step.
In closed-loop runs the FMU's rule is therefore set to ``never`` and the controller decides
(:meth:`cosim.config.RunConfig.fmu_overrides`).
"""
from __future__ import annotations

import math

RULES = ("never", "time", "vertical")
RULE_DESCRIPTION = ("release rule: never | time (at release_time) | vertical (the chord crosses the "
                    "local vertical swinging back, after pay-out has stopped)")
#: valid range of release_time [s]
RELEASE_TIME_RANGE = (0.0, 1.0e9)
DEFAULTS = {"release_rule": "never", "release_time": 0.0}


def check_rule(value) -> str:
    if value not in RULES:
        raise ValueError(f"release_rule must be one of {', '.join(RULES)}, not {value!r}")
    return value


def check_time(value) -> float:
    if isinstance(value, bool):
        raise ValueError(f"release_time must be a number, not {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"release_time must be a number, not {value!r}") from None
    lo, hi = RELEASE_TIME_RANGE
    if not (math.isfinite(v) and lo <= v <= hi):
        raise ValueError(f"release_time = {value!r} is out of range: valid [{lo:g}, {hi:g}] s")
    return v


class ReleaseDecider:
    """Latched release decision for one run (see the module docstring).

    ``decide(t, theta_P, dL_dep) -> bool`` for the sample at time t [s]. A repeated sample
    time returns the previous answer; an earlier time starts a new run (state cleared).
    """

    __slots__ = ("rule", "release_time", "released", "t_decided", "by", "_t_prev", "_th_prev", "_requested")

    def __init__(self, release_rule: str = "never", release_time: float = 0.0):
        self.rule = check_rule(release_rule)
        self.release_time = check_time(release_time)
        self.reset()

    def reset(self) -> None:
        self.released = False
        self.t_decided: float | None = None  # sample time [s] of the first release answer
        self.by: str | None = None  # what released: "service" (a hand release) or "rule"
        self._t_prev: float | None = None
        self._th_prev: float | None = None
        self._requested = False

    def set_params(self, release_rule: str | None = None, release_time: float | None = None) -> None:
        """Change the rule/time (validated; nothing changes on ValueError); from the next sample."""
        rule = self.rule if release_rule is None else check_rule(release_rule)
        t = self.release_time if release_time is None else check_time(release_time)
        self.rule, self.release_time = rule, t

    def request(self) -> None:
        """Hand release: the next answered sample carries release = True."""
        self._requested = True

    @property
    def active(self) -> bool:
        """True if a sample can release (a rule is set, a hand release is pending, or released)."""
        return self.rule != "never" or self._requested or self.released

    def decide(self, t: float, theta_P: float = 0.0, dL_dep: float = 0.0, armed: bool = True) -> bool:
        """The release answer for the sample at t [s] (chord angle theta_P [rad], pay-out rate
        dL_dep [m/s]; ``armed``: the deployment law has finished its stages -- the rule
        ``vertical`` waits for it, a hand release and the rule ``time`` do not)."""
        if self._t_prev is not None:
            if t == self._t_prev:
                return self.released
            if t < self._t_prev:
                self.reset()
        th_prev = self._th_prev
        self._t_prev, self._th_prev = t, theta_P
        if self.released:
            return True
        rule = self.rule
        rel = self._requested
        if not rel:
            if rule == "time":
                rel = t >= self.release_time
            elif rule == "vertical":
                rel = armed and th_prev is not None and th_prev > 0.0 and theta_P <= 0.0 and dL_dep == 0.0
        if rel:
            self.released = True
            self.t_decided = t
            self.by = "service" if self._requested else "rule"
            self._requested = False
        return rel
