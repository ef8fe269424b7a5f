"""analysis.metrics on signals with known answers, and on the plant model's own motion."""
import math

import numpy as np
import pytest

from analysis import metrics as M


def test_trapezoid_and_windows_exact_for_piecewise_linear():
    t = np.linspace(0.0, 10.0, 101)
    y = 3.0 * t + 1.0
    assert M.trapezoid(t, y) == pytest.approx(3.0 * 50.0 + 10.0, rel=1e-12)
    assert M.window_integral(t, y, 2.0, 4.0) == pytest.approx(1.5 * (16 - 4) + 2.0, rel=1e-12)
    # J_E = int (E_kin_rel + W_T) dt
    assert M.J_E(t, np.ones_like(t), t) == pytest.approx(10.0 + 50.0, rel=1e-12)
    with pytest.raises(ValueError):
        M.trapezoid(t, y[:-1])
    with pytest.raises(ValueError):
        M.window_integral(t, y, 5.0, 1.0)


def test_integral_between_and_J_L():
    t = np.linspace(0.0, 2.0, 2001)
    J = t ** 2  # a cumulative integral output
    assert M.integral_between(t, J) == pytest.approx(4.0)
    assert M.integral_between(t, J, 0.5, 1.5) == pytest.approx(2.0, rel=1e-6)
    # d = 5 + 0.1 sin(3t): 0.5*M*(dd/dt)^2 = 0.5*M*0.09 cos^2(3t)
    d = 5.0 + 0.1 * np.sin(3.0 * t)
    W = np.zeros_like(t)
    exact = 0.5 * 2.0 * 0.09 * (1.0 + np.sin(12.0) / 12.0)  # int_0^2 cos^2(3t) dt = 1 + sin(12)/12
    assert M.J_L(t, d, W, 2.0) == pytest.approx(exact, rel=1e-4)
    assert M.relative_difference(1.0, 1.001) == pytest.approx(0.001 / 1.001)
    assert M.relative_difference(0.0, 0.0) == 0.0


@pytest.mark.parametrize("nu_true,cycles", [(1.7548, 5.26), (55.81, 20.0), (6.4, 12.3)])
def test_dominant_frequency_sub_bin_accuracy(nu_true, cycles):
    om_orb = 1.1332e-3
    om = nu_true * om_orb
    T = cycles * 2 * math.pi / om
    t = np.arange(0.0, T, T / 6000)
    rng = np.random.default_rng(1)
    x = 30.0 * np.cos(om * t + 0.7) * np.exp(-t / (3 * T)) + 0.002 * t + 0.3 * rng.standard_normal(t.size)
    est = M.dominant_frequency(t, x, om_orb)
    assert est.nu == pytest.approx(nu_true, rel=1e-3)
    assert est.resolution > 0.05 * nu_true  # genuinely a few bins only: the fit does the work
    assert est.amplitude == pytest.approx(30.0 * math.exp(-0.5 / 3), rel=0.05)
    assert est.decay == pytest.approx(1 / (3 * T), rel=0.2)


def test_band_picks_weak_mode_not_a_side_lobe_of_the_strong_one():
    t = np.arange(0.0, 2000.0, 0.5)
    strong = 100.0 * np.sin(2 * math.pi * 0.050 * t)
    weak = 2.0 * np.sin(2 * math.pi * 0.0731 * t)  # 2 %: below a rectangular window's side lobes
    x = strong + weak
    top = M.dominant_frequency(t, x)
    assert top.omega == pytest.approx(2 * math.pi * 0.050, rel=1e-4)
    # search above the strong mode: the weak one is found
    w = M.dominant_frequency(t, x, band=(2 * math.pi * 0.06, 2 * math.pi * 0.2))
    assert w.omega == pytest.approx(2 * math.pi * 0.0731, rel=1e-3)
    # a band next to the strong peak that contains only its skirts finds no genuine peak
    with pytest.raises(ValueError, match="no spectral peak"):
        M.dominant_frequency(t, strong, band=(2 * math.pi * 0.053, 2 * math.pi * 0.058))
    peaks = M.spectral_peaks(t, x, k=3)
    assert peaks[0][0] == pytest.approx(2 * math.pi * 0.050, rel=1e-3)
    assert any(abs(p[0] - 2 * math.pi * 0.0731) < 2e-3 for p in peaks)


def test_frequency_bad_input():
    t = np.linspace(0, 10, 100)
    with pytest.raises(ValueError, match="constant"):
        M.dominant_frequency(t, np.ones_like(t))
    with pytest.raises(ValueError, match="16"):
        M.dominant_frequency(t[:5], t[:5])
    with pytest.raises(ValueError, match="omega_orb"):
        M.dominant_frequency(t, np.sin(t), omega_orb=0.0)
    # uneven sampling (merged/truncated recordings) is resampled, not rejected
    tu = np.sort(np.random.default_rng(0).uniform(0, 100, 3000))
    e = M.dominant_frequency(tu, np.sin(0.9 * tu))
    assert e.omega == pytest.approx(0.9, rel=1e-3)


def test_W_T_decay_rate_of_vibration_envelope():
    t = np.arange(0.0, 1000.0, 0.1)
    sigma = 2.0e-3
    slow = 50.0 + 0.2 * t  # a growing static stretch (the swing) must not hide the decay
    W = slow + 40.0 * np.exp(-sigma * t) * np.cos(2 * math.pi * t / 66.0)
    d = M.W_T_decay(t, W)
    assert d.period == pytest.approx(66.0, rel=0.02)
    assert d.rate == pytest.approx(sigma, rel=0.1)
    assert d.half_life == pytest.approx(math.log(2) / d.rate)
    assert d.ratio < 0.25
    grow = M.W_T_decay(t, slow + 40.0 * np.exp(+sigma * t) * np.cos(2 * math.pi * t / 66.0))
    assert grow.rate < 0 and grow.half_life == math.inf


def test_attitude_tumbling_slack_and_tension():
    t = np.linspace(0, 100, 1001)
    calm = 0.5 * np.sin(t / 5)
    a = M.attitude_excursions(t, calm, 0.1 * calm)
    assert not a["tumbling"] and a["max_abs_beta_P"] == pytest.approx(0.5, rel=1e-3)
    assert math.isnan(a["t_tumble"])
    spin = np.angle(np.exp(1j * 0.2 * t))  # a full rotation: wraps through +-pi
    b = M.attitude_excursions(t, spin, np.zeros_like(t))
    assert b["tumbling"] and b["t_tumble"] == pytest.approx(math.pi / 2 / 0.2, abs=0.2)
    T = np.where((t > 10) & (t < 20), 0.0, 5.0 + t)
    s = M.slack_time(t, T)
    assert s["slack_time"] == pytest.approx(10.0, abs=0.2) and s["slack_episodes"] == 1
    e = M.tension_extremes(t, T)
    assert e["T_S_min"] == 0.0 and e["T_S_max"] == pytest.approx(105.0) and e["t_T_S_max"] == 100.0


def test_string_motion_removes_the_chord():
    r = np.array([[10.0, 20.0, 30.0]] * 4)
    u_chord = np.outer([1.0, 2.0, 3.0, 4.0], [1, 2, 3]) / 4.0  # straight line to u_P at r_P = 40
    u_P = np.array([1.0, 2.0, 3.0, 4.0])
    s = M.string_motion(r, u_chord + np.array([0, 0.5, 0]), np.full(4, 40.0), u_P, 2)
    assert s == pytest.approx(np.full(4, 0.5))
    with pytest.raises(ValueError):
        M.string_motion(r, r, np.full(4, 40.0), u_P, 4)


def test_model_stationkeeping_modes():
    """The plant model itself (no FMI): first longitudinal mode and libration."""
    from fmu_tether import layout as L
    from fmu_tether import params as P
    from fmu_tether.model import TetherModel

    m = TetherModel(P.resolve("stationkeeping"), 50)
    T_orb = 2 * math.pi / m.orbital_rate
    h = 2.0
    N = int(3 * T_orb / h)
    r, u = np.empty(N), np.empty(N)
    for k in range(N):
        r[k], u[k] = m.out[L.O["r_P"]], m.out[L.O["u_P"]]
        assert m.advance(h, 0.0)
        m.refresh_outputs()
    t = h * np.arange(N)
    first = t <= T_orb
    lon = M.dominant_frequency(t[first], r[first], m.orbital_rate, band=(10, 200))
    lib = M.dominant_frequency(t, u, m.orbital_rate, band=(0.3, 5))
    assert 55.7 <= lon.nu <= 55.9
    assert lib.nu == pytest.approx(1.755, rel=0.01)


def test_deployment_metrics_on_a_synthetic_mission():
    """Pay-out 1 m/s from t = 10 s to the stop at t = 110 s, theta = 0.5 sin(pi t/200) (peak
    0.5 rad at 100 s, back through the vertical at 200 s), two slack intervals of T_S, release
    at 250 s (nothing after it counts)."""
    from analysis import metrics as M

    t = np.arange(0.0, 300.0 + 1e-9, 0.5)
    L_dep = np.clip(100.0 + (t - 10.0), 100.0, 200.0)
    dL = np.where((t >= 10.0) & (t < 110.0), 1.0, 0.0)
    th = 0.5 * np.sin(np.pi * t / 200.0)
    T = 5.0 + np.sin(t / 7.0)
    T[(t >= 20.0) & (t < 25.0)] = 0.0
    T[(t >= 50.0) & (t < 52.0)] = -0.0
    T[t > 250.0] = 99.0  # after the release: ignored
    rel = (t >= 250.0).astype(float)
    d = M.deployment_metrics(t, L_dep, dL, th, T, rel)
    assert d["t_payout_start"] == 10.0 and d["t_stop"] == 110.0 and d["deployment_time"] == 100.0
    assert d["L_start"] == 100.0 and d["L_final"] == 200.0
    assert d["theta_max"] == pytest.approx(0.5) and d["t_theta_max"] == 100.0
    assert d["t_vertical"] == pytest.approx(200.0, abs=1e-9)
    assert d["t_release"] == 250.0 and d["T_max"] < 7.0
    assert d["slack_episodes"] == 2 and d["slack_time"] == pytest.approx(7.0)
    never = M.deployment_metrics(t, L_dep * 0 + 100.0, dL * 0, th, T)
    assert math.isnan(never["deployment_time"]) and math.isnan(never["t_vertical"])
