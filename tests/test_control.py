"""control.laws: PT1 filter and control laws (pure Python, no ROS)."""
import math

import numpy as np
import pytest

from control import laws as C
from fmu_tether import params as P


def test_pt1_step_response_matches_analytic():
    tau, h = 1.0, 0.01
    f = C.Pt1(tau)
    assert f.update(0.0, None) == 0.0  # first sample initialises to the input
    ys = [f.update(1.0, h) for _ in range(500)]
    t = h * np.arange(1, 501)
    # exact discretisation of a held step: identical to 1 - exp(-t/tau) at the sample times
    np.testing.assert_allclose(ys, 1.0 - np.exp(-t / tau), rtol=0, atol=1e-12)


def test_pt1_first_sample_and_tau_change():
    f = C.Pt1(2.0)
    assert f.update(5.0, 0.1) == 5.0
    f.tau = 0.5
    y = f.update(6.0, 0.1)
    assert y == pytest.approx(5.0 + (1 - math.exp(-0.2)) * 1.0, rel=1e-15)
    with pytest.raises(ValueError, match="tau"):
        C.Pt1(0.0)


def test_controller_first_sample_has_no_transient():
    c = C.WinchController(law="longitudinal", k1=-9.0, k2=260.0, l_ref=950.0)
    F = c.update(0.0, 951.0, 0.1, 0.6, 0.0)
    assert F == pytest.approx(-9.0 * 1.0 + 260.0 * 0.1)


@pytest.mark.parametrize("law,kw,expected", [
    ("longitudinal", dict(k1=-9.0, k2=260.0, l_ref=950.0), -9.0 * (952.5 - 950.0) + 260.0 * 0.02),
    ("lateral", dict(k3=100.0, k4=-30.0), 100.0 * 0.3 - 30.0 * 0.01),
    ("nonlinear", dict(ks=500.0), 500.0 * 0.09),
    ("passive", dict(k1=1e3, k2=1e3, k3=1e3, ks=1e3), 0.0),
])
def test_law_forces_on_constant_inputs(law, kw, expected):
    # constant inputs: the filtered signals equal the inputs at every sample
    c = C.WinchController(law=law, **kw)
    for k in range(5):
        F = c.update(k * 0.01, 952.5, 0.02, 0.3, 0.01, 0.05, -0.02)
        assert F == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_law_acts_on_filtered_signal():
    tau, h = 1.0, 0.01
    c = C.WinchController(law="lateral", k3=10.0, k4=0.0, tau=tau)
    c.update(0.0, 1.0, 0.0, 0.0, 0.0)
    for k in range(1, 101):
        F = c.update(k * h, 1.0, 0.0, 1.0, 0.0)  # theta steps from 0 to 1 rad
    assert F == pytest.approx(10.0 * (1 - math.exp(-1.0)), rel=1e-9)
    assert c.filtered()[2] == pytest.approx(1 - math.exp(-1.0), rel=1e-9)


def test_saturation():
    c = C.WinchController(law="longitudinal", k1=1000.0, l_ref=0.0, f_min=-50.0, f_max=20.0)
    assert c.update(0.0, 1.0, 0.0, 0.0, 0.0) == 20.0
    c2 = C.WinchController(law="longitudinal", k1=-1000.0, l_ref=0.0, f_min=-50.0, f_max=20.0)
    assert c2.update(0.0, 1.0, 0.0, 0.0, 0.0) == -50.0


def test_repeated_and_backward_times():
    c = C.WinchController(law="longitudinal", k1=1.0, l_ref=0.0)
    assert c.update(0.0, 1.0, 0, 0, 0) == 1.0
    F1 = c.update(0.1, 2.0, 0, 0, 0)
    assert c.update(0.1, 50.0, 0, 0, 0) == F1  # same stamp again: same answer, no update
    assert c.update(0.0, 7.0, 0, 0, 0) == 7.0  # time went back: a new run, filters re-initialised


def test_set_params_validated_and_atomic():
    c = C.WinchController(law="longitudinal", k1=-9.0, k2=100.0)
    c.set_params(k2=200.0, tau=0.5)
    assert c.params()["k2"] == 200.0 and all(f.tau == 0.5 for f in c.filters)
    before = c.params()
    for bad, match in [(dict(k2=-1.0), "k2"), (dict(k1=2e4), "k1"), (dict(tau=0.0), "tau"),
                       (dict(tau=101.0), "tau"), (dict(f_min=1.0), "f_min"), (dict(f_max=-1.0), "f_max"),
                       (dict(l_ref=-1.0), "l_ref"), (dict(law="pid"), "law"), (dict(k1=math.nan), "k1"),
                       (dict(k1="abc"), "k1"), (dict(gain=1.0), "unknown"),
                       (dict(k2=5.0, k3=1e7), "k3")]:
        with pytest.raises(ValueError, match=match):
            c.set_params(**bad)
        assert c.params() == before  # nothing changed
    with pytest.raises(ValueError, match="non-finite"):
        c.update(0.0, math.nan, 0, 0, 0)


def test_param_ranges_accept_their_bounds_and_refuse_beyond():
    """Every range accepts its closed bounds, refuses a value just outside (naming the
    parameter and the valid range), and the defaults are valid."""
    from control import deployment as D

    # every parameter is a choice (law, release_rule, deployer), a ranged number, one of the
    # deployment law's arrays, its stages text (deploy_stages) or a boolean (cut_tether)
    assert set(C.PARAM_RANGES) | set(C.CHOICES) | set(D.ARRAYS) | set(C.TEXTS) | set(C.BOOLS) == set(C.PARAM_NAMES)
    C.validate_params(None, **C.DEFAULTS)
    for name, r in C.PARAM_RANGES.items():
        assert r.check(name, r.hi) == r.hi
        if r.lo_open:
            with pytest.raises(ValueError, match=f"{name} = .* out of range"):
                r.check(name, r.lo)
        else:
            assert r.check(name, r.lo) == r.lo
        for v in (r.hi + abs(r.hi) * 1e-9 + 1e-12, r.lo - abs(r.lo) * 1e-9 - 1e-12):
            with pytest.raises(ValueError, match=rf"{name} = .*valid [\[(]"):
                r.check(name, v)


def test_normalised_gains_roundtrip_and_paper_values():
    v = P.resolve("backswing")
    c1, d1 = C.segment_constants(v, 20)
    assert c1 == pytest.approx(3.15e4 / (20e3 / 21))
    assert d1 == pytest.approx(2500.0 / (20e3 / 21))
    k1, k2 = C.normalised_to_absolute(-0.275, 101.08, v, 20)
    assert k1 == pytest.approx(-0.275 * c1) and k2 == pytest.approx(101.08 * d1)
    assert C.absolute_to_normalised(k1, k2, v, 20) == pytest.approx((-0.275, 101.08))
    assert math.isnan(C.absolute_to_normalised(1.0, 1.0, dict(v, D_T=0.0), 20)[1])


def test_controller_parameters_use_reference_length():
    """cosim.config.controller_parameters, the one config -> controller mapping."""
    from cosim.config import RunConfig, controller_parameters
    cfg = RunConfig(scenario="backswing", law="longitudinal", tau=0.5,
                    gains=dict(k1=-9.0, k2=262.0, k3=0.0, k4=0.0, ks=0.0))
    c = C.WinchController(**controller_parameters(cfg))
    p = c.params()
    assert p["l_ref"] == pytest.approx(cfg.reference_length()) and p["l_ref"] > 20e3 / 21
    assert p["k1"] == -9.0 and p["tau"] == 0.5 and p["law"] == "longitudinal"
    # at the equilibrium length the force is zero
    assert c.update(0.0, p["l_ref"], 0.0, 0.0, 0.0) == 0.0
