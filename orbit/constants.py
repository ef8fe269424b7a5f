"""The Earth's constants of the project, in one place (the plant, the entry, the estimates and the
tests all take them from here). SI units.

Altitudes: the plant's ``perigee_alt_P`` / ``apogee_alt_P`` and the release estimates are radii
minus the sphere :data:`R_EARTH`; the entry's altitudes are geodetic heights above the WGS84
ellipsoid (:mod:`orbit.frames`).
"""
from __future__ import annotations

import math

MU_EARTH = 3.986004418e14  # m^3/s^2, the Earth's gravitational parameter (the plant's)
R_EARTH = 6371.0e3  # m, the plant's Earth sphere (its perigee/apogee altitudes)
WGS84_A = 6378137.0  # m, WGS84 equatorial radius
WGS84_F = 1.0 / 298.257223563  # WGS84 flattening
WGS84_B = WGS84_A * (1.0 - WGS84_F)  # m, polar radius
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared
J2_EARTH = 1.08262668e-3  # with the reference radius WGS84_A
OMEGA_EARTH = 7.292115146706979e-5  # rad/s, Earth rotation rate (the ERA rate, per UT1 second)
H_ENTRY = 120.0e3  # m, the entry interface (geodetic)

# The default placement of the plant's frame N (the plant parameters incl_orbit, raan_orbit,
# u0_orbit and epoch take their defaults from here): the ISS's inclination, the node and the
# station at t = 0 on the X axis of the GCRS, and t = 0 at 2026-01-01 UTC (inside astropy's
# bundled IERS tables).
DEFAULT_EPOCH = "2026-01-01T00:00:00Z"  # UTC of plant time 0, ISO 8601
DEFAULT_INCL = math.radians(51.6)  # rad
DEFAULT_RAAN = 0.0  # rad
DEFAULT_U0 = 0.0  # rad
