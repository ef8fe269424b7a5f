"""Pure numerics of the optimiser and the executor, on small stand-in objectives.

These check the algorithmic parts (scaling, finite differences, bounds, divergence penalty,
the robust epigraph, order of results) where an analytic answer exists. The optimiser on the
real closed loop (FMU + controller) is tested in test_optimise.py.
"""
import math
import time
from dataclasses import replace

import numpy as np
import pytest
import yaml

from optimisation import optimise as optim
from optimisation.results import gains_yaml
from optimisation.sweep import parse_axis
from optimisation.executor import item_to_config, make_executor
from cosim.config import RunConfig

BASE = RunConfig(scenario="backswing", t_end=10.0)
K_MIN = (-0.3, 80.0)  # minimum of the smooth stand-in


def _gains(item):
    cfg = item_to_config(item)
    return cfg, cfg.normalised_gains()


def smooth(item):
    """A smooth bowl with its minimum at K_MIN (inside the box, not at the scale's unit)."""
    cfg, (k1n, k2n) = _gains(item)
    J = 1000.0 * (1.0 + (k1n - K_MIN[0]) ** 2 + ((k2n - K_MIN[1]) / 100.0) ** 2)
    return {"J_L": J, "J_E": 2 * J, "diverged": False, "diverged_at": None, "message": ""}


def unstable_beyond_300(item):
    """Minimum at k2n = 400, but every run with k2n > 300 diverges (earlier the larger k2n)."""
    cfg, (k1n, k2n) = _gains(item)
    if k2n > 300.0:
        return {"J_L": math.inf, "J_E": math.inf, "diverged": True,
                "diverged_at": cfg.horizon() * 300.0 / k2n, "message": "fmi2Discard"}
    J = 1000.0 * (1.0 + k1n ** 2 + ((k2n - 400.0) / 100.0) ** 2)
    return {"J_L": J, "J_E": J, "diverged": False, "diverged_at": None, "message": ""}


def per_mass(item):
    """Each case has its optimum at k2n = 60 * M_P/170: the worst case is a compromise."""
    cfg, (k1n, k2n) = _gains(item)
    m = cfg.plant_values()["M_P"] / 170.0
    J = 1000.0 * (1.0 + (k1n + 0.2) ** 2 + ((k2n - 60.0 * m) / 50.0) ** 2)
    return {"J_L": J, "J_E": J, "diverged": False, "diverged_at": None, "message": ""}


def slow_square(x):
    time.sleep(0.05 * (3 - x % 3))
    return x * x


def fails_on_three(x):
    if x == 3:
        raise ValueError("bad item 3")
    return x


@pytest.fixture(scope="module")
def serial():
    ex = make_executor(workers=0)
    yield ex
    ex.close()


def test_slsqp_finds_the_minimum_of_a_smooth_objective(serial):
    lines = []
    # the synthetic objectives here are smooth: the fine step 1e-3 (the default 1e-2 is for the
    # plant criterion, which is rough at ~4e-7 of J, optimisation.optimise docstring)
    r = optim.optimise(optim.Problem(BASE, fd_step=1e-3), serial, evaluate=smooth, log=lines.append)
    assert r.success
    assert abs(r.k1n - K_MIN[0]) < 2e-3 and abs(r.k2n - K_MIN[1]) < 0.5
    J0 = 1000.0 * (1.0 + 0.3 ** 2 + 0.7 ** 2)
    assert r.J_start == pytest.approx(J0, rel=1e-12)
    assert r.ratio == pytest.approx(1000.0 / J0, rel=1e-6)
    assert not r.at_bound
    # progress: one line per iteration with gains, criterion and gradient norm
    assert len(lines) == len(r.history) >= 3 and "|grad|" in lines[0] and "k2/d1" in lines[0]
    # margin: four points at +-10 % of each gain, all worse than the optimum
    assert len(r.margin) == 4 and all(v["rel_increase"] > 0 for v in r.margin.values())
    assert r.margin["k2/d1 +10%"]["k2n"] == pytest.approx(1.1 * r.k2n)
    # every run counted once (cache): start + 2 per gradient + line-search points + margin
    assert r.evaluations < 60


def test_criterion_choice_is_used(serial):
    r = optim.optimise(optim.Problem(BASE, criterion="J_E", fd_step=1e-3), serial, evaluate=smooth, progress=False)
    assert r.criterion == "J_E" and r.J_start == pytest.approx(2000.0 * (1 + 0.09 + 0.49))


def test_diverged_candidates_are_penalised_not_fatal(serial):
    r = optim.optimise(optim.Problem(BASE, start=(0.0, 10.0)), serial, evaluate=unstable_beyond_300, progress=False)
    assert math.isfinite(r.J_opt) and r.k2n <= 300.0
    assert r.k2n > 250.0  # it went as far as the stable region allows
    obj = optim.Objective(optim.Problem(BASE), serial, evaluate=unstable_beyond_300)
    obj.start()
    early = obj.f_cases([(0.0, 900.0)])[0, 0]
    late = obj.f_cases([(0.0, 310.0)])[0, 0]
    assert optim.DIVERGED_F <= late < early < 2 * optim.DIVERGED_F  # finite, and worse the earlier it diverged


def test_a_diverging_start_is_a_clear_error(serial):
    with pytest.raises(ValueError, match="start gains .* diverge"):
        optim.optimise(optim.Problem(BASE, start=(0.0, 500.0)), serial, evaluate=unstable_beyond_300, progress=False)


def test_forward_difference_gradient_and_bounds(serial):
    p = optim.Problem(BASE, fd_step=1e-3)
    obj = optim.Objective(p, serial, evaluate=smooth)
    obj.start()
    J0 = obj.J0[0]
    for k in [(0.0, 10.0), (-0.5, 500.0)]:
        f, G = obj.grad_cases(p.to_x(k))
        exact = np.array([2 * (k[0] - K_MIN[0]) * p.scale[0], 2 * (k[1] - K_MIN[1]) / 100.0 ** 2 * p.scale[1]]) * 1000 / J0
        assert np.allclose(G[0], exact, rtol=2e-3, atol=1e-9)
        fc, Gc = obj.grad_cases(p.to_x(k), fd="central")
        assert np.allclose(Gc[0], exact, rtol=1e-8)
    # at the upper bound the forward step turns round (stays inside the box)
    pts, steps = obj.fd_points(p.to_x((10.0, 1000.0)))
    assert steps == [-p.fd_step, -p.fd_step]
    assert all(lo - 1e-12 <= v <= hi + 1e-12 for q in pts for v, (lo, hi) in zip(q, p.x_bounds()))


def test_robust_minimises_the_worst_case():
    base = RunConfig(scenario="backswing", t_end=10.0)
    cases = [optim.Case("light", {"M_P": 0.8 * 170}), optim.Case("nominal"), optim.Case("heavy", {"M_P": 1.2 * 170})]
    with make_executor(workers=2) as ex:  # the perturbed runs go through a real process pool
        r = optim.optimise(optim.Problem(base, cases=cases, fd_step=1e-3), ex, evaluate=per_mass, progress=False)
    assert r.robust and len(r.case_ratios) == 3
    # brute force: the worst case of J_i/J_i(start) on a fine grid
    J0 = [1000.0 * (1 + 0.04 + ((10.0 - 60.0 * m) / 50.0) ** 2) for m in (0.8, 1.0, 1.2)]

    def worst(k1n, k2n):
        return max(1000.0 * (1 + (k1n + 0.2) ** 2 + ((k2n - 60.0 * m) / 50.0) ** 2) / j for m, j in zip((0.8, 1.0, 1.2), J0))

    grid = min(worst(-0.2, b) for b in np.linspace(40, 80, 4001))
    assert r.ratio == pytest.approx(grid, rel=1e-5)
    assert r.ratio == pytest.approx(max(r.case_ratios), rel=1e-12)
    assert abs(r.k1n + 0.2) < 5e-3


@pytest.mark.parametrize("kw, word", [
    (dict(criterion="J_X"), "criterion"),
    (dict(start=(-1.0, 10.0)), "outside the bounds"),
    (dict(bounds=((1.0, -1.0), (0.0, 10.0))), "lower < upper"),
    (dict(scale=(0.0, 1.0)), "scale"),
    (dict(fd_step=0.0), "fd_step"),
    (dict(base=RunConfig(law="lateral")), "longitudinal"),
])
def test_bad_problems_are_rejected(kw, word):
    with pytest.raises(ValueError, match=word):
        optim.Problem(**{"base": BASE, **kw}).check()


def test_executor_preserves_order_and_propagates_errors():
    with make_executor(workers=2) as ex:
        assert ex.map(slow_square, range(7)) == [x * x for x in range(7)]
        assert ex.map(slow_square, []) == []
        with pytest.raises(ValueError, match="bad item 3"):
            ex.map(fails_on_three, range(5))
        assert ex.map(slow_square, [4]) == [16]  # still usable after a failed map
    with pytest.raises(ValueError, match="not both"):
        make_executor(workers=2, scheduler="tcp://127.0.0.1:1")
    with pytest.raises(ValueError):
        make_executor(workers=-1)


def test_unreachable_scheduler_is_a_clear_error():
    with pytest.raises(RuntimeError, match="Dask scheduler"):
        make_executor(scheduler="tcp://127.0.0.1:9", connect_timeout=1.0)


def test_work_items_are_checked():
    with pytest.raises(TypeError):
        item_to_config(b"\x80\x04pickle")
    with pytest.raises(TypeError):
        item_to_config({"scenario": "backswing", "no_such_field": 1})
    with pytest.raises(ValueError):
        item_to_config({"scenario": "backswing", "step": -1.0})


@pytest.mark.parametrize("v", [1e-5, -16.5375, 3.0, 0.0, 9999.999999999998, -2.5e-300, 279.41666666666663])
def test_gains_yaml_floats_read_back_exactly(v):
    cfg = BASE.with_normalised_gains(0.0, 10.0)
    cfg = replace(cfg, gains=dict(cfg.gains, k1=v))
    got = yaml.safe_load(gains_yaml(cfg))["tether_controller"]["ros__parameters"]["k1"]
    assert isinstance(got, float) and got == v
    with pytest.raises(ValueError, match="k1"):
        gains_yaml(replace(cfg, gains=dict(cfg.gains, k1=math.nan)))


def test_gains_yaml_structure():
    cfg = BASE.with_normalised_gains(-0.275, 101.08)
    d = yaml.safe_load(gains_yaml(cfg))
    p = d["tether_controller"]["ros__parameters"]
    assert p["law"] == "longitudinal" and p["k1"] == cfg.gains["k1"] and p["k2"] == cfg.gains["k2"]
    assert p["l_ref"] == cfg.reference_length() and p["tau"] == 1.0
    assert set(p) == {"law", "k1", "k2", "k3", "k4", "ks", "l_ref", "tau", "f_min", "f_max", "release_rule", "release_time"}
    assert all(isinstance(p[k], float) for k in p if k not in ("law", "release_rule"))
    assert p["release_rule"] == "never"


def test_sweep_axes():
    assert np.allclose(parse_axis("-0.5:0.5:5", "k1n"), [-0.5, -0.25, 0, 0.25, 0.5])
    assert np.allclose(parse_axis("1:1000:4log", "k2n"), [1, 10, 100, 1000])
    assert np.allclose(parse_axis("0,10,101.08", "k2n"), [0, 10, 101.08])
    for bad in ["1:2", "a:b:3", "0:10:0", "0:10:3log", ""]:
        with pytest.raises(ValueError, match="k2n"):
            parse_axis(bad, "k2n")
