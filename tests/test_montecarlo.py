"""Monte Carlo of a mission (real FMU + controller + entry, in process): the dispersions are
applied (release time, mass, density), a denser atmosphere lands the capsule earlier along
track, the down-/cross-range frame is checked against spherical trigonometry, and the outputs
(CSV, JSON, plots) are written."""
import csv
import json
import math

from dataclasses import replace

import numpy as np
import pytest

from cosim import plants
from cosim.config import RunConfig
from optimisation import montecarlo as MC
from optimisation.executor import make_executor
from optimisation.mission import down_cross_range, great_circle
from orbit.constants import R_EARTH


@pytest.fixture(scope="module", autouse=True)
def _free_cached_plants():
    yield
    plants.clear_cache()


def test_down_cross_range_frame():
    """A point reached by flying d along the heading is (d, 0); one to the right is (0, +d)
    (the destination formula of spherical trigonometry, independent of the projection code)."""
    R = R_EARTH

    def dest(lat, lon, brg, d):
        p1, l1, a = math.radians(lat), math.radians(lon), d / R
        p2 = math.asin(math.sin(p1) * math.cos(a) + math.cos(p1) * math.sin(a) * math.cos(brg))
        l2 = l1 + math.atan2(math.sin(brg) * math.sin(a) * math.cos(p1), math.cos(a) - math.sin(p1) * math.sin(p2))
        return math.degrees(p2), math.degrees(l2)

    lat0, lon0, hd = -9.8, 75.5, math.radians(143.4)
    dr, cr = down_cross_range(*dest(lat0, lon0, hd, 150e3), lat0, lon0, hd)
    assert dr == pytest.approx(150e3, rel=1e-9) and abs(cr) < 1e-3
    dr, cr = down_cross_range(*dest(lat0, lon0, hd + math.pi / 2, 20e3), lat0, lon0, hd)
    assert cr == pytest.approx(20e3, rel=1e-9) and abs(dr) < 1e-3
    assert great_circle(0, 0, 0, 90)[0] == pytest.approx(math.pi / 2)


def test_montecarlo_of_a_landing_static_release(tmp_path):
    cfg = RunConfig(scenario="static_release", t_end=12.0, law="passive", overrides={"h_orbit": 250e3}).validate()
    sig = MC.sigmas_for(cfg, {"density_scale": 0.3, "M_P": 0.0})
    assert set(sig) == {"release_time", "density_scale", "M_P"}  # no theta_0: the tether hangs
    with pytest.raises(ValueError, match="unknown dispersion"):
        MC.sigmas_for(cfg, {"wind": 1.0})
    ex = make_executor(workers=0)
    try:
        doc = MC.run_montecarlo(cfg, 4, ex, sigmas=sig, seed=3)
    finally:
        ex.close()
    rows = doc["rows"]
    assert doc["t_release_nominal"] == pytest.approx(10.0)
    assert MC.draw(cfg, 4, sig, 3) == [{k[2:]: r[k] for k in r if k.startswith("d_")} for r in rows]
    for r in rows:
        assert r["status"] == "ok" and r["landed"]
        assert r["t_release"] == pytest.approx(round((10.0 + r["d_release_time"]) / 0.01) * 0.01, abs=1e-9)
    # a denser atmosphere brings the capsule down earlier: down-range falls with the density error
    d = np.array([r["d_density_scale"] for r in rows])
    dr = np.array([r["down_range"] for r in rows])
    assert np.corrcoef(d, dr)[0, 1] < -0.8
    land = doc["summary"]["landing"]
    assert land["std_down"] > 10 * land["std_cross"]  # the dispersion is along the track
    paths = MC.write_outputs(doc, tmp_path)
    names = {p.name for p in paths}
    assert names == {"runs.csv", "montecarlo.json", "perigee_dispersion.png", "landing_dispersion.png"}
    with open(tmp_path / "runs.csv") as f:
        assert len(list(csv.DictReader(f))) == 4
    assert json.loads((tmp_path / "montecarlo.json").read_text())["summary"]["landed"] == 4


def test_aim_rejects_bad_targets_clearly():
    from optimisation import aim as A

    assert A.parse_target("perigee=170") == 170e3
    for bad, msg in (("apogee=3", "expected perigee=ALT_KM"), ("perigee=abc", "not a number"),
                     ("perigee=nan", "not a finite")):
        with pytest.raises(ValueError, match=msg):
            A.parse_target(bad)
    ex = make_executor(workers=0)
    with pytest.raises(ValueError, match="must be between 0 and the station"):
        A.Aim(RunConfig(scenario="dynamic_release"), 500e3, ex)
    with pytest.raises(ValueError, match="does not release at the vertical"):
        A.Aim(RunConfig(scenario="static_release"), 100e3, ex)


def test_pay_out_rate_dispersion_applies_to_deployment_and_changes_the_config():
    """v_pay (relative) applies to law deployment only and lands in RunConfig.deployment (floored
    at 5 %); brake_F0 only with the brake deployer (no mission flown)."""
    dyn = RunConfig(scenario="dynamic_release").validate()
    assert "v_pay" not in MC.applicable(dyn) and "brake_F0" not in MC.applicable(dyn)
    with pytest.raises(ValueError, match="does not apply"):
        MC.sigmas_for(dyn, {"v_pay": 0.05})
    cfg = RunConfig(scenario="deployment", law="deployment", deployment={"L_target": 3.0e3}).validate()
    names = MC.applicable(cfg)
    assert "v_pay" in names and "v_eject" in names and "brake_F0" not in names
    sig = MC.sigmas_for(cfg, {"v_pay": 0.05})
    assert sig["v_pay"] == 0.05
    v_pay0 = cfg.deployment_params()["v_pay"]
    c, _ = MC.dispersed(cfg, 100.0, {"v_pay": 0.1}, {})
    assert c.deployment["v_pay"] == pytest.approx(v_pay0 * 1.1) and c.deployment["L_target"] == 3.0e3
    assert c.deployment_params()["v_pay"] == pytest.approx(v_pay0 * 1.1)
    assert cfg.deployment.get("v_pay") is None  # the base config is untouched
    c, _ = MC.dispersed(cfg, 100.0, {"v_pay": -3.0}, {})  # never a stopped or reversed pay-out
    assert c.deployment["v_pay"] == pytest.approx(0.05 * v_pay0)
    devs = MC.draw(cfg, 6, sig, 1)
    vals = {MC.dispersed(cfg, 100.0, d, {})[0].deployment["v_pay"] for d in devs}
    assert len(vals) == 6  # every draw changes the run's pay-out rate
    brk = RunConfig(scenario="deployment", law="deployment", overrides={"deployer": "brake"}).validate()
    assert brk.deployment_params()["deployer"] == "brake" and "brake_F0" in MC.applicable(brk)
    c, _ = MC.dispersed(brk, 100.0, {"brake_F0": 3.0}, {})
    assert c.deployment["brake_F0"] == pytest.approx(brk.deployment_params()["brake_F0"] + 3.0)
    c, _ = MC.dispersed(brk, 100.0, {"brake_F0": -1e9}, {})
    assert c.deployment["brake_F0"] == 0.0


def test_aim_deployment_problem_set_up_and_one_short_evaluation():
    """law deployment aims the pay-out (v_pay <= v_eject, a_stop) instead of theta_0/k2n; the
    variables land in RunConfig.deployment; one 3 km deployment through the objective/constraint
    (real FMU + controller, rule vertical after the stop)."""
    from cosim.config import DEPLOYMENT_K1N, DEPLOYMENT_K2N
    from optimisation import aim as A

    base = RunConfig(scenario="deployment", law="deployment", deployment={"L_target": 3.0e3})
    base = base.with_normalised_gains(DEPLOYMENT_K1N, DEPLOYMENT_K2N).validate()
    ex = make_executor(workers=0)
    try:
        aim = A.make_aim(base, 300e3, ex)
        assert isinstance(aim, A.AimDeployment) and aim.NAMES == ("v_pay", "a_stop")
        v_ej = base.plant_values()["v_eject"]
        assert aim.BOUNDS[0][1] == v_ej and aim.x0 == (base.deployment_params()["v_pay"], 0.02)
        c = aim.config(5.0, 0.03)
        d = c.deployment_params()
        assert (d["v_pay"], d["a_stop"], d["L_target"]) == (5.0, 0.03, 3.0e3)
        assert c.horizon() >= 3.0e3 / 5.0 + 5.0 / 0.06 + A.T_SWING - c.step and c.gains == base.gains
        with pytest.raises(ValueError, match="outside its bounds"):
            A.make_aim(base, 300e3, ex, x0=(v_ej + 1.0, 0.02))
        with pytest.raises(ValueError, match="law deployment"):
            A.AimDeployment(replace(base, law="longitudinal"), 300e3, ex)
        assert isinstance(A.make_aim(RunConfig(scenario="dynamic_release"), 170e3, ex), A.Aim)
        # one evaluation through the objective/constraint (a 3 km deployment)
        r = aim._eval([aim.x0])[0]
        assert r["status"] == "ok" and r["released"] and aim.runs == 1
        assert r["t_release"] > 3.0e3 / aim.x0[0]  # after the stop (rule vertical needs dL_dep = 0)
        aim.J0 = r["J_L"]
        f0, c0 = aim._fc(r)
        assert f0 == 1.0 and c0 == pytest.approx((r["perigee_alt"] - 300e3) / A.PERIGEE_UNIT)
        assert r["perigee_alt"] < base.plant_values()["h_orbit"]  # released below the station
    finally:
        ex.close()
