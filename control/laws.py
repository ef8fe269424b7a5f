"""The winch controller as plain Python: PT1 sensor filter and the paper's control laws.

No rclpy import: the ROS node (:mod:`ros_nodes.controller`), the offline closed loop and the
gain optimiser all run exactly this code, so a live run and an offline run agree.

Laws (Dignath & Schiehlen 2000, section 2), all on PT1-filtered signals, then saturated to
``[f_min, f_max]``:

* ``longitudinal``  F_act = k1*(l_S - l_ref) + k2*dl_S        (eq. 2.3, measured from l_ref)
* ``lateral``       F_act = k3*theta_S + k4*dtheta_S
* ``nonlinear``     F_act = ks*theta_S**2
* ``passive``       F_act = 0 (no control; ``off`` is a deprecated alias: a bare ``off`` is a
  YAML boolean, so ROS parameter files, ``-p law:=off`` and ``ros2 param set`` send false)
* ``deployment``    pay-out along a profile (``v_reel``), stop at ``L_target``, then the
                    longitudinal law (:mod:`control.deployment`)

``l_ref`` [m] is the length of segment 0 at the quasi-static equilibrium (the FMU's ``l_S_eq``),
so the winch force is zero at rest. Positive F_act pulls the first bead towards the station.

PT1 filter (time constant ``tau`` [s]) with the exact discretisation of dy/dt = (u - y)/tau
for an input held over the sample interval h: ``a = exp(-h/tau)``, ``y += (1 - a)*(u - y)``;
the first sample initialises the state to the input (no start-up transient).

Timing: :meth:`WinchController.update` takes the sample time ``t`` [s]; the interval h is the
difference to the previous sample. The ROS node passes ``t = stamp_ns * 1e-9`` (use
:func:`stamp_to_time`), and so must any offline loop that wants bit-identical forces.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from control import deployment as D
from control import release as R

LAWS = ("longitudinal", "lateral", "nonlinear", "passive", "deployment")
#: deprecated law names -> their law
LAW_ALIASES = {"off": "passive"}


def law_name(value):
    """The law a value names: ``off`` (also as the YAML boolean false a bare ``off`` becomes)
    is ``passive``; anything else unchanged (validated by :func:`validate_params`)."""
    if value is False:
        return "passive"
    return LAW_ALIASES.get(value, value) if isinstance(value, str) else value


class Command(NamedTuple):
    """The controller's answer to one sample, held by the plant over [t_k, t_k + h]:
    ``F_act`` [N] winch force, ``v_reel`` [m/s] commanded pay-out rate (0: none),
    ``release`` (True: release the capsule), ``cut_tether`` (True: cut the tether at the
    deployer after the release; latched in the plant)."""

    F_act: float
    v_reel: float = 0.0
    release: bool = False
    cut_tether: bool = False


@dataclass(frozen=True)
class Range:
    """Valid range of a numeric controller parameter (closed unless ``lo_open``)."""

    lo: float
    hi: float
    unit: str
    description: str
    lo_open: bool = False

    def check(self, name: str, value) -> float:
        """``value`` as float, or ValueError naming the parameter, the value and the range."""
        if isinstance(value, bool):
            raise ValueError(f"{name} must be a number, not {value!r}")
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a number, not {value!r}") from None
        if not math.isfinite(v) or v < self.lo or v > self.hi or (self.lo_open and v == self.lo):
            raise ValueError(f"{name} = {value!r} is out of range: valid {self.text()}")
        return v

    def text(self) -> str:
        return f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}] {self.unit}".rstrip()


#: The numeric parameters of the controller, their units and valid ranges (also the ranges of
#: the ROS node's parameter descriptors).
PARAM_RANGES: dict[str, Range] = {
    "k1": Range(-1.0e4, 1.0e4, "N/m", "longitudinal stiffness gain: F += k1*(l_S - l_ref)"),
    "k2": Range(0.0, 1.0e5, "N s/m", "longitudinal damping gain: F += k2*dl_S"),
    "k3": Range(-1.0e6, 1.0e6, "N/rad", "lateral gain on theta_S: F += k3*theta_S"),
    "k4": Range(-1.0e6, 1.0e6, "N s/rad", "lateral gain on dtheta_S: F += k4*dtheta_S"),
    "ks": Range(-1.0e6, 1.0e6, "N/rad^2", "nonlinear gain: F = ks*theta_S^2"),
    "tau": Range(0.0, 100.0, "s", "PT1 sensor filter time constant (> 0)", lo_open=True),
    "f_min": Range(-1.0e6, 0.0, "N", "lower winch force limit (saturation)"),
    "f_max": Range(0.0, 1.0e6, "N", "upper winch force limit (saturation)"),
    "l_ref": Range(0.0, 1.0e7, "m", "reference length of segment 0 (equilibrium l_S_eq: zero force at rest)"),
}
PARAM_RANGES.update({k: Range(lo, hi, unit, desc, lo_open) for k, (lo, hi, unit, desc, lo_open) in D.RANGES.items()})
PARAM_RANGES["release_time"] = Range(*R.RELEASE_TIME_RANGE, "s", "release time of release_rule = time")
LAW_DESCRIPTION = "control law: " + " | ".join(LAWS)
#: the string-valued parameters and their choices
CHOICES: dict[str, tuple] = {"law": LAWS, "release_rule": R.RULES, **D.STRINGS}
DESCRIPTIONS: dict[str, str] = {"law": LAW_DESCRIPTION, "release_rule": R.RULE_DESCRIPTION,
                                "deployer": "deployment law: the plant's deployer"}
#: free-text string parameters (validated by their parser)
TEXTS: dict[str, str] = {D.STAGES_PARAM: D.STAGES_DESCRIPTION}
#: boolean parameters
BOOLS: dict[str, str] = {"cut_tether": "cut the tether at the deployer at the sample after the release"}

#: default parameter values (the node's defaults; RunConfig's defaults agree)
DEFAULTS: dict = dict(law="longitudinal", k1=0.0, k2=0.0, k3=0.0, k4=0.0, ks=0.0,
                      tau=1.0, f_min=-1.0e4, f_max=1.0e4, l_ref=0.0, **D.DEFAULTS, **R.DEFAULTS,
                      deploy_stages="", cut_tether=False)
PARAM_NAMES = tuple(DEFAULTS)


def validate_params(current: dict | None = None, **kw) -> dict:
    """Validate ``kw`` over ``current`` (default :data:`DEFAULTS`); return the merged set.

    Raises ValueError with a reason (unknown name, wrong type, value out of range,
    f_min > f_max) and leaves ``current`` untouched.
    """
    out = dict(DEFAULTS if current is None else current)
    for name, value in kw.items():
        if name in CHOICES:
            if name == "law":
                value = law_name(value)
            if value not in CHOICES[name]:
                raise ValueError(f"{name} must be one of {', '.join(CHOICES[name])}, not {value!r}")
            out[name] = value
        elif name in PARAM_RANGES:
            out[name] = PARAM_RANGES[name].check(name, value)
        elif name in D.ARRAYS:
            out[name] = D.check_array(name, value)
        elif name in TEXTS:
            if not isinstance(value, str):
                raise ValueError(f"{name} must be a string (YAML or JSON), not {value!r}")
            D.parse_stages(value)
            out[name] = value
        elif name in BOOLS:
            if not isinstance(value, bool):
                raise ValueError(f"{name} must be true or false, not {value!r}")
            out[name] = value
        else:
            raise ValueError(f"unknown controller parameter {name!r}; known: {', '.join(PARAM_NAMES)}")
    if out["f_min"] > out["f_max"]:
        raise ValueError(f"need f_min <= f_max, got f_min = {out['f_min']:g} N > f_max = {out['f_max']:g} N")
    D.check_consistency(out)
    return out


class Pt1:
    """First-order lag y' = (u - y)/tau, exactly discretised for a sample-and-hold input.

    ``update(u, h)``: ``a = exp(-h/tau)``, ``y += (1 - a)*(u - y)``. The first call after
    construction or :meth:`reset` sets y = u. ``tau`` [s] may be changed between samples.
    """

    __slots__ = ("tau", "y", "_h", "_tau_a", "_b")

    def __init__(self, tau: float):
        if not (tau > 0 and math.isfinite(tau)):
            raise ValueError(f"tau must be > 0 s, not {tau!r}")
        self.tau = float(tau)
        self.y: float | None = None
        self._h = self._tau_a = None  # cache of (h, tau) -> b = 1 - exp(-h/tau)
        self._b = 0.0

    def reset(self) -> None:
        self.y = None

    def gain(self, h: float) -> float:
        """1 - exp(-h/tau) for the interval h [s] (cached for a constant h and tau)."""
        if h != self._h or self.tau != self._tau_a:
            self._h, self._tau_a = h, self.tau
            self._b = 1.0 - math.exp(-h / self.tau)
        return self._b

    def update(self, u: float, h: float | None) -> float:
        """Feed input u held since the previous sample, h [s] ago; return the filtered value."""
        if self.y is None or h is None:
            self.y = float(u)
        else:
            self.y += self.gain(h) * (u - self.y)
        return self.y


def law_force(law: str, p: dict, l_S: float, dl_S: float, theta: float, dtheta: float) -> float:
    """Unsaturated winch force [N] of ``law`` for (filtered) signals and parameters ``p``."""
    if law == "longitudinal":
        return p["k1"] * (l_S - p["l_ref"]) + p["k2"] * dl_S
    if law == "lateral":
        return p["k3"] * theta + p["k4"] * dtheta
    if law == "nonlinear":
        return p["ks"] * theta * theta
    if law == "passive":
        return 0.0
    raise ValueError(f"unknown law {law!r}")


def saturate(F: float, f_min: float, f_max: float) -> float:
    return f_min if F < f_min else (f_max if F > f_max else F)


_isfinite = math.isfinite


def stamp_to_time(stamp_ns: int) -> float:
    """Sample time [s] from a header stamp [ns], as the controller node computes it."""
    return stamp_ns * 1e-9


class WinchController:
    """PT1 filters on the six winch sensors, one control law, saturation.

    ``update(t, l_S, dl_S, theta, dtheta, phi, dphi) -> F_act`` [N] (:meth:`command`: the same
as a :class:`Command`): t [s] sample time, l_S [m]
    length of segment 0, dl_S [m/s], theta/phi [rad] in-plane/out-of-plane inclination of
    segment 0, dtheta/dphi [rad/s]. The interval h is taken from consecutive sample times.
    A repeated sample time returns the previous force unchanged (no filter update); a time
    earlier than the previous one starts a new run (filters re-initialised).
    """

    def __init__(self, **params):
        self.p = validate_params(None, **params)
        self.release = R.ReleaseDecider(self.p["release_rule"], self.p["release_time"])
        tau = self.p["tau"]
        self.filters = [Pt1(tau) for _ in range(6)]  # l_S, dl_S, theta, dtheta, phi, dphi
        self.t_prev: float | None = None
        self.F_prev = 0.0
        self.v_reel = 0.0  # m/s, pay-out rate of the last answer (law deployment)
        self.deploy = D.Deployment()
        self.n_samples = 0
        self.cut = False  # the tether cut has been commanded (latched)
        self.t_cut: float | None = None

    # ---- parameters
    def set_params(self, **kw) -> None:
        """Change parameters (validated all together; ValueError with a reason, nothing changed).

        Takes effect on the next sample; the filter states are kept (a new tau applies from
        the next interval on).
        """
        self.p = validate_params(self.p, **kw)
        if self.p["law"] != "deployment":
            self.v_reel = 0.0
        for f in self.filters:
            f.tau = self.p["tau"]
        self.release.set_params(self.p["release_rule"], self.p["release_time"])

    def params(self) -> dict:
        return dict(self.p)

    #: the dynamic state of a controller (:meth:`get_state`), beside its parameters
    _STATE = ("t_prev", "F_prev", "v_reel", "n_samples", "cut", "t_cut")
    _DEPLOY_STATE = ("phase", "t_stop", "stage", "t_stage", "events", "v_ref", "err", "err_max")
    _RELEASE_STATE = ("released", "t_decided", "by", "_t_prev", "_th_prev", "_requested")

    def get_state(self) -> dict:
        """The controller's dynamic state as plain data (filters, sample time, the deployment
        law's phase and stage, the release decision, the cut), without the parameters: a
        controller built with other parameters continues from it with :meth:`set_state` (e.g.
        the landing aim's candidates from a common point of the mission)."""
        return {"filters": [f.y for f in self.filters], **{k: getattr(self, k) for k in self._STATE},
                "deploy": {k: (list(getattr(self.deploy, k)) if k in ("events", "err_max") else getattr(self.deploy, k))
                           for k in self._DEPLOY_STATE},
                "release": {k: getattr(self.release, k) for k in self._RELEASE_STATE}}

    def set_state(self, state: dict) -> None:
        """Continue from a :meth:`get_state` (the parameters stay this controller's)."""
        for f, y in zip(self.filters, state["filters"]):
            f.y = y
        for k in self._STATE:
            setattr(self, k, state[k])
        for k in self._DEPLOY_STATE:
            v = state["deploy"][k]
            setattr(self.deploy, k, [tuple(e) for e in v] if k == "events" else (list(v) if k == "err_max" else v))
        for k in self._RELEASE_STATE:
            setattr(self.release, k, state["release"][k])

    def reset(self) -> None:
        for f in self.filters:
            f.reset()
        self.t_prev = None
        self.F_prev = 0.0
        self.v_reel = 0.0
        self.deploy.reset()
        self.n_samples = 0
        self.release.reset()
        self.cut, self.t_cut = False, None

    # ---- the control step
    def update(self, t: float, l_S: float, dl_S: float, theta: float, dtheta: float,
               phi: float = 0.0, dphi: float = 0.0, L_dep: float = 0.0, dL_dep: float = 0.0) -> float:
        """Winch force F_act [N] for the sample at time t [s] (see the class docstring);
        ``L_dep`` [m], ``dL_dep`` [m/s]: the spool sensors (used by law ``deployment``, which
        also sets :attr:`v_reel`, the pay-out rate of this answer)."""
        isfinite = _isfinite
        if not (isfinite(l_S) and isfinite(dl_S) and isfinite(theta) and isfinite(dtheta) and isfinite(phi)
                and isfinite(dphi)):
            raise ValueError(f"non-finite sensor sample at t = {t!r} s")
        if self.t_prev is None or t < self.t_prev:
            if self.t_prev is not None:
                self.reset()
            h = None
        elif t == self.t_prev:
            return self.F_prev
        else:
            h = t - self.t_prev
        f0, f1, f2, f3, f4, f5 = self.filters
        if h is not None and f0.tau == f1.tau == f2.tau == f3.tau == f4.tau == f5.tau:
            # the six filters' Pt1.update with their common gain, computed once (the same
            # operations: y += b*(u - y), b = 1 - exp(-h/tau); the gain's cache read here)
            b = f0._b if (h == f0._h and f0.tau == f0._tau_a) else f0.gain(h)
            lf = f0.y = f0.y + b * (l_S - f0.y)
            dlf = f1.y = f1.y + b * (dl_S - f1.y)
            thf = f2.y = f2.y + b * (theta - f2.y)
            dthf = f3.y = f3.y + b * (dtheta - f3.y)
            f4.y = f4.y + b * (phi - f4.y)
            f5.y = f5.y + b * (dphi - f5.y)
        else:
            lf = f0.update(l_S, h)
            dlf = f1.update(dl_S, h)
            thf = f2.update(theta, h)
            dthf = f3.update(dtheta, h)
            f4.update(phi, h)
            f5.update(dphi, h)
        p = self.p
        if p["law"] == "deployment":
            if not (isfinite(L_dep) and isfinite(dL_dep)):
                raise ValueError(f"non-finite spool sample at t = {t!r} s")
            F, self.v_reel = self.deploy.step(p, t, h, L_dep, dL_dep, lf, dlf)
            lo, hi = p["f_min"], p["f_max"]
            F = lo if F < lo else (hi if F > hi else F)  # saturate()
        else:
            F = saturate(law_force(p["law"], p, lf, dlf, thf, dthf), p["f_min"], p["f_max"])
        self.t_prev = t
        self.F_prev = F
        self.n_samples += 1
        return F

    @property
    def armed(self) -> bool:
        """The release rule may fire: always, except with law ``deployment`` before its last
        stage has finished."""
        return self.p["law"] != "deployment" or self.deploy.finished

    @property
    def extended(self) -> bool:
        """The answer carries the law's status and the cut (stages or cut_tether set): the
        command message then has the joints ``cut_tether`` and ``deploy_stage`` too."""
        return bool(self.p["deploy_stages"]) or self.p["cut_tether"]

    def decide_cut(self, t: float) -> bool:
        """The tether cut for the sample at t [s]: with ``cut_tether``, at the first sample after
        the one that carried the release; latched."""
        if not self.cut and self.p["cut_tether"]:
            r = self.release
            if r.released and r.t_decided is not None and t > r.t_decided:
                self.cut, self.t_cut = True, t
        return self.cut

    def status(self) -> tuple[float, float, float]:
        """(deployment stage index, v_ref [m/s], tracking error [m/s]) of the last answer
        (:meth:`control.deployment.Deployment.status`; zeros for the other laws)."""
        if self.p["law"] != "deployment":
            return 0.0, 0.0, 0.0
        return self.deploy.status()

    def command(self, t: float, l_S: float, dl_S: float, theta: float, dtheta: float,
                phi: float = 0.0, dphi: float = 0.0, L_dep: float = 0.0, dL_dep: float = 0.0,
                theta_P: float = 0.0) -> Command:
        """The answer to the sample at time t [s]: :meth:`update`'s force, the pay-out rate
        (law ``deployment``; the laws of the paper command the force only, v_reel = 0), the
        release decision (:class:`control.release.ReleaseDecider`: rule ``release_rule`` on
        the chord angle theta_P [rad] and the pay-out rate dL_dep [m/s], armed after the
        deployment law's last stage, latched) and the tether cut (:meth:`decide_cut`) as a
        :class:`Command`. From the release on the spool holds (``v_reel = 0``): a release
        during the pay-out stops the pay-out there (the capsule is gone; the deployment law
        would otherwise go on paying out towards L_target)."""
        F = self.update(t, l_S, dl_S, theta, dtheta, phi, dphi, L_dep, dL_dep)
        rel = self.release.decide(t, theta_P, dL_dep, self.armed)
        if rel:
            self.v_reel = 0.0
        return Command(F, self.v_reel, rel, self.decide_cut(t))

    def filtered(self) -> tuple:
        """Current filter outputs (l_S, dl_S, theta, dtheta, phi, dphi); None before the first sample."""
        return tuple(f.y for f in self.filters)


# ---- normalised gains (the paper's k1/c1, k2/d1)
def segment_constants(values: dict, n: int) -> tuple[float, float]:
    """(c1, d1): stiffness EA_T/l0 [N/m] and damping D_T/l0 [N s/m] of one tether segment.

    ``values``: plant parameters (``L_T`` [m], ``EA_T`` [N], ``D_T`` [N s]); n beads, so
    l0 = L_T/(n+1) is the unstretched segment length.
    """
    l0 = values["L_T"] / (n + 1)
    return values["EA_T"] / l0, values["D_T"] / l0


def normalised_to_absolute(k1n: float, k2n: float, values: dict, n: int) -> tuple[float, float]:
    """(k1 [N/m], k2 [N s/m]) from the paper's normalised gains (k1/c1, k2/d1)."""
    c1, d1 = segment_constants(values, n)
    return k1n * c1, k2n * d1


def absolute_to_normalised(k1: float, k2: float, values: dict, n: int) -> tuple[float, float]:
    """(k1/c1, k2/d1) from absolute gains; k2/d1 is NaN for an undamped tether (D_T = 0)."""
    c1, d1 = segment_constants(values, n)
    return k1 / c1, (k2 / d1 if d1 > 0 else math.nan)
