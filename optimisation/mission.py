"""One whole mission as plain data: the closed loop (real FMU + the controller, which decides
the release) up to the release, then the capsule's flight to the ground
(:func:`analysis.entry.entry_from_state`). Shared by ``tether montecarlo``, ``tether optimise
deployment`` and ``bench/bench_mission_entry.py``.

The closed loop stops at the communication point right after the release (the controller's
decision is latched in :class:`control.release.ReleaseDecider`; the plant's state there is
the capsule's free state, two-body only from then on in the plant), or at the horizon. The entry
starts from the capsule's ECI state ``x_P..vz_P`` at that time, with the orbit placement of the
run's parameters (``incl_orbit``, ``raan_orbit``, ``u0_orbit``, ``epoch``), a ballistic
coefficient that scales with the capsule mass (``beta = beta_nominal * M_P / M_P_scenario``) and
the atmosphere density scale.

Work items and results are plain dicts (JSON-able), so they travel to local or Dask workers
(:mod:`optimisation.executor`) without pickling anything read from a file.
"""
from __future__ import annotations

import math
import time

from cosim.config import RunConfig, controller_parameters
from cosim.loop import run_loop
from cosim.plants import POOL, checkout
from cosim.transport import InProcess
from fmu_tether import params as P
from fmu_tether.layout import O
from orbit.constants import R_EARTH

#: entry settings of a mission (``analysis.entry.entry_from_state`` keywords) and their defaults
ENTRY_DEFAULTS = {"beta": 100.0, "atmosphere": "msis-table", "density_scale": 1.0, "max_days": 30.0, "j2": True}
STATE = ("x_P", "y_P", "z_P", "vx_P", "vy_P", "vz_P")


class _Released(Exception):
    """Raised by the loop's check after the step that carried the release."""


def mission_item(cfg: RunConfig, entry: dict | None | bool = None, tag=None, fork: dict | None = None) -> dict:
    """The work item of one mission: the run configuration (plain dict) and the entry settings
    (``False``: the closed loop only, no entry flight); ``fork``: continue from a common point
    of the mission instead of t = 0 (:func:`fly`)."""
    if entry is False:
        return {"config": cfg.to_dict(), "entry": False, "tag": tag, "fork": fork}
    e = dict(ENTRY_DEFAULTS)
    e.update(P.SCENARIOS[cfg.scenario].get("_entry", {}))  # the scenario's capsule (e.g. yes2's beta)
    e.update(entry or {})
    unknown = sorted(set(e) - set(ENTRY_DEFAULTS))
    if unknown:
        raise ValueError(f"unknown entry settings {unknown}; known: {sorted(ENTRY_DEFAULTS)}")
    check_entry(e)
    return {"config": cfg.to_dict(), "entry": e, "tag": tag, "fork": fork}


def check_entry(e: dict) -> dict:
    """ValueError (one line, naming the option) unless the entry settings can fly: a known
    atmosphere, a finite beta > 0 [kg/m^2], a finite max_days > 0, a finite density_scale > 0
    (as ``tether entry`` refuses them, before any run)."""
    from orbit.atmosphere import ATMOSPHERES

    if e.get("atmosphere", "msis-table") not in ATMOSPHERES:
        raise ValueError(f"--atmosphere must be one of {', '.join(ATMOSPHERES)}, not {e['atmosphere']!r}")
    for key, opt, unit in (("beta", "--beta", "kg/m^2"), ("max_days", "--max-days", "d"),
                           ("density_scale", "density_scale", "")):
        v = e.get(key, 1.0)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
            raise ValueError(f"{opt} must be a finite number > 0{' ' + unit if unit else ''}, not {v!r}")
    return e


def fly(cfg: RunConfig, plant=None, *, entry: dict | None = None, stop_at_release: bool = True,
        watch=None, fork: dict | None = None) -> dict:
    """Run one mission (module docstring) and return its result as a plain dict.

    Keys: ``status`` (ok | not released | diverged | error), ``message``, ``released``,
    ``t_release`` [s], ``t_state`` [s] (plant time of the state handed to the entry),
    ``perigee_alt``/``apogee_alt`` [m], ``ecc`` (the plant's osculating orbit at t_state),
    ``J_E``/``J_L`` [J s] (vibration criteria up to t_state), ``state`` (x_P..vz_P),
    ``entered``/``landed``, ``entry`` (t [s after release], lat/lon [deg], speed_rel [m/s],
    fpa_rel [deg]), ``landing`` (t, lat, lon), ``lifetime_days``, ``lifetime_method``,
    ``wall_loop``/``wall_entry`` [s]. ``watch(plant, controller)``: called after every step.

    ``fork`` (:func:`fork_point`): ``{"k": step, "plant": bytes, "controller": dict}``, a state
    of another run of the same plant at step k; the run continues from there with ``cfg``'s
    controller parameters. It is the same run as from t = 0 when ``cfg`` and the forked run
    agree up to step k (the landing aim's candidates differ only in the last stage's end
    length and the release instant, both after the fork).
    """
    cfg.validate()
    e = dict(ENTRY_DEFAULTS)
    e.update(P.SCENARIOS[cfg.scenario].get("_entry", {}))
    e.update(entry or {})  # entry=False: no entry flight
    transport = InProcess(controller_parameters(cfg))
    with checkout(cfg, plant) as plant:
        start_k = 0
        if fork is not None:
            plant.deserialize_state(fork["plant"])
            transport.controller.set_state(fork["controller"])
            start_k = int(fork["k"])
        return _fly(cfg, plant, e, entry, transport, stop_at_release, watch, start_k)


def fork_point(plant, controller, step: float) -> dict:
    """The state of a run after a step (plant and controller, plain data) for :func:`fly`'s
    ``fork``: call it from a ``watch``."""
    h_ns = round(step * 1e9)
    return {"k": plant.time_ns // h_ns, "plant": plant.serialize_state(), "controller": controller.get_state()}


def _fly(cfg, plant, e, entry, transport, stop_at_release, watch=None, start_k=0):
    decider = transport.controller.release

    def check():
        if watch is not None:  # e.g. sampling the plant's outputs (bench/run_yes2.py)
            watch(plant, transport.controller)
        if stop_at_release and decider.released:
            raise _Released

    t0 = time.perf_counter()
    status, message = "ok", ""
    try:
        res = run_loop(cfg, plant, transport, check=check if (stop_at_release or watch is not None) else None,
                       start_k=start_k)
        if res.status != "ok":
            status, message = res.status, res.message
    except _Released:
        message = f"released at t = {decider.t_decided:.9g} s"
    wall_loop = time.perf_counter() - t0
    sc = plant.scalars()
    out = {"status": status, "message": message, "released": bool(sc[O["released"]] > 0.5),
           "t_release": float(sc[O["t_release"]]), "t_state": plant.time,
           "perigee_alt": float(sc[O["perigee_alt_P"]]), "apogee_alt": float(sc[O["apogee_alt_P"]]),
           "ecc": float(sc[O["ecc_P"]]), "J_E": float(sc[O["J_E"]]), "J_L": float(sc[O["J_L"]]),
           "state": [float(sc[O[k]]) for k in STATE], "entered": False, "landed": False, "entry": None,
           "landing": None, "lifetime_days": None, "lifetime_method": None, "wall_loop": wall_loop,
           "wall_entry": 0.0}
    if status != "ok":
        return out
    if not out["released"]:
        out["status"], out["message"] = "not released", f"the capsule was not released by t = {plant.time:g} s"
        return out
    if entry is False:  # the closed loop only (aiming at a perigee)
        return out
    from analysis import entry as E

    v = cfg.plant_values()
    M_nom = P.resolve(cfg.scenario, {}, cfg.n)["M_P"]
    t1 = time.perf_counter()
    try:
        # the tethered phase's environment, if the plant had one (the entry's dispersed density
        # factor then multiplies the plant's density_scale)
        pe = E.plant_environment(v)
        atm_e, j2_e = pe.get("atmosphere", e["atmosphere"]), pe.get("j2", e["j2"])
        sw = {k: pe[k] for k in ("f107", "f107a", "ap") if k in pe}
        res = E.entry_from_state(out["state"][:3], out["state"][3:], t_release=out["t_release"],
                                 t_state=out["t_state"], incl=v["incl_orbit"], raan=v["raan_orbit"],
                                 u0=v["u0_orbit"], epoch=v["epoch"], beta=e["beta"] * v["M_P"] / M_nom,
                                 atmosphere=atm_e, density_scale=e["density_scale"] * pe.get("density_scale", 1.0),
                                 j2=j2_e, max_days=e["max_days"], **sw)
    except E.EntryError as exc:
        out["status"], out["message"] = "error", f"entry: {exc}"
        return out
    rep = res.report
    out["wall_entry"] = time.perf_counter() - t1
    out["entered"], out["landed"] = bool(rep.entered), bool(rep.landed)
    if rep.entry is not None:
        out["entry"] = {"t": float(rep.entry.t), "lat": float(rep.entry.lat), "lon": float(rep.entry.lon),
                        "speed_rel": float(rep.entry.speed_rel), "fpa_rel": float(rep.entry.fpa_rel)}
    if rep.landing is not None:
        out["landing"] = {"t": float(rep.landing.t), "lat": float(rep.landing.lat), "lon": float(rep.landing.lon)}
    out["lifetime_days"] = None if rep.lifetime_days is None else float(rep.lifetime_days)
    out["lifetime_method"] = rep.lifetime_method
    return out


def run_mission_item(item: dict) -> dict:
    """Worker function: one :func:`mission_item` on this worker's cached plants."""
    from optimisation.executor import item_to_config

    cfg = item_to_config(item["config"])
    with POOL.borrow(cfg) as plant:
        out = fly(cfg, plant, entry=item.get("entry"), fork=item.get("fork"))
    out["tag"] = item.get("tag")
    return out


def great_circle(lat1, lon1, lat2, lon2) -> tuple[float, float]:
    """(central angle [rad], initial bearing [rad] from north) from point 1 to point 2 [deg]."""
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dl = math.radians(lon2 - lon1)
    c = math.sin(p1) * math.sin(p2) + math.cos(p1) * math.cos(p2) * math.cos(dl)
    ang = math.acos(max(-1.0, min(1.0, c)))
    brg = math.atan2(math.sin(dl) * math.cos(p2), math.cos(p1) * math.sin(p2) - math.sin(p1) * math.cos(p2) * math.cos(dl))
    return ang, brg


def down_cross_range(lat, lon, lat0, lon0, heading, R: float = R_EARTH) -> tuple[float, float]:
    """Down-range and cross-range [m] of a point (lat, lon) [deg] from the reference (lat0, lon0)
    with the flight direction ``heading`` [rad from north] there (azimuthal equidistant
    projection about the reference: distance along the great circle, bearing relative to the
    heading; cross-range positive to the right of the flight direction)."""
    ang, brg = great_circle(lat0, lon0, lat, lon)
    d = R * ang
    return d * math.cos(brg - heading), d * math.sin(brg - heading)


def landing_heading(result: dict) -> float:
    """Flight direction [rad from north] at the landing point: the reverse of the bearing from
    the landing point back to the entry interface point."""
    en, la = result["entry"], result["landing"]
    _, back = great_circle(la["lat"], la["lon"], en["lat"], en["lon"])
    return back + math.pi
