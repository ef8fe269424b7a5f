"""Rigid-rod estimates of a tethered release: the capsule's new orbit after a *static* release
(cut from a tether hanging at the local vertical) and after a *dynamic* release (cut at the
local vertical while swinging back from an in-plane amplitude ``theta_0``), and the tether
length either needs for the same perigee (the paper's "about half the length", sec. 1).

Model (the estimate, not the plant): the station S (415 t >> the 170 kg capsule) moves on a
circular orbit of radius ``R_S = R_E + h_orbit`` at the rate ``Omega`` (default
``sqrt(mu / R_S^3)``); the capsule P is a point mass on a massless rigid rod of length ``L``
pivoted at S. In the frame rotating with ``Omega`` S is fixed, the rod's constraint does no work
and the Coriolis force does none either, so ``0.5 L^2 dtheta^2 + U(theta)`` is conserved with
the effective potential ``U = -mu/rho - 0.5 Omega^2 rho^2`` and
``rho^2 = R_S^2 - 2 R_S L cos(theta) + L^2`` (theta: in-plane angle of the rod from the local
vertical, positive ahead). This is exact in ``L / R_S`` (its small-``L`` limit is the dumbbell's
``dtheta^2 = 3 Omega^2 (sin^2 theta_0 - sin^2 theta)``). At the vertical the capsule's inertial
velocity is purely along-track, ``v = Omega (R_S - L) + L dtheta`` (``dtheta < 0`` swinging back
from ahead): a release there is at the apogee of the new orbit, and vis-viva gives its perigee.

Neglected: tether mass and elasticity, the system's centre of mass offset from the station
(about ``L M_P / M_S`` = 8 m for 20 km), J2 and drag. Altitudes are above the plant's 6371 km
sphere (as the FMU's ``perigee_alt_P``). Units: SI (m, s, rad) throughout.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from scipy.optimize import brentq

from .constants import MU_EARTH, R_EARTH
from .twobody import apsides

H_ORBIT = 400.0e3  # m, station altitude (plant default)

__all__ = ["ReleaseEstimate", "apsides", "static_release", "dynamic_release", "swing_rate_at_vertical",
           "static_drop_expansion", "length_for_perigee", "length_table", "format_length_table"]


@dataclass
class ReleaseEstimate:
    """The capsule's state at the release and its two-body orbit.

    ``r`` [m] radius at the release, ``v_t`` / ``v_r`` [m/s] inertial along-track / radial
    velocity, ``dtheta`` [rad/s] swing rate of the rod at the release (0 for a static release),
    ``perigee_alt`` / ``apogee_alt`` [m] above the sphere ``R_E``, ``ecc`` [1], ``a`` [m]."""

    kind: str
    L: float
    theta_0: float
    r: float
    v_t: float
    v_r: float
    dtheta: float
    a: float
    ecc: float
    perigee_alt: float
    apogee_alt: float

    def to_dict(self) -> dict:
        return asdict(self)


def _omega(R_S: float, mu: float, omega: float | None) -> float:
    return math.sqrt(mu / R_S ** 3) if omega is None else float(omega)


def _check(L: float, R_S: float) -> None:
    if not (0.0 <= L < R_S):
        raise ValueError(f"tether length L = {L:g} m must be in [0, R_S = {R_S:g} m)")


def _estimate(kind, L, theta_0, r, v_t, dtheta, mu, R_E) -> ReleaseEstimate:
    rp, ra, e, a = apsides(r, 0.0, v_t, mu)
    return ReleaseEstimate(kind, L, theta_0, r, v_t, 0.0, dtheta, a, e, rp - R_E, ra - R_E)


def static_release(L: float, h_orbit: float = H_ORBIT, *, mu: float = MU_EARTH, R_E: float = R_EARTH,
                   omega: float | None = None) -> ReleaseEstimate:
    """Release from a tether of length ``L`` [m] hanging at the local vertical: the capsule at
    ``R_S - L`` moving with the station's angular rate, ``v = Omega (R_S - L)``."""
    R_S = R_E + h_orbit
    _check(L, R_S)
    W = _omega(R_S, mu, omega)
    return _estimate("static", L, 0.0, R_S - L, W * (R_S - L), 0.0, mu, R_E)


def swing_rate_at_vertical(L: float, theta_0: float, h_orbit: float = H_ORBIT, *, mu: float = MU_EARTH,
                           R_E: float = R_EARTH, omega: float | None = None, linear: bool = False) -> float:
    """|dtheta| [rad/s] of the rigid rod at the local vertical after a swing from rest at the
    in-plane amplitude ``theta_0`` [rad]: the exact rotating-frame energy integral (module
    docstring), or with ``linear=True`` the dumbbell limit ``sqrt(3) Omega |sin theta_0|``."""
    R_S = R_E + h_orbit
    _check(L, R_S)
    W = _omega(R_S, mu, omega)
    if linear:
        return math.sqrt(3.0) * W * abs(math.sin(theta_0))
    if L == 0.0:
        return 0.0

    def U(th):
        rho2 = R_S * R_S - 2.0 * R_S * L * math.cos(th) + L * L
        return -mu / math.sqrt(rho2) - 0.5 * W * W * rho2

    dU = U(theta_0) - U(0.0)
    return math.sqrt(max(0.0, 2.0 * dU) / (L * L))


def dynamic_release(L: float, theta_0: float, h_orbit: float = H_ORBIT, *, mu: float = MU_EARTH,
                    R_E: float = R_EARTH, omega: float | None = None, linear: bool = False) -> ReleaseEstimate:
    """Release at the local vertical swinging back from ``theta_0`` [rad] ahead:
    ``v = Omega (R_S - L) - L |dtheta|`` (the back-swing brakes the capsule)."""
    R_S = R_E + h_orbit
    W = _omega(R_S, mu, omega)
    rate = swing_rate_at_vertical(L, theta_0, h_orbit, mu=mu, R_E=R_E, omega=omega, linear=linear)
    return _estimate("dynamic", L, theta_0, R_S - L, W * (R_S - L) - L * rate, -rate, mu, R_E)


def static_drop_expansion(L: float, h_orbit: float = H_ORBIT, *, R_E: float = R_EARTH) -> float:
    """Small-``L`` expansion of the static release's perigee drop below the station [m]:
    ``R_S - r_p = 7 L - 30 L^2 / R_S + O(L^3 / R_S^2)`` (from
    ``r_p = R_S (1-x)^4 / (2 - (1-x)^3)``, ``x = L / R_S``, with ``Omega^2 R_S^3 = mu``)."""
    R_S = R_E + h_orbit
    return 7.0 * L - 30.0 * L * L / R_S


def length_for_perigee(perigee_alt: float, kind: str = "static", theta_0: float = 0.0,
                       h_orbit: float = H_ORBIT, *, mu: float = MU_EARTH, R_E: float = R_EARTH,
                       omega: float | None = None) -> float:
    """Tether length [m] a ``static`` or ``dynamic`` (amplitude ``theta_0``) release needs for
    the perigee altitude ``perigee_alt`` [m] (above the sphere). Raises ``ValueError`` when no
    length up to ``h_orbit`` reaches it."""
    if kind not in ("static", "dynamic"):
        raise ValueError(f"kind must be 'static' or 'dynamic', not {kind!r}")

    def f(L):
        est = (static_release(L, h_orbit, mu=mu, R_E=R_E, omega=omega) if kind == "static" else
               dynamic_release(L, theta_0, h_orbit, mu=mu, R_E=R_E, omega=omega))
        return est.perigee_alt - perigee_alt

    lo, hi = 0.0, 0.999 * h_orbit
    if f(lo) < 0.0:
        raise ValueError(f"perigee {perigee_alt:g} m is above the station's orbit ({h_orbit:g} m)")
    if f(hi) > 0.0:
        raise ValueError(f"no {kind} release with L < {hi:g} m reaches perigee {perigee_alt:g} m")
    return brentq(f, lo, hi, xtol=1e-6, rtol=1e-12)


def length_table(perigee_alts=(300e3, 250e3, 200e3, 150e3, 100e3, 50e3),
                 theta_0s=(0.3, 0.6, 0.9, 1.2, math.pi / 2), h_orbit: float = H_ORBIT) -> list[dict]:
    """Rows ``{perigee_alt, L_static, L_dynamic: {theta_0: L}, ratio: {theta_0: L_dyn / L_static}}``."""
    rows = []
    for hp in perigee_alts:
        Ls = length_for_perigee(hp, "static", h_orbit=h_orbit)
        Ld = {th: length_for_perigee(hp, "dynamic", th, h_orbit=h_orbit) for th in theta_0s}
        rows.append({"perigee_alt": hp, "L_static": Ls, "L_dynamic": Ld,
                     "ratio": {th: Ld[th] / Ls for th in theta_0s}})
    return rows


def format_length_table(rows: list[dict]) -> str:
    """The table of :func:`length_table` as Markdown (lengths in km)."""
    ths = list(rows[0]["L_dynamic"])
    head = "| perigee [km] | static L [km] | " + " | ".join(f"dynamic, theta_0 = {t:.2f} rad: L [km] (ratio)"
                                                           for t in ths) + " |"
    sep = "|" + "---|" * (2 + len(ths))
    out = [head, sep]
    for r in rows:
        cells = " | ".join(f"{r['L_dynamic'][t] / 1e3:.2f} ({r['ratio'][t]:.3f})" for t in ths)
        out.append(f"| {r['perigee_alt'] / 1e3:.0f} | {r['L_static'] / 1e3:.2f} | {cells} |")
    return "\n".join(out)
