"""The atmosphere models of the entry: density [kg/m^3] at a geodetic altitude, place and instant.

Atmosphere (:func:`make_atmosphere`): ``msis`` (pymsis NRLMSIS 2.1 at every evaluation, with
F10.7, F10.7a and Ap given so it never downloads), ``msis-table`` (default: above the entry
interface a log-interpolated table of density vs altitude from pymsis, averaged along one
revolution of the initial orbit at the epoch's conditions; below it pymsis directly) or ``exponential`` (the piecewise-exponential CIRA-72 table of Vallado,
*Fundamentals of Astrodynamics*, Table 8-4; also the fallback, with a warning, if pymsis fails).
"""
from __future__ import annotations

import bisect
import datetime as _dt
import math
import warnings as _warnings

import numpy as np

from .frames import EarthFrame, geodetic
from .errors import EntryError
from .twobody import kepler_position, orbit_summary

DEFAULT_F107 = 150.0  # sfu: moderate solar activity
DEFAULT_F107A = 150.0  # sfu
DEFAULT_AP = 15.0  # moderate geomagnetic activity
ATMOSPHERES = ("msis-table", "msis", "exponential", "none")

__all__ = ["NoAtmosphere", "ExponentialAtmosphere", "MsisAtmosphere", "TableAtmosphere", "TABLE_HEIGHTS",
           "msis_track_table", "make_atmosphere", "ATMOSPHERES", "DEFAULT_F107", "DEFAULT_F107A", "DEFAULT_AP"]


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
        self._fast = _FastMsis.make(self)

    def _density_calculate(self, h, lat, lon, tau):
        return float(self.density_many([h], [lat], [lon], [tau])[0])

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
        """One point (what the entry's integrator asks at every evaluation below the interface):
        NRLMSIS's own routine called with the inputs ``pymsis.calculate`` would build
        (:class:`_FastMsis`, ~4x cheaper per call), else ``calculate`` itself."""
        if self._fast is not None:
            self.calls += 1
            return self._fast(h, lat, lon, tau)
        return self._density_calculate(h, lat, lon, tau)

    #: set by make_atmosphere: the along-track table, for the orbit-averaged lifetime estimate
    table = None

    def profile(self, h):
        return self.table.profile(h) if self.table is not None else ExponentialAtmosphere(self.scale).profile(h)


class _FastMsis:
    """A single-point NRLMSIS 2.1 evaluation without ``pymsis.calculate``'s per-call set-up
    (numpy datetime conversions, input broadcasting): the model's routine ``msis21f.pymsiscalc``
    called with the same inputs ``calculate`` builds (``pymsis.msis.create_input``: integer day of
    the year, whole seconds of the day, lon, lat, altitude [km], F10.7, F10.7a, the 7 ap values)
    and under pymsis's own lock and switch initialisation. It leans on pymsis's internals, so
    :meth:`make` returns it only if they are there and it gives ``calculate``'s values, bit for
    bit, at a set of test points; otherwise None (the caller then uses ``calculate``)."""

    def __init__(self, msis: "MsisAtmosphere"):
        from pymsis import msis as _m

        self._m, self._lib, self._lock = _m, _m.msis21f, _m._lock
        self._options = _m.create_options()
        self.scale = msis.scale
        d0 = msis._d0.astype("datetime64[us]").astype(np.int64)  # us since 1970
        self._d0_us = int(d0)
        self._epoch_1970 = _dt.date(1970, 1, 1)
        self._doy: dict[int, float] = {}  # day since 1970 -> day of the year (1..366)
        self._f = np.array([msis.f107]), np.array([msis.f107a]), np.full((1, 7), msis.ap)
        self._a = [np.zeros(1) for _ in range(5)]

    def _day_of_year(self, day: int) -> float:
        doy = self._doy.get(day)
        if doy is None:
            d = self._epoch_1970 + _dt.timedelta(days=day)
            doy = self._doy[day] = float(d.timetuple().tm_yday)
        return doy

    def __call__(self, h, lat, lon, tau) -> float:
        # calculate: dates d0 + (tau * 1e6).astype("timedelta64[us]") (truncated toward zero),
        # then day of the year and whole seconds of the day (datetime64[s]: floor)
        t_us = self._d0_us + int(tau * 1e6)
        t_s = t_us // 1_000_000
        day = t_s // 86400
        a = self._a
        a[0][0] = self._day_of_year(day)
        a[1][0] = float(t_s - day * 86400)
        a[2][0] = lon
        a[3][0] = lat
        a[4][0] = min(max(h, 0.0), 1.0e7) / 1e3
        f107, f107a, aps = self._f
        lib = self._lib
        with self._lock:
            if lib._last_used_options != self._options:
                lib.pyinitswitch(self._options, parmpath=self._m._MSIS_PARAMETER_PATH)
                lib._last_used_options = self._options
            out = lib.pymsiscalc(a[0], a[1], a[2], a[3], a[4], f107, f107a, aps)
        return self.scale * float(out[0, 0])

    @classmethod
    def make(cls, msis: "MsisAtmosphere"):
        try:
            fast = cls(msis)
            pts = [(h, lat, lon, tau) for h in (0.0, 35.5e3, 99.9e3, 119.99e3, 250e3)
                   for lat, lon, tau in ((0.0, 0.0, 0.0), (51.6, -170.25, 3599.9999994), (-63.0, 179.9, 86399.7),
                                         (12.3, 45.6, 1.234e6))]
            for p in pts:
                if fast(*p) != msis._density_calculate(*p):
                    return None
            return fast
        except Exception:  # noqa: BLE001 -- another pymsis: calculate() it is
            return None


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
    pos = np.array([kepler_position(r0, v0, t) for t in ts])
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
