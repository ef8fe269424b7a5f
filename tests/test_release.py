"""The release decided by the controller (control.release): the pure rules, and system runs of
the real FMU + controller (offline loop): static release from the hanging tether, dynamic release
after the 0.6 rad back-swing, checked against vis-viva and the rigid-rod estimate
(orbit.release), and the controller's decision against the FMU's own rule."""
import math

import numpy as np
import pytest

from cosim import plants
from cosim.config import RunConfig, controller_parameters
from cosim.loop import simulate
from fmu_tether.layout import O
from control.laws import WinchController
from control.release import ReleaseDecider
from orbit import release as estimates
from orbit.constants import MU_EARTH as MU
from orbit.constants import R_EARTH as R_E

MISSION = ("released", "t_release", "perigee_alt_P", "apogee_alt_P", "theta_P", "dL_dep",
           "x_P", "y_P", "z_P", "vx_P", "vy_P", "vz_P", "x_S", "y_S", "z_S")


@pytest.fixture(scope="module", autouse=True)
def _free_cached_plants():
    yield
    plants.clear_cache()


# ------------------------------------------------------------------ the pure rules
def test_rule_time_latched_and_repeats():
    d = ReleaseDecider("time", 0.05)
    got = [d.decide(k * 0.01) for k in range(10)]
    assert got == [False] * 5 + [True] * 5  # first sample with t >= 0.05 s, then latched
    assert d.t_decided == 0.05
    assert d.decide(0.09) is True  # a repeated sample time answers the same
    assert d.decide(0.0) is False  # an earlier time starts a new run


def test_rule_vertical_needs_the_back_swing_and_stopped_payout():
    d = ReleaseDecider("vertical")
    # swinging forward through the vertical (- to +) does not release; paying out does not either
    for t, th, dL in [(0, -0.2, 0.0), (1, 0.1, 0.0), (2, 0.05, 8.0), (3, -0.01, 8.0), (4, 0.02, 0.0)]:
        assert d.decide(t, th, dL) is False
    assert d.decide(5, 0.0, 0.0) is True  # > 0 -> <= 0 with dL_dep == 0
    assert d.decide(6, 0.3, 0.0) is True  # latched


def test_hand_release_goes_with_the_next_sample_and_rule_never():
    d = ReleaseDecider("never")
    assert not d.active and d.decide(0.0, 0.5) is False
    d.request()
    assert d.active
    assert d.decide(0.01) is True and d.t_decided == 0.01
    with pytest.raises(ValueError, match="release_rule must be one of"):
        ReleaseDecider("sometimes")
    with pytest.raises(ValueError, match="release_time = -1 is out of range"):
        ReleaseDecider("time", -1)


def test_controller_parameters_carry_the_scenarios_rule_and_the_fmu_rule_is_off():
    cfg = RunConfig(scenario="dynamic_release", t_end=1.0)
    p = controller_parameters(cfg)
    assert (p["release_rule"], p["release_time"]) == ("vertical", 0.0)
    assert cfg.fmu_overrides()["release_rule"] == "never"
    c = WinchController(**p)
    assert c.command(0.0, 1.0, 0.0, 0.0, 0.0, theta_P=0.1).release is False
    assert c.command(0.01, 1.0, 0.0, 0.0, 0.0, theta_P=-0.1).release is True
    with pytest.raises(ValueError, match="release_rule"):
        RunConfig(scenario="static_release", t_end=1.0, release_rule="soon").validate()


# ------------------------------------------------------------------ system runs
def _mission(scenario, t_end, every, **kw):
    cfg = RunConfig(scenario=scenario, t_end=t_end, law="passive", **kw).validate()
    res = simulate(cfg, sample_every=every, sampled=MISSION)
    assert res.status == "ok", res.message
    return cfg, res.samples


def _at_release(s):
    """The first sample after the release: the capsule's free state (the release only cuts)."""
    i = int(np.argmax(s["released"] > 0.5))
    assert s["released"][i] > 0.5
    return i


def _vis_viva_perigee(r, v):
    """Perigee altitude [m] of the two-body orbit of (r, v): independent of the plant's output."""
    r, v = np.asarray(r), np.asarray(v)
    rn = np.linalg.norm(r)
    a = 1.0 / (2.0 / rn - v @ v / MU)
    h = np.cross(r, v)
    e = math.sqrt(max(0.0, 1.0 - (h @ h) / (MU * a)))
    return a * (1.0 - e) - R_E


def test_static_release_perigee_is_vis_viva_and_about_7L_below():
    """Hanging 20 km tether, released by the controller's rule `time` at 10 s: the perigee
    output equals vis-viva of the ECI state, and lies ~7 L below the station (the capsule
    moves at the station's angular rate 2L lower: the drop to the perigee is ~ (1 + 6) L)."""
    cfg, s = _mission("static_release", 12.0, 10)
    i = _at_release(s)
    assert s["t_release"][i] == pytest.approx(10.0, abs=1e-9)
    r = [s[k][i] for k in ("x_P", "y_P", "z_P")]
    v = [s[k][i] for k in ("vx_P", "vy_P", "vz_P")]
    per = _vis_viva_perigee(r, v)
    assert s["perigee_alt_P"][i] == pytest.approx(per, abs=1.0)  # 1 m of 260 km
    h_S = math.hypot(s["x_S"][i], s["y_S"][i], s["z_S"][i]) - R_E
    L = cfg.plant_values()["L_T"]
    drop = (h_S - per) / L
    assert 6.5 < drop < 7.3, drop
    est = estimates.static_release(L, h_orbit=cfg.plant_values()["h_orbit"])
    assert per == pytest.approx(est.perigee_alt, abs=2e3)  # elastic stretch + tether mass: ~0.5 km


def test_dynamic_release_at_the_vertical_lower_than_static_and_rigid_rod():
    """The back-swing from 0.6 rad, released by the controller where the chord crosses the
    vertical: far lower perigee than the static release of the same length, and within 1.5 km
    of the rigid-rod estimate (tether mass and elasticity: the rod neglects both; measured ~0.25 km)."""
    cfg, s = _mission("dynamic_release", 900.0, 50)
    i = _at_release(s)
    t_rel = s["t_release"][i]
    assert 850.0 < t_rel < 900.0
    assert s["theta_P"][i - 1] > 0.0  # the sample before: still ahead
    per = s["perigee_alt_P"][i]
    r = [s[k][i] for k in ("x_P", "y_P", "z_P")]
    v = [s[k][i] for k in ("vx_P", "vy_P", "vz_P")]
    assert per == pytest.approx(_vis_viva_perigee(r, v), abs=1.0)
    vals = cfg.plant_values()
    static = estimates.static_release(vals["L_T"], h_orbit=vals["h_orbit"])
    est = estimates.dynamic_release(vals["L_T"], vals["theta_0"], h_orbit=vals["h_orbit"])
    assert per < static.perigee_alt - 50e3
    assert per == pytest.approx(est.perigee_alt, abs=1.5e3), (per, est.perigee_alt)


def test_controller_release_equals_the_fmus_own_rule_bit_for_bit():
    """The same dynamic release with the FMU's rule `vertical` (plant alone, F_act = 0) and with
    the controller's rule (FMU rule off, law passive: F_act = 0): same release time, same state."""
    from fmu_tether.host import PlantFMU

    cfg = RunConfig(scenario="dynamic_release", t_end=880.0, law="passive").validate()
    res = simulate(cfg, sample_every=88000, sampled=MISSION)
    ctl = {k: v[-1] for k, v in res.samples.items()}
    path = plants.fmu_path(cfg)
    p = PlantFMU(str(path), "dynamic_release", {})
    try:
        for _ in range(88000):
            assert p.step(0.0, 0.01)
        sc = p.scalars()
    finally:
        p.close()
    assert sc[O["released"]] == 1.0 and ctl["released"] == 1.0
    for k in ("t_release", "x_P", "y_P", "vx_P", "vy_P", "perigee_alt_P"):
        assert sc[O[k]] == ctl[k], k


def test_chord_pitch_rate_matches_the_finite_difference_of_theta_P():
    """The joint `chord_pitch` velocity (msgs_conv.convert.chord_rate from the ECI states) is
    the time derivative of the plant's theta_P output (central differences, 0.05 s)."""
    from msgs_conv.convert import chord_rate

    keys = MISSION + ("vx_S", "vy_S", "vz_S")
    cfg = RunConfig(scenario="backswing", t_end=200.0, law="passive").validate()
    res = simulate(cfg, sample_every=5, sampled=keys)
    s = res.samples
    rate = np.array([chord_rate((s["x_S"][j], s["y_S"][j], s["z_S"][j]), (s["vx_S"][j], s["vy_S"][j], s["vz_S"][j]),
                                (s["x_P"][j], s["y_P"][j], s["z_P"][j]), (s["vx_P"][j], s["vy_P"][j], s["vz_P"][j]))
                     for j in range(len(s["t"]))])
    fd = np.gradient(s["theta_P"], s["t"])
    inner = slice(1, -1)
    scale = np.max(np.abs(fd[inner]))
    assert scale > 1e-4  # the swing moves (about 1e-3 rad/s)
    assert np.max(np.abs(rate[inner] - fd[inner])) < 1e-3 * scale
