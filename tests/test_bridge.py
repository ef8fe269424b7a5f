"""The bridge node on its own: started by hand with the console scripts (the documented manual
workflow), without a controller, with bad configuration, and terminated."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from msgs_conv import cdr
from msgs_conv import topics as T
from control.laws import WinchController, stamp_to_time

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = ROOT / "config" / "controller_example.yaml"


#: every test here on a ROS domain no other DDS participant uses (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("free_domain")


def bridge_cmd(*args):
    return [sys.executable, "-m", "tether_cli.bridge", *args]


def finish(p, timeout=60):
    try:
        return p.communicate(timeout=timeout)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.communicate()


def read(path):
    from mcap.reader import make_reader

    out, md = {}, {}
    with open(path, "rb") as f:
        rd = make_reader(f)
        for _, ch, msg in rd.iter_messages(log_time_order=False):
            out.setdefault(ch.topic, []).append(bytes(msg.data))
        for m in rd.iter_metadata():
            if m.name == "tether_sim":
                md.update(m.metadata)
    return out, md


def test_manual_workflow_with_example_params(tmp_path):
    """tether-controller with config/controller_example.yaml + tether-bridge by hand: every
    command is what the same control code computes from the recorded samples."""
    rec = tmp_path / "manual.mcap"
    ctl = subprocess.Popen([sys.executable, "-m", "ros_nodes.controller", "--ros-args", "--params-file",
                            str(EXAMPLE)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           start_new_session=True)
    try:
        res = subprocess.run(bridge_cmd("backswing", "--t-end", "3", "--k1n", "-0.275", "--k2n", "101.08",
                                        "-o", str(rec)), capture_output=True, text=True, timeout=120)
    finally:
        if ctl.poll() is None:
            ctl.send_signal(signal.SIGINT)
        _, ctl_err = finish(ctl)
    assert res.returncode == 0, res.stderr
    assert ctl.returncode == 0 and "Traceback" not in ctl_err
    msgs, md = read(rec)
    assert len(msgs[T.JOINT_STATES]) == 301 and len(msgs[T.EFFORT_COMMAND]) == 300  # + the state at t_N
    params = yaml.safe_load(EXAMPLE.read_text())["tether_controller"]["ros__parameters"]
    params.pop("use_sim_time")
    # the example file holds the paper's gains and the equilibrium l_ref of backswing
    gains = json.loads(md["gains"])
    assert params["k1"] == pytest.approx(gains["k1"], rel=1e-9) and params["k2"] == pytest.approx(gains["k2"], rel=1e-9)
    assert params["l_ref"] == pytest.approx(float(md["l_S_eq"]), rel=1e-9)
    ref = WinchController(**params)
    for s, c in zip(msgs[T.JOINT_STATES], msgs[T.EFFORT_COMMAND]):
        t, pos, vel, _ = cdr.decode_joint_states(s)
        stamp, F = cdr.decode_effort_command(c)
        assert stamp == t
        assert F == ref.update(stamp_to_time(t), pos[0], vel[0], pos[1], vel[1], pos[2], vel[2])


def test_no_controller_is_a_timeout_error_with_finished_recording(tmp_path):
    rec = tmp_path / "alone.mcap"
    t0 = time.monotonic()
    res = subprocess.run(bridge_cmd("backswing", "--t-end", "1", "--discovery-timeout", "1.5", "-o", str(rec)),
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 1
    assert "no controller discovered within 1.5 s" in res.stderr and "ROS_DOMAIN_ID" in res.stderr
    assert time.monotonic() - t0 < 60
    msgs, md = read(rec)
    logs = msgs.pop(T.ROSOUT, [])  # the bridge's own error line, as ros2 bag record -a would keep it
    assert msgs == {} and md["status"] == "error" and md["source"] == "tether run"
    assert any(b"no controller discovered" in m for m in logs)


def test_bad_configuration_is_a_clear_error(tmp_path):
    cfg = tmp_path / "run.json"
    cfg.write_text('{"scenario": "backswing", "t_end": 1.0, "gain": 3}')
    res = subprocess.run(bridge_cmd("--config", str(cfg), "-o", str(tmp_path / "a.mcap")),
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 1 and "unknown keys ['gain']" in res.stderr
    cfg.write_text("{not json")
    res = subprocess.run(bridge_cmd("--config", str(cfg), "-o", str(tmp_path / "a.mcap")),
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 1 and "not valid JSON" in res.stderr
    cfg.write_text('{"scenario": "backswing", "step": -0.01}')
    res = subprocess.run(bridge_cmd("--config", str(cfg), "-o", str(tmp_path / "a.mcap")),
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 1 and "--step" in res.stderr
    for r in (res,):
        assert "Traceback" not in r.stderr
    assert not (tmp_path / "a.mcap").exists()


def test_sigterm_finishes_the_recording(tmp_path):
    rec = tmp_path / "term.mcap"
    ctl = subprocess.Popen([sys.executable, "-m", "ros_nodes.controller", "--ros-args", "--params-file",
                            str(EXAMPLE)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                           start_new_session=True)
    br = subprocess.Popen(bridge_cmd("backswing", "--t-end", "300", "-o", str(rec), "--progress"),
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        line = ""
        t0 = time.monotonic()
        while not line.startswith("PROGRESS") and time.monotonic() - t0 < 60:
            line = br.stdout.readline()
        assert line.startswith("PROGRESS"), line
        br.send_signal(signal.SIGTERM)
        _, err = finish(br)
    finally:
        for p in (br, ctl):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
            finish(p)
    assert br.returncode == 143, err
    assert "interrupted by SIGTERM" in err and "Traceback" not in err
    msgs, md = read(rec)
    assert md["status"] == "interrupted" and len(msgs[T.EFFORT_COMMAND]) > 0


def test_two_controllers_on_the_domain_are_refused(tmp_path):
    """Two controllers up (the graph shows both) and a bridge started by hand without a run key:
    refused with one line whatever the discovery order -- at the start if the bridge's graph
    already lists both, else at the first answer after it discovered the second (checked on
    every answer); the run is long enough that discovery, not the run's end, comes first."""
    from graph_helpers import wait_for_graph

    ctls = [subprocess.Popen([sys.executable, "-m", "ros_nodes.controller"], stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True, start_new_session=True) for _ in range(2)]
    try:
        wait_for_graph(2)  # both announced on the domain: waiting on the graph, not on a sleep
        res = subprocess.run(bridge_cmd("backswing", "--t-end", "800", "-o", str(tmp_path / "two.mcap")),
                             capture_output=True, text=True, timeout=600)
    finally:
        for c in ctls:
            if c.poll() is None:
                c.send_signal(signal.SIGINT)
            finish(c)
    assert res.returncode == 1, res.stderr
    assert "Traceback" not in res.stderr
    errors = [ln for ln in res.stderr.splitlines() if "error" in ln]
    assert len(errors) == 1 and "another controller is running" in errors[0], res.stderr
    msgs, md = read(tmp_path / "two.mcap")
    assert md["status"] == "error" and len(msgs.get(T.EFFORT_COMMAND, [])) < 80_000


def test_parameter_change_during_a_live_lockstep_acts_at_the_next_sample(tmp_path):
    """k2 set with an rclpy parameter client while bridge and controller run lock-step: the
    recording's commands follow the start gains up to one sample and, from the next sample
    on, exactly the same control code with the new k2 (filter states kept)."""
    import copy

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    rec = tmp_path / "param.mcap"
    ctl = subprocess.Popen([sys.executable, "-m", "ros_nodes.controller", "--ros-args", "--params-file",
                            str(EXAMPLE)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                           start_new_session=True)
    # 4000 steps at 10 times real time (at least 4 s of wall time): the change is made after
    # step 1000 and has at least 3 s to arrive, at half the lock-step work of an unpaced 80 s
    br = subprocess.Popen(bridge_cmd("backswing", "--t-end", "40", "--pace", "10", "--k1n", "-0.275", "--k2n",
                                     "101.08", "--beads-every", "1000", "-o", str(rec), "--progress"),
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("param_setter", context=ctx)
    new_k2 = 50.0
    try:
        client = AsyncParameterClient(node, "tether_controller")
        assert client.wait_for_services(timeout_sec=30.0)
        k_before = 0
        while k_before < 1000:  # well into the run
            line = br.stdout.readline()
            assert line, "the bridge ended before the parameter change"
            if line.startswith("PROGRESS"):
                k_before = int(line.split()[1])
        fut = client.set_parameters([Parameter("k2", Parameter.Type.DOUBLE, new_k2)])
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        executor.spin_until_future_complete(fut, timeout_sec=10.0)
        executor.shutdown(timeout_sec=0.0)
        assert fut.done() and fut.result().results[0].successful
        out, err = finish(br, timeout=240)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        for p in (br, ctl):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
            finish(p)
    assert br.returncode == 0, err
    msgs, md = read(rec)
    params = yaml.safe_load(EXAMPLE.read_text())["tether_controller"]["ros__parameters"]
    params.pop("use_sim_time")
    ref = WinchController(**params)
    switched = None
    for k, (s, c) in enumerate(zip(msgs[T.JOINT_STATES], msgs[T.EFFORT_COMMAND])):
        t, pos, vel, _ = cdr.decode_joint_states(s)
        stamp, F = cdr.decode_effort_command(c)
        args = (stamp_to_time(t), pos[0], vel[0], pos[1], vel[1], pos[2], vel[2])
        before = copy.deepcopy(ref)
        if ref.update(*args) != F:
            assert switched is None, f"a second change at sample {k}"
            ref = before
            ref.set_params(k2=new_k2)
            assert ref.update(*args) == F, f"sample {k}: neither the old nor the new k2"
            switched = k
    n = len(msgs[T.EFFORT_COMMAND])
    assert switched is not None and k_before <= switched < n, (k_before, switched, n)
