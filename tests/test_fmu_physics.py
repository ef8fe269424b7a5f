"""Physics of the real TetherPlant.fmu (run by fmpy through PlantFMU), against known values.

Normalised frequencies (by the orbital rate) of the station-keeping case, n = 50: first
longitudinal mode 55.7-55.9 (r_P), in-plane libration 1.755 (u_P), first transverse string
mode 6.3-6.4; energy conservation and balance; the unperturbed equilibrium stays put.
Horizons are the minimum the estimators need (3 orbits give 5 libration periods).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_helpers import O, peak_frequency, run_plant, sine_fit_frequency
from fmu_tether import params as P

N_SK = 50
T_SK = P.orbital_period(P.resolve("stationkeeping", None, N_SK), N_SK)  # s
T_20 = P.orbital_period(P.resolve("backswing", None, 20), 20)


@pytest.fixture(scope="module")
def stationkeeping_3_orbits():
    return run_plant(N_SK, "stationkeeping", None, t_end=float(int(3 * T_SK)), h=1.0)


def test_first_longitudinal_mode(stationkeeping_3_orbits):
    Om, t, rec, _ = stationkeeping_3_orbits
    w = peak_frequency(rec[:, O["r_P"]], 1.0) / Om
    assert w == pytest.approx(55.8, rel=0.01), w


def test_inplane_libration(stationkeeping_3_orbits):
    Om, t, rec, _ = stationkeeping_3_orbits
    u = rec[:, O["u_P"]]
    assert np.ptp(u) > 1.0  # the libration is excited (Coriolis of the longitudinal vibration)
    w_fit = sine_fit_frequency(t, u, math.sqrt(3.0) * Om) / Om
    w_fft = peak_frequency(u, 1.0, hi=10.0 * Om) / Om
    assert w_fit == pytest.approx(1.755, rel=0.01), w_fit
    assert w_fft == pytest.approx(1.755, rel=0.01), w_fft


def test_first_transverse_string_mode():
    Om, t, rec, beads = run_plant(N_SK, "stationkeeping", {"theta_0": 0.05, "strain_0": 0.0},
                                  t_end=float(int(2 * T_SK)), h=1.0, beads=True)
    i = N_SK // 2 - 1  # bead 25
    chord = rec[:, O["u_P"]] * beads[:, 0, i] / rec[:, O["r_P"]]  # straight station-payload line
    x = beads[:, 1, i] - chord
    assert np.ptp(x) > 1.0
    w = peak_frequency(x, 1.0, lo=3.0 * Om, hi=20.0 * Om) / Om
    assert 6.3 <= w <= 6.45, w


def test_energy_conserved_without_damping_and_input():
    Om, t, rec, _ = run_plant(N_SK, "stationkeeping", {"D_T": 0.0}, t_end=float(int(T_SK)), h=1.0)
    E = rec[:, O["E_mech"]]
    peak_W_T = rec[:, O["W_T"]].max()
    assert peak_W_T > 1e4
    assert np.max(np.abs(E - E[0])) < 1e-3 * peak_W_T
    assert np.all(rec[:, O["W_act"]] == 0.0) and np.max(np.abs(rec[:, O["W_diss"]])) < 1e-6 * peak_W_T


def test_energy_balance_with_damping_and_winch_force():
    def F(t):
        return 50.0 * math.sin(0.05 * t)  # N, through the FMU input F_act
    Om, t, rec, _ = run_plant(N_SK, "stationkeeping", None, t_end=float(int(T_SK)), h=1.0, F=F)
    E, W_act, W_diss = rec[:, O["E_mech"]], rec[:, O["W_act"]], rec[:, O["W_diss"]]
    peak_W_T = rec[:, O["W_T"]].max()
    assert abs(W_act[-1]) > 1.0 and W_diss[-1] > 100.0  # both terms matter
    err = (E - E[0]) - (W_act - W_diss)
    assert np.max(np.abs(err)) < 1e-3 * peak_W_T
    assert abs(E[-1] - E[0]) > 100.0 * np.max(np.abs(err))  # the balance is not trivially 0 = 0


def test_unperturbed_equilibrium_stays_put():
    Om, t, rec, _ = run_plant(20, "backswing", {"theta_0": 0.0, "phi_0": 0.0, "strain_0": 0.0},
                              t_end=float(int(T_20)), h=1.0)
    assert np.max(np.abs(rec[:, O["u_P"]])) < 1e-3  # m, over a 20 km tether
    assert np.max(np.abs(rec[:, O["theta_S"]])) < 1e-8  # rad
    assert np.max(np.abs(rec[:, O["w_P"]])) < 1e-6
    assert np.ptp(rec[:, O["r_P"]]) < 1e-3  # no longitudinal vibration either
    assert np.max(np.abs(rec[:, O["l_S"]] - rec[:, O["l_S_eq"]])) < 1e-6


def test_swing3d_payload_tumbles():
    """The swing3d preset (with its small longitudinal vibration, strain_0 = 5e-4): the tether
    goes slack for moments and the capsule, free of its pendulum torque, inverts."""
    Om, t, rec, _ = run_plant(20, "swing3d", None, t_end=1000.0, h=1.0)
    beta = rec[:, O["beta_P"]]
    assert np.max(np.abs(beta)) > math.pi / 2
    assert np.min(rec[:, O["T_S"]]) == 0.0  # the slack episodes that release the capsule


def test_swing3d_without_longitudinal_vibration_does_not_tumble():
    """Counter-check of the mechanism: the same swing with strain_0 = 0 keeps the capsule
    aligned with the tether (taut throughout, |beta_P| stays near the 0.5 rad swing)."""
    Om, t, rec, _ = run_plant(20, "swing3d", {"strain_0": 0.0}, t_end=1000.0, h=1.0)
    assert np.max(np.abs(rec[:, O["beta_P"]])) < 0.6
    assert np.min(rec[:, O["T_S"]]) > 0.0


def test_swing3d_swings_in_and_out_of_plane():
    """What swing3d does in this model: a large libration in both planes, the payload
    following the tether (its pitch tracks the tether's in-plane angle)."""
    Om, t, rec, _ = run_plant(20, "swing3d", {"strain_0": 0.0}, t_end=float(int(T_20)), h=1.0)
    theta, phi, beta = rec[:, O["theta_S"]], rec[:, O["phi_S"]], rec[:, O["beta_P"]]
    assert theta[0] == pytest.approx(0.5, abs=1e-6) and phi[0] == pytest.approx(0.3, abs=1e-6)
    assert theta.min() < -0.4 and np.ptp(phi) > 0.4  # swings through the vertical in both planes
    assert np.max(np.abs(beta + theta)) < 0.1 or np.max(np.abs(beta - theta)) < 0.1
