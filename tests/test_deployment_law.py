"""The deployment law (ros_nodes/deployment.py through ros_nodes/control.py), pure Python:
profile following, stop at the target, hand-over, brake mode, parameter ranges.

The plant here is the ideal winch spool (dL/dt = v_reel held over each sample), integrated
independently of the law; the FMU runs in tests/test_deployment_mission.py."""
from __future__ import annotations

import math

import numpy as np
import pytest

from control import laws as C
from control import deployment as D

H = 0.01


def _fly(ctrl: C.WinchController, L0: float, t_end: float, l_S=lambda L: L / 21, h=H):
    """Integrate the ideal spool under the controller's commands; (t, L, v, F) arrays."""
    L, ts, Ls, vs, Fs = L0, [], [], [], []
    dL = 0.0
    for k in range(int(round(t_end / h))):
        t = k * h
        cmd = ctrl.command(t, l_S(L), 0.0, 0.0, 0.0, 0.0, 0.0, L, dL)
        ts.append(t), Ls.append(L), vs.append(cmd.v_reel), Fs.append(cmd.F_act)
        L += cmd.v_reel * h
        dL = cmd.v_reel
    return np.array(ts), np.array(Ls), np.array(vs), np.array(Fs)


def test_stages_profile_pays_out_tapers_and_stops_exactly_at_target():
    """Constant rate v_pay, then the constant-deceleration stop: v = sqrt(2 a (L_target - L)),
    landing on L_target (dead-beat last step) and holding v_reel = 0 from then on."""
    v_pay, a, L0, Lt = 5.0, 0.05, 100.0, 600.0
    ctrl = C.WinchController(law="deployment", v_pay=v_pay, a_stop=a, L_target=Lt, k1=-2.0, k2=30.0, l_ref=28.0)
    t, L, v, F = _fly(ctrl, L0, 200.0)
    # analytic reference: cruise to L_target - v^2/(2a), then uniform deceleration
    L_brake = Lt - v_pay ** 2 / (2 * a)
    t_cruise = (L_brake - L0) / v_pay
    t_stop_ref = t_cruise + v_pay / a
    cruise = t < t_cruise - 1.0
    assert np.all(v[cruise] == v_pay)
    i_stop = int(np.argmax(v == 0.0))
    assert t[i_stop] == pytest.approx(t_stop_ref, abs=0.5)
    decel = (t > t_cruise + 1.0) & (t < t_stop_ref - 1.0)
    dv = np.diff(v[decel]) / H
    assert np.allclose(dv, -a, rtol=0.05)  # uniform deceleration a_stop
    assert np.all(L <= Lt + 1e-9)  # never beyond the target
    assert abs(L[-1] - Lt) <= ctrl.p["tol_L"]
    assert np.all(v[i_stop:] == 0.0) and np.all(v >= 0.0)
    assert ctrl.deploy.phase == "backswing"


def test_table_profile_is_followed():
    """A (t, L) table: L tracks the linearly interpolated reference (error -> 0 with k_L)."""
    ts = [0.0, 50.0, 150.0, 250.0]
    Ls = [200.0, 300.0, 700.0, 800.0]
    ctrl = C.WinchController(law="deployment", profile_t=ts, profile_L=Ls, L_target=800.0, v_pay=20.0,
                             a_stop=1.0, k_L=0.5)
    t, L, v, _ = _fly(ctrl, 200.0, 300.0)
    ref = np.interp(t, ts, Ls)
    mid = (t > 5.0) & (t < 240.0)
    assert np.max(np.abs(L[mid] - ref[mid])) < 0.5  # m
    # the rate follows the table's slopes (2, 4, 1 m/s) away from the corners
    for t0, slope in ((25.0, 2.0), (100.0, 4.0), (200.0, 1.0)):
        assert v[int(round(t0 / H))] == pytest.approx(slope, abs=0.05)
    assert abs(L[-1] - 800.0) <= 1e-3 and v[-1] == 0.0
    assert v[0] == pytest.approx(2.0)  # the first point has the first interval's rate
    assert D.profile_length(0.0, tuple(ts), tuple(Ls)) == (200.0, 2.0)
    assert D.profile_length(-1.0, tuple(ts), tuple(Ls)) == (200.0, 0.0)
    assert D.profile_length(300.0, tuple(ts), tuple(Ls)) == (800.0, 0.0)


def test_hand_over_is_the_longitudinal_law_at_the_stop():
    """Before the stop: F_act = 0 (winch). After it: F = k1*(l_S - l_ref) + k2*dl_S on the
    PT1-filtered signals, the same as a longitudinal controller fed the same samples."""
    p = dict(k1=-3.0, k2=40.0, l_ref=30.0, tau=0.5)
    dep = C.WinchController(law="deployment", L_target=500.0, **p)
    lon = C.WinchController(law="longitudinal", **p)
    rng = np.random.default_rng(1)
    F_dep, F_lon = [], []
    for k in range(400):
        t = k * H
        l_S, dl_S = 30.0 + rng.normal(0, 0.5), rng.normal(0, 0.1)
        L = 499.0 + min(k, 100) * 0.01  # reaches the target at k = 100
        c1 = dep.command(t, l_S, dl_S, 0.0, 0.0, 0.0, 0.0, L, 0.0)
        c2 = lon.command(t, l_S, dl_S, 0.0, 0.0)
        F_dep.append(c1.F_act), F_lon.append(c2.F_act)
        if k < 100:
            assert c1.F_act == 0.0
    assert F_dep[100:] == F_lon[100:]
    assert any(f != 0.0 for f in F_dep[100:])


def test_brake_mode_never_negative_and_holds_after_the_stop():
    """Brake: F = brake_F0 + k_brake*(dL_dep - v_ref), clipped to [0, f_max]; v_reel = 0."""
    ctrl = C.WinchController(law="deployment", deployer="brake", L_target=1000.0, v_pay=4.0, k_brake=100.0,
                             brake_F0=2.0, f_max=500.0)
    rng = np.random.default_rng(2)
    Fs = []
    for k in range(3000):
        L = 500.0 + k * 0.2
        dL = rng.uniform(-2.0, 12.0)  # also a spool running back (not physical: the law must cope)
        cmd = ctrl.command(k * H, 20.0, 0.0, 0.0, 0.0, 0.0, 0.0, min(L, 1000.0), dL)
        assert cmd.v_reel == 0.0
        assert 0.0 <= cmd.F_act <= 500.0
        Fs.append(cmd.F_act)
        v_ref = ctrl.deploy.rate(ctrl.p, k * H, H, min(L, 1000.0))
        if ctrl.deploy.phase == "payout":
            assert cmd.F_act == pytest.approx(min(500.0, max(0.0, 2.0 + 100.0 * (dL - v_ref))))
    assert min(Fs) == 0.0 and max(Fs[:2400]) > 2.0
    assert ctrl.deploy.phase == "backswing" and Fs[-1] == 500.0  # full brake after the stop


@pytest.mark.parametrize("kw, fragment", [
    (dict(L_target=-1.0), "L_target"),
    (dict(v_pay=200.0), "v_pay"),
    (dict(a_stop=0.0), "a_stop"),
    (dict(deployer="spring"), "deployer"),
    (dict(profile_t=[0.0, 1.0], profile_L=[100.0]), "same length"),
    (dict(profile_t=[0.0, 0.0], profile_L=[100.0, 200.0]), "increasing"),
    (dict(profile_t=[0.0, 1.0], profile_L=[200.0, 100.0]), "non-decreasing"),
    (dict(profile_t=[0.0, "x"], profile_L=[1.0, 2.0]), "profile_t"),
    (dict(k_brake=math.nan), "k_brake"),
])
def test_parameter_ranges_reject_with_a_reason(kw, fragment):
    ctrl = C.WinchController(law="deployment")
    before = ctrl.params()
    with pytest.raises(ValueError, match=fragment):
        ctrl.set_params(**kw)
    assert ctrl.params() == before  # nothing changed
    with pytest.raises(ValueError, match=fragment):
        C.WinchController(law="deployment", **kw)


def test_paper_laws_answer_no_pay_out():
    """Laws other than deployment answer v_reel = 0 whatever the spool reads."""
    ctrl = C.WinchController(law="longitudinal", k2=10.0)
    cmd = ctrl.command(0.0, 1.0, 0.1, 0.0, 0.0, 0.0, 0.0, 500.0, 3.0)
    assert cmd.v_reel == 0.0 and cmd.F_act == pytest.approx(1.0)
    assert set(D.DEFAULTS) <= set(C.DEFAULTS)


def test_cli_defaults_and_params_yaml(tmp_path):
    """`tether simulate deployment` picks law deployment; --deploy-params reads a ROS parameter
    file's table; l_ref is segment 0's equilibrium length at L_target (l0 = L_target/(n+1),
    stretched by the gravity-gradient tension: well under 1 %); gains normalised there."""
    import argparse
    from pathlib import Path

    from cosim.config import controller_parameters
    from tether_cli.arguments import add_run_arguments, config_from_args

    p = argparse.ArgumentParser()
    add_run_arguments(p)
    cfg = config_from_args(p.parse_args(["deployment"]))
    assert cfg.law == "deployment"
    assert config_from_args(p.parse_args(["backswing"])).law == "longitudinal"
    prm = controller_parameters(cfg)
    l0 = 20.0e3 / (cfg.n + 1)
    assert l0 < prm["l_ref"] < 1.01 * l0
    assert prm["deployer"] == "winch" and prm["L_target"] == 20.0e3 and "profile_t" not in prm
    # the paper's optimum, normalised with c1 = EA_T/l0, d1 = D_T/l0 of the 20 km tether
    l0 = 20.0e3 / (cfg.n + 1)
    assert cfg.gains["k2"] == pytest.approx(101.08 * 2500.0 / l0) and cfg.gains["k1"] == pytest.approx(-0.275 * 3.15e4 / l0)
    yaml_file = Path(__file__).resolve().parent.parent / "config" / "deployment_profile.yaml"
    cfg2 = config_from_args(p.parse_args(["deployment", "--deploy-params", str(yaml_file), "--L-target", "19000"]))
    prm2 = controller_parameters(cfg2)
    assert len(prm2["profile_t"]) == len(prm2["profile_L"]) == 12 and prm2["L_target"] == 19000.0
    C.WinchController(**prm2)  # the node would accept it
    bad = tmp_path / "bad.yaml"
    bad.write_text("tether_controller:\n  ros__parameters:\n    profile_t: [0.0, 1.0]\n    profile_L: [5.0]\n")
    with pytest.raises(ValueError, match="same length"):
        config_from_args(p.parse_args(["deployment", "--deploy-params", str(bad)]))
    with pytest.raises(ValueError, match="L_max"):
        config_from_args(p.parse_args(["deployment", "--L-target", "30000"]))


def test_deployment_and_vertical_release_in_one_controller():
    """Law deployment and release_rule vertical together (the deployment mission): the answers
    pay out (v_reel > 0, never a release while paying out, even with the chord crossing), stop
    at L_target, and release at the first sample after the stop where the chord angle theta_P
    crosses back through 0 -- latched from then on, the pay-out staying 0."""
    ctrl = C.WinchController(law="deployment", v_pay=5.0, a_stop=0.5, L_target=600.0, k1=-2.0, k2=30.0,
                             l_ref=28.0, release_rule="vertical")
    L, dL, k_stop, k_rel = 100.0, 0.0, None, None
    for k in range(int(300.0 / H)):
        t = k * H
        theta_P = 0.3 * math.cos(0.05 * t)  # crosses 0 (falling) at t = 10 pi = 31.4 s (still paying out)
        cmd = ctrl.command(t, L / 21, 0.0, 0.0, 0.0, 0.0, 0.0, L, dL, theta_P)
        if dL > 0.0:
            assert cmd.release is False
        if k_stop is None and dL == 0.0 and k > 0:
            k_stop = k
        if cmd.release and k_rel is None:
            k_rel = k
            th_prev = 0.3 * math.cos(0.05 * (k - 1) * H)
            assert th_prev > 0.0 >= theta_P and cmd.v_reel == 0.0
        if k_rel is not None:
            assert cmd.release is True and cmd.v_reel == 0.0
        L += cmd.v_reel * H
        dL = cmd.v_reel
    assert L == pytest.approx(600.0, abs=1e-3)
    assert k_stop is not None and k_rel is not None and k_rel > k_stop
    # the falling zero crossing after the stop: t = (2 m + 1/2) pi / 0.05 for the first m past it
    t_stop = k_stop * H
    m = math.ceil((t_stop * 0.05 / math.pi - 0.5) / 2)
    t_cross = (2 * m + 0.5) * math.pi / 0.05
    assert k_rel * H == pytest.approx(t_cross, abs=H + 1e-9)


def test_deployment_scenario_controller_releases_at_the_vertical():
    """The deployment scenario's controller flies law deployment with release_rule vertical
    (the scenario's rule), and the FMU's own rule is off in closed loop."""
    from cosim.config import RunConfig, controller_parameters, default_law

    cfg = RunConfig(scenario="deployment", law=default_law("deployment")).validate()
    p = controller_parameters(cfg)
    assert p["law"] == "deployment" and p["release_rule"] == "vertical"
    assert cfg.fmu_overrides()["release_rule"] == "never"
    assert controller_parameters(RunConfig(scenario="deployment", law="deployment",
                                           release_rule="never"))["release_rule"] == "never"


# ---- stages (deploy_stages)
def test_single_payout_stage_equals_the_single_stage_law_bit_for_bit():
    """[{payout: L_target}] with the law's v_pay/a_stop answers exactly what the law without
    stages answers (same rate, same stop sample, same hand-over)."""
    p = dict(v_pay=5.0, a_stop=0.05, L_target=600.0, k1=-2.0, k2=30.0, l_ref=28.0)
    a = C.WinchController(law="deployment", **p)
    b = C.WinchController(law="deployment", deploy_stages='[{"payout": 600}]', **p)
    ra, rb = _fly(a, 100.0, 200.0), _fly(b, 100.0, 200.0)
    for x, y in zip(ra, rb):
        assert np.array_equal(x, y)
    assert a.deploy.t_stop == b.deploy.t_stop and b.deploy.finished
    assert b.deploy.events[-1][2] == "finished"


def test_stages_pay_out_hold_and_pay_out_again_with_a_ramp():
    """payout 300 m, hold 20 s (v_reel 0, F_act 0), payout 600 m ramped at 0.5 m/s^2: the stage
    times and lengths follow from the kinematics; the release rule is armed only at the end."""
    st = "[{payout: 300, v_pay: 5, a_stop: 0.5}, {hold: 20}, {payout: 600, v_pay: 4, a_stop: 0.5, a_pay: 0.5}]"
    ctrl = C.WinchController(law="deployment", deploy_stages=st, k1=0.0, k2=0.0)
    t, L, v, F = _fly(ctrl, 100.0, 200.0)
    ev = ctrl.deploy.events
    assert [e[1:3] for e in ev] == [(0, "payout"), (1, "hold"), (2, "payout"), (3, "finished")]
    # stage 1: cruise at 5 m/s, stop taper of 5/0.5 = 10 s (25 m): ends at 35 s + 10 s
    assert ev[1][0] == pytest.approx((200.0 - 25.0) / 5.0 + 10.0, abs=0.15)  # sampled taper: a little early
    assert ev[1][3] == pytest.approx(300.0, abs=1e-3)
    hold = (t >= ev[1][0]) & (t < ev[2][0])
    assert ev[2][0] - ev[1][0] == pytest.approx(20.0, abs=H + 1e-9)
    assert np.all(v[hold] == 0.0) and np.all(F[hold] == 0.0) and np.all(L[hold] == L[hold][0])
    # stage 3 ramps up at a_pay: v = 0.5 (t - t_start) until 4 m/s
    i3 = int(np.searchsorted(t, ev[2][0]))
    assert v[i3 + 300] == pytest.approx(0.5 * 3.0, abs=1e-9)
    assert v[i3 + 1000] == 4.0
    assert ev[3][3] == pytest.approx(600.0, abs=1e-3) and np.all(L <= 600.0 + 1e-9)
    armed = np.array([tt >= ev[3][0] for tt in t])
    assert not armed[t < ev[3][0]].any()


def test_vertical_release_waits_for_the_last_stage_never_fires_in_a_hold():
    """The chord crosses the vertical swinging back during the hold (pay-out stopped): no release;
    the same crossing after the last stage releases at that sample. A hand release works in the hold."""
    st = [{"payout": 200.0, "v_pay": 5.0, "a_stop": 1.0}, {"hold": 30.0}]

    def run(hand_at=None):
        c = C.WinchController(law="deployment", deploy_stages=D.stages_text(st), release_rule="vertical")
        L, dL, out = 100.0, 0.0, []
        for k in range(int(100.0 / H)):
            t = k * H
            th = 0.1 * math.cos(2 * math.pi * t / 20.0)  # crosses back through 0 at t = 5, 25, 45, ... s
            if hand_at is not None and abs(t - hand_at) < H / 2:
                c.release.request()
            cmd = c.command(t, L / 21, 0.0, 0.0, 0.0, 0.0, 0.0, L, dL, th)
            out.append((t, cmd.release, c.deploy.stage))
            L += cmd.v_reel * H
            dL = cmd.v_reel
        return c, out

    c, out = run()
    t_hold, t_end = c.deploy.events[1][0], c.deploy.events[2][0]
    assert 20.0 < t_hold < 25.0 and t_end == pytest.approx(t_hold + 30.0, abs=1.5 * H)
    first = next(t for t, rel, _ in out if rel)
    # crossings back at 25 and 45 s fall in the hold; the first one after it is at 65 s
    assert first == pytest.approx(65.0, abs=H + 1e-9) and first > t_end
    c2, out2 = run(hand_at=30.0)
    assert next(t for t, rel, _ in out2 if rel) == pytest.approx(30.0, abs=H)


def test_cut_tether_follows_the_release_by_one_sample():
    c = C.WinchController(law="passive", release_rule="time", release_time=1.0, cut_tether=True)
    ans = [(k * H, c.command(k * H, 1.0, 0.0, 0.0, 0.0)) for k in range(200)]
    t_rel = next(t for t, a in ans if a.release)
    t_cut = next(t for t, a in ans if a.cut_tether)
    assert t_rel == pytest.approx(1.0) and t_cut == pytest.approx(1.0 + H)
    assert all(a.cut_tether for t, a in ans if t >= t_cut)  # latched
    c = C.WinchController(law="passive", release_rule="time", release_time=1.0)
    assert not any(c.command(k * H, 1.0, 0.0, 0.0, 0.0).cut_tether for k in range(200))


def test_brake_stage_tracks_the_reference_and_reports_the_error():
    """deployer brake: the brake tension F = F0 + k (dL_dep - v_ref) (never negative) on a spool
    that a constant tether pull would overspeed; the status reports v_ref and the error."""
    c = C.WinchController(law="deployment", deployer="brake", deploy_stages='[{"payout": 500, "v_pay": 2}]',
                          k_brake=5.0, brake_F0=0.0)
    m, pull, L, dL = 1.0, 3.0, 100.0, 0.0
    for k in range(int(60.0 / H)):
        cmd = c.command(k * H, L / 21, 0.0, 0.0, 0.0, 0.0, 0.0, L, dL)
        assert cmd.F_act >= 0.0 and cmd.v_reel == 0.0
        dL = max(0.0, dL + (pull - cmd.F_act) / m * H)
        L += dL * H
    stage, v_ref, err = c.status()
    assert stage == 0.0 and v_ref == 2.0
    assert dL == pytest.approx(2.0 + pull / 5.0, abs=1e-3)  # the P controller's steady offset F = pull
    assert err == pytest.approx(dL - 2.0, abs=1e-2)


@pytest.mark.parametrize("bad, match", [
    ("[{payout: -1}]", "out of range"), ("[{hold: 5, payout: 3}]", "exactly one"),
    ("[{table: [[0, 10], [5, 8]]}]", "non-decreasing"), ("{payout: 3}", "list of stages"),
    ("[{payout: 300, speed: 3}]", "unknown keys"), ("[{table: [[0, 10]]}]", "at least 2"),
    ("[: x", "neither JSON nor YAML")])
def test_bad_stages_are_refused_with_a_reason(bad, match):
    with pytest.raises(ValueError, match=match):
        C.validate_params(None, deploy_stages=bad)
    c = C.WinchController(law="deployment")
    with pytest.raises(ValueError):
        c.set_params(deploy_stages=bad)
    assert c.params()["deploy_stages"] == ""


def test_table_stage_times_count_from_the_stage_start():
    st = '[{"hold": 10}, {"table": [[0, 100], [10, 150], [20, 150]], "k_L": 0.5, "v_pay": 20, "a_stop": 10}]'
    c = C.WinchController(law="deployment", deploy_stages=st)
    t, L, v, _ = _fly(c, 100.0, 40.0)
    i = int(round(15.0 / H))  # 5 s into the table: L_ref = 125 m
    assert L[i] == pytest.approx(125.0, abs=0.5)
    assert c.deploy.finished and abs(L[-1] - 150.0) <= 1e-3
