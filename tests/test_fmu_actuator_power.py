"""Actuator power bookkeeping of the real TetherPlant.fmu with ``slack = false``.

With slack off a segment may push, and the winch force F_act acts on segment 0 whatever the
sign of its total force. Held constant over a step (zero-order hold), the actuator's work is
then exactly ``-F_k (l_S(t_{k+1}) - l_S(t_k))`` summed over the steps (power ``-F_act dl_S/dt``):
an independent computation from the sensor output ``l_S`` alone, against which the FMU's
integrated ``W_act`` is checked, together with the balance ``E - E0 = W_act - W_diss``.
"""
from __future__ import annotations

import math

import numpy as np

from fmu_helpers import O, run_plant

N = 20


def test_actuator_work_with_compressed_segment_0_and_slack_off():
    # 2e-3 compression on top of the equilibrium stretch: segment 0 pushes (about -60 N),
    # more than the winch's pull F_act, so its total force stays negative.
    def F(t):
        return 20.0 + 10.0 * math.sin(0.7 * t)  # N
    h = 0.1
    _, t, rec, _ = run_plant(N, "backswing", {"slack": False, "strain_0": -2.0e-3}, t_end=10.0, h=h, F=F)
    T_S, l_S = rec[:, O["T_S"]], rec[:, O["l_S"]]
    E, W_act, W_diss = rec[:, O["E_mech"]], rec[:, O["W_act"]], rec[:, O["W_diss"]]
    F_k = np.array([F(k * h) for k in range(len(t) - 1)])
    assert np.all(F_k > 0.0)
    assert np.mean(T_S[1:] < 0.0) > 0.9, T_S  # segment 0 under compression, with F_act != 0
    W_act_ref = np.concatenate([[0.0], np.cumsum(-F_k * np.diff(l_S))])
    assert np.max(np.abs(W_act_ref)) > 10.0  # the winch does measurable work
    assert np.max(np.abs(W_act - W_act_ref)) < 1e-6 * np.max(np.abs(W_act_ref)) + 1e-9, \
        (W_act[-1], W_act_ref[-1])
    # damping only dissipates (slack off: nothing is clipped)
    assert np.all(np.diff(W_diss) >= -1e-9), np.min(np.diff(W_diss))
    err = (E - E[0]) - (W_act - W_diss)
    assert np.max(np.abs(err)) < 0.05, np.max(np.abs(err))
    assert np.max(np.abs(W_act)) > 100.0 * np.max(np.abs(err))  # the balance is not 0 = 0
