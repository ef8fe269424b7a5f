"""Strangers on the lock-step: a stray publisher on the command topic is ignored, ``kill -9`` of
``tether run`` leaves no child and no temporary folder, every run picks its own free domain,
the bridge serves its parameters, the graph and /rosout during the lock-step, and two runs on one
domain are each driven by their own controller."""
import os
import subprocess
import sys
from pathlib import Path

import pytest


ROOT = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------- strangers on the lock-step
JUNK = r'''
import sys, time, rclpy
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node("stray_junk")
pub = node.create_publisher(JointState, "/tether/winch/effort_command", 10)
print("up", flush=True)
k = 0
while True:
    m = JointState()
    if k % 2:  # stamp 0, no joints (malformed for the bridge)
        pass
    else:  # a well-formed command, stamped off the sample grid
        m.header.stamp.nanosec = 1 + k
        m.name, m.position, m.velocity, m.effort = ["winch"], [0.0], [0.0], [9999.0]
    pub.publish(m)
    k += 1
    time.sleep(0.02)
'''


def _criteria(text):
    return {ln.split()[0]: ln.split()[2] for ln in text.splitlines() if ln.startswith(("J_E", "J_L"))}


@pytest.mark.usefixtures("free_domain")
def test_stray_command_publisher_is_ignored(tmp_path):
    junk = subprocess.Popen([sys.executable, "-c", JUNK], stdout=subprocess.PIPE, text=True)
    try:
        assert junk.stdout.readline().strip() == "up"
        import time
        time.sleep(1.0)  # discovered by then (localhost)
        live = tmp_path / "live.mcap"
        r = subprocess.run([sys.executable, "-m", "tether_cli.main", "run", "backswing", "--t-end", "60",
                            "--no-progress", "-o", str(live)], capture_output=True, text=True, timeout=240)
        assert r.returncode == 0, r.stderr
    finally:
        junk.kill()
        junk.wait()
    off = tmp_path / "off.mcap"
    s = subprocess.run([sys.executable, "-m", "tether_cli.main", "simulate", "backswing", "--t-end", "60",
                        "--no-progress", "-o", str(off)], capture_output=True, text=True, timeout=240)
    assert s.returncode == 0, s.stderr
    from msgs_conv import topics as T
    from msgs_conv.reader import read_recording

    ra, rb = read_recording(live), read_recording(off)
    for topic in (T.EFFORT_COMMAND, T.PLANT_OUTPUTS):  # every command and criterion, bit for bit
        ma, mb = ra.messages(topic), rb.messages(topic)
        assert len(ma) == len(mb) == (6000 if topic == T.EFFORT_COMMAND else 6001)
        assert [bytes(d) for _, d in ma] == [bytes(d) for _, d in mb], topic
    assert "ignored" in r.stderr  # the junk was counted


@pytest.mark.usefixtures("free_domain")
def test_kill9_of_tether_run_leaves_no_child_and_no_temp_folder(tmp_path):
    import tempfile
    import time

    from proc_helpers import PPID, pids_where

    before = set(Path(tempfile.gettempdir()).glob("tether_run_*"))
    p = subprocess.Popen([sys.executable, "-m", "tether_cli.main", "run", "backswing", "--t-end", "400",
                          "--no-progress", "-o", str(tmp_path / "k.mcap")], stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and "matched" not in (line := p.stderr.readline()):
            assert line, "tether run ended before the controller matched"
        children = pids_where(PPID, p.pid, zombies=False)
        assert len(children) == 2, children
    finally:
        p.kill()
        p.wait()
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and any(os.path.exists(f"/proc/{c}") and
                                              open(f"/proc/{c}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"
                                              for c in children):
        time.sleep(0.2)
    alive = [c for c in children if os.path.exists(f"/proc/{c}")
             and open(f"/proc/{c}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"]
    assert alive == []
    left = set(Path(tempfile.gettempdir()).glob("tether_run_*")) - before
    assert left == set()
    # the bridge finished its recording on the way out
    from msgs_conv.reader import read_recording
    assert read_recording(tmp_path / "k.mcap").metadata_value("status") == "interrupted"


def test_run_prints_its_free_domain_and_takes_domain_option(tmp_path, free_domain):

    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    cmd = [sys.executable, "-m", "tether_cli.main", "run", "backswing", "--t-end", "0.05", "--no-progress",
           "--no-record"]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    import re
    m = re.search(r"ROS_DOMAIN_ID=(\d+) ros2 node list", r.stderr)
    assert m, r.stderr
    assert f"matched on ROS_DOMAIN_ID={m.group(1)} " in r.stderr
    d = int(free_domain)  # this worker's free domain (a choice of the library's own is checked above)
    r = subprocess.run(cmd + ["--domain", str(d)], env=dict(env, ROS_DOMAIN_ID="0"), capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert f"matched on ROS_DOMAIN_ID={d} " in r.stderr and "ros2 node list" not in r.stderr


BRIDGE_PROBE = r'''
import sys, time, rclpy
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile, DurabilityPolicy, ReliabilityPolicy
from rcl_interfaces.msg import Log
rclpy.init()
node = rclpy.create_node("bridge_probe")
logs = []
node.create_subscription(Log, "/rosout", lambda m: logs.append((m.name, m.msg)),
                         QoSProfile(depth=1000, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                                    reliability=ReliabilityPolicy.RELIABLE))
def call(fut):
    rclpy.spin_until_future_complete(node, fut, timeout_sec=10)
    assert fut.done(), "no answer"
    return fut.result()
cl = AsyncParameterClient(node, "/tether_bridge")
assert cl.wait_for_services(timeout_sec=20), "no parameter services"
names = sorted(call(cl.list_parameters()).result.names)
vals = call(cl.get_parameters(["scenario", "law", "step", "k2", "use_sim_time"])).values
got = [vals[0].string_value, vals[1].string_value, vals[2].double_value, vals[3].double_value, vals[4].bool_value]
res = call(cl.set_parameters([Parameter("k2", value=1.0)])).results[0]
deadline = time.monotonic() + 10
while time.monotonic() < deadline and not any(n == "tether_bridge" for n, _ in logs):
    rclpy.spin_once(node, timeout_sec=0.1)
deadline = time.monotonic() + 10
while time.monotonic() < deadline and not {"tether_bridge", "tether_controller"} <= set(node.get_node_names()):
    rclpy.spin_once(node, timeout_sec=0.1)
nodes = node.get_node_names()
topics = [t for t, _ in node.get_topic_names_and_types()]
print(repr({"names": names, "got": got, "set_ok": res.successful, "reason": res.reason, "nodes": nodes,
            "topics": topics, "logs": [m for n, m in logs if n == "tether_bridge"]}))
'''


@pytest.mark.usefixtures("free_domain")
def test_bridge_serves_parameters_graph_and_rosout_during_the_lockstep(tmp_path):
    import ast

    run = subprocess.Popen([sys.executable, "-m", "tether_cli.main", "run", "backswing", "--t-end", "200",
                            "--k2n", "101.08", "--no-progress", "--no-record"], stderr=subprocess.PIPE, text=True)
    try:
        while "matched" not in (line := run.stderr.readline()):
            assert line, "tether run ended before the controller matched"
        r = subprocess.run([sys.executable, "-c", BRIDGE_PROBE], capture_output=True, text=True, timeout=120)
        assert run.poll() is None, "the run ended before the probe finished: the probe saw no lock-step"
        assert r.returncode == 0, r.stderr
        rest = run.communicate(timeout=300)[1]
        assert run.returncode == 0, rest
    finally:
        run.kill()
        run.wait()
    out = ast.literal_eval(r.stdout.strip().splitlines()[-1])
    assert {"scenario", "law", "step", "k1", "k2", "tau", "recording", "use_sim_time"} <= set(out["names"])
    scen, law, step, k2, sim_time = out["got"]
    assert (scen, law, step) == ("backswing", "longitudinal", 0.01) and k2 > 0
    assert out["set_ok"] is False and "read-only" in out["reason"].lower().replace("read only", "read-only")
    assert {"tether_bridge", "tether_controller"} <= set(out["nodes"]), out["nodes"]
    assert "/tether/winch/joint_states" in out["topics"] and "/tether/winch/effort_command" in out["topics"]
    assert any("matched" in m for m in out["logs"]), out["logs"]


@pytest.mark.usefixtures("free_domain")
def test_two_runs_on_one_domain_each_driven_by_its_own_controller(tmp_path):
    from msgs_conv import topics as T
    from msgs_conv.reader import read_recording

    domain = os.environ["ROS_DOMAIN_ID"]
    cases = {"a": ["--k1n", "-0.275", "--k2n", "101.08"], "b": ["--k1n", "0", "--k2n", "10"]}
    t_end = {"a": "300", "b": "20"}  # b runs while a steps (a: ~15 s of lock-step)
    base = [sys.executable, "-m", "tether_cli.main"]

    def start(n):
        return subprocess.Popen(base + ["run", "backswing", "--t-end", t_end[n], "--no-progress", "--domain", domain,
                                        "-o", str(tmp_path / f"{n}_live.mcap"), *cases[n]],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    procs, errs = {"a": start("a")}, {}
    try:
        head = ""
        while "matched" not in (line := procs["a"].stderr.readline()):
            assert line, "run a ended before its controller matched"
            head += line
        head += line
        procs["b"] = start("b")
        for n, p in procs.items():
            errs[n] = (head if n == "a" else "") + p.communicate(timeout=300)[1]
            assert p.returncode == 0, errs[n]
        assert "completed" in errs["a"]
    finally:
        for p in procs.values():
            p.kill()
            p.wait()
    for n, g in cases.items():
        off = tmp_path / f"{n}_off.mcap"
        s = subprocess.run(base + ["simulate", "backswing", "--t-end", t_end[n], "--no-progress", "-o", str(off), *g],
                           capture_output=True, text=True, timeout=300)
        assert s.returncode == 0, s.stderr
        live, ref = read_recording(tmp_path / f"{n}_live.mcap"), read_recording(off)
        assert live.complete
        for topic in (T.EFFORT_COMMAND, T.PLANT_OUTPUTS, T.JOINT_STATES):
            ma, mb = live.messages(topic), ref.messages(topic)
            assert [bytes(d) for _, d in ma] == [bytes(d) for _, d in mb], (n, topic)
    # b ran within a: b saw a's commands and said so once (a too, if b stepped while a did)
    assert errs["b"].count("without this run's token") == 1, errs["b"]
    assert all(e.count("without this run's token") <= 1 for e in errs.values()), errs
