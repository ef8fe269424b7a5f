"""The capsule's flight from a state to the ground: point-mass gravity (+ J2), drag through an
atmosphere of :mod:`orbit.atmosphere`, events at the entry interface and the ground; and the
orbit-averaged decay estimate for orbits that do not enter within the propagation time.

Dynamics. Point-mass gravity (mu as the plant) + optional J2 (default on; off in the plant),
drag ``a = -0.5 rho |v_rel| v_rel / beta`` with ``v_rel = v - omega_E x r`` (the atmosphere
co-rotates) and the ballistic coefficient ``beta = m / (C_D A)`` [kg/m^2] (default
:data:`DEFAULT_BETA`). ``scipy.integrate.solve_ivp`` (DOP853, rtol 1e-10) with events at the
entry interface (first downward crossing of 120 km, not terminal) and the ground (terminal).
"""
from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from .atmosphere import MsisAtmosphere, NoAtmosphere
from .constants import DEFAULT_INCL, H_ENTRY, MU_EARTH, OMEGA_EARTH, WGS84_A, WGS84_F
from .errors import EntryError
from .frames import geodetic, geodetic_scalar
from .gravity import acceleration, j2_coefficient, potential

H_TOP = 1500.0e3  # m, no drag above this geodetic altitude
DEFAULT_BETA = 100.0  # kg/m^2: e.g. 170 kg, C_D 2.2 (free molecular), 0.77 m^2 (1 m diameter)
DEFAULT_MAX_DAYS = 30.0

__all__ = ["Trajectory", "specific_energy", "propagate", "lifetime_estimate", "H_TOP", "DEFAULT_BETA",
           "DEFAULT_MAX_DAYS"]


@dataclass
class Trajectory:
    """The flight: ``t`` [s] since the start of the propagation, ``r``/``v`` (k, 3) in Q [m, m/s],
    ``h`` [m] geodetic, ``lat``/``lon`` [deg] (Earth-fixed, frozen precession), and the events."""

    t: np.ndarray
    r: np.ndarray
    v: np.ndarray
    h: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    t_entry: float | None
    y_entry: np.ndarray | None
    t_ground: float | None
    y_ground: np.ndarray | None
    n_rhs: int
    wall_time: float
    status: str


def specific_energy(r, v, j2: bool = False, mu: float = MU_EARTH) -> np.ndarray:
    """Specific mechanical energy [J/kg] in Q (rows of ``r``, ``v``): kinetic + point-mass (+ J2)
    potential; conserved without drag."""
    r, v = np.atleast_2d(r), np.atleast_2d(v)
    return 0.5 * np.einsum("ij,ij->i", v, v) + potential(r, j2, mu)


def propagate(r0, v0, *, tau0: float = 0.0, atmosphere=None, beta: float = DEFAULT_BETA, j2: bool = True,
              t_max: float = DEFAULT_MAX_DAYS * 86400.0, h_entry: float = H_ENTRY, h_ground: float = 0.0,
              rtol: float = 1e-10, atol_r: float = 1e-4, atol_v: float = 1e-7, method: str = "DOP853",
              rtol_entry: float = 1e-8, atol_r_entry: float = 1e-3, atol_v_entry: float = 1e-5,
              mu: float = MU_EARTH) -> Trajectory:
    """Fly a point mass from ``r0``, ``v0`` (Q frame, [m], [m/s]) at ``tau0`` s after the epoch for at
    most ``t_max`` [s]: gravity (+ J2), drag through ``atmosphere`` (an object with
    ``density(h, lat_deg, lon_deg, tau)``; None: vacuum) with ballistic coefficient ``beta``
    [kg/m^2], co-rotating with the Earth. Events: first downward crossing of ``h_entry`` and the
    ground ``h_ground`` (terminal); altitudes geodetic WGS84. Two phases: down to the entry interface
    with ``rtol`` / ``atol_r`` [m] / ``atol_v`` [m/s], below it (drag-dominated) with the looser
    ``rtol_entry`` / ``atol_r_entry`` / ``atol_v_entry`` and, if the atmosphere has an attribute
    ``below`` (the ``msis-table``), that atmosphere. A start below ``h_entry`` has no entry event."""
    if not (beta > 0 and math.isfinite(beta)):
        raise EntryError(f"ballistic coefficient beta = {beta!r} kg/m^2 must be a finite number > 0")
    if not (t_max > 0 and math.isfinite(t_max)):
        raise EntryError(f"propagation time {t_max!r} s must be > 0")
    y0 = np.concatenate([np.asarray(r0, float), np.asarray(v0, float)])
    if y0.shape != (6,) or not np.all(np.isfinite(y0)):
        raise EntryError(f"the initial state must be 6 finite numbers, got {y0!r}")
    atm = None if (atmosphere is None or isinstance(atmosphere, NoAtmosphere)) else atmosphere
    W = OMEGA_EARTH
    kJ2 = j2_coefficient(mu) if j2 else 0.0
    inv_beta = 0.5 / beta
    counter = [0]
    sqrt, atan2, degrees, gravity = math.sqrt, math.atan2, math.degrees, acceleration

    def make_rhs(atm_):
        dens = atm_.density if atm_ is not None else None
        need_lon = isinstance(atm_, MsisAtmosphere)

        def rhs(t, y):
            counter[0] += 1
            x, yy, z, vx, vy, vz = y
            ax, ay, az, r = gravity(x, yy, z, mu, kJ2)
            if dens is not None and r < WGS84_A + H_TOP:
                lat, h = geodetic_scalar(x, yy, z)
                if h < H_TOP:
                    lon = (degrees(atan2(yy, x) - W * (tau0 + t)) + 180.0) % 360.0 - 180.0 if need_lon else 0.0
                    rho = dens(h, degrees(lat), lon, tau0 + t)
                    wx, wy, wz = vx + W * yy, vy - W * x, vz
                    c = -inv_beta * rho * sqrt(wx * wx + wy * wy + wz * wz)
                    ax += c * wx
                    ay += c * wy
                    az += c * wz
            return (vx, vy, vz, ax, ay, az)

        return rhs

    rhs = make_rhs(atm)
    below = getattr(atm, "below", None)
    rhs_entry = make_rhs(below) if below is not None else rhs

    def ev_entry(t, y):
        return geodetic_scalar(y[0], y[1], y[2])[1] - h_entry

    ev_entry.direction = -1.0
    ev_entry.terminal = True

    def ev_ground(t, y):
        return geodetic_scalar(y[0], y[1], y[2])[1] - h_ground

    ev_ground.terminal = True
    ev_ground.direction = -1.0
    w0 = _time.perf_counter()
    ts, ys = [], []
    t_entry = y_entry = t_ground = y_ground = None
    t_start, y_start, message = 0.0, y0, ""
    if geodetic_scalar(*y0[:3])[1] > h_entry:
        # phase 1: orbit down to the entry interface, tight tolerances
        sol = solve_ivp(rhs, (0.0, float(t_max)), y0, method=method, rtol=rtol,
                        atol=np.array([atol_r] * 3 + [atol_v] * 3), events=(ev_entry, ev_ground))
        if sol.status < 0:
            raise EntryError(f"the integration failed: {sol.message}")
        ts.append(sol.t)
        ys.append(sol.y.T)
        message = sol.message
        if len(sol.t_events[0]):
            t_entry, y_entry = float(sol.t_events[0][0]), sol.y_events[0][0]
            t_start, y_start = t_entry, y_entry
        else:
            t_start = None
    if t_start is not None and t_start < t_max:
        # phase 2: below the entry interface the flight is drag-dominated; the atmosphere's own
        # uncertainty (10-20 %) dwarfs the integration error, so the tolerances are relaxed (this
        # also keeps the step size from collapsing on pymsis's float32 density).
        sol = solve_ivp(rhs_entry, (t_start, float(t_max)), y_start, method=method, rtol=rtol_entry,
                        atol=np.array([atol_r_entry] * 3 + [atol_v_entry] * 3), events=(ev_ground,))
        if sol.status < 0:
            raise EntryError(f"the integration failed: {sol.message}")
        ts.append(sol.t[1:] if ts else sol.t)
        ys.append(sol.y.T[1:] if ys else sol.y.T)
        message = sol.message
        if len(sol.t_events[0]):
            t_ground, y_ground = float(sol.t_events[0][0]), sol.y_events[0][0]
    wall = _time.perf_counter() - w0
    T_ = np.concatenate(ts)
    Y = np.concatenate(ys)
    lat, h = geodetic(Y[:, 0], Y[:, 1], Y[:, 2])
    # Earth-fixed longitude (frozen precession/nutation)
    lon = np.degrees(np.arctan2(Y[:, 1], Y[:, 0]) - W * (tau0 + T_))
    lon = (lon + 180.0) % 360.0 - 180.0
    return Trajectory(T_, Y[:, :3], Y[:, 3:], h, np.degrees(lat), lon, t_entry, y_entry, t_ground, y_ground,
                      counter[0], wall, message)


def lifetime_estimate(a: float, ecc: float, beta: float, profile, *, incl: float = DEFAULT_INCL,
                      h_stop: float = H_ENTRY, max_years: float = 25.0, mu: float = MU_EARTH,
                      n_anomaly: int = 128) -> float:
    """Orbit-averaged decay time [s] until the perigee (above the 6371 km sphere) reaches ``h_stop``:
    Gauss's equations for drag along the inertial velocity, ``da/dt = -a^2 rho v^3 / (mu beta)``,
    ``de/dt = -(rho v / beta)(e + cos nu)``, averaged over one revolution (quadrature in the
    eccentric anomaly, weight ``1 - e cos E``) with the altitude-only density ``profile(h)``,
    the altitude taken above the orbit-mean ellipsoid radius ``a_WGS84 (1 - f sin^2(incl) / 2)``
    (6371.6 km at 51.6 deg) and the drag scaled by King-Hele's rotating-atmosphere factor
    ``(1 - r omega_E cos(incl) / v)^2``; J2 is neglected. ``a``, ``ecc`` should be mean elements
    (see :func:`mean_elements`). ``inf`` if not reached in ``max_years``."""
    E = np.linspace(0.0, 2 * math.pi, n_anomaly, endpoint=False)
    cE = np.cos(E)
    R_mean = WGS84_A * (1.0 - WGS84_F * 0.5 * math.sin(incl) ** 2)
    ci = math.cos(incl)

    def rhs(t, s):
        a_, e_ = s[0], min(max(s[1], 0.0), 0.99)
        r = a_ * (1 - e_ * cE)
        v = np.sqrt(mu * (2.0 / r - 1.0 / a_))
        rho = profile(r - R_mean) * (1.0 - r * OMEGA_EARTH * ci / v) ** 2
        w = (1 - e_ * cE)
        cnu = (cE - e_) / w
        da = np.mean(w * (-(a_ * a_) * rho * v ** 3 / (mu * beta)))
        de = np.mean(w * (-(rho * v / beta) * (e_ + cnu)))
        return [da, de]

    if a * (1 - ecc) - R_mean <= h_stop:
        return 0.0

    def ev(t, s):
        return s[0] * (1 - min(max(s[1], 0.0), 0.99)) - R_mean - h_stop

    ev.terminal = True
    sol = solve_ivp(rhs, (0.0, max_years * 365.25 * 86400.0), [a, ecc], method="LSODA", rtol=1e-6,
                    atol=[1e-2, 1e-9], events=ev)
    return float(sol.t_events[0][0]) if len(sol.t_events[0]) else math.inf
