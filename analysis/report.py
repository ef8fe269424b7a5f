"""The report of ``tether analyse``: criteria, frequencies, extremes of MCAP recordings.

:func:`load_run` reads a recording into a :class:`RunData`,
:func:`summarise` computes every metric as a plain dict, :func:`format_summary` makes the
table. Bad input -- a missing file, a file that is not MCAP, a recording without the topics
the analysis needs -- is a one-line error and exit code 2; a truncated recording (its writer
died before ``finish()``) is analysed as far as it goes, with a warning.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from analysis import events
from analysis import metrics as M
from msgs_conv.reader import ORDERED_TOPICS, RecordingError, read_recording
from orbit.constants import MU_EARTH

#: topics the analysis needs; beads are optional (string mode, bead curves)
REQUIRED_TOPICS = ("/tether/plant/outputs",)
OUTPUTS_TOPIC = "/tether/plant/outputs"
BEADS_TOPIC = "/tether/beads"
COMMAND_TOPIC = "/tether/winch/effort_command"
REQUIRED_OUTPUTS = ("r_P", "u_P", "w_P", "beta_P", "gamma_P", "T_S", "E_kin_rel", "W_T", "J_E", "J_L")

#: search bands of the modal frequencies, normalised by the orbital rate
BAND_LONGITUDINAL = (10.0, 1000.0)
BAND_LIBRATION = (0.3, 5.0)
BAND_STRING = (2.0, 30.0)


class AnalysisError(Exception):
    """Input the analysis cannot use; the message is one line for the user."""


@dataclass
class RunData:
    """One recorded run as arrays: ``outputs`` (``t`` [s] + scalar FMU outputs), ``beads``
    (``t``, ``r``, ``u``, ``w`` of shape (samples, n)) or None, ``metadata`` (str -> str)."""

    outputs: dict
    beads: dict | None
    metadata: dict
    omega_orb: float  # rad/s
    label: str = ""
    stem: str = ""
    complete: bool = True
    warnings: list = field(default_factory=list)
    commands: dict | None = None  # /tether/winch/effort_command series (None if not recorded)
    duplicates: int = 0  # duplicate samples (all one-per-sample topics, msgs_conv.reader.ORDERED_TOPICS)
    out_of_order: int = 0  # out-of-order samples (same topics)
    parameter_changes: list = field(default_factory=list)  # analysis.events.parameter_changes

    @property
    def scenario(self) -> str:
        return self.metadata.get("scenario", "unknown")

    def param(self, name: str, default=math.nan) -> float:
        try:
            return float(json.loads(self.metadata["plant_params"])[name])
        except (KeyError, ValueError, TypeError):
            return default


def _omega_from(metadata: dict, outputs: dict) -> float:
    try:
        om = float(metadata["orbital_rate"])
        if om > 0 and math.isfinite(om):
            return om
    except (KeyError, ValueError):
        pass
    if "Omega_orb" in outputs and len(outputs["Omega_orb"]):
        return float(np.asarray(outputs["Omega_orb"])[0])
    raise AnalysisError("recording has no orbital rate (metadata 'orbital_rate' or output Omega_orb)")


def recording_problems(outputs: dict, md: dict, beads: dict | None = None, complete: bool = True) -> list[str]:
    """What a recording's samples say against its own metadata, as one-line warnings (empty:
    consistent): fewer samples than the run it claims (truncated: the writer died, or the file
    was cut), a step or a bead count other than the metadata's (``step``, ``record_every``,
    ``n``), a status other than ``ok``, non-finite plant outputs."""
    out = []
    t = np.asarray(outputs.get("t", ()), float)
    if t.size == 0:
        return ["no plant output samples"]
    try:
        step = float(md["step"]) * int(md.get("record_every", "1"))
    except (KeyError, ValueError):
        step = math.nan
    if t.size >= 2 and math.isfinite(step) and step > 0:
        dt = float(np.median(np.diff(t)))
        if not math.isclose(dt, step, rel_tol=1e-6, abs_tol=1e-9):
            out.append(f"the samples are {dt:.6g} s apart, the metadata says a step of {step:.6g} s: "
                       "not the run the metadata describes")
    try:
        n_steps = int(md["n_steps"])
        every = int(md.get("record_every", "1"))
        t_end = n_steps * float(md["step"])
    except (KeyError, ValueError):
        n_steps = None
    if n_steps is not None and n_steps > 0 and every > 0 and math.isfinite(step) and step > 0:
        status = md.get("status", "")
        expected = n_steps // every + 1
        if status in ("", "ok") and t.size < expected:
            why = "its writer did not finish" if not complete else "the samples end early"
            out.append(f"truncated: {t.size} of the run's {expected} samples, up to t = {t[-1]:.6g} s of "
                       f"t_end = {t_end:.6g} s ({why}); everything after is missing")
        elif status in ("", "ok") and t.size > expected:
            out.append(f"{t.size} samples, more than the {expected} of the run the metadata describes")
    if beads is not None and "n" in md and str(md["n"]).isdigit():
        r = np.asarray(beads.get("r", np.zeros((0, 0))))
        if r.ndim == 2 and r.shape[0] and r.shape[1] != int(md["n"]):
            out.append(f"the bead samples hold {r.shape[1]} beads, the metadata says n = {md['n']}")
    bad = []
    for k, v in outputs.items():
        if k in ("t", "t_ns", "log_time_ns"):
            continue
        a = np.asarray(v)
        if a.dtype.kind == "f":
            n_bad = int(a.size - np.count_nonzero(np.isfinite(a)))
            if n_bad:
                bad.append(f"{k} ({n_bad})")
    if bad:
        out.append(f"non-finite plant outputs: {', '.join(bad[:6])}{' ...' if len(bad) > 6 else ''} samples")
    return out


def load_run(path, label: str | None = None) -> RunData:
    """Read a recording (raises :class:`AnalysisError` with a one-line reason)."""
    p = Path(path)
    if not p.exists():
        raise AnalysisError(f"{p}: no such file")
    if not p.is_file():
        raise AnalysisError(f"{p}: not a file")
    try:
        # the topics analysed (the commands for the deployment law's stages) and those whose
        # sample order is checked, decoded while read (memory: the decoded arrays, not the
        # message bytes)
        want = (OUTPUTS_TOPIC, BEADS_TOPIC, COMMAND_TOPIC, *ORDERED_TOPICS)
        rec = read_recording(p, topics=[t for t in dict.fromkeys(want)
                                        if t in read_recording(p, topics=()).topics], stream=True,
                             times_only=[t for t in ORDERED_TOPICS if t not in (OUTPUTS_TOPIC, COMMAND_TOPIC)])
    except RecordingError as e:  # its message names the file
        raise AnalysisError(str(e).splitlines()[0]) from None
    except (OSError, ValueError, EOFError) as e:
        raise AnalysisError(f"{p}: cannot read as an MCAP recording ({type(e).__name__}: {e})") from None
    warnings = list(getattr(rec, "warnings", []) or [])
    try:
        outputs = rec.series(OUTPUTS_TOPIC)
    except (RecordingError, KeyError) as e:
        raise AnalysisError(f"{p}: recording has no usable {OUTPUTS_TOPIC} ({e})") from None
    if outputs is None or len(outputs.get("t", ())) == 0:
        raise AnalysisError(f"{p}: recording has no messages on {OUTPUTS_TOPIC}")
    missing = [k for k in REQUIRED_OUTPUTS if k not in outputs]
    if missing:
        raise AnalysisError(f"{p}: {OUTPUTS_TOPIC} lacks the outputs {', '.join(missing)}")
    if len(outputs["t"]) < 2:
        raise AnalysisError(f"{p}: only {len(outputs['t'])} sample on {OUTPUTS_TOPIC}; need at least 2")
    beads = None
    try:
        beads = rec.series(BEADS_TOPIC)
        if beads is not None and len(beads.get("t", ())) == 0:
            beads = None
    except (RecordingError, KeyError):
        beads = None
    commands = None
    try:
        commands = rec.series(COMMAND_TOPIC)
        if commands is not None and len(commands.get("t", ())) == 0:
            commands = None
    except (RecordingError, KeyError):
        commands = None
    md = dict(rec.metadata or {})
    complete = bool(getattr(rec, "complete", True))
    if not complete and not any("truncat" in w.lower() or "incomplete" in w.lower() or "out-of-order" in w
                                for w in warnings):
        warnings.append("recording is incomplete (its writer did not finish): analysed up to the last readable sample")
    problems = recording_problems(outputs, md, beads, complete)
    if problems:
        complete = False
        warnings += [f"{p}: {w}" for w in problems]
    return RunData(outputs={k: np.asarray(v) for k, v in outputs.items()},
                   beads=({k: np.asarray(v) for k, v in beads.items()} if beads is not None else None),
                   commands=({k: np.asarray(v) for k, v in commands.items()} if commands is not None else None),
                   metadata=md, omega_orb=_omega_from(md, outputs), label=label or p.stem, stem=p.stem,
                   complete=complete, warnings=warnings,
                   duplicates=sum(getattr(rec, "duplicates", {}).values()),
                   out_of_order=sum(getattr(rec, "out_of_order", {}).values()),
                   parameter_changes=_parameter_changes(p))


# ------------------------------------------------------------------ metrics
def _freq(t, x, om, band, min_ptp=1e-6):
    x = np.asarray(x, float)
    if x.size < 16 or not np.all(np.isfinite(x)) or np.ptp(x) < min_ptp:
        return None
    try:
        return M.dominant_frequency(t, x, om, band).as_dict()
    except ValueError:
        return None


def frequencies(run: RunData, string_bead: int | None = None) -> dict:
    """Dominant modal frequencies normalised by the orbital rate (None where not measurable):

    * ``longitudinal``: depth r_P, band 10-1000, over the first orbit (the initial longitudinal
      vibration is a clean free decay there; later its energy exchange with transverse string
      motion splits the peak);
    * ``libration_in_plane``: u_P, band 0.3-5, whole record;
    * ``libration_out_of_plane``: w_P, band 0.3-5, whole record;
    * ``string``: bead minus straight chord (middle bead unless given), band 2-30, whole record.
    """
    o = run.outputs
    t = np.asarray(o["t"], float)
    om = run.omega_orb
    T_orb = 2 * math.pi / om
    first = t <= t[0] + T_orb
    out = {
        "longitudinal": _freq(t[first], np.asarray(o["r_P"])[first], om, BAND_LONGITUDINAL),
        "libration_in_plane": _freq(t, o["u_P"], om, BAND_LIBRATION),
        "libration_out_of_plane": _freq(t, o["w_P"], om, BAND_LIBRATION),
        "string": None,
    }
    b = run.beads
    if b is not None and all(k in b for k in ("t", "r", "u")) and np.asarray(b["r"]).ndim == 2 and len(b["t"]) >= 16:
        tb = np.asarray(b["t"], float)
        n = np.asarray(b["r"]).shape[1]
        bead = string_bead or max(1, n // 2)
        rP = np.interp(tb, t, np.asarray(o["r_P"], float))
        uP = np.interp(tb, t, np.asarray(o["u_P"], float))
        s = M.string_motion(b["r"], b["u"], rP, uP, bead)
        f = _freq(tb, s, om, BAND_STRING)
        if f is not None:
            f["bead"] = bead
        out["string"] = f
    return out


def mission(run: RunData) -> dict | None:
    """The mission section: deployed length, and the release (``released``, ``t_release``
    [s], the capsule's osculating perigee/apogee altitudes [m] and eccentricity at the first
    sample after the release, and at the end of the record); None for recordings without the
    mission outputs."""
    o = run.outputs
    if "released" not in o or "t_release" not in o:
        return None
    rel = np.asarray(o["released"]) > 0.5
    out = {"released": bool(rel.any()), "t_release": None, "release_by": run.metadata.get("release_by", "fmu")}
    if "t_release_sample" in run.metadata:  # the sample whose answer carried the release (live runs)
        try:
            out["t_release_sample"] = float(run.metadata["t_release_sample"])
        except ValueError:
            pass
    try:
        out["controller_release"] = json.loads(run.metadata.get("controller_release", "null"))
    except ValueError:
        out["controller_release"] = None
    if "L_dep" in o:
        L = np.asarray(o["L_dep"], float)
        out["L_dep_start"], out["L_dep_end"] = float(L[0]), float(L[-1])
    keys = ("perigee_alt_P", "apogee_alt_P", "ecc_P")
    if all(k in o for k in keys):
        out["before"] = {k: float(np.asarray(o[k])[0]) for k in keys}
        if rel.any():
            i = int(np.argmax(rel))
            out["t_release"] = float(np.asarray(o["t_release"])[i])
            out["after"] = {k: float(np.asarray(o[k])[i]) for k in keys}
            out["end"] = {k: float(np.asarray(o[k])[-1]) for k in keys}
            out["state_at_release"] = {k: float(np.asarray(o[k])[i]) for k in
                                       ("x_P", "y_P", "z_P", "vx_P", "vy_P", "vz_P") if k in o}
    return out


def environment(run: RunData) -> dict | None:
    """The low-orbit environment section (recordings with the ``W_aero`` output): the work lost
    to drag ``W_aero`` [J] at the end, the station's altitude loss [m] (drop of its osculating
    semi-major axis from the first to the last sample, from ``x_S .. vz_S``), and the tether's
    mean drag lag angle [rad] (mean chord angle ``theta_P`` while the capsule hangs on the
    tether: before the release; negative = behind the local vertical). None without
    ``W_aero``."""
    o = run.outputs
    if "W_aero" not in o:
        return None
    out = {"W_aero": float(np.asarray(o["W_aero"], float)[-1]), "altitude_loss": None, "mean_lag": None}
    keys = ("x_S", "y_S", "z_S", "vx_S", "vy_S", "vz_S")
    if all(k in o for k in keys):
        def sma(i):
            r = np.array([float(np.asarray(o[k], float)[i]) for k in keys[:3]])
            v = np.array([float(np.asarray(o[k], float)[i]) for k in keys[3:]])
            return 1.0 / (2.0 / np.linalg.norm(r) - (v @ v) / MU_EARTH)

        out["altitude_loss"] = float(sma(0) - sma(-1))
    if "theta_P" in o:
        th = np.asarray(o["theta_P"], float)
        rel = np.asarray(o["released"], float) > 0.5 if "released" in o else np.zeros(th.size, bool)
        hang = th[~rel]
        out["mean_lag"] = float(np.mean(hang)) if hang.size else None
    return out


def summarise(run: RunData) -> dict:
    """Every metric of a run as a plain dict (floats, bools, strings, nested dicts)."""
    o = run.outputs
    t = np.asarray(o["t"], float)
    md = run.metadata
    J_E_fmu = M.integral_between(t, o["J_E"])
    J_L_fmu = M.integral_between(t, o["J_L"])
    J_E_trap = M.J_E(t, o["E_kin_rel"], o["W_T"])
    M_P = run.param("M_P")
    J_L_trap = M.J_L(t, o["d_SP"], o["W_T"], M_P) if ("d_SP" in o and math.isfinite(M_P)) else math.nan
    try:
        gains = json.loads(md.get("gains", "{}"))
    except ValueError:
        gains = {}
    try:
        gains_n = json.loads(md.get("gains_normalised", "{}"))
    except ValueError:
        gains_n = {}
    try:
        decay = M.W_T_decay(t, o["W_T"]).as_dict()
    except ValueError:
        decay = None
    s = {
        "file": run.stem,
        "label": run.label,
        "scenario": run.scenario,
        "source": md.get("source", ""),
        "law": md.get("law", ""),
        "step": float(md["step"]) if "step" in md else float(np.median(np.diff(t))),
        "n": int(md["n"]) if md.get("n", "").isdigit() else None,
        "gains": gains,
        "gains_normalised": gains_n,
        "complete": run.complete,
        "duplicates": run.duplicates,
        "out_of_order": run.out_of_order,
        "status": md.get("status", ""),
        "status_message": md.get("message", ""),
        "warnings": list(run.warnings),
        "samples": int(t.size),
        "t_start": float(t[0]),
        "t_end": float(t[-1]),
        "orbits": float((t[-1] - t[0]) * run.omega_orb / (2 * math.pi)),
        "omega_orb": run.omega_orb,
        "J_E": float(np.asarray(o["J_E"])[-1]),
        "J_L": float(np.asarray(o["J_L"])[-1]),
        "J_E_window_fmu": J_E_fmu,
        "J_E_window_trapezoid": J_E_trap,
        "J_E_rel_diff": M.relative_difference(J_E_fmu, J_E_trap),
        "J_L_window_fmu": J_L_fmu,
        "J_L_window_trapezoid": J_L_trap,
        "J_L_rel_diff": M.relative_difference(J_L_fmu, J_L_trap) if math.isfinite(J_L_trap) else math.nan,
        "W_T": decay,
        "frequencies": frequencies(run),
        "attitude": M.attitude_excursions(t, o["beta_P"], o["gamma_P"]),
        "tension": M.tension_extremes(t, o["T_S"]),
        "slack": M.slack_time(t, o["T_S"]),
        "payload": {"r_P_min": float(np.min(o["r_P"])), "r_P_max": float(np.max(o["r_P"])),
                    "max_abs_u_P": float(np.max(np.abs(o["u_P"]))), "max_abs_w_P": float(np.max(np.abs(o["w_P"])))},
        "deployment": deployment(run),
        "mission": mission(run),
        "stages": stages(run),
        "environment": environment(run),
        "ros_namespace": md.get("ros_namespace", "/"),
        "parameter_changes": list(run.parameter_changes),
    }
    d = s["deployment"]
    if d and d.get("released_during_payout"):
        t_rel = (s["mission"] or {}).get("t_release") or d["t_release"]
        s["warnings"].append(f"{run.stem}: the capsule was released at t = {t_rel:.6g} s while the tether was "
                             f"still paying out (L_dep = {d['L_final']:.6g} m, the pay-out never reached its "
                             "stop): the deployment metrics end at the release")
    return s


def stages(run: RunData) -> dict | None:
    """The deployment law's stages (:func:`analysis.metrics.stage_metrics`) of a recording whose
    commands carry the law's status (joint ``deploy_stage``), else None."""
    c = run.commands
    if c is None or "deploy_stage" not in c:
        return None
    try:
        cfg = json.loads(run.metadata.get("config", "{}"))
    except ValueError:
        cfg = {}
    kinds = ()
    text = ((cfg.get("deployment") or {}).get("deploy_stages")
            or json.loads(run.metadata.get("deploy_stages", "null") or "null"))
    if text:
        from control.deployment import parse_stages

        try:
            kinds = tuple(d["kind"] for d in parse_stages(text))
        except ValueError:
            kinds = ()
    if not kinds:  # the stage count from the commands (the last index is "finished")
        kinds = tuple("stage" for _ in range(int(np.nanmax(c["deploy_stage"]))))
    o = run.outputs
    out = M.stage_metrics(c["t"], c["deploy_stage"], c["err"], c["release"], c["cut_tether"], o["t"],
                          o["L_dep"], o["theta_P"], kinds)
    out["cut_tether_by"] = "controller" if out["t_cut"] is not None else None
    return out


def is_deployment(run: RunData) -> bool:
    """True for a run whose deployed length changes (a pay-out was flown)."""
    o = run.outputs
    return all(k in o for k in ("L_dep", "dL_dep", "theta_P")) and float(np.ptp(o["L_dep"])) > 0.0


def deployment(run: RunData) -> dict | None:
    """:func:`analysis.metrics.deployment_metrics` of a deployment run, else None."""
    if not is_deployment(run):
        return None
    o = run.outputs
    return M.deployment_metrics(o["t"], o["L_dep"], o["dL_dep"], o["theta_P"], o["T_S"], o.get("released"))


def jsonable(x):
    if isinstance(x, dict):
        return {k: jsonable(v) for k, v in x.items() if not str(k).startswith("_")}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None  # JSON has no inf/nan: null
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _g(x, fmt=".6g"):
    """``x`` formatted; "-" for None and NaN (not measured), "inf" for an infinite value."""
    if x is None or (isinstance(x, (float, np.floating)) and math.isnan(x)):
        return "-"
    if isinstance(x, (float, np.floating)) and not math.isfinite(x):
        return str(float(x))
    return format(x, fmt)


def format_summary(summaries: list[dict]) -> str:
    """A readable table: one column per recording."""
    def nu(s, key):
        f = s["frequencies"].get(key)
        return "-" if f is None else f"{f['nu']:.4f}"

    def gn(s, key):
        v = s["gains_normalised"].get(key)
        return "-" if v is None else _g(v, ".4g")

    rows = [
        ("recording", lambda s: s["file"]),
        ("scenario", lambda s: s["scenario"]),
        ("source", lambda s: s["source"] or "-"),
        ("law", lambda s: s["law"] or "-"),
        ("step [s]", lambda s: _g(s["step"])),
        ("k1/c1, k2/d1", lambda s: f"{gn(s, 'k1/c1')}, {gn(s, 'k2/d1')}"),
        ("k1 [N/m], k2 [N s/m]", lambda s: f"{_g(s['gains'].get('k1'), '.4g')}, {_g(s['gains'].get('k2'), '.4g')}"),
        ("time [s] (orbits)", lambda s: f"{_g(s['t_end'], '.6g')} ({_g(s['orbits'], '.3f')})"),
        ("complete", lambda s: "yes" if s["complete"] else (
            f"NO ({s['duplicates']} duplicate, {s['out_of_order']} out-of-order samples)"
            if s.get("duplicates") or s.get("out_of_order") else "NO (truncated)")),
        ("run status", lambda s: s["status"] or "-"),
        ("J_E [J s] (FMU)", lambda s: _g(s["J_E"])),
        ("J_L [J s] (FMU)", lambda s: _g(s["J_L"])),
        ("J_E trapezoid / FMU", lambda s: f"{_g(s['J_E_window_trapezoid'])} ({_g(s['J_E_rel_diff'] * 100, '.3g')} %)"),
        ("W_T peak, final [J]", lambda s: "-" if s["W_T"] is None else f"{_g(s['W_T']['peak'], '.5g')}, {_g(s['W_T']['final'], '.5g')}"),
        ("W_T vib. decay [1/s]", lambda s: "-" if s["W_T"] is None else _g(s["W_T"]["rate"], ".4g")),
        ("nu longitudinal (r_P)", lambda s: nu(s, "longitudinal")),
        ("nu libration (u_P)", lambda s: nu(s, "libration_in_plane")),
        ("nu out-of-plane (w_P)", lambda s: nu(s, "libration_out_of_plane")),
        ("nu string (bead-chord)", lambda s: nu(s, "string")),
        ("r_P min..max [m]", lambda s: f"{_g(s['payload']['r_P_min'], '.6g')}..{_g(s['payload']['r_P_max'], '.6g')}"),
        ("max |u_P|, |w_P| [m]", lambda s: f"{_g(s['payload']['max_abs_u_P'], '.5g')}, {_g(s['payload']['max_abs_w_P'], '.5g')}"),
        ("max |beta_P|, |gamma_P|", lambda s: f"{_g(s['attitude']['max_abs_beta_P'], '.4g')}, {_g(s['attitude']['max_abs_gamma_P'], '.4g')} rad"),
        ("payload tumbling", lambda s: (f"YES (from t = {_g(s['attitude']['t_tumble'], '.5g')} s)" if s["attitude"]["tumbling"] else "no")),
        ("T_S min..max [N]", lambda s: f"{_g(s['tension']['T_S_min'], '.4g')}..{_g(s['tension']['T_S_max'], '.4g')}"),
        ("slack time [s]", lambda s: f"{_g(s['slack']['slack_time'], '.4g')} ({s['slack']['slack_episodes']} episodes)"),
    ]
    if any(s.get("deployment") for s in summaries):
        def dep(key, fmt, none="-"):
            def f(s):
                d = s.get("deployment")
                if not d:
                    return "-"
                v = d[key]
                return none if isinstance(v, float) and math.isnan(v) else _g(v, fmt)
            return f

        def dep_time(s):
            d = s.get("deployment")
            if not d:
                return "-"
            if d.get("released_during_payout"):
                t_rel = (s.get("mission") or {}).get("t_release") or d["t_release"]
                return f"none: released during the pay-out at t = {t_rel:.6g} s"
            if math.isnan(d["deployment_time"]):
                return "none: still paying out at the end" if d["L_final"] > d["L_start"] else "none"
            return _g(d["deployment_time"], ".6g")

        rows += [
            ("L start..final [m]", lambda s: "-" if not s.get("deployment") else
             f"{_g(s['deployment']['L_start'], '.6g')}..{_g(s['deployment']['L_final'], '.6g')}"
             + (" (at the release)" if s["deployment"].get("released_during_payout") else "")),
            ("deployment time [s]", dep_time),
            ("max swing ahead [rad]", lambda s: "-" if not s.get("deployment") else
             f"{_g(s['deployment']['theta_max'], '.4g')} (t = {_g(s['deployment']['t_theta_max'], '.5g')} s)"),
            ("chord at the stop [rad]", lambda s: "- (no stop)" if (s.get("deployment") or {}).get(
                "released_during_payout") else dep("theta_at_stop", ".4g", "- (no stop)")(s)),
            ("back through vertical [s]", dep("t_vertical", ".6g", "- (not seen)")),
            ("peak tension [N]", lambda s: "-" if not s.get("deployment") else
             f"{_g(s['deployment']['T_max'], '.5g')} (t = {_g(s['deployment']['t_T_max'], '.5g')} s)"),
            ("slack (deployment) [s]", lambda s: "-" if not s.get("deployment") else
             f"{_g(s['deployment']['slack_time'], '.4g')} ({s['deployment']['slack_episodes']} episodes)"),
        ]

    if any(s.get("stages") for s in summaries):
        def stage_row(i):
            def f(s):
                st = s.get("stages") or {}
                rows_ = st.get("stages") or []
                if i >= len(rows_):
                    return "-"
                r = rows_[i]
                end = ("running" if r["t_end"] is None else
                       f"{r['t_end']:.6g} s, L {r['L_end']:.6g} m, swing {math.degrees(r['theta_end']):.2f} deg")
                return f"{r['kind']} {r['t_start']:.6g} s .. {end}; |err| <= {r['err_max']:.3g} m/s"
            return f
        n_st = max(len((s.get("stages") or {}).get("stages") or []) for s in summaries)
        rows += [(f"stage {i + 1}", stage_row(i)) for i in range(n_st)]
        rows += [("release armed at [s]", lambda s: _g((s.get("stages") or {}).get("t_armed"), ".6g")),
                 ("tether cut at [s]", lambda s: _g((s.get("stages") or {}).get("t_cut"), ".6g"))]

    def km(s, when, key):
        m = s.get("mission") or {}
        v = (m.get(when) or {}).get(key)
        return "-" if v is None else f"{v / 1e3:.2f}"

    if any(s.get("mission") for s in summaries):
        rows += [
            ("mission: released", lambda s: "-" if not s.get("mission") else (
                f"at t = {_g(s['mission']['t_release'], '.6g')} s (by {s['mission']['release_by']})"
                if s["mission"]["released"] else "no")),
        ]
        if not any(s.get("deployment") for s in summaries):  # else "L start..final" says it
            rows += [
                ("deployed length L [m]", lambda s: "-" if "L_dep_start" not in (s.get("mission") or {}) else
                 f"{_g(s['mission']['L_dep_start'], '.6g')} -> {_g(s['mission']['L_dep_end'], '.6g')}"),
            ]
        rows += [
            ("perigee, apogee before [km]", lambda s: f"{km(s, 'before', 'perigee_alt_P')}, {km(s, 'before', 'apogee_alt_P')}"),
            ("perigee, apogee after release [km]",
             lambda s: f"{km(s, 'after', 'perigee_alt_P')}, {km(s, 'after', 'apogee_alt_P')}"),
            ("eccentricity after release", lambda s: "-" if not (s.get("mission") or {}).get("after") else
             f"{s['mission']['after']['ecc_P']:.5f}"),
        ]
    def env(key, scale, fmt):
        def f(s):
            v = (s.get("environment") or {}).get(key)
            return "-" if v is None else format(v * scale, fmt)
        return f

    if any((s.get("environment") or {}).get("W_aero") for s in summaries):
        rows += [
            ("drag work W_aero [J]", env("W_aero", 1.0, ".5g")),
            ("station altitude loss [m]", env("altitude_loss", 1.0, ".4g")),
            ("mean drag lag (chord) [deg]", env("mean_lag", 180.0 / math.pi, ".4g")),
        ]
    cells = [[name] + [f(s) for s in summaries] for name, f in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(cells[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in cells]
    lines.insert(1, "-" * len(lines[0]))
    for s in summaries:
        changes = s.get("parameter_changes") or []
        if changes:
            lines.append("")
            lines.append(f"parameter changes during {s['file']} ({len(changes)}; t = simulation time when received):")
            lines += [f"  t = {c['t']:.6g} s  {c['node']}  {c['name']} = {_param_text(c['value'])}"
                      + ("" if c["kind"] == "changed" else f" ({c['kind']})") for c in changes]
    return "\n".join(lines)


def _parameter_changes(p: Path) -> list:
    """The run's parameter changes (:func:`analysis.events.parameter_changes`), read on their own
    (one small topic; recordings without it have none)."""
    try:
        if events.T.PARAMETER_EVENTS not in read_recording(p, topics=()).topics:
            return []
        return events.parameter_changes(read_recording(p, topics=[events.T.PARAMETER_EVENTS]))
    except (RecordingError, OSError, ValueError):
        return []


def _param_text(v) -> str:
    if isinstance(v, float):
        return f"{v:.9g}"
    if isinstance(v, list):
        return "[" + ", ".join(_param_text(x) for x in v) + "]"
    return repr(v) if isinstance(v, str) else str(v)


# ---------------------------------------------------------------------- CLI
