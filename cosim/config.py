"""One description of a closed-loop run, shared by ``tether run``, ``tether simulate``,
``tether optimise`` and ``tether sweep`` (and written into every recording's metadata).

A :class:`RunConfig` is three frozen parts, each owning its fields, their defaults and their checks:

* :class:`PlantConfig` (``cfg.plant``): the FMU -- ``scenario``, ``overrides`` (plant parameters
  over the scenario preset), ``n`` (beads), ``fmu`` (file), ``engine`` (what runs it: the FMU's
  model in this process, or the FMU through fmpy). Its parameter set is resolved
  (:func:`fmu_tether.params.resolve`) once, and so is each quasi-static equilibrium
  (:func:`fmu_tether.params.equilibrium`) a run asks of it.
* :class:`ControllerConfig` (``cfg.controller``): the winch controller's parameters as given --
  ``law``, ``gains``, ``tau``, ``f_min``, ``f_max``, ``l_ref``, ``deployment``, ``release_rule``,
  ``release_time``. Their defaults are the controller's own, :data:`control.laws.DEFAULTS` (what
  the ROS node declares); ``None`` means "derived from the plant" (``l_ref``: the equilibrium,
  the release: the scenario's).
* :class:`RunOptions` (``cfg.run``): ``t_end`` (``None``: the scenario's horizon), ``step``
  (communication step) and ``beads_every`` (recording).

``RunConfig(scenario=..., law=..., t_end=...)`` takes the flat keywords it always took (and the
parts: ``RunConfig(plant=..., controller=..., run=...)``); ``cfg.scenario``, ``cfg.law``,
``cfg.step`` ... read the parts. Everything is frozen (the mappings too): a changed run is
``dataclasses.replace(cfg, law="passive")``, which keeps the untouched parts -- and what they
resolved. The values that need both plant and controller (:meth:`RunConfig.deployment_params`,
:meth:`RunConfig.reference_length`, :meth:`RunConfig.controller_release`,
:meth:`RunConfig.horizon`) are computed once per config. :meth:`RunConfig.to_dict` is the flat
dict (the JSON of ``--config run.json``, the recordings' ``config`` metadata, the work items).

The command line is not here: ``tether_cli.arguments`` holds the options every closed-loop command
(and ``tether-bridge``) shares and turns them into a config with :func:`config_from_options`, the
builder the Python API (``tether_sim.config``) calls too. Gains may be given absolute (``k1``
[N/m], ``k2`` [N s/m]) or normalised as in the paper (``k1n`` = k1/c1, ``k2n`` = k2/d1 with
c1 = EA_T/l0, d1 = D_T/l0, l0 = L_T/(n+1)).
"""
from __future__ import annotations

import copy
import dataclasses
import inspect
import json
import sys
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path

from fmu_tether import params as P
from control import deployment as D
from control import release as R
from control.laws import DEFAULTS as CONTROLLER_PARAM_DEFAULTS
from control.laws import LAW_ALIASES, LAWS, law_name, segment_constants, validate_params

GAIN_NAMES = ("k1", "k2", "k3", "k4", "ks")
#: the refusal of a normalised damping gain on an undamped tether (d1 = D_T/l0 = 0 would make
#: any k2/d1 a k2 of 0 without a word)
UNDAMPED_K2N = "--k2n (k2/d1) needs a damped tether: D_T = 0 makes d1 = D_T/l0 = 0; give --k2 in N s/m"
#: default gains of the commands (k1, k2 not given): the paper's initial values (k1/c1, k2/d1) = (0, 10)
DEFAULT_K1N, DEFAULT_K2N = 0.0, 10.0
#: default gains of law deployment's back-swing (at L_target): the paper's optimum, which damps
#: the longitudinal vibration the stop leaves (the initial values (0, 10) barely do)
DEPLOYMENT_K1N, DEPLOYMENT_K2N = -0.275, 101.08
DEFAULT_STEP = 0.01  # s, communication step (docs/ros.md, "The communication step": 0.1 s is unstable for large k2)
DEFAULT_N = 20  # beads of a RunConfig without n (the commands' default is the scenario's)
#: what can run the plant of a run (:attr:`PlantConfig.engine`)
ENGINES = ("model", "fmu")
DEFAULT_BEADS_EVERY = 100  # record /tether/beads every this many steps
MAX_STEP = 1.0e6  # s, largest communication step accepted
MAX_T_END = 1.0e9  # s, largest --t-end accepted (~32 years)
#: how to change a frozen config (the message of every refused change)
FROZEN = "a RunConfig is frozen: make a changed copy with dataclasses.replace(cfg, name=value)"


def step_ns(h: float) -> int:
    """The communication step h [s] in integer ns; ValueError unless h is a positive whole
    number of nanoseconds (stamps and FMU time are both k * step_ns(h))."""
    ok = isinstance(h, (int, float)) and math.isfinite(h) and 0 < h <= MAX_STEP
    h_ns = round(h * 1e9) if ok else 0
    if h_ns <= 0 or abs(h * 1e9 - h_ns) > 1e-3:
        raise ValueError(f"--step must be > 0 s and a whole number of nanoseconds, not {h!r}")
    return h_ns


class FrozenDict(dict):
    """A dict that refuses changes: the mappings of a frozen config (``overrides``, ``gains``,
    ``deployment``). It is a dict for everything that reads it (``json.dumps``, ``dict(m, k=v)``,
    ``{**m}``, equality with a plain dict); a change raises TypeError saying how to make one."""

    __slots__ = ()

    def _refuse(self, *args, **kwargs):
        raise TypeError(f"{FROZEN} (its mappings are read-only: pass a new dict)")

    __setitem__ = __delitem__ = clear = pop = popitem = setdefault = update = __ior__ = _refuse

    def __reduce__(self):  # copy, deepcopy and pickle: rebuilt from a plain dict
        return (type(self), (dict(self),))


def _frozen(value, name: str) -> FrozenDict:
    if value is None:
        return FrozenDict()
    if not isinstance(value, Mapping):
        raise TypeError(f"{name} must be a mapping (dict), not {type(value).__name__}")
    return value if isinstance(value, FrozenDict) else FrozenDict(value)


def _plain(value):
    """A deep copy with the frozen mappings as plain dicts (what ``dataclasses.asdict`` of the
    flat RunConfig gave)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_plain(v) for v in value]
    if isinstance(value, tuple):
        return tuple(_plain(v) for v in value)
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return copy.deepcopy(value)


def _set(obj, **values) -> None:
    for k, v in values.items():
        object.__setattr__(obj, k, v)


def _once(obj, key, compute):
    """``compute()`` the first time ``key`` is asked of ``obj``, its stored value after that."""
    cache = obj.__dict__.setdefault("_cache", {})
    if key not in cache:
        cache[key] = compute()
    return cache[key]


# --------------------------------------------------------------------------- the plant
@dataclass(frozen=True)
class PlantConfig:
    """The plant of a run: the scenario preset, plant parameters over it, the bead count and the
    FMU file. Resolved once: :attr:`values`, :attr:`fmu_values`, :meth:`equilibrium`."""

    scenario: str = P.DEFAULT_SCENARIO
    overrides: Mapping = field(default_factory=FrozenDict)  # plant parameters over the scenario preset
    n: int = DEFAULT_N  # beads (fixed per FMU build)
    fmu: str | None = None  # path; None = build/cached TetherPlant.fmu for n
    #: what runs the plant: "model" (the FMU's model in this process,
    #: :class:`fmu_tether.inprocess.ModelPlant`, bit for bit the FMU's outputs), "fmu" (the FMU
    #: through fmpy); None = "fmu" if an ``fmu`` file is given, else "model"
    engine: str | None = None

    def __post_init__(self):
        _set(self, overrides=_frozen(self.overrides, "overrides"))

    @property
    def engine_used(self) -> str:
        """``engine``, or what None stands for: "fmu" with an ``fmu`` file, else "model"."""
        return self.engine if self.engine is not None else ("fmu" if self.fmu else "model")

    @property
    def values(self) -> FrozenDict:
        """The validated plant parameters (scenario preset + overrides; read-only), resolved on
        first use; ParameterError naming the bad one."""
        return _once(self, "values", lambda: FrozenDict(P.resolve(self.scenario, self.overrides, self.n)))

    def fmu_overrides(self) -> dict:
        """The FMU's parameters over the scenario preset: ``overrides`` with ``release_rule =
        never`` -- in a closed-loop run the controller decides the release (its answer carries
        it), so the plant's own rule stays off and a live run equals the offline loop."""
        return dict(self.overrides, release_rule="never")

    @property
    def fmu_values(self) -> FrozenDict:
        """The FMU's resolved parameters (scenario preset + :meth:`fmu_overrides`; read-only)."""
        return _once(self, "fmu_values", lambda: FrozenDict(P.resolve(self.scenario, self.fmu_overrides(), self.n)))

    def equilibrium(self, L_T: float | None = None) -> P.Equilibrium:
        """The quasi-static equilibrium of the plant (:func:`fmu_tether.params.equilibrium`), at
        the unstretched length ``L_T`` [m] if given (law deployment: its target length); once
        per length. Read it, do not change it: it is shared by every config of this plant."""
        def compute():
            eq = P.equilibrium(self.values if L_T is None else dict(self.values, L_T=L_T), self.n)
            for a in (eq.rho, eq.tension, eq.seg_len):
                a.flags.writeable = False  # shared by every config of this plant
            return eq

        return _once(self, ("equilibrium", L_T), compute)

    def orbital_period(self) -> float:
        """Period of the equilibrium rigid rotation [s] (:func:`fmu_tether.params.orbital_period`)."""
        return 2.0 * math.pi / self.equilibrium().Omega

    def default_horizon(self) -> float:
        """The scenario's horizon [s] (its ``_t_end``, in seconds or orbits)."""
        sc = P.SCENARIOS[self.scenario]
        if sc["_t_end_unit"] == "orbits":
            return sc["_t_end"] * self.orbital_period()
        return float(sc["_t_end"])

    def validate(self) -> "PlantConfig":
        """ParameterError (a ValueError) naming a bad plant parameter, a bad n or scenario."""
        if self.engine not in (None, *ENGINES):
            raise ValueError(f"plant engine must be one of {', '.join(ENGINES)}, not {self.engine!r}")
        if self.engine == "model" and self.fmu:
            raise ValueError(f"--fmu {self.fmu} runs that FMU: leave --plant out or give --plant fmu")
        _ = self.values  # resolved, or ParameterError
        return self


# --------------------------------------------------------------------------- the controller
def _default_gains() -> FrozenDict:
    return FrozenDict({k: CONTROLLER_PARAM_DEFAULTS[k] for k in GAIN_NAMES})


@dataclass(frozen=True)
class ControllerConfig:
    """The winch controller's parameters of a run, as given (:mod:`control.laws` names). The
    defaults are the controller's own (:data:`control.laws.DEFAULTS`, the ROS node's declared
    parameters); ``l_ref`` ``None`` is the plant's equilibrium, ``release_rule`` /
    ``release_time`` ``None`` the scenario's, ``deployment`` the law deployment's parameters over
    :data:`control.deployment.DEFAULTS` and the scenario's (:meth:`RunConfig.deployment_params`)."""

    law: str = CONTROLLER_PARAM_DEFAULTS["law"]
    gains: Mapping = field(default_factory=_default_gains)  # absolute: k1 [N/m], k2 [N s/m], k3, k4, ks
    tau: float = CONTROLLER_PARAM_DEFAULTS["tau"]  # PT1 time constant [s]
    f_min: float = CONTROLLER_PARAM_DEFAULTS["f_min"]  # N
    f_max: float = CONTROLLER_PARAM_DEFAULTS["f_max"]  # N
    l_ref: float | None = None  # m; None = l_S_eq of the plant (zero force at rest)
    #: law ``deployment``: its parameters over :data:`control.deployment.DEFAULTS`
    #: (L_target, v_pay, a_stop, k_L, tol_L, brake_F0, k_brake, profile_t, profile_L,
    #: deploy_stages, cut_tether); the deployer is the plant's
    deployment: Mapping = field(default_factory=FrozenDict)
    # the controller decides the release (control.release); None = the scenario's release_rule /
    # release_time. The FMU's own rule is `never` in closed-loop runs (PlantConfig.fmu_overrides).
    release_rule: str | None = None
    release_time: float | None = None

    def __post_init__(self):
        _set(self, law=law_name(self.law),  # `off` (deprecated) is `passive`
             gains=_frozen(self.gains, "gains"), deployment=_frozen(self.deployment, "deployment"))

    def _check_law(self) -> None:
        if self.law not in LAWS:
            raise ValueError(f"law must be one of {', '.join(LAWS)}, not {self.law!r}")

    def _check_limits(self) -> None:
        if not (self.tau > 0):
            raise ValueError(f"tau must be > 0 s, not {self.tau}")
        if not (self.f_min <= 0.0 <= self.f_max):
            raise ValueError("need f_min <= 0 <= f_max")
        for k, v in self.gains.items():
            if k not in GAIN_NAMES or not math.isfinite(float(v)):
                raise ValueError(f"gain {k} = {v!r} is not a finite number")

    def _check_deployment(self) -> None:
        unknown = sorted(set(self.deployment) - set(D.DEFAULTS) - {"deployer", D.STAGES_PARAM, "cut_tether"})
        if unknown:
            raise ValueError(f"unknown deployment law parameters {unknown}; known: {sorted(D.DEFAULTS)}")
        check_deployment_entries({k: v for k, v in self.deployment.items() if k != "deployer"})

    def validate(self) -> "ControllerConfig":
        """ValueError for a parameter that is wrong on its own (the law, tau, the limits, the
        gains, the deployment law's entries); what needs the plant is checked by
        :meth:`RunConfig.validate`."""
        self._check_law()
        self._check_limits()
        self._check_deployment()
        return self


# --------------------------------------------------------------------------- the run
@dataclass(frozen=True)
class RunOptions:
    """How long, in which steps, and what is recorded."""

    t_end: float | None = None  # s; None = the scenario's horizon
    step: float = DEFAULT_STEP  # communication step [s]
    beads_every: int = DEFAULT_BEADS_EVERY  # record /tether/beads every this many steps

    def _check_step(self) -> None:
        step_ns(self.step)

    def _check_beads(self) -> None:
        if self.beads_every < 1:
            raise ValueError("--beads-every must be >= 1")

    def validate(self) -> "RunOptions":
        self._check_step()
        self._check_beads()
        return self


def _field_defaults(cls) -> dict:
    return {f.name: (f.default_factory() if f.default is dataclasses.MISSING else f.default) for f in fields(cls)}


#: the defaults of each part (one source: the dataclasses' own; the controller's are
#: control.laws.DEFAULTS)
PLANT_DEFAULTS = _field_defaults(PlantConfig)
CONTROLLER_DEFAULTS = _field_defaults(ControllerConfig)
RUN_DEFAULTS = _field_defaults(RunOptions)
#: the flat fields of a RunConfig, in the order of its positional arguments and its dict
FIELDS = ("scenario", "overrides", "n", "t_end", "step", "law", "gains", "tau", "f_min", "f_max", "l_ref",
          "beads_every", "fmu", "deployment", "release_rule", "release_time", "engine")
_PART_FIELDS = {"plant": tuple(PLANT_DEFAULTS), "controller": tuple(CONTROLLER_DEFAULTS), "run": tuple(RUN_DEFAULTS)}
_PART_OF = {name: part for part, names in _PART_FIELDS.items() for name in names}
assert sorted(FIELDS) == sorted(_PART_OF), "every flat field belongs to one part"


def _part(cls, given, changes: dict, name: str):
    if given is None:
        return cls(**changes)
    if isinstance(given, cls):
        return dataclasses.replace(given, **changes) if changes else given
    if isinstance(given, Mapping):  # e.g. dataclasses.asdict(cfg)["plant"]
        return cls(**{**given, **changes})
    raise TypeError(f"RunConfig {name}= must be a {cls.__name__} (or a dict of its fields), not {type(given).__name__}")


def _flat(name: str, part: str):
    def get(self):
        return getattr(getattr(self, part), name)

    get.__name__ = name
    get.__doc__ = f"``{part}.{name}`` (read-only; change it with ``dataclasses.replace(cfg, {name}=...)``)"
    return property(get)


# --------------------------------------------------------------------------- the run configuration
@dataclass(frozen=True, init=False)
class RunConfig:
    """Everything needed to (re-)run one closed-loop case: the :class:`PlantConfig`, the
    :class:`ControllerConfig` and the :class:`RunOptions`.

    ``RunConfig(scenario="backswing", law="passive", t_end=30.0)``: the flat fields (:data:`FIELDS`,
    also positionally in that order) over the parts' defaults or over the parts given
    (``plant=``, ``controller=``, ``run=``: the part or a dict of its fields). Frozen:
    ``dataclasses.replace(cfg, t_end=10.0)`` is the changed copy."""

    plant: PlantConfig
    controller: ControllerConfig
    run: RunOptions

    def __init__(self, *args, plant=None, controller=None, run=None, **flat):
        if len(args) > len(FIELDS):
            raise TypeError(f"RunConfig() takes at most {len(FIELDS)} positional arguments ({', '.join(FIELDS)}), "
                            f"{len(args)} given")
        for name, value in zip(FIELDS, args):
            if name in flat:
                raise TypeError(f"RunConfig() got multiple values for argument {name!r}")
            flat[name] = value
        unknown = sorted(set(flat) - set(FIELDS))
        if unknown:
            raise TypeError(f"RunConfig() got an unexpected keyword argument {unknown[0]!r}; its fields are "
                            f"{', '.join(FIELDS)} (or the parts plant=, controller=, run=)")
        parts = {}
        for part, cls, given in (("plant", PlantConfig, plant), ("controller", ControllerConfig, controller),
                                 ("run", RunOptions, run)):
            parts[part] = _part(cls, given, {k: flat[k] for k in _PART_FIELDS[part] if k in flat}, part)
        _set(self, **parts)

    def __getstate__(self):  # pickle/copy the parts (with what they resolved), not this config's cache
        return {"plant": self.plant, "controller": self.controller, "run": self.run}

    def __setstate__(self, state):
        _set(self, **state)

    # the flat fields, read-only
    scenario = _flat("scenario", "plant")
    overrides = _flat("overrides", "plant")
    n = _flat("n", "plant")
    fmu = _flat("fmu", "plant")
    engine = _flat("engine", "plant")
    law = _flat("law", "controller")
    gains = _flat("gains", "controller")
    tau = _flat("tau", "controller")
    f_min = _flat("f_min", "controller")
    f_max = _flat("f_max", "controller")
    l_ref = _flat("l_ref", "controller")
    deployment = _flat("deployment", "controller")
    release_rule = _flat("release_rule", "controller")
    release_time = _flat("release_time", "controller")
    t_end = _flat("t_end", "run")
    step = _flat("step", "run")
    beads_every = _flat("beads_every", "run")

    def to_dict(self) -> dict:
        """The flat fields as a plain dict (deep copy; :data:`FIELDS` order): ``RunConfig(**d)``
        rebuilds the config; the JSON of ``--config run.json`` and of the recordings."""
        # engine None (the default: the model, or the FMU of an ``fmu`` file) is left out, so the
        # configs of the runs before the field existed read back as they were written
        return {k: _plain(getattr(self, k)) for k in FIELDS if k != "engine" or self.engine is not None}

    # ---- derived (each computed once per config; the plant's resolution once per plant)
    def plant_values(self) -> dict:
        """Validated plant parameters (scenario preset + overrides): a copy of
        :attr:`PlantConfig.values`."""
        return dict(self.plant.values)

    def fmu_overrides(self) -> dict:
        """:meth:`PlantConfig.fmu_overrides`: ``overrides`` with ``release_rule = never``."""
        return self.plant.fmu_overrides()

    def controller_release(self) -> tuple[str, float]:
        """(release_rule, release_time [s]) of the controller: given, or the scenario's."""
        def compute():
            c, v = self.controller, self.plant.values
            rule = c.release_rule if c.release_rule is not None else v.get("release_rule", R.DEFAULTS["release_rule"])
            t = c.release_time if c.release_time is not None else v.get("release_time", R.DEFAULTS["release_time"])
            return str(rule), float(t)

        return _once(self, "controller_release", compute)

    def horizon(self) -> float:
        """t_end, or the scenario's horizon [s]."""
        if self.run.t_end is not None:
            return float(self.run.t_end)
        return _once(self, "horizon", self.plant.default_horizon)

    def n_steps(self) -> int:
        return int(round(self.horizon() / self.run.step))

    def _target_length(self) -> float | None:
        """L_T [m] the gains and l_ref refer to: law deployment's L_target, else None (the plant's)."""
        return float(self._deployment_params()["L_target"]) if self.law == "deployment" else None

    def reference_length(self) -> float:
        """l_ref [m]: given, or the equilibrium length of segment 0 (what the FMU reports as
        l_S_eq); for law ``deployment`` that of the system at the target length L_target (the
        length the back-swing starts from)."""
        if self.controller.l_ref is not None:
            return float(self.controller.l_ref)
        return _once(self, "reference_length",
                     lambda: float(self.plant.equilibrium(self._target_length()).seg_len[0]))

    def _deployment_params(self) -> dict:
        def compute():
            d = {k: v for k, v in D.DEFAULTS.items()}
            d.update(P.SCENARIOS[self.scenario].get("_deployment", {}))
            d.update(self.controller.deployment)
            d["deployer"] = self.plant.values.get("deployer", "winch")
            d["profile_t"] = [float(v) for v in d["profile_t"]]
            d["profile_L"] = [float(v) for v in d["profile_L"]]
            if D.STAGES_PARAM in d:
                text = D.stages_text(d[D.STAGES_PARAM])
                if text:
                    d[D.STAGES_PARAM] = text
                    d["L_target"] = D.final_length(D.parse_stages(text), d["L_target"])
                else:
                    del d[D.STAGES_PARAM]
            if not d.get("cut_tether", True):
                del d["cut_tether"]
            return d

        return _once(self, "deployment_params", compute)

    def deployment_params(self) -> dict:
        """The deployment law's parameters (defaults, the scenario's ``_deployment``, the
        ``deployment`` overrides, the plant's deployer). With stages (``deploy_stages``) the
        stages as their canonical JSON text and ``L_target`` = the length they end at. A copy."""
        return {k: (list(v) if isinstance(v, list) else v) for k, v in self._deployment_params().items()}

    def stages(self) -> tuple:
        """The deployment law's stages (parsed; ``()`` for the single stage)."""
        st = _once(self, "stages", lambda: D.parse_stages(self._deployment_params().get(D.STAGES_PARAM, "")))
        return tuple(dict(d) for d in st)

    def cut_tether(self) -> bool:
        """The controller cuts the tether after the release (``deployment['cut_tether']``, or the
        scenario's)."""
        return bool(self._deployment_params().get("cut_tether", False))

    def _gain_values(self) -> Mapping:
        L_T = self._target_length()
        return self.plant.values if L_T is None else FrozenDict(self.plant.values, L_T=L_T)

    def gain_values(self) -> dict:
        """Plant values the gains are normalised with: the plant's, at L_T = L_target for law
        ``deployment`` (the hand-over to the longitudinal law happens at the target length)."""
        return dict(self._gain_values())

    def segment_constants(self) -> tuple[float, float]:
        """(c1 [N/m], d1 [N s/m]) the gains are normalised with (:func:`control.laws.segment_constants`
        of :meth:`gain_values`)."""
        return _once(self, "segment_constants", lambda: segment_constants(self._gain_values(), self.n))

    def normalised_gains(self) -> tuple[float, float]:
        c1, d1 = self.segment_constants()
        return self.gains["k1"] / c1, (self.gains["k2"] / d1 if d1 > 0 else math.nan)

    def with_normalised_gains(self, k1n: float, k2n: float) -> "RunConfig":
        c1, d1 = self.segment_constants()
        if d1 == 0.0 and k2n != 0.0:
            raise ValueError(UNDAMPED_K2N)
        return dataclasses.replace(self, gains=dict(self.gains, k1=k1n * c1, k2=k2n * d1))

    def validate(self) -> "RunConfig":
        """Raise ValueError with a clear message for anything out of range (the parts' checks and
        what needs plant and controller together, in the order the run reads them)."""
        c, r = self.controller, self.run
        self.plant.validate()
        c._check_law()
        r._check_step()
        t_end = self.horizon()
        if not (math.isfinite(t_end) and 0 < t_end <= MAX_T_END):
            raise ValueError(f"--t-end must be a finite number of seconds in (0, {MAX_T_END:g}], not {t_end!r}")
        if t_end < r.step * (1 - 1e-9):
            raise ValueError(f"--t-end {t_end:g} s is shorter than one step (--step {r.step:g} s)")
        c._check_limits()
        r._check_beads()
        c._check_deployment()
        if self.law == "deployment":
            d = self.deployment_params()
            validate_params(None, **d)
            L_max = self.plant.values.get("L_max", 0.0)
            if L_max and d["L_target"] > L_max:
                raise ValueError(f"L_target = {d['L_target']:g} m is beyond the tether on the spool, L_max = {L_max:g} m")
        rule, t_rel = self.controller_release()
        R.check_rule(rule)
        R.check_time(t_rel)
        return self

    # ---- metadata (recordings are self-describing)
    def to_metadata(self) -> dict[str, str]:
        d = self.to_dict()
        d["t_end"] = self.horizon()
        d["l_ref"] = self.reference_length()
        k1n, k2n = self.normalised_gains()
        return {
            "config": json.dumps(d, sort_keys=True),
            "scenario": self.scenario,
            "law": self.law,
            "step": repr(self.step),
            "gains": json.dumps(self.gains, sort_keys=True),
            "gains_normalised": json.dumps({"k1/c1": k1n, "k2/d1": k2n}),
            "plant_params": json.dumps(self.plant.values, sort_keys=True),
            "n": str(self.n),
        }

    @classmethod
    def from_metadata(cls, md: dict[str, str]) -> "RunConfig":
        d = json.loads(md["config"])
        return cls(**d)


def controller_parameters(cfg: RunConfig) -> dict:
    """The controller's parameters for a run (:mod:`control.laws` names: law, k1..ks,
    tau, f_min, f_max, l_ref = :meth:`RunConfig.reference_length`, release_rule, release_time =
    :meth:`RunConfig.controller_release`), validated. The one
    mapping used by the in-process controller, the ROS node's parameter file and gains.yaml."""
    g = cfg.gains
    params = {"law": cfg.law, "k1": float(g.get("k1", 0.0)), "k2": float(g.get("k2", 0.0)),
              "k3": float(g.get("k3", 0.0)), "k4": float(g.get("k4", 0.0)), "ks": float(g.get("ks", 0.0)),
              "tau": float(cfg.tau), "f_min": float(cfg.f_min), "f_max": float(cfg.f_max),
              "l_ref": float(cfg.reference_length())}
    if cfg.law == "deployment":  # the law's own parameters (an empty table is left out: YAML)
        params.update({k: v for k, v in cfg.deployment_params().items() if v != [] and k != "cut_tether"})
    if cfg.cut_tether():
        params["cut_tether"] = True
    params["release_rule"], params["release_time"] = cfg.controller_release()
    validate_params(None, **params)
    return params


def load_config(path) -> RunConfig:
    """A validated RunConfig from a JSON file holding its fields (what ``tether run`` hands
    the bridge); ValueError naming the file and the cause."""
    try:
        d = json.loads(Path(path).read_text())
    except OSError as e:
        raise ValueError(f"cannot read config {path}: {e.strerror}") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"config {path} is not valid JSON: {e}") from None
    if not isinstance(d, dict):
        raise ValueError(f"config {path} must hold a JSON object")
    unknown = sorted(set(d) - set(FIELDS))
    if unknown:
        raise ValueError(f"config {path}: unknown keys {unknown}; known: {sorted(FIELDS)}")
    try:
        cfg = RunConfig(**d)
    except TypeError as e:
        raise ValueError(f"config {path}: {e}") from None
    return cfg.validate()


def write_config(cfg: RunConfig, path) -> Path:
    """The RunConfig as a JSON file (read back by :func:`load_config`)."""
    path = Path(path)
    path.write_text(json.dumps(cfg.to_dict(), sort_keys=True))
    return path


_TRUE, _FALSE = ("true", "1"), ("false", "0")


def parse_overrides(items: list[str]) -> dict:
    """``--set NAME=VALUE`` items parsed by the parameter's kind: Real a finite float, Bool
    true/false/1/0 only, String one of its allowed choices (free text where it has none).
    ValueError naming the parameter otherwise (unknown names are refused by the validation)."""
    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--set expects NAME=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        k, v = k.strip(), v.strip()
        if k in P.BOOL_PARAMETERS:
            if v.lower() not in _TRUE + _FALSE:
                raise ValueError(f"--set {k}: {v!r} is not a boolean (true, false, 1 or 0)")
            out[k] = v.lower() in _TRUE
        elif k in P.STRING_PARAMETERS:
            choices = P.STRING_PARAMETERS[k][2]
            if choices is not None and v not in choices:
                raise ValueError(f"--set {k}: {v!r} is not one of {', '.join(choices)}")
            out[k] = v
        else:
            try:
                x = float(v)
            except ValueError:
                raise ValueError(f"--set {k}: {v!r} is not a number") from None
            if not math.isfinite(x):
                raise ValueError(f"--set {k}: {v!r} is not a finite number")
            out[k] = x
    return out


#: the longest (t, L) table of the deployment law: a reference shape, not a trajectory (10 000
#: points is one every 0.3 s over the 2640 s pay-out of ``deployment``); the table goes to the
#: controller as a ROS parameter and into every recording's metadata, and a 10^6-point one
#: made a 2 s flight take 75 s and 1.7 GB and the controller node miss its discovery time-out
MAX_PROFILE_POINTS = 10_000
#: the largest --deploy-params file read [bytes] (a full table is about 200 kB of YAML)
MAX_PARAMS_FILE = 1 << 20


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def check_deployment_entries(d: dict, where: str = "deployment law parameters") -> dict:
    """The deployment law's parameters ``d`` with their YAML types checked: the numbers are
    numbers (not strings, not booleans), the table a flat list of at most
    :data:`MAX_PROFILE_POINTS` numbers, no unknown name. ValueError with one line naming every
    offending entry; returns ``d`` with the tables as tuples of floats."""
    bad, out = [], {}
    extra = (D.STAGES_PARAM, "cut_tether")
    unknown = sorted(str(k) for k in d if k not in D.RANGES and k not in D.ARRAYS and k not in extra)
    if unknown:
        from control.laws import PARAM_NAMES

        ctrl = [k for k in unknown if k in PARAM_NAMES]
        hint = (f" ({', '.join(ctrl)}: controller parameters, given on the command line, e.g. --k1, --set)"
                if ctrl else "")
        raise ValueError(f"{where}: unknown {'entry' if len(unknown) == 1 else 'entries'} "
                         f"{', '.join(unknown)}{hint}; known: {', '.join(sorted(set(D.RANGES) | set(D.ARRAYS) | set(extra)))}")
    for k, v in d.items():
        if k == D.STAGES_PARAM:  # a YAML list in the file, or the parameter's text
            try:
                out[k] = D.stages_text(v)
            except ValueError as e:
                bad.append(str(e))
        elif k == "cut_tether":
            if not isinstance(v, bool):
                bad.append(f"{k} must be true or false, not {type(v).__name__} {str(v)[:40]!r}")
            else:
                out[k] = v
        elif k in D.ARRAYS:
            if not isinstance(v, (list, tuple)):
                bad.append(f"{k} must be a list of numbers, not {type(v).__name__} {str(v)[:40]!r}")
            elif len(v) > MAX_PROFILE_POINTS:
                bad.append(f"{k} has {len(v)} points; at most {MAX_PROFILE_POINTS} (a reference shape: the "
                           "law interpolates linearly in between)")
            elif not all(_is_number(x) for x in v):
                first = next(x for x in v if not _is_number(x))
                bad.append(f"{k} must be a flat list of numbers, not one holding {type(first).__name__} "
                           f"{str(first)[:40]!r}")
            else:
                out[k] = tuple(float(x) for x in v)
        elif not _is_number(v):
            bad.append(f"{k} must be a number, not {type(v).__name__} {str(v)[:40]!r}")
        else:
            out[k] = v
    if bad:
        raise ValueError(f"{where}: " + "; ".join(bad))
    return out


def deployment_from_yaml(path) -> dict:
    """The deployment law's parameters from a ROS parameter YAML file (node ``tether_controller``'s
    ``ros__parameters``; other nodes' sections are left alone) or a plain mapping; ValueError
    naming the file and the cause: not a mapping, an unknown name, a wrong type (a quoted
    number, a string where a table belongs, nested lists), a table of more than
    :data:`MAX_PROFILE_POINTS` points or a file of more than :data:`MAX_PARAMS_FILE` bytes."""
    import yaml

    where = f"--deploy-params {path}"
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_PARAMS_FILE + 1)
    except OSError as e:
        raise ValueError(f"cannot read {where}: {e.strerror}") from None
    if len(raw) > MAX_PARAMS_FILE:
        raise ValueError(f"{where} is larger than {MAX_PARAMS_FILE >> 10} KiB: not a parameter file "
                         f"(a table has at most {MAX_PROFILE_POINTS} points)")
    try:
        doc = yaml.safe_load(raw)
    except yaml.YAMLError as e:
        raise ValueError(f"{where} is not valid YAML: {' '.join(str(e).split())}") from None
    if isinstance(doc, dict) and "tether_controller" in doc:
        node = doc["tether_controller"]
        if not (isinstance(node, dict) and set(node) == {"ros__parameters"}
                and isinstance(node["ros__parameters"], (dict, type(None)))):
            raise ValueError(f"{where}: tether_controller must hold a mapping ros__parameters: "
                             "{name: value, ...} (a ROS parameter file)")
        doc = node["ros__parameters"] or {}
    if not isinstance(doc, dict):
        raise ValueError(f"{where} must hold a mapping of parameters, not {type(doc).__name__}")
    if "deployer" in doc:
        raise ValueError(f"{where}: deployer is the plant's (--set deployer=winch|brake), not a law parameter")
    return check_deployment_entries(doc, where)


def default_law(scenario: str) -> str:
    """The law a scenario flies with when --law is not given (its ``_law``, else the
    controller's default, longitudinal; deployment for scenario deployment)."""
    return P.SCENARIOS[scenario].get("_law", "deployment" if scenario == "deployment" else CONTROLLER_DEFAULTS["law"])


#: the run options of the commands (:func:`config_from_options`'s keywords; the dests of
#: ``tether_cli.arguments.add_run_arguments``)
OPTION_NAMES = ("scenario", "t_end", "step", "law", "L_target", "v_pay", "a_stop", "stages", "cut_tether",
                "deploy_params", "k1", "k2", "k1n", "k2n", "k3", "k4", "ks", "tau", "f_min", "f_max",
                "release_rule", "release_time", "set", "n", "beads_every", "fmu", "engine")


def config_from_options(scenario: str, *, t_end: float | None = None, step: float | None = None,
                        law: str | None = None, L_target: float | None = None, v_pay: float | None = None,
                        a_stop: float | None = None, stages: str | None = None, cut_tether: bool | None = None,
                        deploy_params=None, k1: float | None = None, k2: float | None = None,
                        k1n: float | None = None, k2n: float | None = None, k3: float | None = None,
                        k4: float | None = None, ks: float | None = None, tau: float | None = None,
                        f_min: float | None = None, f_max: float | None = None, release_rule: str | None = None,
                        release_time: float | None = None, set=(), n: int | None = None,
                        beads_every: int | None = None, fmu: str | None = None,
                        engine: str | None = None) -> RunConfig:
    """Build and validate the RunConfig of the commands' run options (ValueError on bad input):
    the one builder of ``tether simulate/run/optimise/sweep/montecarlo``, ``tether-bridge`` and
    ``tether_sim.config``. ``None`` is "not given": the parts' defaults (the controller's own),
    ``n`` the scenario's, ``law`` :func:`default_law`, the gains (k1/c1, k2/d1)
    (:data:`DEFAULT_K1N`, :data:`DEFAULT_K2N`), for law deployment (:data:`DEPLOYMENT_K1N`,
    :data:`DEPLOYMENT_K2N`) at L_target. ``set``: ``NAME=VALUE`` items (:func:`parse_overrides`);
    ``stages`` YAML/JSON text; ``deploy_params`` a ROS parameter file (:func:`deployment_from_yaml`),
    under ``L_target``, ``v_pay``, ``a_stop``, ``stages`` and ``cut_tether``."""
    n = n if n is not None else P.SCENARIOS[scenario]["_n"]
    law = law if law is not None else default_law(scenario)
    if law in LAW_ALIASES:
        print(f"warning: --law {law} is deprecated: use --law {LAW_ALIASES[law]}", file=sys.stderr)
    dep = deployment_from_yaml(deploy_params) if deploy_params else {}
    for name, value in (("L_target", L_target), ("v_pay", v_pay), ("a_stop", a_stop)):
        if value is not None:
            dep[name] = value
    if stages is not None:
        dep[D.STAGES_PARAM] = D.stages_text(stages)
    if cut_tether is not None:  # a bool, or the command line's true | false
        if isinstance(cut_tether, str) and cut_tether not in ("true", "false"):
            raise ValueError(f"--cut-tether must be true or false, not {cut_tether!r}")
        dep["cut_tether"] = cut_tether == "true" if isinstance(cut_tether, str) else bool(cut_tether)
    ctrl, run = CONTROLLER_DEFAULTS, RUN_DEFAULTS
    plant = PlantConfig(scenario=scenario, overrides=parse_overrides(set), n=n, fmu=fmu, engine=engine)
    cfg = RunConfig(plant=plant, t_end=t_end, step=step if step is not None else run["step"],
                    law=law_name(law), tau=tau if tau is not None else ctrl["tau"],
                    f_min=f_min if f_min is not None else ctrl["f_min"],
                    f_max=f_max if f_max is not None else ctrl["f_max"],
                    beads_every=beads_every if beads_every is not None else run["beads_every"], deployment=dep,
                    release_rule=release_rule, release_time=release_time)
    c1, d1 = cfg.segment_constants()
    if k1 is not None and k1n is not None:
        raise ValueError("give --k1 or --k1n, not both")
    if k2 is not None and k2n is not None:
        raise ValueError("give --k2 or --k2n, not both")
    k1n0, k2n0 = (DEPLOYMENT_K1N, DEPLOYMENT_K2N) if law == "deployment" else (DEFAULT_K1N, DEFAULT_K2N)
    k1 = k1 if k1 is not None else (k1n if k1n is not None else k1n0) * c1
    if d1 == 0.0 and k2 is None and k2n is not None:
        raise ValueError(UNDAMPED_K2N)
    k2 = k2 if k2 is not None else (k2n if k2n is not None else k2n0) * d1
    g0 = ctrl["gains"]
    gains = {"k1": k1, "k2": k2, "k3": k3 if k3 is not None else g0["k3"], "k4": k4 if k4 is not None else g0["k4"],
             "ks": ks if ks is not None else g0["ks"]}
    return dataclasses.replace(cfg, gains=gains).validate()


def _signature() -> inspect.Signature:
    """``RunConfig(scenario=..., ..., *, plant=None, controller=None, run=None)`` for help(): the
    flat fields with the parts' defaults."""
    defaults = {**PLANT_DEFAULTS, **CONTROLLER_DEFAULTS, **RUN_DEFAULTS}
    kind, kw = inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY
    return inspect.Signature([inspect.Parameter("self", kind)]
                             + [inspect.Parameter(k, kind, default=defaults[k]) for k in FIELDS]
                             + [inspect.Parameter(k, kw, default=None) for k in ("plant", "controller", "run")])


RunConfig.__init__.__signature__ = _signature()

#: moved to the command line's package (the core has no argparse)
_MOVED = {"add_run_arguments": "tether_cli.arguments", "config_from_args": "tether_cli.arguments"}


def __getattr__(name):
    if name in _MOVED:
        raise ImportError(f"cosim.config.{name} moved to {_MOVED[name]}.{name} (the command line); "
                          f"the builder without argparse is cosim.config.config_from_options")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def recording_metadata(cfg: RunConfig, plant, source: str) -> dict[str, str]:
    """The metadata record of a recording, the same for ``tether run`` (the bridge) and
    ``tether simulate``: ``cfg.to_metadata()`` plus the FMU GUID, the plant's constants and
    the source; everything needed to re-run the case."""
    md = dict(cfg.to_metadata())
    md.update({
        "source": source,
        "fmu_guid": str(plant.guid),
        "plant_engine": str(getattr(plant, "engine", "fmu")),
        "orbital_rate": repr(float(plant.orbital_rate)),
        "l_S_eq": repr(float(plant.l_S_eq)),
        "n_steps": str(cfg.n_steps()),
        "beads_every": str(cfg.beads_every),
        "release_by": "controller",
        "controller_release": json.dumps(dict(zip(("release_rule", "release_time"), cfg.controller_release()))),
    })
    return md
