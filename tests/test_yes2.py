"""The staged deployment law with the real FMU: a two-stage run with a real hold releases only
after the last stage, at the vertical (a short synthetic case, not the 2.5 h YES2 mission); the
stage changes and the arming are in the recording and in `tether analyse`; the perigee from the
release state matches two-body vis-viva.

Independent references: the chord angle's sign change in the recorded outputs (the vertical),
vis-viva from the recorded ECI state of the capsule, and the rigid-rod libration with variable
length along the recorded chord length."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cosim import plants
from cosim.config import RunConfig
from cosim.loop import simulate
from orbit.constants import MU_EARTH, R_EARTH

#: dynamic_release (20 km, 0.6 rad ahead): the chord swings back through the vertical at ~877 s,
#: inside the 900 s hold; then 200 m more of pay-out; the next back-swing through the vertical
#: (~one libration period later) is the first the rule may take
STAGES = '[{"hold": 900}, {"payout": 20200, "v_pay": 1.0, "a_stop": 0.01}]'


@pytest.fixture(scope="module")
def staged(tmp_path_factory):
    rec = tmp_path_factory.mktemp("staged") / "staged.mcap"
    # 1 s communication steps: the paper's laws are off (gains 0), the FMU sub-steps internally,
    # and the release is decided per sample (the assertions allow one step)
    cfg = RunConfig(scenario="dynamic_release", law="deployment", t_end=4400.0, step=1.0,
                    gains={"k1": 0.0, "k2": 0.0, "k3": 0.0, "k4": 0.0, "ks": 0.0},
                    overrides={"L_max": 21000.0}, deployment={"deploy_stages": STAGES}, release_rule="vertical")
    try:
        res = simulate(cfg, record=rec, record_every=1)
    finally:
        plants.clear_cache()
    assert res.status == "ok", res.message
    from analysis.report import load_run, summarise

    run = load_run(rec)
    return cfg, run, summarise(run)


def test_two_stage_run_with_a_hold_releases_after_the_last_stage_at_the_vertical(staged):
    cfg, run, summary = staged
    o, c = run.outputs, run.commands
    t, th, rel = (np.asarray(o[k], float) for k in ("t", "theta_P", "released"))
    st = summary["stages"]
    assert [s["kind"] for s in st["stages"]] == ["hold", "payout"]
    hold, pay = st["stages"]
    assert hold["t_start"] == 0.0 and hold["t_end"] == pytest.approx(900.0, abs=0.2)
    # the chord crossed the vertical swinging back during the hold, and nothing was released
    in_hold = (t > 0) & (t < hold["t_end"])
    cross = np.flatnonzero((th[:-1] > 0) & (th[1:] <= 0) & in_hold[1:])
    assert cross.size >= 1
    assert not (rel[t <= pay["t_end"]] > 0.5).any()
    assert pay["L_end"] == pytest.approx(20200.0, abs=0.05)
    assert st["t_armed"] == pytest.approx(pay["t_end"], abs=1e-9)
    # released at the first back-swing through the vertical after the last stage ended
    after = np.flatnonzero((t[1:] > st["t_armed"]) & (th[:-1] > 0) & (th[1:] <= 0))
    assert after.size >= 1
    t_cross = t[after[0] + 1]
    mis = summary["mission"]
    assert mis["released"] and st["t_release"] is not None
    assert t_cross - cfg.step - 1e-9 <= mis["t_release"] <= t_cross + 1e-9
    assert mis["t_release"] > hold["t_end"] + 2000.0  # a libration period later, not in the hold
    # the stage status travelled with every command: stage 0 in the hold, 1 paying out, 2 = finished
    assert set(np.unique(c["deploy_stage"])) == {0.0, 1.0, 2.0}
    assert np.all(np.asarray(c["v_reel"])[np.asarray(c["deploy_stage"]) != 1.0] == 0.0)
    assert st["t_cut"] is None  # cut_tether not set


def test_perigee_from_the_release_state_matches_vis_viva(staged):
    _, run, summary = staged
    o = run.outputs
    i = int(np.argmax(np.asarray(o["released"]) > 0.5))
    r = np.array([o[k][i] for k in ("x_P", "y_P", "z_P")])
    v = np.array([o[k][i] for k in ("vx_P", "vy_P", "vz_P")])
    rn, vn = np.linalg.norm(r), np.linalg.norm(v)
    a = 1.0 / (2.0 / rn - vn * vn / MU_EARTH)  # vis-viva
    h = np.linalg.norm(np.cross(r, v))
    e = math.sqrt(max(0.0, 1.0 - h * h / (MU_EARTH * a)))
    assert abs(a * (1.0 - e) - R_EARTH - o["perigee_alt_P"][i]) < 1.0


#: communication step of the stage-2 test [s] (the mission's is 0.01 s; the winch pay-out rate
#: is the smooth ramp-and-taper of the stage, so 0.1 s samples give the same motion)
STAGE2_STEP = 0.1


@pytest.fixture(scope="module")
def stage2():
    """The yes2 scenario's own stage 2 from the end of the hold: the yes2 plant hanging at 3.5 km,
    the ramped pay-out to 31.7 km, the stop, the back-swing to the vertical (released there)."""
    from fmu_tether.params import SCENARIOS

    stage = SCENARIOS["yes2"]["_deployment"]["deploy_stages"][-1]
    assert "payout" in stage and stage["payout"] == 31.7e3
    cfg = RunConfig(scenario="yes2", law="deployment", t_end=4600.0, step=STAGE2_STEP,
                    gains={"k1": 0.0, "k2": 0.0, "k3": 0.0, "k4": 0.0, "ks": 0.0},
                    overrides={"L_T": 3500.0, "v_eject": 0.0},
                    deployment={"deploy_stages": json.dumps([stage]), "cut_tether": False})
    try:
        res = simulate(cfg, sample_every=int(round(1.0 / STAGE2_STEP)),
                       sampled=("d_SP", "theta_P", "L_dep", "dL_dep", "released", "T_S"))
    finally:
        plants.clear_cache()
    assert res.status == "ok", res.message
    return cfg, res.samples


def test_stage2_swing_follows_the_rigid_rod_along_the_chord_length(stage2):
    """theta'' = -2 (d'/d)(theta' - Omega) - 3 Omega^2 sin(theta) cos(theta) along the recorded
    chord length d(t) (scipy): the swing ahead during the pay-out (~40 deg, the flight's) and the
    back-swing after the stop agree within 3 deg up to the release; the tether is taut (T_S > 0)
    at every 1 s sample from the start of the pay-out to the release."""
    cfg, s = stage2
    t, d, th, rel, T = (np.asarray(s[k], float) for k in ("t", "d_SP", "theta_P", "released", "T_S"))
    i_rel = int(np.argmax(rel > 0.5))
    assert rel[-1] > 0.5 and i_rel > 0
    m = slice(0, i_rel)
    L = np.asarray(s["L_dep"])
    t_stop = t[np.flatnonzero(np.asarray(s["dL_dep"]) > 0)[-1]]
    assert 500.0 < t_stop < t[i_rel]
    assert L[-1] == pytest.approx(31.7e3, abs=0.05)
    W = math.sqrt(MU_EARTH / (R_EARTH + cfg.plant_values()["h_orbit"]) ** 3)
    dd = np.gradient(d, t)

    def f(tt, y):
        di, ddi = np.interp(tt, t, d), np.interp(tt, t, dd)
        return [y[1], -2.0 * ddi / di * (y[1] - W) - 3.0 * W * W * math.sin(y[0]) * math.cos(y[0])]

    sol = solve_ivp(f, (t[0], t[i_rel - 1]), [th[0], 0.0], t_eval=t[m], rtol=1e-9, atol=1e-11, max_step=2.0)
    assert sol.success
    err = np.degrees(np.abs(sol.y[0] - th[m]))
    assert math.radians(35.0) < th[m].max() < math.radians(45.0)  # ~40 deg ahead, the flight's
    assert err.max() < 3.0, err.max()
    taut = (t > 0.0) & (t < t[i_rel])
    assert np.all(T[taut] > 0.0), f"slack at t = {t[taut & (T <= 0.0)][:5]} s"
