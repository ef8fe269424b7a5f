"""Entry and landing of the released capsule (issue 11): frames, atmosphere, propagation, report.

Pure library (no CLI): :func:`entry_from_state` flies the capsule from its state at the release
(in the plant's ECI frame N) to the ground and returns an :class:`EntryResult` (an
:class:`EntryReport`, JSON-able via ``to_dict()``, and the trajectory for plots);
:func:`release_from_outputs` takes a recording's plant outputs ``{name: array}`` and its
parameters and finds that state; :func:`plot_entry` draws the ground track and the altitude
profile. Details, conventions and measured accuracies: ``docs/entry.md``.

Frames.
  N      the plant's ECI frame: origin at the Earth's centre, X through the station's position at
         t = 0, Z along the orbit normal (inertial; DESIGN.md).
  GCRS   N is placed by the orbit elements ``incl``, ``raan``, ``u0`` (argument of latitude of the
         station at t = 0) [rad]: ``r_GCRS = R3(-raan) R1(-incl) R3(-u0) r_N`` (:func:`n_to_gcrs`);
         the plant's t = 0 is the ``epoch`` (ISO 8601 UTC).
  Q      the integration frame: the ITRS of the epoch instant, frozen (``r_Q = C0 r_GCRS`` with
         astropy's GCRS -> ITRS rotation ``C0`` at the epoch). Its Z is the Earth's rotation
         axis, so J2 and the co-rotating atmosphere are exact in it; the Earth-fixed frame at
         ``tau`` seconds after the epoch is ``r_ITRS = R3(OMEGA_EARTH tau) r_Q`` (precession,
         nutation and polar motion frozen at the epoch: < 1e-5 rad over days).
  ITRS   the landing point: astropy's GCRS -> ITRS at the landing instant and its WGS84 geodetic
         latitude / longitude (checked in tests against IAU 1976 precession + GMST 1982).

Altitude. Every altitude of this module (``h``, the entry interface ``H_ENTRY`` = 120 km, the
ground = 0) is the geodetic height above the WGS84 ellipsoid. The plant's ``perigee_alt_P`` /
``apogee_alt_P`` are radii minus the 6371 km sphere: the geodetic height of a point at radius r
is about ``r - 6371 km + (6371 km - R_ellipsoid(lat))``, i.e. 7.1 km *more* than the sphere
altitude over the equator, 6.0 km less at 51.6 deg and 14.2 km less at the poles. Orbit
summaries here (``perigee_alt``, ``apogee_alt``) use the plant's sphere convention.

Dynamics. Point-mass gravity (mu as the plant) + optional J2 (default on; off in the plant),
drag ``a = -0.5 rho |v_rel| v_rel / beta`` with ``v_rel = v - omega_E x r`` (the atmosphere
co-rotates) and the ballistic coefficient ``beta = m / (C_D A)`` [kg/m^2] (default
:data:`DEFAULT_BETA`). ``scipy.integrate.solve_ivp`` (DOP853, rtol 1e-10) with events at the
entry interface (first downward crossing of 120 km, not terminal) and the ground (terminal).

Atmosphere (:func:`make_atmosphere`): ``msis`` (pymsis NRLMSIS 2.1 at every evaluation, with
F10.7, F10.7a and Ap given so it never downloads), ``msis-table`` (default: above the entry
interface a log-interpolated table of density vs altitude from pymsis, averaged along one
revolution of the initial orbit at the epoch's conditions; below it pymsis directly) or ``exponential`` (the piecewise-exponential CIRA-72 table of Vallado,
*Fundamentals of Astrodynamics*, Table 8-4; also the fallback, with a warning, if pymsis fails).
"""
from __future__ import annotations

import bisect
import math
import time as _time
import warnings as _warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

MU_EARTH = 3.986004418e14  # m^3/s^2 (as the plant)
R_SPHERE = 6371.0e3  # m, the plant's Earth radius (its perigee/apogee altitudes)
WGS84_A = 6378137.0  # m
WGS84_F = 1.0 / 298.257223563
WGS84_B = WGS84_A * (1.0 - WGS84_F)
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
J2_EARTH = 1.08262668e-3  # with the reference radius WGS84_A
OMEGA_EARTH = 7.292115146706979e-5  # rad/s, Earth rotation rate (the ERA rate, per UT1 second)
H_ENTRY = 120.0e3  # m, entry interface (geodetic)
H_TOP = 1500.0e3  # m, no drag above this geodetic altitude

from fmu_tether.params import STRING_PARAMETERS as _PLANT_STRINGS  # noqa: E402

#: UTC of plant time 0: the plant parameter ``epoch``'s default (one source of truth,
#: :data:`fmu_tether.params.STRING_PARAMETERS`); inside astropy's bundled IERS tables
DEFAULT_EPOCH = _PLANT_STRINGS["epoch"][0]
from fmu_tether.params import PARAMETERS as _PLANT_PARAMS  # noqa: E402

DEFAULT_INCL = _PLANT_PARAMS["incl_orbit"][0]  # rad (the ISS's 51.6 deg), the plant parameter's default
DEFAULT_RAAN = _PLANT_PARAMS["raan_orbit"][0]  # rad
DEFAULT_U0 = _PLANT_PARAMS["u0_orbit"][0]  # rad
DEFAULT_BETA = 100.0  # kg/m^2: e.g. 170 kg, C_D 2.2 (free molecular), 0.77 m^2 (1 m diameter)
DEFAULT_F107 = 150.0  # sfu: moderate solar activity
DEFAULT_F107A = 150.0  # sfu
DEFAULT_AP = 15.0  # moderate geomagnetic activity
DEFAULT_MAX_DAYS = 30.0
ATMOSPHERES = ("msis-table", "msis", "exponential", "none")

__all__ = [
    "EntryError", "EarthFrame", "n_to_gcrs", "rot1", "rot3", "geodetic", "geodetic_scalar",
    "ExponentialAtmosphere", "MsisAtmosphere", "TableAtmosphere", "NoAtmosphere", "make_atmosphere",
    "propagate", "Trajectory", "orbit_summary", "lifetime_estimate", "mean_elements", "EntryInterface", "Landing",
    "EntryReport", "EntryResult", "entry_from_state", "ReleaseCase", "release_from_outputs",
    "format_report", "plot_entry", "entry_figures", "entry_case", "read_release_recording", "parse_state",
]


class EntryError(ValueError):
    """Input the entry analysis cannot use; the message is one line for the user."""


# ---------------------------------------------------------------------------- frames
def rot1(a: float) -> np.ndarray:
    """Passive rotation about X by ``a`` [rad] (the coordinates of a frame turned by +a)."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]])


def rot3(a: float) -> np.ndarray:
    """Passive rotation about Z by ``a`` [rad]."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def n_to_gcrs(incl: float = DEFAULT_INCL, raan: float = DEFAULT_RAAN, u0: float = DEFAULT_U0) -> np.ndarray:
    """The matrix ``R = R3(-raan) R1(-incl) R3(-u0)``: ``r_GCRS = R @ r_N`` for the orbit placement
    (inclination, right ascension of the ascending node, argument of latitude of the station at
    t = 0; all rad)."""
    for name, v in (("incl_orbit", incl), ("raan_orbit", raan), ("u0_orbit", u0)):
        if not math.isfinite(v):
            raise EntryError(f"{name} = {v!r} is not a finite angle [rad]")
    return rot3(-raan) @ rot1(-incl) @ rot3(-u0)


def _iers_offline():
    from astropy.utils import iers

    iers.conf.auto_download = False
    iers.conf.auto_max_age = None


def parse_epoch(epoch):
    """An astropy ``Time`` (UTC) from an ISO 8601 string; :class:`EntryError` naming it if not."""
    _iers_offline()
    from astropy.time import Time

    s = str(epoch).strip().rstrip("Z").replace(" ", "T")
    try:
        with _warnings.catch_warnings():
            _warnings.simplefilter("ignore")  # ERFA's "dubious year" beyond the leap-second table
            t = Time(s, format="isot", scale="utc")
            t.isot
    except (ValueError, TypeError):
        raise EntryError(f"epoch {epoch!r} is not an ISO 8601 UTC time (e.g. {DEFAULT_EPOCH})") from None
    return t


def gcrs_to_itrs_matrix(t) -> np.ndarray:
    """astropy's GCRS -> ITRS rotation at the instant ``t`` (astropy Time) as a 3x3 matrix."""
    _iers_offline()
    import astropy.units as u
    from astropy.coordinates import GCRS, ITRS, CartesianRepresentation

    with _warnings.catch_warnings():
        _warnings.simplefilter("ignore")
        e = np.eye(3) * 1.0e7
        g = GCRS(CartesianRepresentation(e[0], e[1], e[2], unit=u.m), obstime=t)
        it = g.transform_to(ITRS(obstime=t)).cartesian.xyz.to_value(u.m)
    return it / 1.0e7  # column j = image of e_j


class EarthFrame:
    """The epoch, the N -> GCRS placement and the frozen-ITRS integration frame Q (module doc)."""

    def __init__(self, epoch=DEFAULT_EPOCH, incl=DEFAULT_INCL, raan=DEFAULT_RAAN, u0=DEFAULT_U0):
        with _warnings.catch_warnings():
            _warnings.simplefilter("ignore")  # ERFA's "dubious year" beyond the leap-second table
            self._init(epoch, incl, raan, u0)

    def _init(self, epoch, incl, raan, u0):
        self.epoch = parse_epoch(epoch)
        self.epoch_iso = self.epoch.isot
        self.incl, self.raan, self.u0 = float(incl), float(raan), float(u0)
        self.R_NG = n_to_gcrs(self.incl, self.raan, self.u0)
        self.C0 = gcrs_to_itrs_matrix(self.epoch)
        self.R_NQ = self.C0 @ self.R_NG
        self.notes = []
        from astropy.utils import iers

        mjd = iers.earth_orientation_table.get()["MJD"]
        lo, hi = float(mjd[0].value), float(mjd[-1].value)
        if not (lo <= self.epoch.mjd <= hi):
            self.notes.append(f"epoch {self.epoch_iso} is outside astropy's bundled IERS table (MJD {lo:.0f}-{hi:.0f}): "
                              "UT1-UTC and polar motion are extrapolated (0.004 deg in longitude per second of UT1-UTC)")

    def utc(self, tau: float) -> str:
        """ISO 8601 UTC of ``tau`` seconds after the epoch."""
        from astropy.time import TimeDelta

        with _warnings.catch_warnings():
            _warnings.simplefilter("ignore")  # ERFA's "dubious year" beyond the leap-second table
            return (self.epoch + TimeDelta(float(tau), format="sec")).isot + "Z"

    def datetime64(self, tau):
        return np.datetime64(self.epoch.isot, "us") + (np.asarray(tau) * 1e6).astype("timedelta64[us]")

    def q_to_itrs(self, r_q: np.ndarray, tau) -> np.ndarray:
        """Earth-fixed coordinates (frozen precession/nutation) of Q positions at ``tau`` [s] after
        the epoch; ``r_q`` (k, 3), ``tau`` (k,)."""
        r_q = np.atleast_2d(r_q)
        a = OMEGA_EARTH * np.asarray(tau, dtype=float) * np.ones(len(r_q))
        c, s = np.cos(a), np.sin(a)
        return np.column_stack([c * r_q[:, 0] + s * r_q[:, 1], -s * r_q[:, 0] + c * r_q[:, 1], r_q[:, 2]])

    def geodetic_astropy(self, r_q: np.ndarray, tau: float) -> tuple[float, float, float]:
        """(lat [deg], lon [deg], h [m]) of a Q position at ``tau`` by astropy's GCRS -> ITRS at that
        instant and its WGS84 geodetic conversion."""
        import astropy.units as u
        from astropy.coordinates import GCRS, ITRS, CartesianRepresentation
        from astropy.time import TimeDelta

        r_g = self.C0.T @ np.asarray(r_q, dtype=float)
        with _warnings.catch_warnings():
            _warnings.simplefilter("ignore")
            t = self.epoch + TimeDelta(float(tau), format="sec")
            g = GCRS(CartesianRepresentation(*r_g, unit=u.m), obstime=t)
            loc = g.transform_to(ITRS(obstime=t)).earth_location.to_geodetic("WGS84")
        return float(loc.lat.to_value(u.deg)), float(loc.lon.to_value(u.deg)), float(loc.height.to_value(u.m))


def geodetic(x, y, z):
    """WGS84 geodetic (latitude [rad], height [m]) of Earth-centred positions (arrays), closed form
    (Heikkinen 1982). Longitude is ``atan2(y, x)`` in the Earth-fixed frame."""
    x, y, z = (np.asarray(v, dtype=float) for v in (x, y, z))
    a, b, e2 = WGS84_A, WGS84_B, WGS84_E2
    ep2 = (a * a - b * b) / (b * b)
    p = np.hypot(x, y)
    F = 54.0 * b * b * z * z
    G = p * p + (1.0 - e2) * z * z - e2 * (a * a - b * b)
    c = e2 * e2 * F * p * p / (G ** 3)
    s = np.cbrt(1.0 + c + np.sqrt(c * c + 2.0 * c))
    k = s + 1.0 + 1.0 / s
    P = F / (3.0 * k * k * G * G)
    Q = np.sqrt(1.0 + 2.0 * e2 * e2 * P)
    r0 = -P * e2 * p / (1.0 + Q) + np.sqrt(np.maximum(
        0.5 * a * a * (1.0 + 1.0 / Q) - P * (1.0 - e2) * z * z / (Q * (1.0 + Q)) - 0.5 * P * p * p, 0.0))
    U = np.sqrt((p - e2 * r0) ** 2 + z * z)
    V = np.sqrt((p - e2 * r0) ** 2 + (1.0 - e2) * z * z)
    z0 = b * b * z / (a * V)
    h = U * (1.0 - b * b / (a * V))
    lat = np.arctan2(z + ep2 * z0, p)
    return lat, h


_EP2 = (WGS84_A ** 2 - WGS84_B ** 2) / WGS84_B ** 2


def geodetic_scalar(x: float, y: float, z: float) -> tuple[float, float]:
    """:func:`geodetic` for one point with ``math`` (the integrator's hot path)."""
    a, b, e2 = WGS84_A, WGS84_B, WGS84_E2
    p = math.hypot(x, y)
    F = 54.0 * b * b * z * z
    G = p * p + (1.0 - e2) * z * z - e2 * (a * a - b * b)
    c = e2 * e2 * F * p * p / (G * G * G)
    s = (1.0 + c + math.sqrt(c * c + 2.0 * c)) ** (1.0 / 3.0)
    k = s + 1.0 + 1.0 / s
    P = F / (3.0 * k * k * G * G)
    Q = math.sqrt(1.0 + 2.0 * e2 * e2 * P)
    r0 = -P * e2 * p / (1.0 + Q) + math.sqrt(max(
        0.5 * a * a * (1.0 + 1.0 / Q) - P * (1.0 - e2) * z * z / (Q * (1.0 + Q)) - 0.5 * P * p * p, 0.0))
    d = p - e2 * r0
    U = math.sqrt(d * d + z * z)
    V = math.sqrt(d * d + (1.0 - e2) * z * z)
    z0 = b * b * z / (a * V)
    return math.atan2(z + _EP2 * z0, p), U * (1.0 - b * b / (a * V))


# ---------------------------------------------------------------------------- atmosphere
#: Vallado, Fundamentals of Astrodynamics, Table 8-4 (CIRA-72): base altitude [km], density
#: [kg/m^3], scale height [km]
_EXP_TABLE = (
    (0, 1.225, 7.249), (25, 3.899e-2, 6.349), (30, 1.774e-2, 6.682), (40, 3.972e-3, 7.554),
    (50, 1.057e-3, 8.382), (60, 3.206e-4, 7.714), (70, 8.770e-5, 6.549), (80, 1.905e-5, 5.799),
    (90, 3.396e-6, 5.382), (100, 5.297e-7, 5.877), (110, 9.661e-8, 7.263), (120, 2.438e-8, 9.473),
    (130, 8.484e-9, 12.636), (140, 3.845e-9, 16.149), (150, 2.070e-9, 22.523), (180, 5.464e-10, 29.740),
    (200, 2.789e-10, 37.105), (250, 7.248e-11, 45.546), (300, 2.418e-11, 53.628), (350, 9.518e-12, 53.298),
    (400, 3.725e-12, 58.515), (450, 1.585e-12, 60.828), (500, 6.967e-13, 63.822), (600, 1.454e-13, 71.835),
    (700, 3.614e-14, 88.667), (800, 1.170e-14, 124.64), (900, 5.245e-15, 181.05), (1000, 3.019e-15, 268.00),
)


class NoAtmosphere:
    """Vacuum (for checks)."""

    name = "none"

    def density(self, h, lat, lon, tau):
        return 0.0

    def profile(self, h):
        return np.zeros_like(np.asarray(h, dtype=float))


class ExponentialAtmosphere:
    """Piecewise-exponential static atmosphere (Vallado Table 8-4, CIRA-72), times ``scale``;
    depends on the geodetic altitude only. ``density(h [m], lat, lon, tau) -> kg/m^3``."""

    name = "exponential"

    def __init__(self, scale: float = 1.0):
        self.scale = float(scale)
        self._h0 = [r[0] * 1e3 for r in _EXP_TABLE]

    def density(self, h, lat=0.0, lon=0.0, tau=0.0):
        i = max(0, bisect.bisect_right(self._h0, h) - 1)
        h0, rho0, H = _EXP_TABLE[i]
        return self.scale * rho0 * math.exp(-(h - h0 * 1e3) / (H * 1e3))

    def profile(self, h):
        return np.array([self.density(float(v)) for v in np.ravel(h)]).reshape(np.shape(h))


class MsisAtmosphere:
    """NRLMSIS 2.1 by ``pymsis`` at every call (geodetic lat/lon [deg], altitude [m], the instant
    ``tau`` s after the epoch), with F10.7 / F10.7a / Ap given explicitly (never downloads).
    Total mass density [kg/m^3] times ``scale``."""

    name = "msis"

    def __init__(self, earth: EarthFrame, f107=DEFAULT_F107, f107a=DEFAULT_F107A, ap=DEFAULT_AP, scale=1.0):
        import pymsis  # noqa: F401 (fails here, not in the integrator)

        self._pymsis = pymsis
        self.earth, self.scale = earth, float(scale)
        self.f107, self.f107a, self.ap = float(f107), float(f107a), float(ap)
        self._d0 = np.datetime64(earth.epoch.isot, "us")
        self.calls = 0
        rho = self.density_many(np.array([200e3]), np.zeros(1), np.zeros(1), np.zeros(1))
        if not (np.all(np.isfinite(rho)) and rho[0] > 0):
            raise RuntimeError(f"pymsis returned {rho[0]!r} at 200 km")

    def density_many(self, h, lat, lon, tau):
        n = len(h)
        dates = self._d0 + (np.asarray(tau) * 1e6).astype("timedelta64[us]")
        out = self._pymsis.calculate(dates, np.asarray(lon, float), np.asarray(lat, float),
                                     np.clip(np.asarray(h, float), 0.0, 1.0e7) / 1e3,
                                     np.full(n, self.f107), np.full(n, self.f107a), np.full((n, 7), self.ap),
                                     version=2.1)
        self.calls += n
        return self.scale * np.asarray(out[..., 0], dtype=float).reshape(n)

    def density(self, h, lat, lon, tau):
        return float(self.density_many([h], [lat], [lon], [tau])[0])

    #: set by make_atmosphere: the along-track table, for the orbit-averaged lifetime estimate
    table = None

    def profile(self, h):
        return self.table.profile(h) if self.table is not None else ExponentialAtmosphere(self.scale).profile(h)


class TableAtmosphere:
    """Density vs geodetic altitude, log-linearly interpolated (``heights`` [m], ``rho`` [kg/m^3]);
    above the table: exponential with the top layer's scale height."""

    name = "msis-table"

    def __init__(self, heights, rho, source: str = ""):
        self.h = np.asarray(heights, dtype=float)
        self.logrho = np.log(np.asarray(rho, dtype=float))
        self.source = source
        self.below = None  # the atmosphere below the entry interface (msis-table: direct NRLMSIS)
        self._hl, self._ll = self.h.tolist(), self.logrho.tolist()
        self._top_slope = (self._ll[-1] - self._ll[-2]) / (self._hl[-1] - self._hl[-2])

    def density(self, h, lat=0.0, lon=0.0, tau=0.0):
        hl = self._hl
        if h >= hl[-1]:
            return math.exp(self._ll[-1] + self._top_slope * (h - hl[-1]))
        if h <= hl[0]:
            return math.exp(self._ll[0])
        i = bisect.bisect_right(hl, h) - 1
        w = (h - hl[i]) / (hl[i + 1] - hl[i])
        return math.exp(self._ll[i] + w * (self._ll[i + 1] - self._ll[i]))

    def profile(self, h):
        return np.array([self.density(float(v)) for v in np.ravel(h)]).reshape(np.shape(h))


#: altitude grid of the MSIS table [m]: 1 km to 200 km, 5 km to 1000 km
TABLE_HEIGHTS = np.concatenate([np.arange(0.0, 200.0, 1.0), np.arange(200.0, 1000.1, 5.0)]) * 1e3


def msis_track_table(msis: MsisAtmosphere, r_q0, v_q0, tau0: float, n_track: int = 96,
                     heights=TABLE_HEIGHTS) -> TableAtmosphere:
    """The ``msis-table`` atmosphere: at every height of ``heights``, the mean NRLMSIS density over
    ``n_track`` points equally spaced in time along one two-body revolution of the initial orbit
    (their geodetic latitude, longitude and instant: the latitudes and local solar times the orbit
    samples), evaluated in one vectorised pymsis call."""
    r0, v0 = np.asarray(r_q0, float), np.asarray(v_q0, float)
    el = orbit_summary(r0, v0)
    T = el["period"] if math.isfinite(el["period"]) else 5400.0
    ts = np.linspace(0.0, T, n_track, endpoint=False)
    pos = np.array([_kepler_position(r0, v0, t) for t in ts])
    itrs = msis.earth.q_to_itrs(pos, tau0 + ts)
    lat, _ = geodetic(itrs[:, 0], itrs[:, 1], itrs[:, 2])
    lat, lon = np.degrees(lat), np.degrees(np.arctan2(itrs[:, 1], itrs[:, 0]))
    H = np.repeat(np.asarray(heights, float), n_track)
    rho = msis.density_many(H, np.tile(lat, len(heights)), np.tile(lon, len(heights)),
                            np.tile(tau0 + ts, len(heights))).reshape(len(heights), n_track)
    return TableAtmosphere(heights, rho.mean(axis=1), source=f"NRLMSIS 2.1 mean over {n_track} track points")


def make_atmosphere(kind: str, earth: EarthFrame | None = None, *, r_q0=None, v_q0=None, tau0: float = 0.0,
                    f107=DEFAULT_F107, f107a=DEFAULT_F107A, ap=DEFAULT_AP, scale: float = 1.0,
                    warnings: list | None = None):
    """An atmosphere by name (:data:`ATMOSPHERES`). ``msis`` / ``msis-table`` fall back to
    ``exponential`` with a warning (appended to ``warnings`` and issued) if pymsis fails."""
    if kind not in ATMOSPHERES:
        raise EntryError(f"atmosphere {kind!r} is not one of {', '.join(ATMOSPHERES)}")
    for name, v in (("f107", f107), ("f107a", f107a), ("ap", ap), ("density scale", scale)):
        if not (math.isfinite(v) and v >= 0):
            raise EntryError(f"{name} = {v!r} must be a finite number >= 0")
    if kind == "none":
        return NoAtmosphere()
    if kind == "exponential":
        return ExponentialAtmosphere(scale)
    if kind == "msis-table" and (r_q0 is None or v_q0 is None):
        raise EntryError("the msis-table atmosphere needs the initial state (r_q0, v_q0) for its track")
    try:
        msis = MsisAtmosphere(earth, f107, f107a, ap, scale)
        table = msis_track_table(msis, r_q0, v_q0, tau0) if r_q0 is not None and v_q0 is not None else None
    except Exception as e:  # noqa: BLE001 -- any failure of pymsis means: fall back
        msg = f"pymsis failed ({type(e).__name__}: {e}); using the exponential atmosphere"
        _warnings.warn(msg, RuntimeWarning, stacklevel=2)
        if warnings is not None:
            warnings.append(msg)
        return ExponentialAtmosphere(scale)
    msis.table = table  # None: the lifetime estimate uses the exponential profile
    if kind == "msis":
        return msis
    table.below = msis
    return table


# ---------------------------------------------------------------------------- two-body helpers
def orbit_summary(r, v, mu: float = MU_EARTH) -> dict:
    """Osculating two-body orbit of a state (any inertial frame): ``a`` [m], ``ecc``,
    ``perigee_alt`` / ``apogee_alt`` [m] above the 6371 km sphere (the plant's convention),
    ``period`` [s] (inf if unbound), ``energy`` [J/kg]."""
    r, v = np.asarray(r, float), np.asarray(v, float)
    rn, vn = float(np.linalg.norm(r)), float(np.linalg.norm(v))
    eps = 0.5 * vn * vn - mu / rn
    h = np.cross(r, v)
    evec = np.cross(v, h) / mu - r / rn
    e = float(np.linalg.norm(evec))
    if eps < 0:
        a = -mu / (2 * eps)
        return {"a": a, "ecc": e, "perigee_alt": a * (1 - e) - R_SPHERE, "apogee_alt": a * (1 + e) - R_SPHERE,
                "period": 2 * math.pi * math.sqrt(a ** 3 / mu), "energy": eps}
    p = float(h @ h) / mu
    return {"a": math.inf, "ecc": e, "perigee_alt": p / (1 + e) - R_SPHERE, "apogee_alt": math.inf,
            "period": math.inf, "energy": eps}


def _kepler_position(r0, v0, t, mu: float = MU_EARTH):
    """Two-body position [m] after ``t`` [s] of an elliptic state (Kepler's equation by Newton,
    then the f and g functions); used to sample the track of the ``msis-table``."""
    r0, v0 = np.asarray(r0, float), np.asarray(v0, float)
    rn = float(np.linalg.norm(r0))
    a = 1.0 / (2.0 / rn - float(v0 @ v0) / mu)
    n = math.sqrt(mu / a ** 3)
    ec, es = 1.0 - rn / a, float(r0 @ v0) / math.sqrt(mu * a)
    e, E0 = math.hypot(ec, es), math.atan2(es, ec)
    M = E0 - e * math.sin(E0) + n * t
    E = M
    for _ in range(50):
        dE_ = (E - e * math.sin(E) - M) / (1.0 - e * math.cos(E))
        E -= dE_
        if abs(dE_) < 1e-14:
            break
    dE = E - E0
    f = 1.0 - a / rn * (1.0 - math.cos(dE))
    g = t - (dE - math.sin(dE)) / n
    return f * r0 + g * v0


# ---------------------------------------------------------------------------- propagation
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
    rn = np.linalg.norm(r, axis=1)
    U = -mu / rn
    if j2:
        sin2 = (r[:, 2] / rn) ** 2
        U = U + mu * J2_EARTH * WGS84_A ** 2 / rn ** 3 * 0.5 * (3 * sin2 - 1)
    return 0.5 * np.einsum("ij,ij->i", v, v) + U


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
    kJ2 = 1.5 * J2_EARTH * mu * WGS84_A ** 2 if j2 else 0.0
    inv_beta = 0.5 / beta
    counter = [0]
    sqrt, atan2, degrees = math.sqrt, math.atan2, math.degrees

    def make_rhs(atm_):
        dens = atm_.density if atm_ is not None else None
        need_lon = isinstance(atm_, MsisAtmosphere)

        def rhs(t, y):
            counter[0] += 1
            x, yy, z, vx, vy, vz = y
            r2 = x * x + yy * yy + z * z
            r = sqrt(r2)
            k = -mu / (r2 * r)
            ax, ay, az = k * x, k * yy, k * z
            if kJ2:
                f = -kJ2 / (r2 * r2 * r)
                q = 5.0 * z * z / r2
                ax += f * x * (1.0 - q)
                ay += f * yy * (1.0 - q)
                az += f * z * (3.0 - q)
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


def mean_elements(t, r, v, mu: float = MU_EARTH) -> tuple[float, float, float]:
    """Mean ``(a [m], ecc, incl [rad])`` over the last revolution of a trajectory (time-weighted
    average of the osculating values: J2's short-period terms, several km in the osculating
    perigee, average out)."""
    t, r, v = np.asarray(t, float), np.atleast_2d(r), np.atleast_2d(v)
    T = orbit_summary(r[-1], v[-1], mu)["period"]
    m = t >= t[-1] - (T if math.isfinite(T) else 0.0)
    if m.sum() < 4:
        el = orbit_summary(r[-1], v[-1], mu)
        hv = np.cross(r[-1], v[-1])
        return el["a"], el["ecc"], math.acos(hv[2] / np.linalg.norm(hv))
    rr, vv, tt = r[m], v[m], t[m]
    rn = np.linalg.norm(rr, axis=1)
    a = 1.0 / (2.0 / rn - np.einsum("ij,ij->i", vv, vv) / mu)
    hv = np.cross(rr, vv)
    ev = np.cross(vv, hv) / mu - rr / rn[:, None]
    e = np.linalg.norm(ev, axis=1)
    inc = np.arccos(hv[:, 2] / np.linalg.norm(hv, axis=1))
    w = np.gradient(tt)
    return float(np.sum(w * a) / w.sum()), float(np.sum(w * e) / w.sum()), float(np.sum(w * inc) / w.sum())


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
        final.update(mean_a=am, mean_ecc=em, mean_incl=im, mean_perigee_alt=am * (1 - em) - R_SPHERE,
                     mean_apogee_alt=am * (1 + em) - R_SPHERE)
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


def read_release_recording(path) -> tuple[dict, dict]:
    """(plant outputs ``{name: array}``, plant parameters) of a recording, via the project's reader
    (the placement ``incl_orbit``, ``raan_orbit``, ``u0_orbit``, ``epoch`` from its metadata where the
    parameters lack them); :class:`EntryError` naming the file otherwise."""
    import json

    from msgs_conv.reader import RecordingError, read_recording

    p = Path(path)
    if not p.is_file():
        raise EntryError(f"{p}: no such file")
    try:
        rec = read_recording(p)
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
               beta: float = DEFAULT_BETA, atmosphere: str = "msis-table", f107: float = DEFAULT_F107,
               f107a: float = DEFAULT_F107A, ap: float = DEFAULT_AP, density_scale: float = 1.0,
               j2: bool = True, max_days: float = DEFAULT_MAX_DAYS) -> EntryResult:
    """What ``tether entry`` computes: the capsule's entry and landing from a ``recording`` (the
    first sample with ``released`` true, the placement from its parameters) or from ``state``
    (x, y, z, vx, vy, vz in N [m, m/s] at plant time ``t_state`` [s]). ``incl``, ``raan``, ``u0``
    [deg] and ``epoch`` (ISO 8601 UTC) override the placement; the flight options are those of
    :func:`entry_from_state`. :class:`EntryError` with the command's one-line message on bad input;
    the report's ``warnings`` name the placement defaults used."""
    if (recording is None) == (state is None):
        raise EntryError("give either a recording REC.mcap or --state x,y,z,vx,vy,vz")
    if atmosphere not in ATMOSPHERES:
        raise EntryError(f"atmosphere must be one of {', '.join(ATMOSPHERES)}, not {atmosphere!r}")
    warns: list[str] = []
    place = {"incl": DEFAULT_INCL, "raan": DEFAULT_RAAN, "u0": DEFAULT_U0, "epoch": DEFAULT_EPOCH}
    if recording is not None:
        outputs, params = read_release_recording(recording)
        case = release_from_outputs(outputs, params)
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
    return entry_from_state(r, v, t_release=t_rel, t_state=t_st, incl=place["incl"], raan=place["raan"],
                            u0=place["u0"], epoch=place["epoch"], beta=beta, atmosphere=atmosphere,
                            f107=f107, f107a=f107a, ap=ap, density_scale=density_scale, j2=j2,
                            max_days=max_days, warnings=warns)
