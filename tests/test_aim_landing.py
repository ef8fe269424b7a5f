"""Aiming at a landing site (optimisation.aim.AimLanding): the last pay-out stage's end length
and the release instant are tuned until the capsule lands at the target in the entry
propagation. A short staged case stands in for the 2.5 h YES2 mission (the measured yes2 run is
in docs/mission.md): the 20 km static-release system from a 250 km station pays out 500 m more,
then is released by time; the target is the landing of a different (length, instant) flown
directly, so it is reachable."""
from __future__ import annotations

import pytest

from cosim import plants
from cosim.config import RunConfig
from optimisation.aim import AimLanding, parse_landing
from optimisation.executor import make_executor
from optimisation.mission import fly

STAGES = '[{"payout": 20500, "v_pay": 5.0, "a_stop": 0.5}]'
ENTRY = {"atmosphere": "exponential"}


def _base(h_orbit=250.0e3):
    return RunConfig(scenario="static_release", law="deployment", t_end=200.0,
                     gains={"k1": 0.0, "k2": 0.0, "k3": 0.0, "k4": 0.0, "ks": 0.0},
                     overrides={"h_orbit": h_orbit, "L_max": 25.0e3},
                     deployment={"deploy_stages": STAGES}, release_rule="time", release_time=150.0)


def test_parse_landing_refuses_bad_targets():
    assert parse_landing("landing=48.5,66.25") == (48.5, 66.25)
    for bad in ("landing=48.5", "landing=a,b", "landing=95,0", "perigee=100"):
        with pytest.raises(ValueError, match="--target"):
            parse_landing(bad)


def test_a_case_whose_perigee_stays_above_the_interface_is_refused():
    ex = make_executor(workers=0)
    try:
        with pytest.raises(ValueError, match="above the 120 km entry interface"):
            AimLanding(_base(h_orbit=400.0e3), (0.0, 0.0), ex).solve()
    finally:
        ex.close()
        plants.clear_cache()


@pytest.mark.slow
def test_aimed_landing_lands_within_10_km_of_its_target():
    ex = make_executor(workers=0)
    try:
        # the entry through the exponential atmosphere (the aim does not depend on the density
        # model; NRLMSIS below the interface costs ~3 s per evaluation)
        aim = AimLanding(_base(), (0.0, 0.0), ex, maxiter=6, entry=ENTRY)
        # the target: where a 1 km longer stage and a release 6 s later land
        tgt = fly(aim.config(20_900.0, 156.0), entry=ENTRY)
        assert tgt["landed"], tgt["message"]
        aim.lat, aim.lon = tgt["landing"]["lat"], tgt["landing"]["lon"]
        res = aim.solve()
    finally:
        ex.close()
        plants.clear_cache()
    assert res["start"]["miss"] > 30.0e3  # the start misses it clearly
    assert res["miss"] < 10.0e3 and res["hit"], res["history"]
    assert res["iterations"] <= 6


def test_an_evaluation_from_the_fork_is_the_run_from_t0():
    """The aim's evaluations continue from the base run's state before the last stage's earliest
    stop taper (the fork): the same release state, criteria and landing, bit for bit, as the same
    candidate flown from t = 0."""
    ex = make_executor(workers=0)
    try:
        aim = AimLanding(_base(), (0.0, 0.0), ex, maxiter=1, entry=ENTRY)
        aim.x0 = aim.start()
        assert aim.fork is not None and 0 < aim.fork["k"]
        x = (20_700.0, 153.0)
        r_fork = aim._eval([x])[0]
        aim.fork, aim.cache = None, {}
        r_full = aim._eval([x])[0]
    finally:
        ex.close()
        plants.clear_cache()
    assert r_fork["landed"] and r_fork["status"] == "ok"
    for k in ("t_release", "t_state", "state", "perigee_alt", "J_E", "J_L", "landing", "entry"):
        assert r_fork[k] == r_full[k], k
