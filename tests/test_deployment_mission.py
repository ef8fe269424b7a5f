"""The deployment mission end to end with the real FMU: `tether simulate deployment` (no extra
options) flies pay-out, stop and back-swing; `tether analyse` reports and draws it; a live
`tether run deployment` (controller and bridge over DDS) equals the offline loop bit for bit.

Independent reference: the rigid-rod libration equation with variable length,
theta'' + 2 (L'/L)(theta' - Omega) + 3 Omega^2 sin(theta) cos(theta) = 0, integrated by scipy
along the recorded L(t)."""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from msgs_conv import cdr
from msgs_conv import topics as T

pytestmark = pytest.mark.usefixtures("free_domain")


def _tether(*args, timeout=400):
    return subprocess.run([sys.executable, "-m", "tether_cli.main", *args], capture_output=True, text=True,
                          timeout=timeout)


def _messages(path):
    from mcap.reader import make_reader

    out = {}
    with open(path, "rb") as f:
        for _, ch, msg in make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(ch.topic, []).append((msg.log_time, bytes(msg.data)))
    return out


@pytest.fixture(scope="module")
def mission(tmp_path_factory):
    d = tmp_path_factory.mktemp("mission")
    rec = d / "deployment.mcap"
    res = _tether("simulate", "deployment", "--record-every", "50", "--no-progress", "-o", str(rec))
    assert res.returncode == 0, res.stderr
    an = _tether("analyse", str(rec), "--json", "--plots", str(d / "fig"))
    assert an.returncode == 0, an.stderr
    return rec, json.loads(an.stdout), res.stdout


def test_mission_reaches_the_target_stops_and_swings_back(mission):
    from analysis.report import load_run

    rec, doc, summary = mission
    assert "law deployment" in summary
    o = load_run(rec).outputs
    t, L, dL, th = (np.asarray(o[k], float) for k in ("t", "L_dep", "dL_dep", "theta_P"))
    dep = doc["recordings"][0]["deployment"]
    t_stop = dep["t_stop"]
    assert t_stop is not None and 0 < t_stop < t[-1]
    after = t >= t_stop
    assert np.all(np.abs(L[after] - 20.0e3) <= 1e-2)  # the law's L_target, within tol
    assert np.all(dL[after] == 0.0)  # stopped for good
    assert np.all(dL[(t > 0.5) & (t < t_stop - 1.0)] > 0.0)  # paying out until then
    assert np.all(L <= 20.0e3 + 1e-9)  # never beyond the target (no snap at L_max)
    # swings ahead while paying out, back through the vertical after the stop
    assert dep["theta_max"] > 0.3 and dep["t_theta_max"] < t_stop
    assert np.all(th[(t > 60.0) & (t < t_stop)] > 0.0)
    assert dep["t_vertical"] is not None and dep["t_vertical"] > t_stop
    assert np.any(th[after] < 0.0) or (dep["t_release"] is not None and dep["t_release"] >= dep["t_vertical"] - 1.0)
    # the release at the vertical is the controller's (its rule `vertical`; the FMU's own rule is
    # off in closed loop): released right after the chord crossed back, within two steps
    mis = doc["recordings"][0]["mission"]
    assert mis["released"] and mis["release_by"] == "controller"
    assert dep["t_vertical"] <= mis["t_release"] <= dep["t_vertical"] + 0.02 + 1e-9
    rel = np.asarray(o["released"]) > 0.5
    assert not rel[t < dep["t_vertical"]].any() and rel[-1]
    assert dep["T_max"] > 0 and dep["deployment_time"] == pytest.approx(t_stop - dep["t_payout_start"])
    assert any(f.endswith("_deployment.png") for f in doc["figures"])


def test_swing_ahead_follows_the_rigid_rod_libration(mission):
    """theta_P of the bead model vs the rigid rod along the same L(t): within a few degrees up
    to the stop (the peak within 0.05 rad)."""
    from analysis.report import load_run

    rec, _, _ = mission
    run = load_run(rec)
    o = run.outputs
    t, L, dL, th = (np.asarray(o[k], float) for k in ("t", "L_dep", "dL_dep", "theta_P"))
    W = run.omega_orb

    def f(tt, y):
        Lt, dLt = np.interp(tt, t, L), np.interp(tt, t, dL)
        return [y[1], -2.0 * dLt / Lt * (y[1] - W) - 3.0 * W * W * math.sin(y[0]) * math.cos(y[0])]

    t_stop = t[np.flatnonzero(dL > 0)[-1]]
    m = t <= t_stop
    sol = solve_ivp(f, (0.0, t_stop), [th[0], 0.0], t_eval=t[m], rtol=1e-8, atol=1e-10, max_step=2.0)
    assert sol.success
    assert np.max(np.abs(sol.y[0] - th[m])) < math.radians(4.0)
    assert abs(sol.y[0].max() - th[m].max()) < 0.05


def test_live_deployment_equals_offline(tmp_path):
    """The first 30 s of the mission (pay-out at 8 m/s from 500 m) through `tether run` (two
    processes over DDS) and `tether simulate`: identical payloads."""
    live, off = tmp_path / "live.mcap", tmp_path / "off.mcap"
    r1 = _tether("run", "deployment", "--t-end", "30", "--no-progress", "-o", str(live))
    assert r1.returncode == 0, r1.stderr
    r2 = _tether("simulate", "deployment", "--t-end", "30", "--no-progress", "-o", str(off))
    assert r2.returncode == 0, r2.stderr
    a, b = _messages(live), _messages(off)
    for topic in (T.JOINT_STATES, T.EFFORT_COMMAND, T.PLANT_OUTPUTS):
        assert [m[1] for m in a[topic]] == [m[1] for m in b[topic]], topic
    cmds = [cdr.decode_command(m[1]) for m in a[T.EFFORT_COMMAND]]
    assert len(cmds) == 3000 and all(c[2] == 8.0 for c in cmds)  # v_reel travelled over DDS
    _, pos, vel, _ = cdr.decode_joint_states(a[T.JOINT_STATES][-1][1])
    assert pos[3] == pytest.approx(500.0 + 8.0 * 30.0, abs=1e-6) and vel[3] == 8.0  # joint spool


def test_brake_deployer_regulates_the_pay_out_rate():
    """deployer = brake (the plant's friction-brake spool, F_act = brake tension): the law's
    rate feedback holds the pay-out at v_pay = 6 m/s after the 8 m/s ejection, with a brake
    tension that is never negative."""
    from cosim import plants
    from cosim.config import RunConfig
    from cosim.loop import simulate

    cfg = RunConfig(scenario="deployment", law="deployment", t_end=30.0, overrides={"deployer": "brake"},
                    deployment={"v_pay": 6.0, "k_brake": 50.0})
    try:
        r = simulate(cfg, sample_every=100, sampled=("L_dep", "dL_dep", "T_S"))
    finally:
        plants.clear_cache()
    assert not r.diverged, r.message
    s = r.samples
    assert s["dL_dep"][0] == pytest.approx(8.0)
    late = s["t"] >= 15.0
    err = np.abs(s["dL_dep"][late] - 6.0)
    assert np.all(err < 0.05) and err[-1] < 0.01
    assert r.F_min >= 0.0 and r.F_max > 0.0  # the brake worked, never pushed
    # the deployed length is the integral of the pay-out rate (trapezoid on the 1 s samples)
    assert s["L_dep"][-1] == pytest.approx(500.0 + np.trapezoid(s["dL_dep"], s["t"]), abs=2.0)
