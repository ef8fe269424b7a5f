"""Frames of the entry: the plant's frame N placed in the GCRS, the frozen-ITRS integration
frame Q, the Earth-fixed ITRS and WGS84 geodetic coordinates.

Frames.
  N      the plant's ECI frame: origin at the Earth's centre, X through the station's position at
         t = 0, Z along the orbit normal (inertial; docs/model.md).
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

Altitude. Every altitude of the entry (``h``, the entry interface ``H_ENTRY`` = 120 km, the
ground = 0) is the geodetic height above the WGS84 ellipsoid. The plant's ``perigee_alt_P`` /
``apogee_alt_P`` are radii minus the 6371 km sphere: the geodetic height of a point at radius r
is about ``r - 6371 km + (6371 km - R_ellipsoid(lat))``, i.e. 7.1 km *more* than the sphere
altitude over the equator, 6.0 km less at 51.6 deg and 14.2 km less at the poles. Orbit
summaries here (``perigee_alt``, ``apogee_alt``) use the plant's sphere convention.
"""
from __future__ import annotations

import math
import warnings as _warnings

import numpy as np

from .constants import DEFAULT_EPOCH, DEFAULT_INCL, DEFAULT_RAAN, DEFAULT_U0, OMEGA_EARTH, WGS84_A, WGS84_B, WGS84_E2
from .errors import EntryError

__all__ = ["rot1", "rot3", "n_to_gcrs", "parse_epoch", "gcrs_to_itrs_matrix", "EarthFrame", "geodetic",
           "geodetic_scalar"]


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
            _ = t.isot  # formatting raises for a date ERFA cannot place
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
