"""Slack transitions: the segments' slack/taut switches located inside the RK4 steps.

* ``swing3d`` with D_T = 0 (slack episodes, the capsule tumbles), one orbit through the real FMU:
  the energy balance closes within 5e-3 of the peak W_T at the automatic step.
* Through slack episodes the state converges at RK4's order (>= 3 between two step sizes;
  the kernel before event location, ``kernel_legacy`` of a pinned revision, does not: order < 2.5).
* What a slack segment carries: nothing while l <= l0, ``max(0, c (l - l0) + d ldot)`` while
  l > l0 (checked on the FMU's segment-0 outputs against that law, computed here), W_diss
  never decreases, and the balance closes with damping (the law's jump at l = l0).
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from fmu_helpers import O, run_plant
from fmu_tether import dynamics as dyn
from fmu_tether import layout as L
from fmu_tether import params as P
from fmu_tether.model import TetherModel

ROOT = Path(__file__).resolve().parents[1]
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


@pytest.fixture(scope="module")
def first_slack():
    """(model, state) 1 s before the first slack switch of swing3d with D_T = 0, and the
    reference solution over the next T_WINDOW (through the tether's first slack wave) with 2560
    sub-steps of the kernel with event location."""
    m = TetherModel(P.resolve("swing3d", {"D_T": 0.0, "max_step": 0.05}, N), N)
    for _ in range(200):
        y = m.y.copy()
        assert m.advance(1.0, 0.0)
        if m.y[L.off_dsc(N) + L.DSC_SNAPPED] > 0.5:
            ref, n_ev = _run(dyn.rk4_advance, m, y, 2560)
            assert n_ev >= 10  # the window holds slack switches
            return m, y, ref
    raise AssertionError("no slack switch in 200 s")


T_WINDOW = 4.0  # s


def _run(adv, m, y0, nsub):
    y, buf = y0.copy(), dyn.make_buffers(N)
    assert adv(y, m.p, np.zeros(L.N_INPUT), N, T_WINDOW, nsub, buf, 0.0) == 0
    return y[:L.off_q_s(N)], buf[dyn.ROW_STATS, 0]


def _errors(adv, first_slack):
    """Errors at 80 and 160 sub-steps (0.05 s: the automatic step is 0.048 s) and the order."""
    m, y0, ref = first_slack
    e1 = np.max(np.abs(_run(adv, m, y0, 80)[0] - ref))
    e2 = np.max(np.abs(_run(adv, m, y0, 160)[0] - ref))
    return e1, e2, math.log2(e1 / e2)


def test_slack_transitions_converge_at_rk4_order(first_slack):
    e1, e2, order = _errors(dyn.rk4_advance, first_slack)
    assert order >= 3.0, (e1, e2, order)


@pytest.mark.proc  # git show
def test_the_kernel_without_event_location_loses_the_order(first_slack):
    """The check above can fail: the kernel before event location (``kernel_legacy`` of a pinned
    revision, bench/baseline.py) converges at order < 2.5 through the same slack wave, with
    errors ten times larger."""
    sys.path.insert(0, str(ROOT / "bench"))
    from baseline import BaselineUnavailable, legacy_kernel

    try:
        leg = legacy_kernel()
    except BaselineUnavailable as e:
        pytest.skip(str(e))
    ev = _errors(dyn.rk4_advance, first_slack)
    old = _errors(leg.rk4_advance_legacy, first_slack)
    assert old[2] < 2.5, (ev, old)  # without event location the kink costs the order
    assert ev[1] < 0.1 * old[1], (ev, old)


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
