"""Slack transitions (issue 10): the segments' slack/taut switches located inside the RK4 steps.

* ``swing3d`` with D_T = 0 (slack episodes, the capsule tumbles), one orbit through the real FMU:
  the energy balance closes within 5e-3 of the peak W_T at the automatic step.
* Through slack episodes the state converges at RK4's order (>= 3 between two step sizes;
  the kernel before event location, :mod:`fmu_tether.kernel_legacy`, does not: order < 2.5).
* What a slack segment carries: nothing while l <= l0, ``max(0, c (l - l0) + d ldot)`` while
  l > l0 (checked on the FMU's segment-0 outputs against that law, computed here), W_diss
  never decreases, and the balance closes with damping (the law's jump at l = l0).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_helpers import O, run_plant
from fmu_tether import dynamics as dyn
from fmu_tether import kernel_legacy as leg
from fmu_tether import layout as L
from fmu_tether import params as P
from fmu_tether.model import TetherModel

N = 20
SW = P.resolve("swing3d", None, N)
T_SW = P.orbital_period(SW, N)
L0 = SW["L_T"] / (N + 1)  # unstretched segment length [m]


def test_undamped_slack_energy_balance_one_orbit():
    Om, t, rec, _ = run_plant(N, "swing3d", {"D_T": 0.0}, t_end=float(int(T_SW)), h=1.0)
    E, W_act, W_diss = rec[:, O["E_mech"]], rec[:, O["W_act"]], rec[:, O["W_diss"]]
    peak_W_T = rec[:, O["W_T"]].max()
    assert peak_W_T > 100.0
    slack = rec[:, O["l_S"]] <= L0
    assert slack.sum() > 10 and np.all(rec[slack, O["T_S"]] == 0.0)  # slack episodes happen
    err = (E - E[0]) - (W_act - W_diss)
    assert np.max(np.abs(err)) < 5e-3 * peak_W_T, np.max(np.abs(err)) / peak_W_T
    assert np.max(np.abs(W_diss)) < 1e-9 * peak_W_T  # D_T = 0: nothing dissipates


def _first_slack_state():
    """(model, state) 1 s before the first slack switch of swing3d with D_T = 0."""
    m = TetherModel(P.resolve("swing3d", {"D_T": 0.0, "max_step": 0.05}, N), N)
    for _ in range(200):
        y = m.y.copy()
        assert m.advance(1.0, 0.0)
        if m.y[L.off_dsc(N) + L.DSC_SNAPPED] > 0.5:
            return m, y
    raise AssertionError("no slack switch in 200 s")


def test_slack_transitions_converge_at_rk4_order():
    m, y0 = _first_slack_state()
    n, p, u = N, m.p, np.zeros(L.N_INPUT)
    T = 4.0  # s, through the tether's first slack wave

    def run(adv, nsub):
        y, buf = y0.copy(), dyn.make_buffers(n)
        assert adv(y, p, u, n, T, nsub, buf, 0.0) == 0
        return y[:L.off_q_s(n)], buf[dyn.ROW_STATS, 0]

    ref, n_ev = run(dyn.rk4_advance, 2560)
    assert n_ev >= 10  # the window holds slack switches
    errs = {}
    for name, adv in (("events", dyn.rk4_advance), ("legacy", leg.rk4_advance_legacy)):
        e1 = np.max(np.abs(run(adv, 80)[0] - ref))  # 0.05 s (the automatic step is 0.048 s)
        e2 = np.max(np.abs(run(adv, 160)[0] - ref))
        errs[name] = (e1, e2, math.log2(e1 / e2))
    e1, e2, order = errs["events"]
    assert order >= 3.0, errs
    assert errs["legacy"][2] < 2.5, errs  # without event location the kink costs the order
    assert e2 < 0.1 * errs["legacy"][1], errs


def test_slack_segment_carries_nothing_and_dissipation_never_decreases():
    Om, t, rec, _ = run_plant(N, "swing3d", None, t_end=1500.0, h=1.0)  # preset D_T = 2500
    l, dl, T = rec[:, O["l_S"]], rec[:, O["dl_S"]], rec[:, O["T_S"]]
    EA, D = SW["EA_T"], SW["D_T"]
    f = EA * (l - L0) / L0 + D * dl / L0
    slack = l <= L0
    assert slack.sum() > 5
    assert np.all(T[slack] == 0.0)
    # the old law max(0, f) would have pulled on these slack samples (stretched fast)
    assert np.any(slack & (f > 0.0)), "no fast-stretched slack sample: the check is void"
    taut = ~slack
    np.testing.assert_allclose(T[taut], np.maximum(f[taut], 0.0), rtol=1e-9, atol=1e-9)
    W_diss = rec[:, O["W_diss"]]
    assert W_diss[-1] > 10.0
    assert np.all(np.diff(W_diss) >= -1e-9 * W_diss[-1])
    E = rec[:, O["E_mech"]]
    err = (E - E[0]) - (rec[:, O["W_act"]] - W_diss)
    assert np.max(np.abs(err)) < 5e-3 * rec[:, O["W_T"]].max()
