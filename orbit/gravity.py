"""The Earth's gravity on a point mass: the point mass ``mu`` plus, optionally, the J2 zonal term
(reference radius :data:`orbit.constants.WGS84_A`), in an Earth-centred frame whose Z is the
rotation axis (the entry's frame Q). SI units; scalar ``math`` code (the integrator's hot path).
"""
from __future__ import annotations

import math

import numpy as np

from .constants import J2_EARTH, MU_EARTH, WGS84_A

__all__ = ["j2_coefficient", "acceleration", "potential"]


def j2_coefficient(mu: float = MU_EARTH) -> float:
    """``1.5 J2 mu a^2`` [m^5/s^2], the factor of the J2 acceleration in :func:`acceleration`."""
    return 1.5 * J2_EARTH * mu * WGS84_A ** 2


def acceleration(x: float, y: float, z: float, mu: float = MU_EARTH, kJ2: float = 0.0):
    """Gravity ``(ax, ay, az)`` [m/s^2] at ``(x, y, z)`` [m] and the radius ``r`` [m], as
    ``(ax, ay, az, r)``: ``-mu r / |r|^3`` plus, if ``kJ2`` (:func:`j2_coefficient`) is non-zero,
    the J2 term ``-kJ2 / r^5 (x (1 - 5 z^2/r^2), y (1 - 5 z^2/r^2), z (3 - 5 z^2/r^2))``."""
    r2 = x * x + y * y + z * z
    r = math.sqrt(r2)
    k = -mu / (r2 * r)
    ax, ay, az = k * x, k * y, k * z
    if kJ2:
        f = -kJ2 / (r2 * r2 * r)
        q = 5.0 * z * z / r2
        ax += f * x * (1.0 - q)
        ay += f * y * (1.0 - q)
        az += f * z * (3.0 - q)
    return ax, ay, az, r


def potential(r, j2: bool = False, mu: float = MU_EARTH) -> np.ndarray:
    """The gravitational potential [J/kg] at the rows of ``r`` [m]: ``-mu/|r|`` (+ the J2 term
    ``mu J2 a^2 / |r|^3 (3 sin^2(lat) - 1) / 2``)."""
    r = np.atleast_2d(r)
    rn = np.linalg.norm(r, axis=1)
    U = -mu / rn
    if j2:
        sin2 = (r[:, 2] / rn) ** 2
        U = U + mu * J2_EARTH * WGS84_A ** 2 / rn ** 3 * 0.5 * (3 * sin2 - 1)
    return U
