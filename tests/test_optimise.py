"""The gain optimiser on the real closed loop: the FMU under fmpy and the winch controller.

Horizon: the tests optimise backswing over the first T = 50 s (5000 steps of 0.01 s) instead of
the paper's 800 s so that the whole module runs in well under a minute on 2 cores; the full
800 s optimisation is bench/bench_optimise.py. Over 50 s the optimum lies on the k1/c1 = -0.5
bound with k2/d1 inside the box (about 25), which the grid check below confirms.
"""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from cli_helpers import tether_here
from proc_helpers import PGRP, pids_where
import yaml

from optimisation import optimise as optim
from optimisation.executor import config_to_item, evaluate_config, make_executor
from cosim.config import RunConfig

T = 50.0
ARGS = ["backswing", "--t-end", str(T)]


def tether(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "tether_cli.main", *args], capture_output=True, text=True,
                          timeout=timeout)


#: every test here on a ROS domain no other DDS participant uses (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("free_domain")


@pytest.fixture(scope="module")
def opt(tmp_path_factory):
    """One real optimisation through the CLI (2 local worker processes)."""
    out = tmp_path_factory.mktemp("opt")
    p = tether("optimise", *ARGS, "--workers", "2", "-o", str(out))
    assert p.returncode == 0, p.stdout + p.stderr
    hist = json.loads((out / "history.json").read_text())
    return {"dir": out, "stdout": p.stdout, "stderr": p.stderr, "hist": hist, "res": hist["result"]}


@pytest.fixture(scope="module")
def base():
    return RunConfig(scenario="backswing", t_end=T)


@pytest.fixture(scope="module")
def local2():
    ex = make_executor(workers=2, warm=RunConfig(scenario="backswing", t_end=T))
    yield ex
    ex.close()


def test_optimiser_moves_converges_and_reports(opt):
    r = opt["res"]
    (a1, b1), (a2, b2) = optim.DEFAULT_BOUNDS
    assert r["success"], r["message"]
    assert a1 <= r["k1n"] <= b1 and a2 <= r["k2n"] <= b2
    # it moved from (0, 10) and improved the criterion
    assert abs(r["k1n"] - 0.0) > 0.1 and abs(r["k2n"] - 10.0) > 5.0
    assert 0.0 < r["ratio"] < 0.999 and r["J_opt"] == pytest.approx(r["ratio"] * r["J_start"], rel=1e-12)
    hist = opt["hist"]["history"]
    assert len(hist) >= 3 and hist[0]["k1n"] == 0.0 and hist[0]["k2n"] == 10.0
    # the result is the best point seen: no iterate is better (SLSQP's final point may be
    # evaluated after its last callback, so it need not be in the history)
    assert r["ratio"] <= min(h["f"] for h in hist) * (1 + 1e-12)
    # progress lines and the printed summary: ratio and margin
    assert opt["stdout"].count("iter ") >= len(hist) - 1 and "|grad|" in opt["stdout"]
    assert "ratio optimised/initial" in opt["stdout"] and "margin" in opt["stdout"]
    assert set(r["margin"]) == {"k1/c1 -10%", "k1/c1 +10%", "k2/d1 -10%", "k2/d1 +10%"}
    # inside the box the +-10 % points are all worse (a point outside a bound may be better)
    for name, m in r["margin"].items():
        assert m["inside_bounds"] == (a1 <= m["k1n"] <= b1 and a2 <= m["k2n"] <= b2)
        if m["inside_bounds"]:
            assert m["rel_increase"] > 0, name


def test_outputs_recordings_and_overlay(opt):
    from msgs_conv.reader import read_recording

    d, r = opt["dir"], opt["res"]
    g = yaml.safe_load((d / "gains.yaml").read_text())["tether_controller"]["ros__parameters"]
    assert g["law"] == "longitudinal" and g["k1"] == r["k1"] and g["k2"] == r["k2"]
    assert f"k1/c1 = {r['k1n']!r}" in (d / "gains.yaml").read_text()
    recs = opt["hist"]["recordings"]
    # the recorded runs are the optimiser's runs: same criterion, bit for bit
    assert recs["initial"]["J_L"] == r["J_start"] and recs["optimised"]["J_L"] == r["J_opt"]
    for name in ("initial", "optimised"):
        rec = read_recording(d / f"{name}.mcap")
        out = rec.series("/tether/plant/outputs")
        assert len(out["t"]) == int(round(T / 0.01)) + 1 and out["t"][-1] == T and rec.complete  # ends at t_N
        md = rec.metadata_value("gains_normalised")
        md = json.loads(md) if isinstance(md, str) else md
        want = (0.0, 10.0) if name == "initial" else (r["k1n"], r["k2n"])
        assert md["k1/c1"] == pytest.approx(want[0], abs=1e-12) and md["k2/d1"] == pytest.approx(want[1], rel=1e-12)
    png = (d / "overlay.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


def test_grid_around_the_optimum_confirms_a_local_minimum(opt, base, local2):
    r = opt["res"]
    k0 = (r["k1n"], r["k2n"])
    (a1, b1), (a2, b2) = optim.DEFAULT_BOUNDS
    pts = []
    for d1 in (-0.02, 0.0, 0.02):
        for d2 in (-2.0, 0.0, 2.0):
            k = (k0[0] + d1, k0[1] + d2)
            if (d1, d2) != (0.0, 0.0) and a1 <= k[0] <= b1 and a2 <= k[1] <= b2:
                pts.append(k)
    assert len(pts) >= 5
    items = [config_to_item(base.with_normalised_gains(*k)) for k in [k0, *pts]]
    res = local2.map(evaluate_config, items)
    J = [x["J_L"] for x in res]
    assert J[0] == r["J_opt"]  # same run as the optimiser's, bit for bit
    for k, Jk in zip(pts, J[1:]):
        assert Jk > J[0], f"{k}: {Jk} <= {J[0]}"


def test_slsqp_gradient_agrees_with_central_differences(base, local2):
    prob = optim.Problem(base)
    obj = optim.Objective(prob, local2)
    obj.start()
    for k in [(0.0, 10.0), (-0.3, 60.0)]:
        x = prob.to_x(k)
        _, g_fwd = obj.grad_cases(x)  # what SLSQP gets
        _, g_ctr = obj.grad_cases(x, step=1e-2, fd="central")
        # within 3 % of the gradient's norm: the criterion is rough at ~4e-7 of J since the plant
        # locates its slack switches (optimisation.optimise docstring)
        assert np.linalg.norm(g_fwd[0] - g_ctr[0]) <= 0.03 * np.linalg.norm(g_ctr[0]), (k, g_fwd, g_ctr)
        assert np.linalg.norm(g_ctr[0]) > 1e-3  # a real slope, not noise


def test_dask_cluster_and_local_pool_give_the_same_result(opt, base):
    from distributed import LocalCluster

    # the first two SLSQP iterations on the cluster: the same iterates and values, bit for bit, as
    # the local pool's run (SLSQP is deterministic, so equal evaluations make equal runs)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with make_executor(scheduler=cluster.scheduler_address, warm=base) as ex:
            assert ex.workers == 2
            r = optim.optimise(optim.Problem(base, maxiter=2), ex, progress=False)
            pids = {x["pid"] for x in ex.map(__import__("optimisation.executor").executor.worker_info, range(4))}
    local = opt["hist"]["history"]
    assert 2 <= len(r.history) < len(local)
    assert [(h["k1n"], h["k2n"], h["f"]) for h in r.history] == [(h["k1n"], h["k2n"], h["f"]) for h in local[:len(r.history)]]
    assert len(pids) == 2


def test_robust_worst_case_on_the_real_closed_loop(tmp_path):
    p = tether("optimise", "backswing", "--t-end", "20", "--robust", "--maxiter", "2", "--workers", "2",
               "--no-record", "-o", str(tmp_path))
    assert p.returncode == 0, p.stderr
    h = json.loads((tmp_path / "history.json").read_text())
    r = h["result"]
    assert r["robust"] and len(r["cases"]) == 8 and len(h["problem"]["cases"]) == 8
    assert {c["name"] for c in h["problem"]["cases"]} >= {"nominal", "M_P=136", "M_P=204", "step=0.02"}
    assert r["ratio"] == max(r["case_ratios"]) < 1.0  # the worst case improved on the start's
    assert all(len(it["f_cases"]) == 8 for it in h["history"])
    assert h["history"][0]["f"] == 1.0  # every case scaled by its own value at the start
    assert "worst ratio" in p.stdout and not (tmp_path / "initial.mcap").exists()


def test_a_diverging_start_is_reported_not_crashed(tmp_path):
    p = tether("optimise", "backswing", "--t-end", "5", "--step", "0.5", "--set", "max_step=0.5",
               "--workers", "0", "-o", str(tmp_path / "x"))
    assert p.returncode == 2
    assert "diverge" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "x" / "gains.yaml").exists()


def test_missing_or_invalid_fmu_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.fmu"
    bad.write_text("not a zip")
    for fmu, word in [(tmp_path / "none.fmu", "FMU not found"), (bad, "not a valid FMU")]:
        p = tether("optimise", *ARGS, "--workers", "2", "--fmu", str(fmu), "-o", str(tmp_path / "z"))
        assert p.returncode == 1 and word in p.stderr and "Traceback" not in p.stderr, p.stderr


def test_bad_options_are_clear_errors(tmp_path):
    for args, word in [(["--start", "20", "10"], "outside the bounds"), (["--k1n", "0.1"], "--start"),
                       (["--law", "lateral"], "longitudinal")]:
        p = tether_here("optimise", *ARGS, "--workers", "0", *args, "-o", str(tmp_path / "y"))
        assert p.returncode == 2 and word in p.stderr and "Traceback" not in p.stderr, (args, p.stderr)


def _group_alive(pgid: int) -> list[int]:
    """Live (non-zombie) processes of a process group."""
    return pids_where(PGRP, pgid, zombies=False)


@pytest.mark.parametrize("workers", ["2", "0"])
def test_ctrl_c_stops_the_optimiser_and_its_workers(tmp_path, workers):
    p = subprocess.Popen([sys.executable, "-m", "tether_cli.main", "optimise", "backswing", "--t-end", "100",
                          "--workers", workers, "-o", str(tmp_path / "int")], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        t0 = time.monotonic()
        line = ""
        while "iter   1" not in line and time.monotonic() - t0 < 120:  # inside the optimisation
            line = p.stdout.readline()
            if not line and p.poll() is not None:
                break
        assert "iter   1" in line, p.stderr.read()
        os.killpg(p.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the whole group
        rc = p.wait(timeout=30)
        err = p.stderr.read()
        assert rc == 130 and "interrupted" in err and "Traceback" not in err, err
        t1 = time.monotonic()
        while _group_alive(p.pid) and time.monotonic() - t1 < 60:  # a wait that ends when they are gone
            time.sleep(0.2)
        assert not _group_alive(p.pid)  # no stray worker processes
        assert not (tmp_path / "int" / "gains.yaml").exists()
    finally:
        if p.poll() is None or _group_alive(p.pid):
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        p.wait(timeout=10)


# ---------------------------------------------------------------- ROS 2: the node and a live run
def _stop(proc, timeout=10.0):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        return proc.communicate()


def test_gains_yaml_loads_into_the_controller_node(opt):
    rclpy = pytest.importorskip("rclpy")
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter_client import AsyncParameterClient

    names = ["law", "k1", "k2", "k3", "k4", "ks", "l_ref", "tau", "f_min", "f_max", "release_rule", "release_time"]
    want = yaml.safe_load((opt["dir"] / "gains.yaml").read_text())["tether_controller"]["ros__parameters"]
    proc = subprocess.Popen([sys.executable, "-m", "ros_nodes.controller", "--ros-args", "--params-file",
                             str(opt["dir"] / "gains.yaml")], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("optimise_probe", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    try:
        client = AsyncParameterClient(node, "tether_controller")
        assert client.wait_for_services(timeout_sec=30.0), "controller parameter services not found"
        fut = client.get_parameters(names)
        t0 = time.monotonic()
        while not fut.done() and time.monotonic() - t0 < 10.0:
            ex.spin_once(timeout_sec=0.05)
        assert fut.done()
        vals = fut.result().values
        got = {n: (v.string_value if n in ("law", "release_rule") else v.double_value) for n, v in zip(names, vals)}
        assert got == want
        assert proc.poll() is None  # the node runs with these parameters
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        _, err = _stop(proc)
    assert "Traceback" not in err


def test_live_run_with_the_optimised_gains_reproduces_the_criterion(opt, tmp_path):
    from msgs_conv.reader import read_recording

    r = opt["res"]
    rec = tmp_path / "live.mcap"
    # the same horizon: the recording ends with the state at T, the optimiser's criterion exactly
    p = tether("run", "backswing", "--t-end", repr(T), "--k1", repr(r["k1"]), "--k2", repr(r["k2"]),
               "-o", str(rec), "--no-progress", timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    out = read_recording(rec).series("/tether/plant/outputs")
    assert out["t"][-1] == T
    J_live = float(out["J_L"][-1])
    assert J_live == r["J_opt"], (J_live, r["J_opt"])
    from analysis.report import load_run, summarise

    assert summarise(load_run(rec))["J_L"] == r["J_opt"]  # tether analyse reports the same
