"""User parameters of the plant, the paper's scenarios, and their validation.

One function, :func:`validate`, checks a parameter set; the FMU calls it in
``exit_initialization_mode`` and the project's tools call it before a value ever reaches
an FMU, so both give the same message.

Units are SI throughout (``rho_T`` in kg/m: the paper's 5.76 kg/km is 5.76e-3 kg/m).
"""
from __future__ import annotations

import datetime
import math
from dataclasses import dataclass

import numpy as np

from orbit.constants import DEFAULT_EPOCH, DEFAULT_INCL, DEFAULT_RAAN, DEFAULT_U0, MU_EARTH, R_EARTH

from . import layout as L

# name: (default, unit, description, (lo, hi, lo_open, hi_open))
#: The FMU's real-valued user parameters (and ``slack``, a boolean). Defaults are the
#: ``backswing`` scenario, the FMU's default.
PARAMETERS: dict[str, tuple] = {
    "L_T": (20.0e3, "m", "unstretched tether length", (0.0, 1.0e7, True, False)),
    "rho_T": (0.3e-3, "kg/m", "tether line density (paper: kg/km / 1000)", (0.0, 100.0, True, False)),
    "EA_T": (3.15e4, "N", "tether axial stiffness E*A", (0.0, 1.0e12, True, False)),
    "D_T": (2500.0, "N.s", "tether strain-rate damping (segment force D_T*d(strain)/dt)", (0.0, 1.0e9, False, False)),
    "M_S": (415.0e3, "kg", "space station mass", (0.0, 1.0e12, True, False)),
    "M_P": (170.0, "kg", "payload (reentry capsule) mass", (0.0, 1.0e9, True, False)),
    "h_orbit": (400.0e3, "m", "station altitude above the 6371 km Earth radius (its perigee altitude if e_orbit > 0)", (0.0, 1.0e8, True, False)),
    "theta_0": (0.6, "rad", "initial in-plane tether angle from the local vertical (positive ahead)", (-1.4, 1.4, False, False)),
    "phi_0": (0.0, "rad", "initial out-of-plane tether angle from the local vertical", (-1.4, 1.4, False, False)),
    "strain_0": (2.0e-4, "1", "initial extra uniform strain on top of the equilibrium stretch", (-0.5, 0.5, False, False)),
    "max_step": (0.0, "s", "largest internal integration step; 0 = chosen from the highest model frequency at the current deployed length (recomputed every doStep)", (0.0, 1.0e4, False, False)),
    "L_max": (0.0, "m", "tether on the spool: pay-out stops at this deployed length; 0 = L_T (no pay-out beyond the initial length)", (0.0, 1.0e7, False, False)),
    "release_time": (0.0, "s", "release time of release_rule = time", (0.0, 1.0e9, False, False)),
    "v_eject": (0.0, "m/s", "initial ejection speed of the capsule straight down the tether, relative to the rigid rotation (beads in proportion to their arc length)", (-100.0, 100.0, False, False)),
    "m_spool": (1.0, "kg", "brake deployer: effective mass of the spool's rotation at the exit radius, J_spool/r^2", (0.0, 1.0e6, True, False)),
    "J_P_xx": (20.0, "kg.m2", "payload principal inertia about body x", (0.0, 1.0e9, True, False)),
    "J_P_yy": (20.0, "kg.m2", "payload principal inertia about body y", (0.0, 1.0e9, True, False)),
    "J_P_zz": (25.0, "kg.m2", "payload principal inertia about body z (its symmetry axis, towards the tether)", (0.0, 1.0e9, True, False)),
    "a_P": (0.5, "m", "tether attachment point on the payload's body z axis, distance from its CM", (0.0, 100.0, False, False)),
    "incl_orbit": (DEFAULT_INCL, "rad", "orbit placement (the analysis; the plant with gravity = j2 or an atmosphere): inclination of frame N's XY plane to the equator", (0.0, math.pi, False, False)),
    "raan_orbit": (DEFAULT_RAAN, "rad", "orbit placement (the analysis; the plant with gravity = j2 or an atmosphere): right ascension of the ascending node", (-2.0 * math.pi, 2.0 * math.pi, False, False)),
    "u0_orbit": (DEFAULT_U0, "rad", "orbit placement (the analysis; the plant with gravity = j2 or an atmosphere): argument of latitude of the station at t = 0 (frame N's X axis)", (-2.0 * math.pi, 2.0 * math.pi, False, False)),
    # low-orbit environment (defaults: point-mass Earth, vacuum, circular orbit)
    "F107": (150.0, "1", "daily solar radio flux F10.7 in sfu (1e-22 W/m2/Hz) for atmosphere = msis", (0.0, 1000.0, False, False)),
    "F107a": (150.0, "1", "81-day mean F10.7 in sfu for atmosphere = msis", (0.0, 1000.0, False, False)),
    "Ap": (15.0, "1", "daily geomagnetic index Ap for atmosphere = msis", (0.0, 400.0, False, False)),
    "density_scale": (1.0, "1", "factor on the atmosphere's density", (0.0, 1.0e3, False, False)),
    "d_T": (0.5e-3, "m", "tether diameter (cross-flow drag)", (0.0, 1.0, False, False)),
    "Cd_T": (2.2, "1", "tether cross-flow drag coefficient (on the velocity component normal to a segment)", (0.0, 10.0, False, False)),
    "CdA_S": (0.0, "m2", "station drag coefficient times area (flat-plate drag on its CM); 0 = no drag", (0.0, 1.0e5, False, False)),
    "CdA_P": (0.0, "m2", "capsule drag coefficient times area (flat-plate drag on its CM); 0 = no drag", (0.0, 1.0e3, False, False)),
    "e_orbit": (0.0, "1", "eccentricity of the station's orbit (h_orbit is then its perigee altitude)", (0.0, 0.9, False, True)),
    "nu0_orbit": (0.0, "rad", "true anomaly of the station at t = 0 (e_orbit > 0)", (-2.0 * math.pi, 2.0 * math.pi, False, False)),
}
BOOL_PARAMETERS: dict[str, tuple] = {
    "slack": (True, "segments carry tension only (a tether cannot push)"),
}
#: String parameters: name -> (default, description, allowed values or None for free text)
STRING_PARAMETERS: dict[str, tuple] = {
    "deployer": ("winch", "winch: pay-out at the commanded rate v_reel; brake: friction-brake spool, F_act is the brake tension", ("winch", "brake")),
    "release_rule": ("never", "never / time (at release_time) / vertical (the chord crosses the local vertical swinging back, after pay-out has stopped); the release input releases in every case", ("never", "time", "vertical")),
    "gravity": ("kepler", "kepler: point-mass Earth; j2: with J2 on every body and bead (frame N placed by incl_orbit, raan_orbit, u0_orbit, epoch)", ("kepler", "j2")),
    "atmosphere": ("none", "none: vacuum; exponential: the entry's piecewise-exponential table; msis: NRLMSIS 2.1 (pymsis) tabulated at initialisation with F107, F107a, Ap (the mean along the initial orbit); density at the WGS84 geodetic altitude, co-rotating", ("none", "exponential", "msis")),
    "epoch": (DEFAULT_EPOCH, "orbit placement (the analysis; the plant with gravity = j2 or an atmosphere): UTC epoch of t = 0, ISO 8601", None),
}
#: shortest deployed length the winch reels in to [m] (per segment: L_MIN_SEGMENT * (n + 1))
L_MIN_SEGMENT = 1.0

#: Rigid-body constants (not FMU parameters): station and capsule inertia, attachments.
STATION_INERTIA = (8.76e7, 1.049e8, 1.645e8)  # kg m^2, body x = radial, y = along-track, z = normal
STATION_ATTACH = (0.0, 0.0, 0.0)  # m, body axes (at the CM)
#: the payload's inertia and attachment are parameters (J_P_xx, J_P_yy, J_P_zz, a_P)

#: Scenario presets (the paper's cases); anything not listed keeps its default.
SCENARIOS: dict[str, dict] = {
    "stationkeeping": dict(
        L_T=100.0e3, rho_T=5.76e-3, M_P=500.0, EA_T=2.8e5, D_T=2500.0,
        theta_0=0.0, phi_0=0.0, strain_0=3.0e-4,
        _n=50, _t_end=3, _t_end_unit="orbits",
        _doc="station-keeping: vertical tether, large longitudinal vibration (extra strain 3e-4)",
    ),
    # strain_0 = 5e-4 (about 10 m): the paper's "small longitudinal vibrations" that excite the
    # capsule's tumbling; without them this model keeps the capsule aligned with the tether
    # (max |beta_P| 0.51 rad over 2 orbits, no inversion). See docs/model.md.
    "swing3d": dict(
        L_T=20.0e3, rho_T=0.3e-3, M_P=170.0, EA_T=3.15e4, D_T=2500.0,
        theta_0=0.5, phi_0=0.3, strain_0=5.0e-4,
        _n=20, _t_end=2, _t_end_unit="orbits",
        _doc="3-D swing: straight tether 0.5 rad ahead and 0.3 rad out of plane, small longitudinal vibration",
    ),
    "backswing": dict(
        L_T=20.0e3, rho_T=0.3e-3, M_P=170.0, EA_T=3.15e4, D_T=2500.0,
        theta_0=0.6, phi_0=0.0, strain_0=2.0e-4,
        _n=20, _t_end=800.0, _t_end_unit="s",
        _doc="back-swing of the dynamic release: 0.6 rad ahead plus extra strain 2e-4, cut-off at 800 s",
    ),
}
SCENARIOS.update({
    "static_release": dict(
        L_T=20.0e3, rho_T=0.3e-3, M_P=170.0, EA_T=3.15e4, D_T=2500.0,
        theta_0=0.0, phi_0=0.0, strain_0=0.0, release_rule="time", release_time=10.0,
        _n=20, _t_end=100.0, _t_end_unit="s",
        _doc="static release: the back-swing system hanging at equilibrium, released at t = 10 s",
    ),
    "dynamic_release": dict(
        L_T=20.0e3, rho_T=0.3e-3, M_P=170.0, EA_T=3.15e4, D_T=2500.0,
        theta_0=0.6, phi_0=0.0, strain_0=2.0e-4, release_rule="vertical",
        _n=20, _t_end=1000.0, _t_end_unit="s",
        _doc="dynamic release: the back-swing, released where the chord crosses the local vertical",
    ),
    # ISS case, the paper's tether: from 500 m, capsule ejected downwards at 8 m/s; with the
    # winch paying out at the same constant v_reel = 8 m/s (the plant alone: `_v_reel`, for the
    # tools) the capsule swings ahead (up to 1.02 rad), the pay-out stops at L_max = 20 km after
    # 2438 s (a snap load), and the capsule swings back through the vertical at ~3270 s.
    "deployment": dict(
        L_T=500.0, L_max=20.0e3, rho_T=0.3e-3, M_S=415.0e3, M_P=170.0, EA_T=3.15e4, D_T=2500.0,
        h_orbit=400.0e3, theta_0=0.0, phi_0=0.0, strain_0=0.0, v_eject=8.0,
        deployer="winch", release_rule="vertical",
        _n=20, _t_end=3600.0, _t_end_unit="s", _v_reel=8.0,
        _doc="deployment: ISS, 170 kg capsule from 500 m to 20 km (v_reel 8 m/s), back-swing, release at the vertical",
    ),
})
# YES2 on Foton-M3 (25 Sept 2007; public data and the sources in docs/mission.md): a 6.5 t station,
# 31.7 km of 0.5 mm Dyneema (0.19 kg/km; EA and D_T of the braided line, see there), the 6 kg
# Fotino capsule ejected by springs at 3 m/s towards the Earth, the deployment law's two stages
# with a pause (`_deployment`), the release at the vertical and the tether cut by the controller.
#: stage 1: L(t) = 50 m + 3450 m * (1 - (1 - t/5400 s)^4.7), sampled every 30 s: 3 m/s at the
#: ejection (the springs' speed: no snap), decelerating smoothly to rest at 3.5 km after 90 min
#: (30 s knots: the table's rate steps between knots, ~0.07 m/s at the start, snap the short
#: tether much less than 300 s knots did)
_YES2_STAGE1 = [[30.0 * i, round(50.0 + 3450.0 * (1.0 - (1.0 - i / 180.0) ** 4.7), 3)] for i in range(181)]
SCENARIOS["yes2"] = dict(
    L_T=50.0, L_max=31.7e3, rho_T=0.19e-3, M_S=6500.0, M_P=6.0, EA_T=6000.0, D_T=20.0,
    h_orbit=260.0e3, e_orbit=0.003, theta_0=0.0, phi_0=0.0, strain_0=0.0, v_eject=3.0,
    J_P_xx=0.08, J_P_yy=0.08, J_P_zz=0.08, a_P=0.2,
    deployer="winch", release_rule="vertical",
    incl_orbit=math.radians(63.0), raan_orbit=0.0, u0_orbit=0.0, epoch="2007-09-25T05:00:00Z",
    _n=20, _t_end=10000.0, _t_end_unit="s", _law="deployment",
    _deployment=dict(
        deploy_stages=[{"table": _YES2_STAGE1},
                       {"hold": 240.0},
                       {"payout": 31.7e3, "v_pay": 12.0, "a_stop": 0.02, "a_pay": 0.005}],
        cut_tether=True, v_pay=3.0, a_stop=0.002),
    # Fotino: 6 kg, 40 cm sphere (A = 0.126 m^2), C_D ~ 1 (hypersonic sphere): beta = m/(C_D A) ~ 48 kg/m^2
    _entry=dict(beta=48.0),
    # Monte Carlo 1-sigma defaults of this case: capsule mass 0.3 kg (of 6), ejection 0.1 m/s; the
    # law's v_pay is only stage 1's rate cap here (the stages carry their own rates): off
    _sigmas=dict(M_P=0.3, v_pay=0.0),
    _doc="YES2 / Foton-M3: 6 kg capsule on 31.7 km of 0.5 mm Dyneema, stage 1 to 3.5 km in 90 min, "
         "hold, stage 2 fast, release at the vertical, tether cut",
)
DEFAULT_SCENARIO = "backswing"


class ParameterError(ValueError):
    """A plant parameter outside its valid range; the message names it and the range."""

    def __init__(self, name: str, value, valid: str):
        self.name, self.value, self.valid = name, value, valid
        super().__init__(f"invalid parameter {name} = {value!r}: {valid}")


def scenario_values(scenario: str) -> dict:
    """The full parameter set of a scenario preset (user parameters only)."""
    if scenario not in SCENARIOS:
        raise ParameterError("scenario", scenario, "must be one of " + ", ".join(SCENARIOS))
    values = {k: v[0] for k, v in PARAMETERS.items()}
    values.update({k: v[0] for k, v in BOOL_PARAMETERS.items()})
    values.update({k: v[0] for k, v in STRING_PARAMETERS.items()})
    values.update({k: v for k, v in SCENARIOS[scenario].items() if not k.startswith("_")})
    return values


def _range_text(lo, hi, lo_open, hi_open, unit):
    return f"valid range {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'} {unit}".rstrip()


def validate(values: dict, n: int) -> dict:
    """Check a complete parameter set; return it with floats normalised.

    Raises :class:`ParameterError` naming the first bad parameter and its valid range.
    ``n`` is the number of beads (fixed per FMU build).
    """
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 1 or n > 2000:
        raise ParameterError("n", n, "number of beads must be an integer in [1, 2000]")
    out = dict(values)
    for name in values:
        if name not in PARAMETERS and name not in BOOL_PARAMETERS and name not in STRING_PARAMETERS:
            raise ParameterError(name, values[name], "unknown parameter; known: "
                                 + ", ".join([*PARAMETERS, *BOOL_PARAMETERS, *STRING_PARAMETERS]))
    for name, (default, unit, _, (lo, hi, lo_open, hi_open)) in PARAMETERS.items():
        v = values.get(name, default)
        try:
            v = float(v)
        except (TypeError, ValueError):
            raise ParameterError(name, v, "must be a number") from None
        bad = (not math.isfinite(v) or v < lo or v > hi or (lo_open and v == lo) or (hi_open and v == hi))
        if bad:
            raise ParameterError(name, v, _range_text(lo, hi, lo_open, hi_open, unit))
        out[name] = v
    for name, (default, _) in BOOL_PARAMETERS.items():
        out[name] = bool(values.get(name, default))
    for name, (default, _, choices) in STRING_PARAMETERS.items():
        v = values.get(name, default)
        if not isinstance(v, str):
            raise ParameterError(name, v, "must be a string")
        if choices is not None and v not in choices:
            raise ParameterError(name, v, "must be one of " + ", ".join(choices))
        out[name] = v
    try:
        datetime.datetime.fromisoformat(out["epoch"].replace("Z", "+00:00"))
    except ValueError:
        raise ParameterError("epoch", out["epoch"], "must be an ISO 8601 date-time, e.g. 2026-01-01T00:00:00Z") from None
    if out["L_max"] == 0.0:
        out["L_max"] = out["L_T"]
    L_min = L_MIN_SEGMENT * (n + 1)
    if out["L_T"] < L_min:
        raise ParameterError("L_T", out["L_T"], f"shorter than the minimum deployed length {L_min:g} m "
                             f"({L_MIN_SEGMENT:g} m per segment, n = {n})")
    if out["L_max"] < out["L_T"]:
        raise ParameterError("L_max", out["L_max"], f"must be >= L_T = {out['L_T']:g} m (or 0 for L_T)")
    if out["L_max"] >= out["h_orbit"]:
        raise ParameterError("L_max", out["L_max"], f"the payload would reach the Earth's surface: need L_max < h_orbit = {out['h_orbit']:g} m")
    J = [out["J_P_xx"], out["J_P_yy"], out["J_P_zz"]]
    for i, name in enumerate(("J_P_xx", "J_P_yy", "J_P_zz")):
        if J[i] > J[(i + 1) % 3] + J[(i + 2) % 3]:
            raise ParameterError(name, J[i], "principal inertia must not exceed the sum of the other two "
                                 f"(a rigid body's triangle inequality; J_P = {J})")
    if out["atmosphere"] != "none" and out["h_orbit"] < 100.0e3:
        raise ParameterError("h_orbit", out["h_orbit"], "with an atmosphere the station must fly at >= 100 km "
                             "(the tethered phase is a low-orbit model, not an entry)")
    if out["L_T"] * (1.0 + max(out["strain_0"], 0.0)) >= out["h_orbit"]:
        raise ParameterError("L_T", out["L_T"], "the payload would start below the Earth's surface: "
                             f"need L_T < h_orbit = {out['h_orbit']:g} m")
    return out


def resolve(scenario: str = DEFAULT_SCENARIO, overrides: dict | None = None, n: int | None = None) -> dict:
    """Scenario preset, then explicit overrides, validated. Returns the full parameter set."""
    values = scenario_values(scenario)
    values.update(overrides or {})
    return validate(values, n if n is not None else SCENARIOS[scenario]["_n"])


@dataclass(frozen=True)
class Equilibrium:
    """Quasi-static vertical equilibrium of the rigidly rotating system."""

    Omega: float  # orbital rate of the rigid rotation [rad/s]
    rho: np.ndarray  # radii of S, beads 1..n, payload attachment point [m], length n+2
    tension: np.ndarray  # segment tensions [N], length n+1
    seg_len: np.ndarray  # stretched segment lengths [m], length n+1
    R_P: float  # radius of the payload CM [m]


def kernel_params(values: dict, n: int, Omega: float = 0.0) -> np.ndarray:
    """The kernel's parameter vector (layout :data:`fmu_tether.layout.PARAM_NAMES`)."""
    p = np.zeros(L.N_PARAM)
    p[L.P_MU] = MU_EARTH
    p[L.P_MS] = values["M_S"]
    p[L.P_MP] = values["M_P"]
    p[L.P_RHO] = values["rho_T"]
    p[L.P_EA] = values["EA_T"]
    p[L.P_D] = values["D_T"]
    p[L.P_LMAX] = values.get("L_max", 0.0) or values["L_T"]
    p[L.P_LT] = values["L_T"]
    p[L.P_LMIN] = min(L_MIN_SEGMENT * (n + 1), values["L_T"])
    p[L.P_DEPLOYER] = L.DEPLOYER_CODES[values.get("deployer", "winch")]
    p[L.P_MSPOOL] = values.get("m_spool", 1.0)
    p[L.P_SLACK] = 1.0 if values["slack"] else 0.0
    p[L.P_IS:L.P_IS + 3] = STATION_INERTIA
    p[L.P_IP:L.P_IP + 3] = (values["J_P_xx"], values["J_P_yy"], values["J_P_zz"])
    p[L.P_AS:L.P_AS + 3] = STATION_ATTACH
    p[L.P_AP:L.P_AP + 3] = (0.0, 0.0, values["a_P"])
    p[L.P_OMEGA] = Omega
    if values.get("gravity", "kepler") != "kepler" or values.get("atmosphere", "none") != "none":
        from .environment import environment_params  # the orbit package, only when needed

        p = environment_params(values, p)
    return p


def equilibrium(values: dict, n: int, iterations: int = 200) -> Equilibrium:
    """Vertical relative equilibrium: every mass co-rotates at one rate Omega about +Z.

    Radial balance of body i (0 = station ... n+1 = payload), radius rho_i:
    ``m_i*(Omega^2*rho_i - mu/rho_i^2) + T_{i-1} - T_i = 0``; their sum fixes Omega, the
    payload's balance fixes the lowest tension, and each segment is stretched by T/c.
    Solved by fixed-point iteration (converges to machine precision in a few dozen steps).
    """
    mu = MU_EARTH
    m = np.full(n + 2, values["rho_T"] * values["L_T"] / n)
    m[0], m[-1] = values["M_S"], values["M_P"]
    l0 = values["L_T"] / (n + 1)
    c = values["EA_T"] / l0
    a_p = values["a_P"]
    rho_s = R_EARTH + values["h_orbit"]
    if values.get("e_orbit", 0.0) > 0.0:  # the circular equilibrium at the station's radius at t = 0
        e, nu = values["e_orbit"], values.get("nu0_orbit", 0.0)
        rho_s = rho_s * (1.0 + e) / (1.0 + e * math.cos(nu))
    seg = np.full(n + 1, l0)
    Omega = math.sqrt(mu / rho_s ** 3)
    for _ in range(iterations):
        rho = rho_s - np.concatenate(([0.0], np.cumsum(seg)))  # S, beads, payload attachment
        r_cm = rho.copy()
        r_cm[-1] -= a_p  # payload CM hangs a_p below its attachment point
        Omega_new = math.sqrt(np.sum(m * mu / r_cm ** 2) / np.sum(m * r_cm))
        net = m * (Omega_new ** 2 * r_cm - mu / r_cm ** 2)  # outward net specific force * m
        # T_{i-1} = T_i - net_i, from the payload (T_{n+1} = 0) upwards
        T = np.zeros(n + 1)
        T[n] = -net[n + 1]
        for i in range(n, 0, -1):
            T[i - 1] = T[i] - net[i]
        T = np.maximum(T, 0.0)
        seg_new = l0 + T / c
        done = abs(Omega_new - Omega) < 1e-16 and np.max(np.abs(seg_new - seg)) < 1e-10
        Omega, seg = Omega_new, seg_new
        if done:
            break
    rho = rho_s - np.concatenate(([0.0], np.cumsum(seg)))
    return Equilibrium(Omega=Omega, rho=rho, tension=T, seg_len=seg, R_P=rho[-1] - a_p)


def orbital_period(values: dict, n: int) -> float:
    """Period of the equilibrium rigid rotation [s]."""
    return 2.0 * math.pi / equilibrium(values, n).Omega
