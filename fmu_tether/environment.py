"""The plant's low-orbit environment, set up once at initialisation from the ``orbit`` package
(the same Earth as the entry: constants, frames, atmosphere models): the Earth's axis in frame
N, J2, and the density table the kernel interpolates (:func:`fmu_tether.dynamics.density`).

Frame N (X through the station at t = 0, Z its orbit normal) is placed in the GCRS by
``incl_orbit``, ``raan_orbit``, ``u0_orbit`` and in the Earth's frame at the ``epoch`` as the
entry does (``orbit.frames.EarthFrame``: N -> GCRS -> frozen ITRS of the epoch, Q); the Earth's
rotation axis in N is the third row of that rotation. J2 and the altitude-only density tables
are axisymmetric, so the Earth's rotation angle does not enter; the atmosphere co-rotates at
``OMEGA_EARTH`` about the axis.

Density table: rho at 1 km nodes from 0 to 1000 km geodetic altitude, log-linear between
them (the kernel: ``rho_i exp(w d_i)`` with the exp as a polynomial, :func:`kernel_table`),
continued above with the top layer's slope. ``exponential``: the entry's
piecewise-exponential table (its band edges are whole kilometres, so the nodes reproduce it
except within the 1 km below an edge, where the table itself jumps by < 0.2 %). ``msis``: the
entry's ``msis-table`` (NRLMSIS 2.1 via pymsis with F107, F107a, Ap given: never downloads;
the mean over 96 points along one revolution of the initial orbit at the epoch) on the same
nodes. ``density_scale`` multiplies in the kernel.
"""
from __future__ import annotations

import functools
import math

import numpy as np

from orbit.constants import J2_EARTH, MU_EARTH, OMEGA_EARTH, R_EARTH, WGS84_A, WGS84_B, WGS84_E2

from . import layout as L

GRAVITY_CODES = {"kepler": 0.0, "j2": 1.0}
#: density table nodes [m]
TABLE_H0, TABLE_DH, TABLE_N = 0.0, 1000.0, 1001


def active(values: dict) -> bool:
    """True if the plant needs the Earth's placement (J2 or an atmosphere)."""
    return values.get("gravity", "kepler") != "kepler" or values.get("atmosphere", "none") != "none"


@functools.lru_cache(maxsize=16)
def _earth_frame(epoch: str, incl: float, raan: float, u0: float):
    from orbit.frames import EarthFrame

    return EarthFrame(epoch, incl, raan, u0)


def earth_frame(values: dict):
    """The entry's ``EarthFrame`` of the placement parameters (cached)."""
    return _earth_frame(values["epoch"], float(values["incl_orbit"]), float(values["raan_orbit"]),
                        float(values["u0_orbit"]))


def earth_axis(values: dict) -> np.ndarray:
    """The Earth's rotation axis (unit vector) in frame N."""
    k = np.asarray(earth_frame(values).R_NQ)[2, :]
    return k / np.linalg.norm(k)


def station_orbit(values: dict) -> tuple[float, float, float, float]:
    """(radius [m], radial velocity [m/s], transverse velocity [m/s], orbital frame rate
    [rad/s]) of the station's Kepler orbit at t = 0: perigee radius ``R_EARTH + h_orbit``,
    eccentricity ``e_orbit``, true anomaly ``nu0_orbit``."""
    e, nu = float(values.get("e_orbit", 0.0)), float(values.get("nu0_orbit", 0.0))
    r_p = R_EARTH + values["h_orbit"]
    p = r_p * (1.0 + e)  # semi-latus rectum
    r = p / (1.0 + e * math.cos(nu))
    s = math.sqrt(MU_EARTH / p)
    v_r, v_t = s * e * math.sin(nu), s * (1.0 + e * math.cos(nu))
    return r, v_r, v_t, v_t / r


def exponential_table() -> np.ndarray:
    """ln(rho [kg/m^3]) of the entry's exponential atmosphere at the table nodes."""
    from orbit.atmosphere import ExponentialAtmosphere

    atm = ExponentialAtmosphere(1.0)
    h = TABLE_H0 + TABLE_DH * np.arange(TABLE_N)
    return np.log([atm.density(float(x)) for x in h])


def msis_table(values: dict) -> np.ndarray:
    """ln(rho [kg/m^3]) of the entry's ``msis-table`` for this orbit at the table nodes.
    Raises :class:`fmu_tether.params.ParameterError` (naming ``atmosphere`` and pymsis) if
    pymsis is missing or fails."""
    from .params import ParameterError

    try:
        import pymsis  # noqa: F401
    except ImportError as exc:
        raise ParameterError("atmosphere", "msis", f"needs the Python package pymsis (pip install pymsis): {exc}") from None
    from orbit.atmosphere import MsisAtmosphere, msis_track_table

    earth = earth_frame(values)
    r, v_r, v_t, _ = station_orbit(values)
    R = np.asarray(earth.R_NQ)
    try:
        msis = MsisAtmosphere(earth, values["F107"], values["F107a"], values["Ap"], 1.0)
        table = msis_track_table(msis, R @ np.array([r, 0.0, 0.0]), R @ np.array([v_r, v_t, 0.0]), 0.0)
    except Exception as exc:  # noqa: BLE001 -- pymsis' own failure, named
        raise ParameterError("atmosphere", "msis", f"pymsis failed: {type(exc).__name__}: {exc}") from None
    h = TABLE_H0 + TABLE_DH * np.arange(TABLE_N)
    return np.log(table.profile(h))


#: the largest ln-density step between nodes the kernel's polynomial exp takes (relative error
#: of the density < 4e-7; the exponential table has at most 0.19, at 90 km)
MAX_LN_STEP = 0.25


def kernel_table(ln_rho: np.ndarray) -> np.ndarray:
    """The kernel's density table of ln(rho [kg/m^3]) at the nodes: pairs (rho_i, d_i), d_i =
    ln rho_i+1 - ln rho_i (the last node repeats the top layer's d), flattened
    (:func:`fmu_tether.dynamics._table_density`)."""
    ln_rho = np.asarray(ln_rho, dtype=float)
    d = np.diff(ln_rho)
    d = np.append(d, d[-1])
    if not np.all(np.isfinite(ln_rho)) or np.max(np.abs(d)) > MAX_LN_STEP:
        raise ValueError(f"density table: ln-density steps up to {np.max(np.abs(d)):.3g} between nodes "
                         f"(the kernel takes <= {MAX_LN_STEP})")
    return np.column_stack([np.exp(ln_rho), d]).ravel()


def environment_params(values: dict, p: np.ndarray) -> np.ndarray:
    """The kernel's parameter vector p with the environment filled in (returned extended by the
    density table when an atmosphere is on); with the defaults p is returned unchanged."""
    if not active(values):
        return p
    p = p.copy()
    p[L.P_GRAV] = GRAVITY_CODES[values["gravity"]]
    p[L.P_J2R2] = J2_EARTH * WGS84_A ** 2
    p[L.P_KN:L.P_KN + 3] = earth_axis(values)
    p[L.P_OMEGA_E] = OMEGA_EARTH
    p[L.P_RHO_SCALE] = values["density_scale"]
    p[L.P_CDD_T] = values["Cd_T"] * values["d_T"]
    p[L.P_CDA_S] = values["CdA_S"]
    p[L.P_CDA_P] = values["CdA_P"]
    p[L.P_RB] = WGS84_B
    p[L.P_E2] = WGS84_E2
    atm = values["atmosphere"]
    if atm == "none":
        return p
    table = exponential_table() if atm == "exponential" else msis_table(values)
    p[L.P_ATM] = 1.0
    p[L.P_ATM_H0], p[L.P_ATM_DH], p[L.P_ATM_N] = TABLE_H0, TABLE_DH, float(TABLE_N)
    return np.concatenate([p[:L.N_PARAM], kernel_table(table)])
