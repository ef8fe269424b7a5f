"""One description of a closed-loop run, shared by ``tether run``, ``tether simulate``,
``tether optimise`` and ``tether sweep`` (and written into every recording's metadata).

:class:`RunConfig` is plain data; :func:`add_run_arguments` / :func:`config_from_args` are the
command-line side. Gains may be given absolute (``--k1`` [N/m], ``--k2`` [N s/m]) or normalised
as in the paper (``--k1n`` = k1/c1, ``--k2n`` = k2/d1 with c1 = EA_T/l0, d1 = D_T/l0,
l0 = L_T/(n+1)).
"""
from __future__ import annotations

import argparse
import json
import sys
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from fmu_tether import params as P
from control import deployment as D
from control.laws import LAW_ALIASES, LAWS, law_name, segment_constants, validate_params

GAIN_NAMES = ("k1", "k2", "k3", "k4", "ks")
#: the refusal of a normalised damping gain on an undamped tether (d1 = D_T/l0 = 0 would make
#: any k2/d1 a k2 of 0 without a word)
UNDAMPED_K2N = "--k2n (k2/d1) needs a damped tether: D_T = 0 makes d1 = D_T/l0 = 0; give --k2 in N s/m"
#: default gains: the paper's initial values (k1/c1, k2/d1) = (0, 10)
DEFAULT_K1N, DEFAULT_K2N = 0.0, 10.0
#: default gains of law deployment's back-swing (at L_target): the paper's optimum, which damps
#: the longitudinal vibration the stop leaves (the initial values (0, 10) barely do)
DEPLOYMENT_K1N, DEPLOYMENT_K2N = -0.275, 101.08
DEFAULT_STEP = 0.01  # s, communication step (docs/ros.md, "The communication step": 0.1 s is unstable for large k2)
MAX_STEP = 1.0e6  # s, largest communication step accepted
MAX_T_END = 1.0e9  # s, largest --t-end accepted (~32 years)


def step_ns(h: float) -> int:
    """The communication step h [s] in integer ns; ValueError unless h is a positive whole
    number of nanoseconds (stamps and FMU time are both k * step_ns(h))."""
    ok = isinstance(h, (int, float)) and math.isfinite(h) and 0 < h <= MAX_STEP
    h_ns = round(h * 1e9) if ok else 0
    if h_ns <= 0 or abs(h * 1e9 - h_ns) > 1e-3:
        raise ValueError(f"--step must be > 0 s and a whole number of nanoseconds, not {h!r}")
    return h_ns


@dataclass
class RunConfig:
    """Everything needed to (re-)run one closed-loop case."""

    scenario: str = P.DEFAULT_SCENARIO
    overrides: dict = field(default_factory=dict)  # plant parameters over the scenario preset
    n: int = 20  # beads (fixed per FMU build)
    t_end: float | None = None  # s; None = the scenario's horizon
    step: float = DEFAULT_STEP  # communication step [s]
    law: str = "longitudinal"
    gains: dict = field(default_factory=lambda: {k: 0.0 for k in GAIN_NAMES})  # absolute
    tau: float = 1.0  # PT1 time constant [s]
    f_min: float = -1.0e4  # N
    f_max: float = 1.0e4  # N
    l_ref: float | None = None  # m; None = l_S_eq of the plant (zero force at rest)
    beads_every: int = 100  # record /tether/beads every this many steps
    fmu: str | None = None  # path; None = build/cached TetherPlant.fmu for n
    #: law ``deployment``: its parameters over :data:`control.deployment.DEFAULTS`
    #: (L_target, v_pay, a_stop, k_L, tol_L, brake_F0, k_brake, profile_t, profile_L); the
    #: deployer is the plant's
    deployment: dict = field(default_factory=dict)
    # the controller decides the release (control.release); None = the scenario's release_rule /
    # release_time. The FMU's own rule is `never` in closed-loop runs (fmu_overrides).
    release_rule: str | None = None
    release_time: float | None = None

    def __post_init__(self):
        self.law = law_name(self.law)  # `off` (deprecated) is `passive`

    # ---- derived
    def plant_values(self) -> dict:
        """Validated plant parameters (scenario preset + overrides)."""
        return P.resolve(self.scenario, self.overrides, self.n)

    def fmu_overrides(self) -> dict:
        """The FMU's parameters over the scenario preset: ``overrides`` with ``release_rule =
        never`` -- in a closed-loop run the controller decides the release (its answer carries
        it), so the plant's own rule stays off and a live run equals the offline loop."""
        return dict(self.overrides, release_rule="never")

    def controller_release(self) -> tuple[str, float]:
        """(release_rule, release_time [s]) of the controller: given, or the scenario's."""
        v = self.plant_values()
        rule = self.release_rule if self.release_rule is not None else v.get("release_rule", "never")
        t = self.release_time if self.release_time is not None else v.get("release_time", 0.0)
        return str(rule), float(t)

    def horizon(self) -> float:
        """t_end, or the scenario's horizon [s]."""
        if self.t_end is not None:
            return float(self.t_end)
        sc = P.SCENARIOS[self.scenario]
        if sc["_t_end_unit"] == "orbits":
            return sc["_t_end"] * P.orbital_period(self.plant_values(), self.n)
        return float(sc["_t_end"])

    def n_steps(self) -> int:
        return int(round(self.horizon() / self.step))

    def reference_length(self) -> float:
        """l_ref [m]: given, or the equilibrium length of segment 0 (what the FMU reports as
        l_S_eq); for law ``deployment`` that of the system at the target length L_target (the
        length the back-swing starts from)."""
        if self.l_ref is not None:
            return float(self.l_ref)
        return float(P.equilibrium(self.gain_values(), self.n).seg_len[0])

    def deployment_params(self) -> dict:
        """The deployment law's parameters (defaults, the scenario's ``_deployment``, the
        ``deployment`` overrides, the plant's deployer). With stages (``deploy_stages``) the
        stages as their canonical JSON text and ``L_target`` = the length they end at."""
        d = {k: v for k, v in D.DEFAULTS.items()}
        d.update(P.SCENARIOS[self.scenario].get("_deployment", {}))
        d.update(self.deployment)
        d["deployer"] = self.plant_values().get("deployer", "winch")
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

    def stages(self) -> tuple:
        """The deployment law's stages (parsed; ``()`` for the single stage)."""
        return D.parse_stages(self.deployment_params().get(D.STAGES_PARAM, ""))

    def cut_tether(self) -> bool:
        """The controller cuts the tether after the release (``deployment['cut_tether']``, or the
        scenario's)."""
        return bool(self.deployment_params().get("cut_tether", False))

    def gain_values(self) -> dict:
        """Plant values the gains are normalised with: the plant's, at L_T = L_target for law
        ``deployment`` (the hand-over to the longitudinal law happens at the target length)."""
        v = self.plant_values()
        if self.law == "deployment":
            v = dict(v, L_T=float(self.deployment_params()["L_target"]))
        return v

    def normalised_gains(self) -> tuple[float, float]:
        c1, d1 = segment_constants(self.gain_values(), self.n)
        return self.gains["k1"] / c1, (self.gains["k2"] / d1 if d1 > 0 else math.nan)

    def with_normalised_gains(self, k1n: float, k2n: float) -> "RunConfig":
        c1, d1 = segment_constants(self.gain_values(), self.n)
        if d1 == 0.0 and k2n != 0.0:
            raise ValueError(UNDAMPED_K2N)
        g = dict(self.gains, k1=k1n * c1, k2=k2n * d1)
        return RunConfig(**{**asdict(self), "gains": g})

    def validate(self) -> "RunConfig":
        """Raise ValueError with a clear message for anything out of range."""
        self.plant_values()
        if self.law not in LAWS:
            raise ValueError(f"law must be one of {', '.join(LAWS)}, not {self.law!r}")
        step_ns(self.step)
        t_end = self.horizon()
        if not (math.isfinite(t_end) and 0 < t_end <= MAX_T_END):
            raise ValueError(f"--t-end must be a finite number of seconds in (0, {MAX_T_END:g}], not {t_end!r}")
        if t_end < self.step * (1 - 1e-9):
            raise ValueError(f"--t-end {t_end:g} s is shorter than one step (--step {self.step:g} s)")
        if not (self.tau > 0):
            raise ValueError(f"tau must be > 0 s, not {self.tau}")
        if not (self.f_min <= 0.0 <= self.f_max):
            raise ValueError("need f_min <= 0 <= f_max")
        for k, v in self.gains.items():
            if k not in GAIN_NAMES or not math.isfinite(float(v)):
                raise ValueError(f"gain {k} = {v!r} is not a finite number")
        if self.beads_every < 1:
            raise ValueError("--beads-every must be >= 1")
        unknown = sorted(set(self.deployment) - set(D.DEFAULTS) - {"deployer", D.STAGES_PARAM, "cut_tether"})
        if unknown:
            raise ValueError(f"unknown deployment law parameters {unknown}; known: {sorted(D.DEFAULTS)}")
        check_deployment_entries({k: v for k, v in self.deployment.items() if k != "deployer"})
        if self.law == "deployment":
            d = self.deployment_params()
            validate_params(None, **d)
            L_max = self.plant_values().get("L_max", 0.0)
            if L_max and d["L_target"] > L_max:
                raise ValueError(f"L_target = {d['L_target']:g} m is beyond the tether on the spool, L_max = {L_max:g} m")
        from control.release import check_rule, check_time
        rule, t_rel = self.controller_release()
        check_rule(rule)
        check_time(t_rel)
        return self

    # ---- metadata (recordings are self-describing)
    def to_metadata(self) -> dict[str, str]:
        d = asdict(self)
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
            "plant_params": json.dumps(self.plant_values(), sort_keys=True),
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
    known = {f.name for f in fields(RunConfig)}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f"config {path}: unknown keys {unknown}; known: {sorted(known)}")
    try:
        cfg = RunConfig(**d)
    except TypeError as e:
        raise ValueError(f"config {path}: {e}") from None
    return cfg.validate()


def write_config(cfg: RunConfig, path) -> Path:
    """The RunConfig as a JSON file (read back by :func:`load_config`)."""
    path = Path(path)
    path.write_text(json.dumps(asdict(cfg), sort_keys=True))
    return path


def add_run_arguments(p: argparse.ArgumentParser, scenario_positional: bool = True) -> None:
    """The options every closed-loop command shares."""
    if scenario_positional:
        p.add_argument("scenario", choices=sorted(P.SCENARIOS), help="the paper's case to run")
    p.add_argument("--t-end", type=float, default=None, help="end time [s] (default: the scenario's horizon)")
    p.add_argument("--step", type=float, default=DEFAULT_STEP, help=f"communication step [s] (default {DEFAULT_STEP})")
    p.add_argument("--law", choices=LAWS + tuple(LAW_ALIASES), default=None,
                   help="winch control law (default: deployment for scenario deployment, else longitudinal; "
                        "off = passive, deprecated)")
    d = p.add_argument_group("deployment law (--law deployment; control/deployment.py)")
    d.add_argument("--L-target", type=float, help=f"target deployed length [m] (default {D.DEFAULTS['L_target']:g})")
    d.add_argument("--v-pay", type=float, help=f"pay-out rate [m/s] (default {D.DEFAULTS['v_pay']:g})")
    d.add_argument("--a-stop", type=float, help=f"deceleration of the stop [m/s^2] (default {D.DEFAULTS['a_stop']:g})")
    d.add_argument("--stages", metavar="YAML",
                   help="deployment law stages, a YAML/JSON list, e.g. '[{payout: 3500, v_pay: 2}, {hold: 240}, "
                        "{payout: 30000, v_pay: 8}]' ({table: [[t, L], ...]} follows a table, t from the stage's "
                        "start); default: the scenario's, or the single stage --L-target/--v-pay/--a-stop")
    d.add_argument("--cut-tether", choices=("true", "false"), default=None,
                   help="cut the tether at the deployer after the release (default: the scenario's)")
    d.add_argument("--deploy-params", metavar="YAML",
                   help="deployment law parameters from a ROS parameter file (tether_controller: "
                        "ros__parameters: profile_t, profile_L, L_target, ...)")
    g = p.add_argument_group("gains (absolute, or normalised as in the paper; default (k1/c1, k2/d1) = (0, 10), "
                             "for law deployment (-0.275, 101.08) at L_target)")
    g.add_argument("--k1", type=float, help="longitudinal stiffness gain k1 [N/m]")
    g.add_argument("--k2", type=float, help="longitudinal damping gain k2 [N s/m]")
    g.add_argument("--k1n", type=float, help="k1/c1 (c1 = EA_T/l0); paper optimum -0.275")
    g.add_argument("--k2n", type=float, help="k2/d1 (d1 = D_T/l0); paper optimum 101.08")
    g.add_argument("--k3", type=float, default=0.0, help="lateral gain on theta [N/rad]")
    g.add_argument("--k4", type=float, default=0.0, help="lateral gain on dtheta [N s/rad]")
    g.add_argument("--ks", type=float, default=0.0, help="nonlinear gain on theta^2 [N/rad^2]")
    p.add_argument("--tau", type=float, default=1.0, help="PT1 sensor filter time constant [s] (default 1)")
    p.add_argument("--f-min", type=float, default=-1.0e4, help="winch force lower limit [N]")
    p.add_argument("--f-max", type=float, default=1.0e4, help="winch force upper limit [N]")
    p.add_argument("--release-rule", choices=("never", "time", "vertical"), default=None,
                   help="the controller's release rule (default: the scenario's release_rule; the FMU's own "
                        "rule is off in closed-loop runs)")
    p.add_argument("--release-time", type=float, default=None,
                   help="release time [s] of --release-rule time (default: the scenario's release_time)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a plant parameter (repeatable), e.g. --set D_T=0 --set M_P=200")
    p.add_argument("--n", type=int, default=None, help="beads (default: the scenario's, 20 or 50)")
    p.add_argument("--beads-every", type=int, default=100, help="record /tether/beads every N steps (default 100)")
    p.add_argument("--fmu", default=None, help="TetherPlant.fmu to use (default: built on demand for --n)")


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
    """The law a scenario flies with when --law is not given (its ``_law``, else longitudinal;
    deployment for scenario deployment)."""
    return P.SCENARIOS[scenario].get("_law", "deployment" if scenario == "deployment" else "longitudinal")


def config_from_args(args: argparse.Namespace) -> RunConfig:
    """Build and validate a RunConfig from parsed arguments (ValueError on bad input)."""
    n = args.n if args.n is not None else P.SCENARIOS[args.scenario]["_n"]
    law = args.law if getattr(args, "law", None) is not None else default_law(args.scenario)
    if law in LAW_ALIASES:
        print(f"warning: --law {law} is deprecated: use --law {LAW_ALIASES[law]}", file=sys.stderr)
    dep = deployment_from_yaml(args.deploy_params) if getattr(args, "deploy_params", None) else {}
    for opt, name in (("L_target", "L_target"), ("v_pay", "v_pay"), ("a_stop", "a_stop")):
        if getattr(args, opt, None) is not None:
            dep[name] = getattr(args, opt)
    if getattr(args, "stages", None) is not None:
        dep[D.STAGES_PARAM] = D.stages_text(args.stages)
    if getattr(args, "cut_tether", None) is not None:
        dep["cut_tether"] = args.cut_tether == "true"
    cfg = RunConfig(scenario=args.scenario, overrides=parse_overrides(args.set), n=n, t_end=args.t_end,
                    step=args.step, law=law_name(law), tau=args.tau, f_min=args.f_min, f_max=args.f_max,
                    beads_every=args.beads_every, fmu=args.fmu, deployment=dep,
                    release_rule=getattr(args, "release_rule", None), release_time=getattr(args, "release_time", None))
    c1, d1 = segment_constants(cfg.gain_values(), n)
    if args.k1 is not None and args.k1n is not None:
        raise ValueError("give --k1 or --k1n, not both")
    if args.k2 is not None and args.k2n is not None:
        raise ValueError("give --k2 or --k2n, not both")
    k1n0, k2n0 = (DEPLOYMENT_K1N, DEPLOYMENT_K2N) if law == "deployment" else (DEFAULT_K1N, DEFAULT_K2N)
    k1 = args.k1 if args.k1 is not None else (args.k1n if args.k1n is not None else k1n0) * c1
    if d1 == 0.0 and args.k2 is None and args.k2n is not None:
        raise ValueError(UNDAMPED_K2N)
    k2 = args.k2 if args.k2 is not None else (args.k2n if args.k2n is not None else k2n0) * d1
    cfg.gains = {"k1": k1, "k2": k2, "k3": args.k3, "k4": args.k4, "ks": args.ks}
    return cfg.validate()


def recording_metadata(cfg: RunConfig, plant, source: str) -> dict[str, str]:
    """The metadata record of a recording, the same for ``tether run`` (the bridge) and
    ``tether simulate``: ``cfg.to_metadata()`` plus the FMU GUID, the plant's constants and
    the source; everything needed to re-run the case."""
    md = dict(cfg.to_metadata())
    md.update({
        "source": source,
        "fmu_guid": str(plant.guid),
        "orbital_rate": repr(float(plant.orbital_rate)),
        "l_S_eq": repr(float(plant.l_S_eq)),
        "n_steps": str(cfg.n_steps()),
        "beads_every": str(cfg.beads_every),
        "release_by": "controller",
        "controller_release": json.dumps(dict(zip(("release_rule", "release_time"), cfg.controller_release()))),
    })
    return md
