"""Pay-out and reel-in of the variable-length plant (real TetherPlant.fmu under fmpy, except the
gravity-free momentum check, which needs mu = 0 and runs the model in-process), against
independent references: the rigid-rod libration equation with variable length integrated by
scipy, an independent momentum sum, and a one-degree-of-freedom spring-damper for the snap load.
"""
from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fmu_helpers import O
from fmu_tether import layout as L
from fmu_tether import params as P
from fmu_tether.host import PlantFMU, ensure_fmu
from fmu_tether.model import TetherModel

N = 20


def run(scenario, overrides, t_end, h, v_reel):
    """Scalars (steps+1, N_SCALAR_OUT) of a run with the constant pay-out command v_reel [m/s]."""
    with PlantFMU(ensure_fmu(N), scenario, overrides) as plant:
        rows = [plant.scalars()]
        for k in range(int(round(t_end / h))):
            assert plant.step(0.0, h, v_reel=v_reel), f"step {k} discarded"
            rows.append(plant.scalars())
        return plant.orbital_rate, np.arange(len(rows)) * h, np.array(rows)


def rigid_rod(Om, t, L0, v, th0):
    """Chord angle of a rigid massless rod of length L(t) = L0 + v t with the capsule at its end,
    in the Hill frame of a circular orbit of rate Om (theta from the local vertical, positive
    ahead): theta'' = -2 (L'/L)(theta' - Om) - 3 Om^2 sin(theta) cos(theta)."""
    def f(_t, s):
        Lt = L0 + v * _t
        return [s[1], -2.0 * v / Lt * (s[1] - Om) - 3.0 * Om ** 2 * math.sin(s[0]) * math.cos(s[0])]
    sol = solve_ivp(f, [t[0], t[-1]], [th0, 0.0], t_eval=t, rtol=1e-10, atol=1e-12, max_step=1.0)
    assert sol.success
    return sol.y[0]


def test_constant_rate_payout_follows_the_rigid_rod_and_swings_ahead():
    """From 500 m at 8 m/s (capsule ejected downwards at 8 m/s): 600 s, to 5.3 km."""
    v = 8.0
    Om, t, rec = run("deployment", {"v_eject": v}, 600.0, 1.0, v)
    L_dep = rec[:, O["L_dep"]]
    assert L_dep[1:] == pytest.approx(500.0 + v * t[1:], abs=1e-6)
    assert np.all(rec[1:, O["dL_dep"]] == v)
    th = rec[:, O["theta_P"]]
    th_rod = rigid_rod(Om, t, 500.0, v, 0.0)
    err = np.degrees(np.max(np.abs(th - th_rod)))
    print(f"pay-out: max |theta - theta_rod| = {err:.4f} deg, theta(600 s) = {th[-1]:.4f} rad")
    assert err < 2.0
    assert th[-1] > 0.4  # the capsule swings ahead (Coriolis) while paying out downwards
    assert np.all(np.diff(th[10:]) > 0.0)
    assert rec[:, O["T_S"]].min() > 0.0  # stays taut


def test_reel_in_without_control_is_unstable():
    """From 20 km hanging 0.05 rad ahead at rest, reel in at 5 m/s for 3200 s (to 4 km): the
    swing grows (retrieval is unstable) as the rigid rod with shrinking length predicts."""
    Om, t, rec = run("backswing", {"theta_0": 0.05, "strain_0": 0.0}, 3200.0, 2.0, -5.0)
    assert rec[-1, O["L_dep"]] == pytest.approx(4000.0, abs=1e-6)
    th = rec[:, O["theta_P"]]
    th_rod = rigid_rod(Om, t, 20000.0, -5.0, 0.05)
    err = np.degrees(np.max(np.abs(th - th_rod)))
    print(f"reel-in: max |theta - theta_rod| = {err:.3f} deg, |theta| max {np.abs(th).max():.3f} rad")
    assert err < 3.0
    # the swing amplitude grows: the largest |theta| of each half of the run, > 10x the initial angle
    amp = [np.abs(q).max() for q in np.array_split(th, 2)]
    assert amp[1] > amp[0] > 10 * 0.05, amp


def test_payout_stops_at_L_max_with_a_snap_load():
    """Pay-out at 8 m/s from 500 m stops at L_max = 600 m exactly (a spool that runs empty): the
    moving capsule is stopped by the tether, whose peak tension matches a 1-DOF spring-damper."""
    v, L_max = 8.0, 600.0
    Om, t, rec = run("deployment", {"v_eject": v, "L_max": L_max}, 40.0, 0.5, v)
    L_dep, dL = rec[:, O["L_dep"]], rec[:, O["dL_dep"]]
    assert L_dep.max() == L_max and np.all(L_dep <= L_max)
    stop = int(np.argmax(L_dep == L_max))
    assert t[stop] == pytest.approx((L_max - 500.0) / v, abs=0.5)
    assert np.all(dL[stop:] == 0.0)
    T = rec[:, O["T_S"]]
    T_before, T_peak = T[1:stop].max(), T[stop:].max()
    # independent estimate: capsule (M_P) at relative speed v stopped by stiffness EA/L and
    # damping D/L (the tether's mass is 1e-3 of the capsule's, the station 2000x heavier)
    M = 170.0
    k, d = 3.15e4 / L_max, 2500.0 / L_max
    sol = solve_ivp(lambda _t, s: [s[1], -(k * s[0] + d * s[1]) / M], [0.0, 20.0], [0.0, v], max_step=1e-3)
    T_1dof = float(np.max(k * sol.y[0] + d * sol.y[1]))
    print(f"snap: tension before {T_before:.3f} N, peak {T_peak:.2f} N, 1-DOF {T_1dof:.2f} N")
    assert T_peak > 20.0 * T_before
    assert T_peak == pytest.approx(T_1dof, rel=0.05)


def _momentum(model, v):
    """Total linear momentum [kg m/s] of station + beads + capsule: an independent sum over
    the state with the masses M_S + rho_T (L_T - L), rho_T L / n, M_P."""
    y, n = model.y, model.n
    iv = L.off_v(n)
    Vel = y[iv:iv + 3 * (n + 2)].reshape(-1, 3)
    L_dep = y[L.off_dep(n)]
    m = np.r_[v["M_S"] + v["rho_T"] * (v["L_T"] - L_dep), np.full(n, v["rho_T"] * L_dep / n), v["M_P"]]
    return (m[:, None] * Vel).sum(axis=0)


def test_momentum_conserved_in_payout_and_reel_in_without_gravity():
    """Gravity off (mu = 0), velocities taken relative to the station's (Galilean frame), pay-out
    at 8 m/s then reel-in at 3 m/s: the momentum flux of the paid-out tether and its reaction
    keep the total momentum constant. Scale: the tether's own momentum ~ rho L v ~ 1 kg m/s."""
    v = P.resolve("deployment", {"v_eject": 8.0, "release_rule": "never"}, N)
    m = TetherModel(v, N)
    m.p[L.P_MU] = 0.0
    iv = L.off_v(N)
    VS = m.y[iv:iv + 3].copy()
    for i in range(N + 2):
        m.y[iv + 3 * i:iv + 3 * i + 3] -= VS
    P0 = _momentum(m, v)
    for _ in range(20):
        assert m.advance(1.0, 0.0, v_reel=8.0)
    assert m.L_dep == pytest.approx(660.0)
    P1 = _momentum(m, v)
    for _ in range(20):
        assert m.advance(1.0, 0.0, v_reel=-3.0)
    P2 = _momentum(m, v)
    tether = v["rho_T"] * m.L_dep * 8.0
    print(f"momentum: |dP| pay-out {np.linalg.norm(P1 - P0):.2e}, reel-in {np.linalg.norm(P2 - P0):.2e} kg m/s")
    assert np.linalg.norm(P1 - P0) < 1e-8 * tether
    assert np.linalg.norm(P2 - P0) < 1e-8 * tether


def test_bad_mission_parameters_name_the_parameter():
    for over, name in [({"deployer": "motor"}, "deployer"), ({"release_rule": "soon"}, "release_rule"),
                       ({"L_max": 100.0}, "L_max"), ({"J_P_zz": 100.0}, "J_P_zz"), ({"a_P": -1.0}, "a_P"),
                       ({"L_T": 10.0}, "L_T"), ({"epoch": "yesterday"}, "epoch")]:
        with pytest.raises(P.ParameterError, match=f"invalid parameter {name} ") as e:
            P.resolve("backswing", over, N)
        assert "\n" not in str(e.value)


def test_brake_deployer_follows_the_rigid_rod_with_a_friction_brake_and_sticks():
    """deployer = brake, F_act = brake tension 3 N, capsule ejected at 5 m/s from 2 km: the spool
    pays out while the tension at the exit exceeds the brake, decelerates, sticks and never
    reels in. Reference: the rigid rod with the length as a degree of freedom,
    (M_P + m_spool) L'' = M_P L (theta'^2 - 2 Om theta' + 3 Om^2 cos^2 theta) - F_brake while
    slipping, L' = 0 once stuck (scipy, with the stick as a terminal event)."""
    F_b, M, m_sp = 3.0, 170.0, 1.0
    over = {"deployer": "brake", "L_T": 2000.0, "v_eject": 5.0, "release_rule": "never", "m_spool": m_sp}
    with PlantFMU(ensure_fmu(N), "deployment", over) as plant:
        Om = plant.orbital_rate
        rows = [plant.scalars()]
        for _k in range(700):
            assert plant.step(F_b, 1.0)
            rows.append(plant.scalars())
    rec = np.array(rows)
    t = np.arange(len(rec)) * 1.0
    L_dep, dL = rec[:, O["L_dep"]], rec[:, O["dL_dep"]]
    assert np.all(dL >= 0.0) and np.all(np.diff(L_dep) >= 0.0)  # never reels in

    def f(_t, s):
        th, dth, Lt, dLt = s
        acc = (M * Lt * (dth ** 2 - 2.0 * Om * dth + 3.0 * Om ** 2 * math.cos(th) ** 2) - F_b) / (M + m_sp)
        return [dth, -2.0 * dLt / Lt * (dth - Om) - 3.0 * Om ** 2 * math.sin(th) * math.cos(th), dLt, acc]
    stick = lambda _t, s: s[3]  # noqa: E731
    stick.terminal, stick.direction = True, -1
    sol = solve_ivp(f, [0.0, t[-1]], [0.0, 0.0, 2000.0, 5.0], rtol=1e-10, atol=1e-10, max_step=1.0,
                    events=stick, dense_output=True)
    t_stick = float(sol.t_events[0][0])
    L_stick = float(sol.y_events[0][0][2])
    tt = t[t < t_stick]
    L_ref = sol.sol(tt)[2]
    i_stop = int(np.argmax(dL == 0.0))
    print(f"brake: stops at {t[i_stop]:.0f} s, L {L_dep[-1]:.1f} m; rigid rod {t_stick:.1f} s, {L_stick:.1f} m; "
          f"max |L - L_rod| while slipping {np.abs(L_dep[:len(tt)] - L_ref).max():.2f} m")
    assert dL[0] > 0.0 and dL[i_stop - 1] > 0.0
    assert np.all(dL[i_stop:] == 0.0) and np.all(L_dep[i_stop:] == L_dep[i_stop])  # stuck
    assert L_dep[-1] == pytest.approx(L_stick, abs=10.0)
    assert t[i_stop] == pytest.approx(t_stick, abs=10.0)
    assert np.abs(L_dep[:len(tt)] - L_ref).max() < 10.0
    # the exit tension equals the brake tension while slipping (a spool of 1 kg barely accelerates)
    slip = slice(50, i_stop - 5)
    assert np.abs(rec[slip, O["T_S"]] - F_b).max() < 0.05 * F_b
    assert rec[i_stop:, O["T_S"]].max() < F_b  # stuck: the tension stays below the brake's


def test_energy_balance_closes_through_a_damped_deployment_and_snap():
    """Winch pay-out at 5 m/s from 2 km to L_max = 3 km (D_T = 2500 N s), the snap at L_max and
    100 s after it: E_mech - E_mech(0) = W_act - W_diss - W_reel + E_paid within 1e-3 of the peak
    elastic energy W_T of the stretched tether (dl_P > 0)."""
    over = {"L_T": 2000.0, "L_max": 3000.0, "v_eject": 5.0, "release_rule": "never"}
    Om, t, rec = run("deployment", over, 300.0, 1.0, 5.0)
    E = rec[:, O["E_mech"]]
    B = rec[:, O["W_act"]] - rec[:, O["W_diss"]] - rec[:, O["W_reel"]] + rec[:, O["E_paid"]]
    err = np.abs((E - E[0]) - (B - B[0]))
    stretched = rec[:, O["dl_P"]] > 0.0
    peak = rec[stretched, O["W_T"]].max()
    print(f"energy: max |balance error| {err.max():.3f} J, peak W_T {peak:.1f} J, ratio {err.max() / peak:.2e}; "
          f"W_reel {rec[-1, O['W_reel']]:.1f} J, E_paid {rec[-1, O['E_paid']]:.1f} J, W_diss {rec[-1, O['W_diss']]:.1f} J")
    assert rec[-1, O["L_dep"]] == 3000.0
    assert peak > 100.0  # the snap loads the tether
    assert abs(rec[-1, O["W_reel"]]) > 10 * err.max() and abs(rec[-1, O["E_paid"]]) > 10 * err.max()
    assert err.max() < 1e-3 * peak


def test_raw_fmi_bad_string_parameters_name_them(tmp_path):
    """Through the raw FMI API (the host's checks bypassed): a bad deployer or release rule is an
    FMI error (fmi2Fatal from exitInitializationMode) whose message names the parameter."""
    from test_fmu_plantfmu import RAW

    cases = {"deployer": ["string", "deployer", "motor"], "release_rule": ["string", "release_rule", "soon"],
             "good": ["string", "release_rule", "vertical"]}
    script = tmp_path / "raw.py"
    script.write_text(RAW)
    r = subprocess.run([sys.executable, str(script), str(ensure_fmu(N)), json.dumps(cases)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    res = json.loads(r.stdout.strip().splitlines()[-1])
    for name, text in [("deployer", "invalid parameter deployer = 'motor': must be one of winch, brake"),
                       ("release_rule", "invalid parameter release_rule = 'soon': must be one of never, time, vertical")]:
        assert res[name]["status"] == 4, res[name]
        assert any(text in m for m in res[name]["messages"]), res[name]["messages"]
    assert res["good"]["status"] == 0
