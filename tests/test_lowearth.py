"""Low-orbit physics of the tethered phase (J2, drag, eccentric orbits, the tether cut) against
independent computations written here: scipy integrations of the same equations, Kepler's
equation, the rigid-rod libration equation, a quasi-static string, and the J2 secular rates.

The plant runs as :class:`fmu_tether.model.TetherModel` (the object the FMU wraps; the FMU's
own inputs and errors are checked through fmpy at the end).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import fsolve

from fmu_tether import environment as ENV
from fmu_tether import layout as L
from fmu_tether import params as P
from fmu_tether.model import TetherModel
from orbit.atmosphere import ExponentialAtmosphere
from orbit.constants import J2_EARTH, MU_EARTH, OMEGA_EARTH, R_EARTH, WGS84_A
from orbit.frames import geodetic_scalar

O = L.O

#: a short, light tether under a heavy station: the station's orbit is (nearly) its own
LONE = dict(L_T=200.0, L_max=0.0, rho_T=1.0e-3, EA_T=50.0, D_T=20.0, M_S=1000.0, M_P=1.0,
            theta_0=0.0, phi_0=0.0, strain_0=0.0, a_P=0.0)


def model(scenario="backswing", n=1, **over) -> TetherModel:
    values = P.scenario_values(scenario)
    values.update(over)
    return TetherModel(values, n)


def cm_state(m: TetherModel):
    """Centre of mass position and velocity of every body and bead [m, m/s]."""
    n, y = m.n, m.y
    L_dep = y[L.off_dep(n)]
    mass = np.full(n + 2, m.p[L.P_RHO] * L_dep / n)
    mass[0] = m.p[L.P_MS] + m.p[L.P_RHO] * (m.p[L.P_LT] - L_dep)
    mass[-1] = m.p[L.P_MP]
    X = y[:L.off_v(n)].reshape(-1, 3)
    V = y[L.off_v(n):L.off_q_s(n)].reshape(-1, 3)
    return mass @ X / mass.sum(), mass @ V / mass.sum()


def station(m: TetherModel):
    iv = L.off_v(m.n)
    return m.y[0:3].copy(), m.y[iv:iv + 3].copy()


# ------------------------------------------------------------------ defaults and errors
def test_defaults_leave_the_kernel_parameters_and_state_untouched():
    m = model()
    assert m.env is None and m.p.shape == (L.N_PARAM,)
    assert np.all(m.p[L.P_GRAV:] == 0.0)  # the environment's block is all zero: vacuum, point mass
    assert m.out[O["W_aero"]] == 0.0 and m.out[O["tether_cut"]] == 0.0


@pytest.mark.parametrize("name, value", [("e_orbit", 0.95), ("d_T", -1e-3), ("CdA_S", -1.0),
                                         ("density_scale", float("nan")), ("gravity", "j3"),
                                         ("atmosphere", "jacchia")])
def test_invalid_environment_parameters_are_named(name, value):
    with pytest.raises(P.ParameterError, match=name):
        P.resolve("backswing", {name: value}, 20)


# ------------------------------------------------------------------ the tether cut
def test_cut_waits_for_the_release_then_the_station_flies_free():
    """Cut commanded at t = 2 s (latched), release at t = 5 s: the cut takes effect at the first
    step after the release; from then on the station follows a two-body orbit (scipy) to
    < 1 mm over 200 s, while without the cut the tether's recoil pulls it off by far more."""
    def run(cut):
        m = model("static_release", n=4, release_time=5.0)
        rows, states = [], []
        for k in range(230):
            m.advance(1.0, 0.0, None, 0.0, None, cut and k >= 2)
            rows.append((m.time, m.released, m.tether_cut))
            if k == 29:
                states.append(station(m))
        m.refresh_outputs()
        return m, rows, states[0], station(m)

    m, rows, (x0, v0), (x1, v1) = run(True)
    t_rel = next(t for t, r, c in rows if r)
    t_cut = next(t for t, r, c in rows if c)
    assert t_rel == 5.0 and t_cut == 6.0  # latched at 2 s, effective after the release
    assert m.out[O["tether_cut"]] == 1.0 and m.out[O["T_S"]] == 0.0 and m.out[O["dL_dep"]] == 0.0

    def kepler(t, s):
        r = s[:3]
        return np.concatenate([s[3:], -MU_EARTH * r / np.linalg.norm(r) ** 3])

    ref = solve_ivp(kepler, (30.0, 230.0), np.concatenate([x0, v0]), method="DOP853", rtol=1e-12, atol=1e-6)
    err_cut = np.linalg.norm(x1 - ref.y[:3, -1])
    _, _, (x0u, v0u), (x1u, _) = run(False)
    ref_u = solve_ivp(kepler, (30.0, 230.0), np.concatenate([x0u, v0u]), method="DOP853", rtol=1e-12, atol=1e-6)
    err_uncut = np.linalg.norm(x1u - ref_u.y[:3, -1])
    print(f"cut: station vs two-body after 200 s {err_cut:.3g} m (uncut {err_uncut:.3g} m)")
    assert err_cut < 1e-3
    assert err_uncut > 20 * err_cut


# ------------------------------------------------------------------ drag: orbit decay
def test_station_orbit_decay_matches_a_point_mass_propagation():
    """300 km, exponential atmosphere, drag on the station only (the tether short and light,
    d_T = 0): the loss of the system's semi-major axis over 6 h within 1 % of a scipy
    point-mass propagation with the entry's density (exact WGS84 geodetic altitude) and the
    same CdA, in the Earth-centred frame with the Earth's axis along Z."""
    values = dict(P.scenario_values("backswing"), **LONE, h_orbit=300.0e3, atmosphere="exponential",
                  CdA_S=20.0, d_T=0.0)
    m = TetherModel(values, 1)
    X0, V0 = cm_state(m)
    M = m.p[L.P_MS] + m.p[L.P_MP] + m.p[L.P_RHO] * m.p[L.P_LT]
    T_end = 6 * 3600.0
    while m.time < T_end - 1e-9:
        assert m.advance(60.0, 0.0)
    X1, V1 = cm_state(m)

    R = np.asarray(ENV.earth_frame(values).R_NQ)  # N -> Earth-axis frame Q
    atm = ExponentialAtmosphere(1.0)
    w = np.array([0.0, 0.0, OMEGA_EARTH])

    def rhs(t, s):
        r, v = s[:3], s[3:]
        vr = v - np.cross(w, r)
        _, h = geodetic_scalar(*r)
        a_d = -0.5 * atm.density(h) * 20.0 / M * np.linalg.norm(vr) * vr
        return np.concatenate([v, -MU_EARTH * r / np.linalg.norm(r) ** 3 + a_d])

    ref = solve_ivp(rhs, (0.0, T_end), np.concatenate([R @ X0, R @ V0]), method="DOP853", rtol=1e-11, atol=1e-4)

    def sma(x, v):
        return 1.0 / (2.0 / np.linalg.norm(x) - (v @ v) / MU_EARTH)

    da_plant = sma(X0, V0) - sma(X1, V1)
    da_ref = sma(R @ X0, R @ V0) - sma(ref.y[:3, -1], ref.y[3:, -1])
    print(f"decay: semi-major axis loss plant {da_plant:.5g} m, scipy {da_ref:.5g} m ({da_plant / da_ref - 1:+.2e})")
    assert da_ref > 100.0  # the case decays measurably (~510 m)
    assert da_plant == pytest.approx(da_ref, rel=0.01)
    # the work lost to drag is the system's orbital energy loss (to the elastic/kinetic wiggles)
    dE_orb = M * MU_EARTH / 2 * (1 / sma(X1, V1) - 1 / sma(X0, V0))
    m.refresh_outputs()
    print(f"decay: W_aero {m.out[O['W_aero']]:.5g} J, orbital energy loss {dE_orb:.5g} J")
    assert m.out[O["W_aero"]] == pytest.approx(dE_orb, rel=0.01)


# ------------------------------------------------------------------ J2 secular rates
def _node_frame(m: TetherModel, k: np.ndarray):
    """(e-vector, h, u) of the station's osculating orbit: eccentricity vector, angular momentum
    [m^2/s], argument of latitude [rad] from the node on the equator (axis k)."""
    x, v = station(m)
    h = np.cross(x, v)
    node = np.cross(k, h)
    node /= np.linalg.norm(node)
    ev = np.cross(v, h) / MU_EARTH - x / np.linalg.norm(x)
    u = math.atan2((np.cross(node, x) @ h) / np.linalg.norm(h), node @ x)
    return ev, h, u


def _angles(k, ev, h):
    """(RAAN, argument of perigee) [rad] of the orbit with e-vector ev, angular momentum h, in
    fixed axes of the equator (axis k)."""
    node = np.cross(k, h)
    e1 = np.cross(k, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(k, e1)
    nh = node / np.linalg.norm(node)
    return (math.atan2(node @ e2, node @ e1),
            math.atan2((np.cross(nh, ev) @ h) / np.linalg.norm(h), nh @ ev))


def _secular(values):
    r_p = R_EARTH + values["h_orbit"]
    e = values["e_orbit"]
    a = r_p / (1.0 - e)
    p = a * (1.0 - e * e)
    n = math.sqrt(MU_EARTH / a ** 3)
    i = values["incl_orbit"]
    f = J2_EARTH * (WGS84_A / p) ** 2 * n
    return -1.5 * f * math.cos(i), 0.75 * f * (5.0 * math.cos(i) ** 2 - 1.0)


@pytest.mark.parametrize("e", [0.0, 0.01])
def test_j2_nodal_regression_and_perigee_drift(e):
    """12 h with gravity = j2: the station's node regresses at -1.5 n J2 (R/p)^2 cos i within 1 %
    and (e = 0.01) its perigee advances at 0.75 n J2 (R/p)^2 (5 cos^2 i - 1) within 1 %: the
    orbit's e-vector and angular momentum averaged over each revolution (node to node, equal
    time samples: the short-period terms average out), slopes by least squares."""
    values = dict(P.scenario_values("backswing"), **LONE, h_orbit=400.0e3, gravity="j2", e_orbit=e,
                  incl_orbit=math.radians(51.6), raan_orbit=0.3, u0_orbit=0.2)
    m = TetherModel(values, 1)
    k = ENV.earth_axis(values)
    revs, acc, u_prev = [], None, None
    while m.time < 12 * 3600.0:
        assert m.advance(20.0, 0.0)
        ev, h, u = _node_frame(m, k)
        if u_prev is not None and u_prev < 0.0 <= u:  # ascending node: a revolution ends
            if acc is not None:
                revs.append((acc[0] / acc[3], *_angles(k, acc[1] / acc[3], acc[2] / acc[3])))
            acc = [0.0, np.zeros(3), np.zeros(3), 0]
        if acc is not None:
            acc[0] += m.time
            acc[1] = acc[1] + ev
            acc[2] = acc[2] + h
            acc[3] += 1
        u_prev = u
    s = np.array(revs)
    assert len(s) >= 6
    dW, dw = _secular(values)
    slope_W = np.polyfit(s[:, 0], np.unwrap(s[:, 1]), 1)[0]
    slope_w = np.polyfit(s[:, 0], np.unwrap(s[:, 2]), 1)[0]
    print(f"J2 e={e}: node {slope_W:.5g} rad/s vs {dW:.5g} ({slope_W / dW - 1:+.2e}); "
          f"perigee {slope_w:.5g} vs {dw:.5g} ({slope_w / dw - 1:+.2e})")
    assert slope_W == pytest.approx(dW, rel=0.01)
    if e > 0:
        assert slope_w == pytest.approx(dw, rel=0.01)


# ------------------------------------------------------------------ eccentric orbit
def test_eccentric_orbit_follows_kepler_and_librates_like_a_rigid_rod():
    """e = 0.05 from perigee: the station's radius follows Kepler's ellipse (Kepler's equation
    solved here) within 1 m over one orbit, and the chord's in-plane angle follows the rigid
    rod's libration under the eccentric forcing, (1 + e cos nu) th'' - 2 e sin nu (1 + th') +
    3 sin th cos th = 0 (th about the orbit normal, so th = -theta_P), within 2 % of its swing."""
    e = 0.05
    values = dict(P.scenario_values("backswing"), **dict(LONE, M_S=1.0e5, EA_T=500.0), h_orbit=400.0e3,
                  e_orbit=e, nu0_orbit=0.0)
    m = TetherModel(values, 2)
    r_p = R_EARTH + 400.0e3
    a = r_p / (1 - e)
    nmean = math.sqrt(MU_EARTH / a ** 3)
    T = 2 * math.pi / nmean
    h = 30.0
    ts, r_err, nus, ths = [], [], [], []
    while m.time < T - 1e-9:
        assert m.advance(h, 0.0)
        m.refresh_outputs()
        Mn = nmean * m.time
        E = Mn
        for _ in range(30):  # Kepler's equation by Newton's method
            E -= (E - e * math.sin(E) - Mn) / (1.0 - e * math.cos(E))
        r_kep = a * (1 - e * math.cos(E))
        nu = 2 * math.atan2(math.sqrt(1 + e) * math.sin(E / 2), math.sqrt(1 - e) * math.cos(E / 2))
        r_err.append(np.linalg.norm(station(m)[0]) - r_kep)
        ts.append(m.time)
        nus.append(nu)
        ths.append(-m.out[O["theta_P"]])
    nus = np.unwrap(nus)

    def rod(nu, s):
        th, dth = s
        return [dth, (2 * e * math.sin(nu) * (1 + dth) - 3 * math.sin(th) * math.cos(th)) / (1 + e * math.cos(nu))]

    ref = solve_ivp(rod, (0.0, nus[-1]), [0.0, 0.0], t_eval=nus, rtol=1e-10, atol=1e-12)
    ths = np.array(ths)
    swing = np.max(np.abs(ref.y[0]))
    print(f"eccentric: max |r - r_Kepler| {np.max(np.abs(r_err)):.3g} m; libration swing {swing:.4g} rad, "
          f"max |th - th_rod| {np.max(np.abs(ths - ref.y[0])):.3g} rad")
    assert np.max(np.abs(r_err)) < 1.0
    assert swing > 0.05  # the forcing drives a real libration
    assert np.max(np.abs(ths - ref.y[0])) < 0.02 * swing


# ------------------------------------------------------------------ drag lag of a hanging tether
def _string_lag(values, Om, n_nodes=400):
    """Quasi-static in-plane string (scipy): the hanging tether in the station's orbital frame
    under the tidal field 3 Om^2 x (x up), cross-flow drag 1/2 rho Cd d |w_n| w_n of the wind
    w = -(Om - omega_E) (R + x) e_t (equatorial orbit), and the capsule's tidal and drag load;
    shooting for the capsule's position so that the string ends at the station. Returns the
    chord's angle from the vertical (positive ahead) [rad]."""
    atm = ExponentialAtmosphere(1.0)
    R_S = R_EARTH + values["h_orbit"]
    lam, L_T, m_P = values["rho_T"], values["L_T"], values["M_P"]
    CdD, CdA_P = values["Cd_T"] * values["d_T"], values["CdA_P"]

    def wind(x):
        return np.array([0.0, -(Om - OMEGA_EARTH) * (R_S + x)])

    def rho(x):
        return atm.density(R_S + x - WGS84_A)

    def ode(s, z):  # z = (x, y, Tx, Ty) from the capsule upwards, s = arc length
        x, y, Tx, Ty = z
        T = math.hypot(Tx, Ty)
        t = np.array([Tx, Ty]) / T
        w = wind(x)
        wn = w - (w @ t) * t
        f = np.array([lam * 3 * Om * Om * x, 0.0]) + 0.5 * rho(x) * CdD * np.linalg.norm(wn) * wn
        return [t[0], t[1], -f[0], -f[1]]

    def miss(xy):
        xP, yP = xy
        w = wind(xP)
        F_P = np.array([m_P * 3 * Om * Om * xP, 0.0]) + 0.5 * rho(xP) * CdA_P * np.linalg.norm(w) * w
        sol = solve_ivp(ode, (0.0, L_T), [xP, yP, -F_P[0], -F_P[1]], rtol=1e-10, atol=1e-9)
        return sol.y[:2, -1]

    xP, yP = fsolve(miss, [-L_T, -0.05 * L_T], xtol=1e-12)
    return math.atan2(yP, -xP)


@pytest.mark.slow
def test_drag_lag_of_a_hanging_tether_matches_a_quasi_static_string():
    """A YES2-like 25 km line (0.5 mm, 0.19 kg/km) with a 6 kg capsule (CdA 0.28 m^2) under a
    heavy station at 290 km, equatorial (the wind along-track): the mean chord angle over one
    libration period (started at the string's angle) within 5 % of the quasi-static string's."""
    over = dict(L_T=25.0e3, L_max=0.0, rho_T=0.19e-3, EA_T=2.0e4, D_T=2.0e4, M_S=4.0e5, M_P=6.0,
                a_P=0.0, h_orbit=290.0e3, phi_0=0.0, strain_0=0.0, incl_orbit=0.0,
                atmosphere="exponential", d_T=0.5e-3, Cd_T=2.2, CdA_P=0.28, CdA_S=0.0)
    values = dict(P.scenario_values("backswing"), **over, theta_0=0.0)
    Om = P.equilibrium(P.validate(values, 10), 10).Omega
    th_ref = _string_lag(values, Om)
    assert th_ref < -0.02  # drag tilts the line back by degrees
    m = TetherModel(dict(values, theta_0=th_ref), 10)
    T_lib = 2 * math.pi / (math.sqrt(3.0) * Om)
    ths = []
    while m.time < T_lib - 1e-9:
        assert m.advance(10.0, 0.0)
        m.refresh_outputs()
        ths.append(m.out[O["theta_P"]])
    print(f"drag lag: plant mean chord angle {np.mean(ths):.5g} rad, string {th_ref:.5g} rad "
          f"({np.mean(ths) / th_ref - 1:+.2e})")
    assert np.mean(ths) == pytest.approx(th_ref, rel=0.05)


# ------------------------------------------------------------------ energy balance with drag
@pytest.mark.parametrize("case", ["stationkeeping", "deployment"])
def test_energy_balance_closes_with_drag_and_j2(case):
    """At 300 km with J2 and the exponential atmosphere on tether, station and capsule:
    E - E0 = W_act - W_diss - W_reel + E_paid - W_aero to 1e-3 of peak W_T, while the drag
    work is many times that. ``stationkeeping`` (n = 50, as the vacuum balance test of
    test_fmu_physics): a winch force at fixed length, 600 s; ``deployment``: paying out at
    8 m/s from 5 km for 300 s with a lightly damped tether (D_T = 100 N s: RK4 steps; the
    stabilised RKC2 steps of the overdamped short tether close the balance only to ~1e-3 of
    E_paid, vacuum or not, docs/model.md), the J2 potential riding in E_paid; the tether pays
    out nearly slack (peak W_T ~ 2 J), so there the bound is 1e-3 of |E_paid|."""
    over = dict(h_orbit=300.0e3, gravity="j2", atmosphere="exponential", CdA_S=10.0, CdA_P=0.5, d_T=2.0e-3)
    if case == "deployment":
        over.update(L_T=5.0e3, D_T=100.0)
    values = dict(P.scenario_values(case), **over)
    m = TetherModel(values, 50 if case == "stationkeeping" else 20)
    m.refresh_outputs()
    E0 = m.out[O["E_mech"]]
    W_T = 0.0
    worst = 0.0
    for k in range(600 if case == "stationkeeping" else 300):
        if case == "stationkeeping":
            assert m.advance(1.0, 50.0 * math.sin(0.05 * k))
        else:
            assert m.advance(1.0, 0.0, None, 8.0)
        o = m.refresh_outputs()
        W_T = max(W_T, o[O["W_T"]])
        bal = (o[O["E_mech"]] - E0) - (o[O["W_act"]] - o[O["W_diss"]] - o[O["W_reel"]] + o[O["E_paid"]] - o[O["W_aero"]])
        worst = max(worst, abs(bal))
    assert m.out[O["W_aero"]] > 10 * W_T
    scale = W_T
    if case == "deployment":  # a slack pay-out: W_T stays ~1 J; the energy through it is E_paid
        assert m.out[O["L_dep"]] > 7000.0 and abs(m.out[O["E_paid"]]) > 100 * W_T
        scale = abs(m.out[O["E_paid"]])
    print(f"{case}: balance {worst:.3g} J, peak W_T {W_T:.4g} J, E_paid {m.out[O['E_paid']]:.4g} J, "
          f"W_aero {m.out[O['W_aero']]:.4g} J")
    assert worst < 1e-3 * scale


# ------------------------------------------------------------------ atmosphere = msis
MSIS = dict(atmosphere="msis", F107=180.0, F107a=160.0, Ap=12.0)


def _entry_msis_table(m: TetherModel):
    """The entry's own msis-table (orbit.atmosphere) for the plant's initial orbit and solar
    and geomagnetic inputs: the table the plant's kernel should reproduce."""
    from orbit.atmosphere import make_atmosphere

    earth = ENV.earth_frame(m.values)
    R = np.asarray(earth.R_NQ)
    r, v_r, v_t, _ = ENV.station_orbit(m.values)
    return make_atmosphere("msis-table", earth, r_q0=R @ np.array([r, 0.0, 0.0]), v_q0=R @ np.array([v_r, v_t, 0.0]),
                           f107=m.values["F107"], f107a=m.values["F107a"], ap=m.values["Ap"])


def test_msis_density_matches_the_entrys_msis_table():
    """atmosphere = msis: the kernel's density (the entry's msis-table resampled at 1 km nodes,
    ln-linear, the exp a polynomial: < 4e-7) at points of known geodetic altitude (over the
    equator: r - a; over the pole: r - b) vs the entry's own msis-table, from 120 km to above
    the table's top: within 1e-6."""
    from fmu_tether import dynamics as dyn
    from orbit.constants import WGS84_B

    m = model("backswing", n=1, h_orbit=300.0e3, **MSIS)
    table = _entry_msis_table(m)
    k = m.p[L.P_KN:L.P_KN + 3]
    e = np.cross(k, [1.0, 0.0, 0.0])
    e /= np.linalg.norm(e)  # in the equatorial plane
    worst = 0.0
    for h in (120.0e3, 255.5e3, 300.0e3, 433.3e3, 812.7e3, 1050.0e3):
        for x, r in ((e * (WGS84_A + h), WGS84_A + h), (k * (WGS84_B + h), WGS84_B + h)):
            rho_plant = dyn.density(x[0], x[1], x[2], r, m.p)
            rho_entry = table.density(h)
            worst = max(worst, abs(rho_plant / rho_entry - 1.0))
    print(f"msis: plant vs entry's msis-table, worst relative difference {worst:.2e}")
    assert worst < 1e-6


def test_density_pass_is_the_density_function_to_the_bit():
    """The derivative's density pass (which keeps each point's table interval between calls)
    gives dynamics.density at every point bit for bit: points below the table, inside, across
    a node, at the top node and above the table (the exp continuation), over three calls (all
    intervals new; the same; some moved by 0.4 km and 3 km)."""
    from fmu_tether import dynamics as dyn

    n = 7
    m = model("backswing", n=n, h_orbit=300.0e3, atmosphere="exponential")
    k = m.p[L.P_KN:L.P_KN + 3]
    e = np.cross(k, [1.0, 0.0, 0.0])
    e /= np.linalg.norm(e)
    dirs = [e, k, (e + k) / np.linalg.norm(e + k), (e - 0.3 * k) / np.linalg.norm(e - 0.3 * k)]
    radii = WGS84_A + np.array([-5.0e3, 89.99e3, 300.0e3, 555.5e3, 999.7e3, 1000.2e3, 1250.0e3, 420.0e3, 700.0e3])
    work = dyn.make_buffers(n)[5].copy()
    pts = np.array([dirs[j % 4] * radii[j] for j in range(n + 2)])
    for shift in (0.0, 0.0, 400.0, 3000.0):
        pts = pts + shift * pts / np.linalg.norm(pts, axis=1)[:, None] * (np.arange(n + 2) % 2)[:, None]
        y = m.y.copy()
        y[3:3 * (n + 1)] = pts[1:n + 1].ravel()
        dyn._env_points(y, n, work, pts[0].copy(), np.zeros(3), pts[n + 1].copy(), np.zeros(3))
        dyn._env_density(m.p, n, work)
        got = work[dyn.W_ENV + dyn.W_RHO * (n + 2):dyn.W_ENV + (dyn.W_RHO + 1) * (n + 2)]
        ref = np.array([dyn.density(*x, np.linalg.norm(x), m.p) for x in pts])
        assert np.array_equal(got, ref), (shift, got / ref - 1)


def test_msis_plant_flies_with_the_entrys_drag():
    """A 60 s run with atmosphere = msis (drag on the station only, d_T = 0): W_aero equals the
    work of -1/2 rho CdA |v_rel| v_rel (v_rel against the co-rotating air) on the station's
    inertial velocity, from its states, rho the entry's
    msis-table at the exact geodetic altitude (trapezoid over 2 s steps): within 1e-3 (the
    kernel's altitude is within ~5 m of the geodetic one)."""
    m = model("backswing", n=1, **LONE, h_orbit=300.0e3, CdA_S=20.0, d_T=0.0, **MSIS)
    table = _entry_msis_table(m)
    R = np.asarray(ENV.earth_frame(m.values).R_NQ)
    k = m.p[L.P_KN:L.P_KN + 3]

    def drag_power():
        x, v = station(m)
        vr = v - OMEGA_EARTH * np.cross(k, x)
        _, h = geodetic_scalar(*(R @ x))
        return 0.5 * table.density(h) * 20.0 * np.linalg.norm(vr) * (vr @ v)  # -F.v, v inertial

    P = [drag_power()]
    for _ in range(30):
        assert m.advance(2.0, 0.0)
        P.append(drag_power())
    m.refresh_outputs()
    W_ref = float(np.sum(0.5 * (np.array(P[1:]) + np.array(P[:-1]))) * 2.0)
    print(f"msis run: W_aero {m.out[O['W_aero']]:.6g} J, entry's drag work {W_ref:.6g} J "
          f"({m.out[O['W_aero']] / W_ref - 1:+.1e})")
    assert W_ref > 1.0e3
    assert m.out[O["W_aero"]] == pytest.approx(W_ref, rel=1e-3)


def test_fmu_without_pymsis_names_atmosphere_and_pymsis(tmp_path):
    """The real FMU (fmpy) in a process where ``import pymsis`` fails (``sys.modules['pymsis'] =
    None``: Python raises ImportError): atmosphere = msis is an FMI error whose message names
    the parameter and the package; the host catches it and goes on."""
    import subprocess
    import sys

    from fmu_tether.host import ensure_fmu

    script = (
        "import sys\n"
        "sys.modules['pymsis'] = None  # import pymsis raises ImportError from here on\n"
        "from fmpy import simulate_fmu\n"
        "try:\n"
        f"    simulate_fmu({str(ensure_fmu(20))!r}, start_values={{'atmosphere': 'msis'}}, stop_time=1.0)\n"
        "except Exception as exc:\n"
        "    print('host caught', type(exc).__name__)\n"
        "else:\n"
        "    print('host: no error')\n"
        "print('host alive')\n")
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "host caught" in r.stdout and r.stdout.rstrip().endswith("host alive"), r.stdout
    lines = [x for x in r.stderr.splitlines() if "invalid parameter atmosphere = 'msis'" in x]
    assert lines and "pymsis" in lines[0], r.stderr[-2000:]


# ------------------------------------------------------------------ the entry and the analysis
def test_the_entry_takes_the_plants_environment():
    from analysis.entry import plant_environment

    assert plant_environment({"gravity": "kepler", "atmosphere": "none"}) == {}  # today's entry
    env = plant_environment({"gravity": "j2", "atmosphere": "msis", "density_scale": "1.3", "F107": 200.0,
                             "F107a": 180.0, "Ap": 4.0})
    assert env == {"j2": True, "atmosphere": "msis-table", "density_scale": 1.3, "f107": 200.0, "f107a": 180.0,
                   "ap": 4.0}
    assert plant_environment({"gravity": "kepler", "atmosphere": "exponential"}) == {"j2": False,
                                                                                       "atmosphere": "exponential"}


# ------------------------------------------------------------------ through the FMU (fmpy)
def test_fmu_cut_tether_input_and_tether_cut_output():
    """The real FMU: cut_tether set before the release waits; the release at 3 s, the cut at
    the next step: tether_cut 0 -> 1, T_S 0 and the spool stopped from then on."""
    from fmu_tether.host import PlantFMU, ensure_fmu

    with PlantFMU(ensure_fmu(20), "static_release", {"release_time": 3.0}) as plant:
        rows = []
        for k in range(8):
            assert plant.step(0.0, 1.0, 0.0, False, k >= 1)
            rows.append(plant.scalars())
    rows = np.array(rows)
    assert list(rows[:, O["released"]]) == [0, 0, 1, 1, 1, 1, 1, 1]
    assert list(rows[:, O["tether_cut"]]) == [0, 0, 0, 1, 1, 1, 1, 1]
    assert np.all(rows[3:, O["T_S"]] == 0.0) and np.all(rows[:2, O["T_S"]] > 1.0)


@pytest.mark.parametrize("name, value, text", [
    ("e_orbit", "0.95", "invalid parameter e_orbit = 0.95: valid range [0, 0.9) 1"),
    ("gravity", "j3", "invalid parameter gravity = 'j3': must be one of kepler, j2"),
])
def test_fmpy_names_a_bad_environment_parameter(name, value, text, tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    from fmu_tether.host import ensure_fmu

    fmpy = Path(sys.executable).parent / "fmpy"
    r = subprocess.run([str(fmpy), "simulate", str(ensure_fmu(20)), "--start-values", name, value,
                        "--stop-time", "1"], capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert r.returncode != 0
    assert text in r.stderr


def test_analyse_reports_drag_work_altitude_loss_and_lag():
    """`tether analyse`'s environment section from a run's outputs (drag on the tether and the
    capsule only, from the vertical at 250 km): W_aero at the end; the station's semi-major
    axis drop as computed here from its state; the mean chord angle, behind the vertical."""
    from analysis.report import RunData, environment

    values = dict(P.scenario_values("static_release"), release_rule="never", h_orbit=250.0e3,
                  atmosphere="exponential", CdA_S=0.0, CdA_P=0.5)
    m = TetherModel(values, 4)
    rows, ts = [m.refresh_outputs().copy()], [0.0]
    for _ in range(60):
        assert m.advance(10.0, 0.0)
        rows.append(m.refresh_outputs().copy())
        ts.append(m.time)
    rows = np.array(rows)
    outputs = {name: rows[:, i] for name, i in O.items()}
    outputs["t"] = np.array(ts)
    env = environment(RunData(outputs, None, {}, m.orbital_rate))
    assert env["W_aero"] == rows[-1, O["W_aero"]] > 0.0

    def sma(row):
        x = row[[O["x_S"], O["y_S"], O["z_S"]]]
        v = row[[O["vx_S"], O["vy_S"], O["vz_S"]]]
        return 1.0 / (2.0 / np.linalg.norm(x) - v @ v / MU_EARTH)

    assert env["altitude_loss"] == pytest.approx(sma(rows[0]) - sma(rows[-1]), rel=1e-9, abs=1e-9)
    assert env["mean_lag"] == pytest.approx(np.mean(rows[:, O["theta_P"]]), rel=1e-12)
    assert env["mean_lag"] < 0.0
