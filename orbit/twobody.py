"""Two-body relations: the osculating orbit of a state, Kepler's position after a time, mean
elements over a revolution and the apsides of a planar state. SI units; altitudes above the
plant's sphere :data:`orbit.constants.R_EARTH`."""
from __future__ import annotations

import math

import numpy as np

from .constants import MU_EARTH, R_EARTH

__all__ = ["orbit_summary", "kepler_position", "mean_elements", "apsides"]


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
        return {"a": a, "ecc": e, "perigee_alt": a * (1 - e) - R_EARTH, "apogee_alt": a * (1 + e) - R_EARTH,
                "period": 2 * math.pi * math.sqrt(a ** 3 / mu), "energy": eps}
    p = float(h @ h) / mu
    return {"a": math.inf, "ecc": e, "perigee_alt": p / (1 + e) - R_EARTH, "apogee_alt": math.inf,
            "period": math.inf, "energy": eps}


def kepler_position(r0, v0, t, mu: float = MU_EARTH):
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


def apsides(r: float, v_r: float, v_t: float, mu: float = MU_EARTH) -> tuple[float, float, float, float]:
    """Two-body orbit of a state at radius ``r`` [m] with radial / transverse velocity [m/s]:
    ``(r_perigee, r_apogee, ecc, a)`` [m, m, 1, m] from vis-viva and the angular momentum.
    Raises ``ValueError`` for an unbound (parabolic/hyperbolic) state."""
    v2 = v_r * v_r + v_t * v_t
    eps = 0.5 * v2 - mu / r
    if eps >= 0.0:
        raise ValueError(f"unbound state (specific energy {eps:g} J/kg >= 0): no perigee/apogee")
    a = -mu / (2.0 * eps)
    h = r * abs(v_t)
    ecc = math.sqrt(max(0.0, 1.0 - h * h / (mu * a)))
    return a * (1.0 - ecc), a * (1.0 + ecc), ecc, a
