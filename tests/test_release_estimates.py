"""Rigid-rod release estimates (orbit.release) against independent computations: a two-body
integration for the perigee, the small-L expansion, the dumbbell limit and the plant's
quarter libration period."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from orbit import release as estimates

MU, RE, H = estimates.MU_EARTH, estimates.R_EARTH, estimates.H_ORBIT
RS = RE + H
OMEGA = math.sqrt(MU / RS ** 3)


def _min_radius_two_body(r, v_t):
    """Perigee radius by integrating the two-body motion over one period (independent of vis-viva)."""
    def f(t, y):
        rr = math.hypot(y[0], y[1])
        return [y[2], y[3], -MU * y[0] / rr ** 3, -MU * y[1] / rr ** 3]

    T = 2 * math.pi * math.sqrt(r ** 3 / MU)
    sol = solve_ivp(f, (0, T), [r, 0, 0, v_t], method="DOP853", rtol=1e-12, atol=1e-6, dense_output=True)
    t = np.linspace(0, T, 20001)
    y = sol.sol(t)
    return float(np.min(np.hypot(y[0], y[1])))


@pytest.mark.parametrize("L", [5e3, 20e3])
def test_static_perigee_equals_two_body_flight(L):
    est = estimates.static_release(L)
    assert est.v_t == pytest.approx(OMEGA * (RS - L), rel=1e-14)
    assert est.apogee_alt == pytest.approx(H - L, abs=1e-3)  # released at the apogee
    rp = _min_radius_two_body(RS - L, est.v_t)
    assert est.perigee_alt + RE == pytest.approx(rp, abs=2.0)


def test_static_drop_is_about_7L_and_matches_the_expansion():
    res = []
    for L in (1e3, 2e3, 4e3):
        drop = H - estimates.static_release(L).perigee_alt
        assert drop / L == pytest.approx(7.0, rel=5e-3)  # 7 - 30 L / R_S
        res.append(drop - estimates.static_drop_expansion(L))
    # the residual of 7L - 30L^2/R is third order: doubling L multiplies it by ~8, coefficient ~116 x^3 R
    assert res[1] / res[0] == pytest.approx(8.0, rel=0.02)
    assert res[2] / res[1] == pytest.approx(8.0, rel=0.02)
    x = 4e3 / RS
    assert res[2] / (x ** 3 * RS) == pytest.approx(116.0, rel=0.03)


def test_dynamic_release_lower_than_static_and_swing_rate():
    s = estimates.static_release(20e3)
    prev = s.perigee_alt
    for th in (0.2, 0.6, 1.0, 1.4):
        d = estimates.dynamic_release(20e3, th)
        assert d.perigee_alt < prev  # larger amplitude, lower perigee
        prev = d.perigee_alt
        assert d.dtheta < 0 and d.v_t < s.v_t
    # the swing rate tends to the dumbbell's sqrt(3) Omega sin(theta_0) for L << R
    for th in (0.3, 0.6, 1.2):
        exact = estimates.swing_rate_at_vertical(500.0, th)
        assert exact == pytest.approx(math.sqrt(3) * OMEGA * math.sin(th), rel=1e-3)
    # the ISS case of the issue: about 186 km after the 0.6 rad back-swing of a 20 km tether
    assert estimates.dynamic_release(20e3, 0.6).perigee_alt == pytest.approx(186e3, abs=2e3)


def test_back_swing_reaches_the_vertical_after_a_quarter_libration():
    """Integrate the rod's equation of motion L^2 theta'' = -U'(theta) in the rotating frame from rest
    at 0.6 rad: the rate at the vertical is the energy integral's, reached after the dumbbell's
    quarter libration period K(sin theta_0) / (sqrt(3) Omega) (a pendulum in 2 theta; about 880 s,
    the plant's back-swing cut-off is "about 800 s")."""
    from scipy.special import ellipk

    L, th0 = 20e3, 0.6

    def U(th):
        rho2 = RS ** 2 - 2 * RS * L * math.cos(th) + L ** 2
        return -MU / math.sqrt(rho2) - 0.5 * OMEGA ** 2 * rho2

    def f(t, y):
        h = 1e-6
        dU = (U(y[0] + h) - U(y[0] - h)) / (2 * h)
        return [y[1], -dU / L ** 2]

    ev = lambda t, y: y[0]  # noqa: E731
    ev.terminal = True
    sol = solve_ivp(f, (0, 3000), [th0, 0.0], method="DOP853", rtol=1e-10, atol=1e-12, events=ev)
    t_v, rate = sol.t_events[0][0], sol.y_events[0][0][1]
    assert t_v == pytest.approx(ellipk(math.sin(th0) ** 2) / (math.sqrt(3) * OMEGA), rel=3e-3)
    assert -rate == pytest.approx(estimates.swing_rate_at_vertical(L, th0), rel=1e-6)


def test_length_for_perigee_and_the_half_length_claim():
    for hp in (250e3, 150e3):
        Ls = estimates.length_for_perigee(hp, "static")
        assert estimates.static_release(Ls).perigee_alt == pytest.approx(hp, abs=0.01)
        Ld = estimates.length_for_perigee(hp, "dynamic", 0.6)
        assert estimates.dynamic_release(Ld, 0.6).perigee_alt == pytest.approx(hp, abs=0.01)
    rows = estimates.length_table(perigee_alts=(200e3,), theta_0s=(0.3, 0.6, 1.2, math.pi / 2))
    ratios = list(rows[0]["ratio"].values())
    assert all(a > b for a, b in zip(ratios, ratios[1:]))  # larger swing, shorter tether
    # linear theory: perigee drop (7 + 4 sqrt(3) sin theta_0) L -> ratio 7 / (7 + 4 sqrt(3) sin theta_0)
    for th, q in rows[0]["ratio"].items():
        assert q == pytest.approx(7 / (7 + 4 * math.sqrt(3) * math.sin(th)), rel=0.02)
    assert ratios[-1] == pytest.approx(0.5, abs=0.01)  # "about half" holds for a 90 deg swing
    assert "| 200 |" in estimates.format_length_table(rows)
    with pytest.raises(ValueError, match="above the station"):
        estimates.length_for_perigee(500e3)
