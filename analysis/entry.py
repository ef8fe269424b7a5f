"""Entry and landing of the released capsule: the report of a flight to the ground, the release
state from a recording, the text and the plots.

:func:`entry_from_state` flies the capsule from its state at the release (in the plant's ECI frame
N) to the ground with the orbit package (frames :mod:`orbit.frames`, atmosphere
:mod:`orbit.atmosphere`, propagation :mod:`orbit.propagation`) and returns an
:class:`EntryResult` (an :class:`EntryReport`, JSON-able via ``to_dict()``, and the trajectory for
plots); :func:`release_from_outputs` takes a recording's plant outputs ``{name: array}`` and its
parameters and finds that state; :func:`plot_entry` draws the ground track and the altitude
profile. Details, conventions and measured accuracies: ``docs/entry.md``.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from orbit.atmosphere import (ATMOSPHERES, DEFAULT_AP, DEFAULT_F107, DEFAULT_F107A, NoAtmosphere,
                              make_atmosphere)
from orbit.constants import (DEFAULT_EPOCH, DEFAULT_INCL, DEFAULT_RAAN, DEFAULT_U0, H_ENTRY, OMEGA_EARTH,
                             R_EARTH, WGS84_B)
from orbit.errors import EntryError
from orbit.frames import EarthFrame
from orbit.propagation import DEFAULT_BETA, DEFAULT_MAX_DAYS, Trajectory, lifetime_estimate, propagate
from orbit.twobody import mean_elements, orbit_summary

__all__ = [
    "EntryError", "EntryInterface", "Landing", "EntryReport", "EntryResult", "entry_from_state", "ReleaseCase",
    "release_from_outputs", "plant_environment", "format_report", "plot_entry", "entry_figures", "entry_case",
    "read_release_recording", "parse_state",
    # the settings' defaults (from the orbit package), for the command line and the mission
    "ATMOSPHERES", "DEFAULT_AP", "DEFAULT_F107", "DEFAULT_F107A", "DEFAULT_BETA", "DEFAULT_MAX_DAYS",
    "DEFAULT_EPOCH", "DEFAULT_INCL", "DEFAULT_RAAN", "DEFAULT_U0", "H_ENTRY",
]


# ---------------------------------------------------------------------------- report
@dataclass
class EntryInterface:
    """The first downward crossing of the entry interface (geodetic ``alt`` [m])."""

    t: float  # s after the release
    utc: str
    alt: float
    lat: float  # deg
    lon: float  # deg
    speed_rel: float  # m/s, relative to the co-rotating atmosphere
    speed_inertial: float  # m/s
    fpa_rel: float  # deg, flight-path angle of the relative velocity (negative: descending)
    fpa_inertial: float  # deg


@dataclass
class Landing:
    """The ground impact (WGS84 height 0) by astropy's GCRS -> ITRS at that instant."""

    t: float  # s after the release
    utc: str
    lat: float  # deg
    lon: float  # deg
    speed_rel: float  # m/s at impact


@dataclass
class EntryReport:
    """Everything the entry analysis found; :meth:`to_dict` gives plain JSON-able values."""

    release_utc: str
    t_release: float  # s after the epoch (plant time of the release)
    orbit: dict  # osculating two-body orbit at the release (perigee/apogee above the 6371 km sphere)
    entered: bool
    landed: bool
    entry: EntryInterface | None
    landing: Landing | None
    propagated_days: float
    lifetime_days: float | None  # time to the entry interface: propagated, or estimated
    lifetime_method: str  # "propagated" / "orbit-averaged estimate" / "none"
    final_orbit: dict
    settings: dict
    wall_time: float  # s, the integration
    n_rhs: int
    warnings: list = field(default_factory=list)

    def to_dict(self) -> dict:
        return _jsonable(asdict(self))


def _jsonable(o):
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, (np.floating, float)):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, np.ndarray):
        return _jsonable(o.tolist())
    return o


@dataclass
class EntryResult:
    report: EntryReport
    trajectory: Trajectory
    earth: EarthFrame


def _fpa(r, v) -> float:
    return math.degrees(math.asin(float(np.dot(r, v)) / (np.linalg.norm(r) * np.linalg.norm(v))))


def _v_rel(r, v):
    return np.asarray(v) - np.cross([0.0, 0.0, OMEGA_EARTH], r)


def entry_from_state(r_N, v_N, *, t_release: float = 0.0, t_state: float | None = None,
                     incl: float = DEFAULT_INCL, raan: float = DEFAULT_RAAN, u0: float = DEFAULT_U0,
                     epoch: str = DEFAULT_EPOCH, beta: float = DEFAULT_BETA, atmosphere: str = "msis-table",
                     f107: float = DEFAULT_F107, f107a: float = DEFAULT_F107A, ap: float = DEFAULT_AP,
                     density_scale: float = 1.0, j2: bool = True, max_days: float = DEFAULT_MAX_DAYS,
                     h_entry: float = H_ENTRY, rtol: float = 1e-10, earth: EarthFrame | None = None,
                     warnings: list | None = None) -> EntryResult:
    """Fly the capsule from its state ``r_N`` [m], ``v_N`` [m/s] in the plant frame N at plant time
    ``t_state`` (default ``t_release``) [s after the epoch] to the ground (module docstring).
    Times in the report are seconds after ``t_release``."""
    warns = list(warnings or [])
    r_N, v_N = np.asarray(r_N, float).reshape(-1), np.asarray(v_N, float).reshape(-1)
    if r_N.shape != (3,) or v_N.shape != (3,) or not (np.all(np.isfinite(r_N)) and np.all(np.isfinite(v_N))):
        raise EntryError("the release state must be 3 finite position and 3 finite velocity components")
    if np.linalg.norm(r_N) < WGS84_B:
        raise EntryError(f"the release position |r| = {np.linalg.norm(r_N):.0f} m is inside the Earth")
    if not (max_days > 0 and math.isfinite(max_days)):
        raise EntryError(f"max_days = {max_days!r} must be > 0")
    t_state = t_release if t_state is None else float(t_state)
    earth = earth or EarthFrame(epoch, incl, raan, u0)
    warns += earth.notes
    r_q, v_q = earth.R_NQ @ r_N, earth.R_NQ @ v_N
    atm = make_atmosphere(atmosphere, earth, r_q0=r_q, v_q0=v_q, tau0=t_state, f107=f107, f107a=f107a, ap=ap,
                          scale=density_scale, warnings=warns)
    orbit = orbit_summary(r_q, v_q)
    traj = propagate(r_q, v_q, tau0=t_state, atmosphere=atm, beta=beta, j2=j2, t_max=max_days * 86400.0,
                     h_entry=h_entry, rtol=rtol)
    dt = t_state - t_release  # report times after the release
    entry = landing = None
    if traj.t_entry is not None:
        y = traj.y_entry
        lat, lon, hh = earth.geodetic_astropy(y[:3], t_state + traj.t_entry)
        vr = _v_rel(y[:3], y[3:])
        entry = EntryInterface(traj.t_entry + dt, earth.utc(t_state + traj.t_entry), hh, lat, lon,
                               float(np.linalg.norm(vr)), float(np.linalg.norm(y[3:])), _fpa(y[:3], vr),
                               _fpa(y[:3], y[3:]))
    if traj.t_ground is not None:
        y = traj.y_ground
        lat, lon, _ = earth.geodetic_astropy(y[:3], t_state + traj.t_ground)
        landing = Landing(traj.t_ground + dt, earth.utc(t_state + traj.t_ground), lat, lon,
                          float(np.linalg.norm(_v_rel(y[:3], y[3:]))))
    final = orbit_summary(traj.r[-1], traj.v[-1])
    if entry is not None:
        life, method = entry.t / 86400.0, "propagated"
    elif isinstance(atm, NoAtmosphere) or atmosphere == "none":
        life, method = None, "none"
    else:
        am, em, im = mean_elements(traj.t, traj.r, traj.v)
        final.update(mean_a=am, mean_ecc=em, mean_incl=im, mean_perigee_alt=am * (1 - em) - R_EARTH,
                     mean_apogee_alt=am * (1 + em) - R_EARTH)
        rest = lifetime_estimate(am, em, beta, atm.profile, incl=im, h_stop=h_entry) \
            if math.isfinite(am) else math.inf
        life, method = (traj.t[-1] + dt + rest) / 86400.0, "orbit-averaged estimate"
    settings = {"epoch": earth.epoch_iso, "incl_orbit": earth.incl, "raan_orbit": earth.raan, "u0_orbit": earth.u0,
                "beta": beta, "atmosphere": getattr(atm, "name", atmosphere), "atmosphere_requested": atmosphere,
                "f107": f107, "f107a": f107a, "ap": ap, "density_scale": density_scale, "j2": j2,
                "max_days": max_days, "h_entry": h_entry, "rtol": rtol}
    rep = EntryReport(earth.utc(t_release), t_release, orbit, entry is not None, landing is not None, entry, landing,
                      float(traj.t[-1]) / 86400.0, life, method, final, settings, traj.wall_time, traj.n_rhs, warns)
    return EntryResult(rep, traj, earth)


# ---------------------------------------------------------------------------- recordings
RELEASE_STATE = ("x_P", "y_P", "z_P", "vx_P", "vy_P", "vz_P")


@dataclass
class ReleaseCase:
    """The capsule's state right after the release, read from plant outputs."""

    t_release: float  # s (plant time)
    t_state: float  # s, the sample the state belongs to (first sample with released = true)
    r_N: np.ndarray
    v_N: np.ndarray
    incl: float
    raan: float
    u0: float
    epoch: str
    plant_perigee_alt: float | None  # m, the plant's own perigee_alt_P at that sample (if recorded)
    defaults_used: list


def release_from_outputs(outputs: dict, params: dict | None = None) -> ReleaseCase:
    """The release state from a recording's plant outputs ``{name: array}`` (``t``, ``x_P`` ...
    ``vz_P`` in N, ``released``, optionally ``t_release`` and ``perigee_alt_P``) and its parameters
    (``incl_orbit``, ``raan_orbit``, ``u0_orbit`` [rad], ``epoch``; defaults where missing).
    :class:`EntryError` with a one-line reason if the outputs cannot give it."""
    params = dict(params or {})
    missing = [k for k in ("t",) + RELEASE_STATE + ("released",) if k not in outputs]
    if missing:
        raise EntryError(f"the plant outputs lack {', '.join(missing)} (a recording of a plant with the release)")
    rel = np.asarray(outputs["released"], dtype=float)
    idx = np.flatnonzero(rel > 0.5)
    if len(idx) == 0:
        raise EntryError("the capsule was never released in this recording (output 'released' is never true)")
    i = int(idx[0])
    t = np.asarray(outputs["t"], dtype=float)
    t_rel = float(np.asarray(outputs["t_release"], float)[i]) if "t_release" in outputs else float(t[i])
    r = np.array([float(np.asarray(outputs[k], float)[i]) for k in RELEASE_STATE[:3]])
    v = np.array([float(np.asarray(outputs[k], float)[i]) for k in RELEASE_STATE[3:]])
    used = []

    def get(name, default, conv=float):
        if name in params and params[name] not in (None, ""):
            try:
                return conv(params[name])
            except (TypeError, ValueError):
                raise EntryError(f"parameter {name} = {params[name]!r} is not valid") from None
        used.append(name)
        return default

    pp = outputs.get("perigee_alt_P")
    return ReleaseCase(t_rel, float(t[i]), r, v, get("incl_orbit", DEFAULT_INCL), get("raan_orbit", DEFAULT_RAAN),
                       get("u0_orbit", DEFAULT_U0), get("epoch", DEFAULT_EPOCH, str),
                       float(np.asarray(pp, float)[i]) if pp is not None else None, used)


#: the plant's atmosphere -> the entry's (the plant tabulates NRLMSIS along the orbit like msis-table)
PLANT_ATMOSPHERE = {"exponential": "exponential", "msis": "msis-table"}


def plant_environment(params: dict | None) -> dict:
    """The entry settings that follow from the plant's parameters (a recording's ``plant_params``
    or a run's values), so that the tethered phase and the free flight share one environment:
    with the plant's ``gravity = j2`` or an atmosphere on, ``atmosphere`` (exponential ->
    exponential, msis -> msis-table), ``density_scale``, ``f107``, ``f107a``, ``ap`` and ``j2``
    (the plant's gravity) are the plant's. With the plant's defaults (point-mass Earth, vacuum:
    it says nothing about the air) an empty dict: the entry keeps its own defaults.
    :class:`EntryError` on an unreadable value."""
    params = dict(params or {})
    grav, atm = str(params.get("gravity", "kepler")), str(params.get("atmosphere", "none"))
    if grav == "kepler" and atm == "none":
        return {}
    out = {"j2": grav == "j2"}
    if atm != "none":
        if atm not in PLANT_ATMOSPHERE:
            raise EntryError(f"plant parameter atmosphere = {atm!r} is not one of none, exponential, msis")
        out["atmosphere"] = PLANT_ATMOSPHERE[atm]
    for key, name in (("density_scale", "density_scale"), ("f107", "F107"), ("f107a", "F107a"), ("ap", "Ap")):
        if name in params:
            try:
                out[key] = float(params[name])
            except (TypeError, ValueError):
                raise EntryError(f"plant parameter {name} = {params[name]!r} is not a number") from None
    return out


# ---------------------------------------------------------------------------- text and plots
def format_report(rep: EntryReport) -> str:
    """A short text of the report."""
    o = rep.orbit
    s = rep.settings
    lines = [f"release: {rep.release_utc} (t = {rep.t_release:.3f} s after the epoch {s['epoch']}Z)",
             f"orbit at release: perigee {o['perigee_alt'] / 1e3:.2f} km, apogee {o['apogee_alt'] / 1e3:.2f} km "
             f"(above the 6371 km sphere), e = {o['ecc']:.5f}, period {o['period'] / 60:.2f} min",
             f"model: beta {s['beta']:g} kg/m^2, atmosphere {s['atmosphere']} (F10.7 {s['f107']:g}, F10.7a "
             f"{s['f107a']:g}, Ap {s['ap']:g}, scale {s['density_scale']:g}), J2 {'on' if s['j2'] else 'off'}"]
    if rep.entry:
        e = rep.entry
        lines.append(f"entry interface ({e.alt / 1e3:.0f} km): t = {e.t:.1f} s ({e.t / 86400:.3f} d) after release, "
                     f"{e.utc}, lat {e.lat:.3f} deg, lon {e.lon:.3f} deg")
        lines.append(f"  speed {e.speed_rel:.1f} m/s relative to the atmosphere ({e.speed_inertial:.1f} m/s inertial), "
                     f"flight-path angle {e.fpa_rel:.3f} deg ({e.fpa_inertial:.3f} deg inertial)")
    else:
        f = rep.final_orbit
        lines.append(f"no entry within {rep.propagated_days:.2f} d: final perigee {f['perigee_alt'] / 1e3:.2f} km, "
                     f"apogee {f['apogee_alt'] / 1e3:.2f} km")
        if rep.lifetime_days is not None:
            lines.append(f"  estimated lifetime to {s['h_entry'] / 1e3:.0f} km: {rep.lifetime_days:.2f} d "
                         f"({rep.lifetime_method})")
    if rep.landing:
        g = rep.landing
        lines.append(f"landing: t = {g.t:.1f} s after release, {g.utc}, lat {g.lat:.4f} deg, lon {g.lon:.4f} deg, "
                     f"impact {g.speed_rel:.1f} m/s")
    elif rep.entered:
        lines.append("landing: not reached within the propagation time")
    lines.append(f"propagation: {rep.propagated_days * 86400:.0f} s of flight in {rep.wall_time:.2f} s wall, "
                 f"{rep.n_rhs} evaluations")
    return "\n".join(lines)


def entry_figures(result: EntryResult) -> list:
    """The figures of :func:`plot_entry` as ``[(suffix, Figure)]`` (``ground_track``: longitude /
    latitude with the entry interface and landing marked; ``altitude``: geodetic altitude vs
    time), drawn with matplotlib's object API (no pyplot state: safe in notebooks and workers)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    tr, rep = result.trajectory, result.report
    lon = np.array(tr.lon, float)
    jumps = np.flatnonzero(np.abs(np.diff(lon)) > 180.0)
    lon_plot = np.insert(lon, jumps + 1, np.nan)
    lat_plot = np.insert(np.array(tr.lat, float), jumps + 1, np.nan)
    fig = Figure(figsize=(9, 4.8))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(lon_plot, lat_plot, lw=0.8, label="ground track")
    if rep.entry:
        ax.plot(rep.entry.lon, rep.entry.lat, "o", color="tab:orange", label="entry interface")
    if rep.landing:
        ax.plot(rep.landing.lon, rep.landing.lat, "*", ms=12, color="tab:red", label="landing")
    ax.set_xlim(-180, 180)
    ax.set_ylim(-90, 90)
    ax.set_xlabel("longitude [deg]")
    ax.set_ylabel("geodetic latitude [deg]")
    ax.set_title("capsule ground track (WGS84)")
    ax.grid(True, lw=0.3)
    ax.legend(loc="lower left", fontsize=8)
    fig2 = Figure(figsize=(9, 4.2))
    FigureCanvasAgg(fig2)
    ax2 = fig2.add_subplot(1, 1, 1)
    days = tr.t[-1] > 2 * 86400
    tt = tr.t / (86400.0 if days else 60.0)
    ax2.plot(tt, tr.h / 1e3, lw=0.8)
    ax2.axhline(rep.settings["h_entry"] / 1e3, color="tab:orange", ls="--", lw=0.8, label="entry interface")
    ax2.set_xlabel("time since the state [d]" if days else "time since the state [min]")
    ax2.set_ylabel("geodetic altitude [km]")
    ax2.set_title("capsule altitude profile")
    ax2.grid(True, lw=0.3)
    ax2.legend(fontsize=8)
    return [("ground_track", fig), ("altitude", fig2)]


def plot_entry(result: EntryResult, outdir, stem: str = "entry") -> list[Path]:
    """``<stem>_ground_track.png`` and ``<stem>_altitude.png`` (:func:`entry_figures`) in
    ``outdir``; returns the paths."""
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for suffix, fig in entry_figures(result):
        p = out / f"{stem}_{suffix}.png"
        fig.savefig(p, dpi=110)
        paths.append(p)
    return paths


# ---------------------------------------------------------------------------- the tether entry command's case
OUTPUTS_TOPIC = "/tether/plant/outputs"


def read_release_recording(path, problems: list | None = None) -> tuple[dict, dict]:
    """(plant outputs ``{name: array}``, plant parameters) of a recording, via the project's reader
    (the placement ``incl_orbit``, ``raan_orbit``, ``u0_orbit``, ``epoch`` from its metadata where the
    parameters lack them); :class:`EntryError` naming the file otherwise. Only the plant outputs
    are read, decoded while read (``stream=True``). ``problems``: a list that gets one line per
    thing the recording's samples say against its metadata (truncated, another step, NaN
    outputs: :func:`analysis.report.recording_problems`) and the reader's warnings."""
    import json

    from msgs_conv.reader import RecordingError, read_recording

    p = Path(path)
    if not p.is_file():
        raise EntryError(f"{p}: no such file")
    try:
        rec = read_recording(p, topics=(OUTPUTS_TOPIC,), stream=True)
        outputs = rec.series(OUTPUTS_TOPIC)
    except (RecordingError, KeyError, OSError, ValueError, EOFError) as e:
        raise EntryError(f"{p}: {str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
    md = dict(rec.metadata or {})
    params = {}
    try:
        params.update(json.loads(md.get("plant_params", "{}")))
    except (TypeError, ValueError):
        pass
    for k in ("incl_orbit", "raan_orbit", "u0_orbit", "epoch"):
        if k in md:
            params.setdefault(k, md[k])
    if problems is not None:
        from analysis.report import recording_problems

        found = [w.split(": ", 1)[1] if w.startswith(str(p)) else w for w in rec.warnings]
        found += recording_problems(outputs, md, None, rec.complete)
        problems += [f"{p}: {w}" for w in found]
    return outputs, params


def parse_state(state) -> tuple[list, list]:
    """``x,y,z,vx,vy,vz`` [m, m/s] (a comma-separated string or six numbers) -> (r, v);
    :class:`EntryError` unless six finite numbers."""
    text = state if isinstance(state, str) else ",".join(repr(v) for v in state)
    try:
        vals = [float(v) for v in text.replace(" ", "").split(",")]
    except (TypeError, ValueError):
        raise EntryError(f"--state {text!r}: six comma-separated numbers x,y,z,vx,vy,vz [m, m/s]") from None
    if len(vals) != 6 or not all(math.isfinite(v) for v in vals):
        raise EntryError(f"--state {text!r}: six finite comma-separated numbers x,y,z,vx,vy,vz [m, m/s]")
    return vals[:3], vals[3:]


def entry_case(recording=None, *, state=None, t_state: float = 0.0, incl: float | None = None,
               raan: float | None = None, u0: float | None = None, epoch: str | None = None,
               beta: float = DEFAULT_BETA, atmosphere: str | None = None, f107: float | None = None,
               f107a: float | None = None, ap: float | None = None, density_scale: float | None = None,
               j2: bool | None = None, max_days: float = DEFAULT_MAX_DAYS) -> EntryResult:
    """What ``tether entry`` computes: the capsule's entry and landing from a ``recording`` (the
    first sample with ``released`` true, the placement from its parameters) or from ``state``
    (x, y, z, vx, vy, vz in N [m, m/s] at plant time ``t_state`` [s]). ``incl``, ``raan``, ``u0``
    [deg] and ``epoch`` (ISO 8601 UTC) override the placement; the flight options are those of
    :func:`entry_from_state`; those left None come from the recording plant's environment if it had
    one (:func:`plant_environment`), else the entry's defaults (msis-table, F10.7 150, 150, Ap 15,
    density factor 1, J2). :class:`EntryError` with the command's one-line message on bad input;
    the report's ``warnings`` name the placement defaults used."""
    if (recording is None) == (state is None):
        raise EntryError("give either a recording REC.mcap or --state x,y,z,vx,vy,vz")
    if atmosphere is not None and atmosphere not in ATMOSPHERES:
        raise EntryError(f"atmosphere must be one of {', '.join(ATMOSPHERES)}, not {atmosphere!r}")
    warns: list[str] = []
    place = {"incl": DEFAULT_INCL, "raan": DEFAULT_RAAN, "u0": DEFAULT_U0, "epoch": DEFAULT_EPOCH}
    if recording is not None:
        problems: list[str] = []
        outputs, params = read_release_recording(recording, problems)
        warns += problems
        try:
            case = release_from_outputs(outputs, params)
        except EntryError as e:
            cut = sorted((w for w in problems if "truncated" in w or "incomplete" in w),
                         key=lambda w: "truncated: " not in w)
            if cut:  # say why: the release may be in the part that is missing
                raise EntryError(f"{e}; but the recording is cut short ({cut[0].split(': ', 1)[-1]})") from None
            raise
        r, v, t_rel, t_st = case.r_N, case.v_N, case.t_release, case.t_state
        place.update(incl=case.incl, raan=case.raan, u0=case.u0, epoch=case.epoch)
        if case.defaults_used:
            warns.append(f"the recording lacks {', '.join(case.defaults_used)}: using the defaults")
    else:
        r, v = parse_state(state)
        t_rel = t_st = float(t_state)
    for name, deg in (("incl", incl), ("raan", raan), ("u0", u0)):
        if deg is not None:
            place[name] = math.radians(deg)
    if epoch is not None:
        place["epoch"] = epoch
    env = {"atmosphere": "msis-table", "f107": DEFAULT_F107, "f107a": DEFAULT_F107A, "ap": DEFAULT_AP,
           "density_scale": 1.0, "j2": True}
    if recording is not None:  # the tethered phase's environment (explicit options win)
        env.update(plant_environment(params))
    for key, val in (("atmosphere", atmosphere), ("f107", f107), ("f107a", f107a), ("ap", ap),
                     ("density_scale", density_scale), ("j2", j2)):
        if val is not None:
            env[key] = val
    return entry_from_state(r, v, t_release=t_rel, t_state=t_st, incl=place["incl"], raan=place["raan"],
                            u0=place["u0"], epoch=place["epoch"], beta=beta, atmosphere=env["atmosphere"],
                            f107=env["f107"], f107a=env["f107a"], ap=env["ap"], density_scale=env["density_scale"],
                            j2=bool(env["j2"]), max_days=max_days, warnings=warns)
