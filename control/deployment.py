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

Stages (parameter ``deploy_stages``: a YAML/JSON list, empty = the single stage above, exactly
today's law). Each stage is one mapping:

* ``{payout: L [m], v_pay: [m/s], a_stop: [m/s^2], a_pay: [m/s^2]}`` -- pay out to ``L`` with
  the rate limit ``v_pay`` and the stop taper ``a_stop`` (both default to the law's
  ``v_pay``/``a_stop``), optionally ramped up from rest: ``v_ref <= a_pay*(t - t_start)`` (a
  tether paid out faster than the capsule can follow goes slack); ends when ``L - L_dep <= tol_L``;
* ``{hold: T [s]}`` -- the brake blocked for ``T`` seconds (winch: ``v_reel = 0``, ``F_act = 0``;
  brake: ``F_act = f_max``); ends at the first sample ``>= T`` after the stage began;
* ``{table: [[t, L], ...], k_L: [1/s], v_pay: [m/s], a_stop: [m/s^2]}`` -- track a (t, L) table, t [s] counted
  from the stage's start, ``L`` non-decreasing; then taper onto its last length and end as a
  pay-out stage.

After the last stage the law is in the back-swing phase (as after today's stop); the release
rule ``vertical`` is armed only then (:attr:`Deployment.finished`), never during a hold.
The law's status per sample (:meth:`Deployment.status`: stage index, reference rate, tracking
error ``dL_dep - v_ref``) travels with the command message (joint ``deploy_stage``) when stages
are given; :attr:`Deployment.events` lists the stage changes ``(t, index, kind, L_dep)``.
"""
from __future__ import annotations

import json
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
#: the stages parameter (one string, YAML or JSON, so that ``ros2 param set`` changes it in one call)
STAGES_PARAM = "deploy_stages"
STAGES_DESCRIPTION = ("deployment law stages, a YAML/JSON list of {payout: L, v_pay, a_stop} | {hold: T} | "
                      "{table: [[t, L], ...], k_L, v_pay}; empty = the single stage L_target/v_pay/a_stop")
STAGE_KINDS = ("payout", "hold", "table")
_STAGE_KEYS = {"payout": {"payout", "v_pay", "a_stop", "a_pay"}, "hold": {"hold"}, "table": {"table", "k_L", "v_pay", "a_stop"}}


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


def _num(where: str, name: str, v, lo: float, hi: float, lo_open: bool = False) -> float:
    if isinstance(v, bool):
        raise ValueError(f"{where}: {name} must be a number, not {v!r}")
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: {name} must be a number, not {v!r}") from None
    if not math.isfinite(f) or f < lo or f > hi or (lo_open and f == lo):
        raise ValueError(f"{where}: {name} = {v!r} is out of range {'(' if lo_open else '['}{lo:g}, {hi:g}]")
    return f


def parse_stages(value) -> tuple:
    """The stages of ``deploy_stages`` (a YAML/JSON string, or a list of mappings) as a tuple of
    plain dicts with a ``kind`` (module docstring); ``()`` for an empty value. ValueError naming
    the stage and the cause."""
    if value is None:
        return ()
    if isinstance(value, str):
        text = value.strip()
        if not text:
            return ()
        try:
            doc = json.loads(text)
        except json.JSONDecodeError:
            import yaml

            try:
                doc = yaml.safe_load(text)
            except yaml.YAMLError as e:
                raise ValueError(f"{STAGES_PARAM} is neither JSON nor YAML: {str(e).splitlines()[0]}") from None
    else:
        doc = value
    if doc is None:
        return ()
    if isinstance(doc, dict) or isinstance(doc, (str, bytes)) or not hasattr(doc, "__iter__"):
        raise ValueError(f"{STAGES_PARAM} must be a list of stages, not {doc!r}")
    out = []
    R = RANGES
    for i, st in enumerate(doc):
        where = f"{STAGES_PARAM} stage {i + 1}"
        if not isinstance(st, dict):
            raise ValueError(f"{where} must be a mapping ({{payout: L}}, {{hold: T}} or {{table: [[t, L], ...]}}), not {st!r}")
        kinds = [k for k in STAGE_KINDS if k in st]
        if len(kinds) != 1:
            raise ValueError(f"{where} must have exactly one of {', '.join(STAGE_KINDS)}; got keys {sorted(st)}")
        kind = kinds[0]
        extra = sorted(set(st) - _STAGE_KEYS[kind])
        if extra:
            raise ValueError(f"{where} ({kind}): unknown keys {extra}; known: {sorted(_STAGE_KEYS[kind])}")
        d = {"kind": kind}
        if kind == "payout":
            d["L"] = _num(where, "payout", st["payout"], 0.0, R["L_target"][1], True)
        elif kind == "hold":
            d["T"] = _num(where, "hold", st["hold"], 0.0, 1.0e9)
        else:
            tab = st["table"]
            if isinstance(tab, (str, bytes, dict)) or not hasattr(tab, "__iter__"):
                raise ValueError(f"{where}: table must be a list of [t, L] pairs")
            ts, Ls = [], []
            for row in tab:
                if isinstance(row, (str, bytes, dict)) or not hasattr(row, "__len__") or len(row) != 2:
                    raise ValueError(f"{where}: table rows must be [t, L] pairs, not {row!r}")
                ts.append(_num(where, "table t", row[0], 0.0, 1.0e9))
                Ls.append(_num(where, "table L", row[1], 0.0, R["L_target"][1], True))
            if len(ts) < 2:
                raise ValueError(f"{where}: a table needs at least 2 points")
            if any(b <= a for a, b in zip(ts, ts[1:])):
                raise ValueError(f"{where}: table times must be strictly increasing")
            if any(b < a for a, b in zip(Ls, Ls[1:])):
                raise ValueError(f"{where}: table lengths must be non-decreasing (the law pays out only)")
            d["t"], d["Lt"], d["L"] = tuple(ts), tuple(Ls), Ls[-1]
            if "k_L" in st:
                d["k_L"] = _num(where, "k_L", st["k_L"], *R["k_L"][:2])
        if "v_pay" in st:
            d["v_pay"] = _num(where, "v_pay", st["v_pay"], *R["v_pay"][:2])
        if "a_stop" in st:
            d["a_stop"] = _num(where, "a_stop", st["a_stop"], R["a_stop"][0], R["a_stop"][1], True)
        if "a_pay" in st:
            d["a_pay"] = _num(where, "a_pay", st["a_pay"], R["a_stop"][0], R["a_stop"][1], True)
        out.append(d)
    return tuple(out)


def stages_text(value) -> str:
    """The canonical JSON text of a stages value (validated; ``""`` for none): what the
    controller parameter ``deploy_stages`` holds."""
    st = parse_stages(value)
    if not st:
        return ""
    return json.dumps(stage_rows(st))


def stage_rows(stages) -> list[dict]:
    """Parsed stages (:func:`parse_stages`) back in their parameter form, one mapping a stage
    (``{payout: L, ...}``, ``{hold: T}``, ``{table: [[t, L], ...], ...}``)."""
    rows = []
    for d in stages:
        if d["kind"] == "payout":
            r = {"payout": d["L"]}
        elif d["kind"] == "hold":
            r = {"hold": d["T"]}
        else:
            r = {"table": [[a, b] for a, b in zip(d["t"], d["Lt"])]}
        r.update({k: d[k] for k in ("v_pay", "a_stop", "a_pay", "k_L") if k in d})
        rows.append(r)
    return rows


def final_length(stages: tuple, default: float) -> float:
    """The deployed length [m] the stages end at (the last pay-out's or table's), else ``default``."""
    L = None
    for d in stages:
        if d["kind"] != "hold":
            L = d["L"]
    return default if L is None else L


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
    """State of one deployment (phase ``payout`` -> ``backswing``, latched), see the module docstring.

    With stages (``deploy_stages``): ``stage`` the index of the current stage (``len(stages)``
    once finished), ``t_stage`` its start [s], ``events`` the stage changes, ``v_ref`` and
    ``err`` the reference rate [m/s] and the tracking error ``dL_dep - v_ref`` [m/s] of the last
    sample, ``err_max`` the largest |err| of each stage."""

    __slots__ = ("phase", "t_stop", "stage", "t_stage", "events", "v_ref", "err", "err_max",
                 "_text", "_stages")

    def __init__(self):
        self._text, self._stages = None, ()
        self.reset()

    def reset(self) -> None:
        self.phase = "payout"
        self.t_stop: float | None = None
        self.stage = 0
        self.t_stage: float | None = None
        self.events: list = []
        self.v_ref = 0.0
        self.err = 0.0
        self.err_max: list = []

    @property
    def finished(self) -> bool:
        """True once the last stage has ended (the back-swing phase: the release rule is armed)."""
        return self.phase == "backswing"

    def stages(self, p: dict) -> tuple:
        """The parsed stages of ``p`` (cached on the text)."""
        text = p.get(STAGES_PARAM, "")
        if text != self._text:
            self._text, self._stages = text, parse_stages(text)
        return self._stages

    def status(self) -> tuple[float, float, float]:
        """(stage index, v_ref [m/s], tracking error dL_dep - v_ref [m/s]) of the last sample."""
        return float(self.stage), self.v_ref, self.err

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
        if p.get(STAGES_PARAM):
            return self._step_stages(p, t, h, L_dep, dL_dep, l_S, dl_S)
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

    # ---- stages
    def _done(self, d: dict, p: dict, t: float, L_dep: float) -> bool:
        if d["kind"] == "hold":
            return t - self.t_stage >= d["T"]
        if d["kind"] == "table" and t - self.t_stage < d["t"][-1]:
            return False
        return d["L"] - L_dep <= p["tol_L"]

    def _stage_rate(self, d: dict, p: dict, t: float, h: float | None, L_dep: float) -> float:
        # min(a, b) written out as `b if b < a else a` (what min returns, NaN and signed zeros
        # alike) and max(0, x) as `x if x > 0 else 0`: once per sample, without the calls
        kind = d["kind"]
        if kind == "hold":
            return 0.0
        rest = d["L"] - L_dep
        if rest <= 0.0:
            return 0.0
        v = d.get("v_pay", p["v_pay"])
        w = math.sqrt(2.0 * d.get("a_stop", p["a_stop"]) * rest)
        if w < v:
            v = w
        if "a_pay" in d:
            w = d["a_pay"] * (t - self.t_stage)
            if w < v:
                v = w
        if kind == "table":
            L_ref, dL_ref = profile_length(t - self.t_stage, d["t"], d["Lt"])
            w = dL_ref + d.get("k_L", p["k_L"]) * (L_ref - L_dep)
            w = w if w > 0.0 else 0.0
            if w < v:
                v = w
        if h:
            w = rest / h
            if w < v:
                v = w
        return v

    def _step_stages(self, p, t, h, L_dep, dL_dep, l_S, dl_S):
        stages = self.stages(p)
        n = len(stages)
        if self.t_stage is None:  # the first sample: stage 0 begins
            self.t_stage = t
            self.events.append((t, 0, stages[0]["kind"], L_dep))
            self.err_max = [0.0] * n
        while self.stage < n and self._done(stages[self.stage], p, t, L_dep):
            self.stage += 1
            self.t_stage = t
            if self.stage == n:
                self.phase, self.t_stop = "backswing", t
                self.events.append((t, n, "finished", L_dep))
            else:
                self.events.append((t, self.stage, stages[self.stage]["kind"], L_dep))
        brake = p["deployer"] == "brake"
        if self.stage >= n:
            self.v_ref, self.err = 0.0, dL_dep
            if brake:
                return p["f_max"], 0.0
            return p["k1"] * (l_S - p["l_ref"]) + p["k2"] * dl_S, 0.0
        d = stages[self.stage]
        v = self._stage_rate(d, p, t, h, L_dep)
        self.v_ref, self.err = v, dL_dep - v
        if abs(self.err) > self.err_max[self.stage]:
            self.err_max[self.stage] = abs(self.err)
        if d["kind"] == "hold":
            return (p["f_max"], 0.0) if brake else (0.0, 0.0)
        if brake:
            F = p["brake_F0"] + p["k_brake"] * (dL_dep - v)
            return (0.0 if F < 0.0 else (p["f_max"] if F > p["f_max"] else F)), 0.0
        return 0.0, v
