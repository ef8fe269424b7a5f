"""The automatic internal step chosen inside the stepping kernel (``dynamics.step_choice``)
against the plain-Python choice it replaced, written out here (the shortest wave's rate, RK4's
step, the RKC2 stage count and the model's rules): the same RKC2 stage count, the same
event-location flag and the same internal step to the bit, over deployed lengths from 20 m to
40 km, pay-out, reel-in and fixed length, snapped or not, winch and brake, stabilised or not.
(~1 s.)"""
from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_tether import dynamics as dyn
from fmu_tether import layout as L
from fmu_tether import params as P

N = 20


def highest_rate(pf, n, L_dep):
    """The shortest wave's eigenvalue magnitude [1/s], in plain Python (lambda^2 + b lambda + k = 0)."""
    m = pf[L.P_RHO] * L_dep / n
    l0 = L_dep / (n + 1)
    c = pf[L.P_EA] / l0
    d = pf[L.P_D] / l0
    k, b = 4.0 * c / m, 4.0 * d / m
    disc = b * b - 4.0 * k
    if disc < 0.0:
        return math.sqrt(k)
    return 0.5 * (b + math.sqrt(disc))


def auto_max_step(pf, n, L_dep, snapped=False):
    """RK4's internal step [s], in plain Python (the rules of ``dynamics.auto_max_step``)."""
    m = pf[L.P_RHO] * L_dep / n
    l0 = L_dep / (n + 1)
    k, b = 4.0 * pf[L.P_EA] / l0 / m, 4.0 * pf[L.P_D] / l0 / m
    if b * b - 4.0 * k >= 0.0:
        factor = dyn.RK4_STEP_FACTOR_REAL
    else:
        factor = dyn.RK4_STEP_FACTOR
        if snapped:
            zeta = 0.5 * b / math.sqrt(k)
            z = max(dyn.RK4_ZETA_FRACTION * zeta, dyn.RK4_ZETA_FLOOR)
            factor = min(factor, (144.0 * z) ** 0.2)
    return factor / highest_rate(pf, n, L_dep)


def rkc_choice(pf, n, L_dep, h):
    """(internal step [s], RKC2 stages), in plain Python (the rules of ``dynamics.rkc_choice``)."""
    ms = auto_max_step(pf, n, L_dep)
    m = pf[L.P_RHO] * L_dep / n
    l0 = L_dep / (n + 1)
    k, b = 4.0 * pf[L.P_EA] / l0 / m, 4.0 * pf[L.P_D] / l0 / m
    if not b * b - 4.0 * k >= 0.0 or h <= dyn.RKC_MIN_GAIN * ms:  # not overdamped
        return ms, 0
    dt = h / math.ceil(h / dyn.RKC_MAX_STEP - 1e-9)
    need = dyn.RKC_SAFETY * dt * highest_rate(pf, n, L_dep)
    s = 2
    while dyn.rkc_beta(s) < need:
        s += 1
    return dt, s


def python_choice(pf, n, Ld, v, h, brake, snapped, stabilised):
    """The model's step choice as it was made in Python (the model's ``_update_step`` and
    ``_set_max_step`` before the choice moved into the kernel), verbatim."""
    L_max, L_min = pf[L.P_LMAX], pf[L.P_LMIN]
    if brake:
        L_lo = Ld
    else:
        vv = v
        if (vv > 0.0 and Ld >= L_max) or (vv < 0.0 and Ld <= L_min):
            vv = 0.0
        L_lo = max(min(Ld, Ld + vv * h), L_min)
    stab = stabilised and (brake or v >= 0.0)
    ms, s = rkc_choice(pf, n, L_lo, h) if stab else (0.0, 0)
    if s == 0 and (snapped or not stab):
        ms = auto_max_step(pf, n, L_lo, snapped)
    locate = not (ms * highest_rate(pf, n, Ld) > dyn.RK4_STABILITY_LIMIT)
    if s >= 2:
        locate = True
    return ms, s, locate


@pytest.mark.parametrize("scenario,over", [("yes2", {}), ("deployment", {}), ("yes2", {"D_T": 0.0}),
                                           ("deployment", {"deployer": "brake"})])
def test_compiled_step_choice_is_the_python_one_bit_for_bit(scenario, over):
    values = P.resolve(scenario, over, N)
    eq = P.equilibrium(values, N)
    p = P.kernel_params(values, N, eq.Omega)
    pf = p.tolist()
    brake = values["deployer"] == "brake"
    y = np.zeros(L.state_size(N))
    u = np.zeros(L.N_INPUT)
    ch = np.zeros(5)
    i_L, i_snap = L.off_dep(N) + L.DEP_L, L.off_dsc(N) + L.DSC_SNAPPED
    lengths = np.geomspace(max(20.0, pf[L.P_LMIN]), min(4.0e4, pf[L.P_LMAX]), 157)
    lengths = np.concatenate((lengths, [pf[L.P_LMIN], pf[L.P_LMAX]]))
    n_rkc = 0
    for Ld in lengths:
        for v in (0.0, 3.0, 12.0, -2.0, 1e-3):
            for h in (0.01, 0.1, 1.0):
                for snapped in (False, True):
                    for stabilised in (True, False):
                        y[i_L], y[i_snap], u[1] = Ld, 1.0 if snapped else 0.0, v
                        dyn.step_choice(y, p, u, N, h, stabilised, ch)
                        ms, s, locate = python_choice(pf, N, float(Ld), v, h, brake, snapped, stabilised)
                        got = (float(ch[4]), int(ch[2]), bool(ch[3] > 0.5))
                        assert got == (ms, s, locate), (Ld, v, h, snapped, stabilised, got, (ms, s, locate))
                        assert math.copysign(1.0, ch[4]) == 1.0
                        n_rkc += s >= 2
    if not values["D_T"] == 0.0:
        assert n_rkc > 0  # the stabilised branch was exercised
