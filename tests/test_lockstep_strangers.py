"""Strangers on the lock-step: a stray publisher on the command topic is ignored, ``kill -9`` of
``tether run`` leaves no child and no temporary folder, every run picks its own free domain,
the bridge serves its parameters, the graph and /rosout during the lock-step, and two runs on one
domain are each driven by their own controller.

Also (the pairing of bridge and controller, docs/ros.md "Strangers on the domain"): a node that
reads the run token from the joint states and answers with it, a second controller that shows
up while the bridge steps, a second holder of the run key. Real rclpy processes over DDS; the
outcome is decided by the graph and by the sender of every answer, never by how long anything
took."""
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from cli_helpers import tether_here

from graph_helpers import wait_for_graph
from msgs_conv import cdr
from msgs_conv import topics as T
from ros_nodes.pairing import AnswerGate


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
        wait_for_graph(1, subscribers=0)  # the junk publisher is announced: on the graph, not a sleep
        live = tmp_path / "live.mcap"
        # 20 s at 5 times real time (at least 4 s of wall time: some 200 junk messages)
        r = subprocess.run([sys.executable, "-m", "tether_cli.main", "run", "backswing", "--t-end", "20",
                            "--pace", "5", "--no-progress", "-o", str(live)], capture_output=True, text=True,
                           timeout=240)
        assert r.returncode == 0, r.stderr
    finally:
        junk.kill()
        junk.wait()
    off = tmp_path / "off.mcap"
    s = tether_here("simulate", "backswing", "--t-end", "20", "--no-progress", "-o", off)  # offline, in this process
    assert s.returncode == 0, s.stderr
    from msgs_conv import topics as T
    from msgs_conv.reader import read_recording

    ra, rb = read_recording(live), read_recording(off)
    for topic in (T.EFFORT_COMMAND, T.PLANT_OUTPUTS):  # every command and criterion, bit for bit
        ma, mb = ra.messages(topic), rb.messages(topic)
        assert len(ma) == len(mb) == (2000 if topic == T.EFFORT_COMMAND else 2001)
        assert [bytes(d) for _, d in ma] == [bytes(d) for _, d in mb], topic
    assert "ignored" in r.stderr  # the junk was counted


@pytest.mark.usefixtures("free_domain")
def test_kill9_of_tether_run_leaves_no_child_and_no_temp_folder(tmp_path):
    import time

    from proc_helpers import PPID, pids_where

    tmp = tmp_path / "tmp"  # its own $TMPDIR: concurrent runs of other sessions do not count
    tmp.mkdir()
    before = set(tmp.glob("tether_run_*"))
    p = subprocess.Popen([sys.executable, "-m", "tether_cli.main", "run", "backswing", "--t-end", "400",
                          "--no-progress", "-o", str(tmp_path / "k.mcap")], stderr=subprocess.PIPE, text=True,
                         env=dict(os.environ, TMPDIR=str(tmp)))
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and "matched" not in (line := p.stderr.readline()):
            assert line, "tether run ended before the controller matched"
        children = pids_where(PPID, p.pid, zombies=False)
        assert len(children) == 2, children
    finally:
        p.kill()
        p.wait()
    deadline = time.monotonic() + 60  # a wait, not a timed assertion: a loaded machine is slow to exit
    while time.monotonic() < deadline and any(os.path.exists(f"/proc/{c}") and
                                              open(f"/proc/{c}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"
                                              for c in children):
        time.sleep(0.2)
    alive = [c for c in children if os.path.exists(f"/proc/{c}")
             and open(f"/proc/{c}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"]
    assert alive == []
    left = set(tmp.glob("tether_run_*")) - before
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
    rclpy.spin_until_future_complete(node, fut, timeout_sec=30)
    assert fut.done(), "no answer"
    return fut.result()
cl = AsyncParameterClient(node, "/tether_bridge")
assert cl.wait_for_services(timeout_sec=20), "no parameter services"
names = sorted(call(cl.list_parameters()).result.names)
vals = call(cl.get_parameters(["scenario", "law", "step", "k2", "use_sim_time"])).values
got = [vals[0].string_value, vals[1].string_value, vals[2].double_value, vals[3].double_value, vals[4].bool_value]
res = call(cl.set_parameters([Parameter("k2", value=1.0)])).results[0]
deadline = time.monotonic() + 30  # a wait that ends when satisfied (a loaded machine is slow)
while time.monotonic() < deadline and not any(n == "tether_bridge" for n, _ in logs):
    rclpy.spin_once(node, timeout_sec=0.1)
deadline = time.monotonic() + 30  # a wait that ends when satisfied (a loaded machine is slow)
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

    # paced (--pace 2): the run lasts at least 30 s of wall time, whatever the machine's speed,
    # for the probe's discovery and calls (an unpaced 200 s took ~10 s on a quiet machine)
    run = subprocess.Popen([sys.executable, "-m", "tether_cli.main", "run", "backswing", "--t-end", "60",
                            "--pace", "2", "--k2n", "101.08", "--no-progress", "--no-record"],
                           stderr=subprocess.PIPE, text=True)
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
    # b runs while a steps: a is paced (--pace 5: its 100 s take at least 20 s of wall time, more
    # than the ~15 s its former unpaced 300 s took on a quiet machine), so b's start-up and its
    # 20 s fall within a's run on any machine, at a third of a's former lock-step work. b is paced
    # too (its 20 s take at least 4 s): unpaced, b once stepped its 2000 steps in 1.4 s under the
    # suite's load before its bridge had discovered a's controller, and saw none of its commands
    t_end = {"a": "100", "b": "20"}
    pace = ["--pace", "5"]  # both runs
    base = [sys.executable, "-m", "tether_cli.main"]

    def start(n):
        return subprocess.Popen(base + ["run", "backswing", "--t-end", t_end[n], "--no-progress", "--domain", domain,
                                        "-o", str(tmp_path / f"{n}_live.mcap"), *pace, *cases[n]],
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
        s = tether_here("simulate", "backswing", "--t-end", t_end[n], "--no-progress", "-o", off, *g)  # offline
        assert s.returncode == 0, s.stderr
        live, ref = read_recording(tmp_path / f"{n}_live.mcap"), read_recording(off)
        assert live.complete
        for topic in (T.EFFORT_COMMAND, T.PLANT_OUTPUTS, T.JOINT_STATES):
            ma, mb = live.messages(topic), ref.messages(topic)
            assert [bytes(d) for _, d in ma] == [bytes(d) for _, d in mb], (n, topic)
    # b ran within a: b saw a's commands and said so once (a too, if b stepped while a did)
    assert errs["b"].count("without this run's token") == 1, errs["b"]
    assert all(e.count("without this run's token") <= 1 for e in errs.values()), errs


#: reads header.frame_id of every joint-state sample and answers with it: F = 1e4 N, release
SPOOFER = r'''
import sys, rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
mode = sys.argv[1]  # "frame": copy the whole frame_id, "token": its first 8 characters
rclpy.init()
node = rclpy.create_node("spoofer")
pub = node.create_publisher(JointState, "/tether/winch/effort_command", 10)
n = [0]
def on_sample(m):
    a = JointState()
    a.header.stamp = m.header.stamp
    a.header.frame_id = m.header.frame_id if mode == "frame" else m.header.frame_id[:8]
    a.name, a.position, a.velocity, a.effort = ["winch", "release"], [0.0, 1.0], [0.0, 0.0], [1e4, 0.0]
    pub.publish(a)
    n[0] += 1
node.create_subscription(JointState, "/tether/winch/joint_states", on_sample, 10)
print("up", flush=True)
ex = SingleThreadedExecutor()
ex.add_node(node)
try:
    while rclpy.ok():
        ex.spin_once(timeout_sec=0.1)
except KeyboardInterrupt:
    pass
print(f"answered {n[0]}", flush=True)
'''

def _stop_proc(p, sig=signal.SIGINT):
    if p.poll() is None:
        p.send_signal(sig)
    try:
        return p.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        p.kill()
        return p.communicate()


def _error_lines(err: str) -> list[str]:
    return [ln for ln in err.splitlines() if "error" in ln.lower()]


def _controller(env=None, *args):
    return subprocess.Popen([sys.executable, "-m", "ros_nodes.controller", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, env=env)


def _commands(path):
    from msgs_conv.reader import read_recording

    rec = read_recording(path)
    return rec, [bytes(d) for _, d in rec.messages(T.EFFORT_COMMAND)]


# ---------------------------------------------------------------- the tag and the gate, pure
def test_keyed_tag_tells_own_answers_from_copies_and_strangers():
    key, other = os.urandom(cdr.RUN_KEY_LEN), os.urandom(cdr.RUN_KEY_LEN)
    token = cdr.check_run_token("rabc1234")
    cmd = cdr.encode_command(12_340_000_000, 123.5, 0.25, False)
    sample = cdr.encode_joint_states(12_340_000_000, 20e3, 0.1, 0.2, 0.01, 0.0, 0.0, 7.0)
    tagged = cdr.with_run_tag(cmd, token, key, cdr.TAG_COMMAND)
    assert cdr.open_run_tag(tagged, token, key, cdr.TAG_COMMAND) == ("own", cmd)
    assert cdr.decode_command(tagged) == cdr.decode_command(cmd)  # alignment of the body kept
    # the same bytes under another key, as a sample, with the token only, altered: all forged
    assert cdr.open_run_tag(tagged, token, other, cdr.TAG_COMMAND) == ("forged", None)
    assert cdr.open_run_tag(tagged, token, key, cdr.TAG_SAMPLE) == ("forged", None)
    assert cdr.open_run_tag(cdr.with_run_token(cmd, token), token, key, cdr.TAG_COMMAND) == ("forged", None)
    altered = bytearray(tagged)
    altered[-9] ^= 0x40  # a bit of the effort
    assert cdr.open_run_tag(bytes(altered), token, key, cdr.TAG_COMMAND) == ("forged", None)
    # another run's token, or none: a stranger's
    assert cdr.open_run_tag(tagged, cdr.check_run_token("rabc1235"), key, cdr.TAG_COMMAND)[0] == "stranger"
    assert cdr.open_run_tag(cmd, token, key, cdr.TAG_COMMAND)[0] == "stranger"
    # a sample's tag does not make a command: what a frame-copying spoofer sends
    ts = cdr.with_run_tag(sample, token, key, cdr.TAG_SAMPLE)
    assert cdr.open_run_tag(ts, token, key, cdr.TAG_SAMPLE) == ("own", sample)
    assert cdr.decode_joint_states(cdr.open_run_tag(ts, token, key, cdr.TAG_SAMPLE)[1])[0] == 12_340_000_000
    copied = tagged[:24] + ts[24:24 + cdr.RUN_TAG_HEX] + tagged[24 + cdr.RUN_TAG_HEX:]
    assert cdr.open_run_tag(copied, token, key, cdr.TAG_COMMAND) == ("forged", None)
    with pytest.raises(ValueError):
        cdr.check_run_key("00" * 31)
    with pytest.raises(ValueError):
        cdr.check_run_key("zz" * 32)


def test_answer_gate_pins_one_publisher():
    a, b = b"A" * 16, b"B" * 16
    keyed = AnswerGate(keyed=True, topic="/t", domain="7")
    assert keyed.publishers(3, "at the start") is None  # another run may share the domain
    assert keyed.check(a) is None and keyed.pinned == a and keyed.check(a) is None
    assert "second publisher holds this run's key" in keyed.check(b)
    bare = AnswerGate(keyed=False, topic="/t", domain="7")
    assert "2 publishers of /t on ROS_DOMAIN_ID=7" in bare.publishers(2, "at the start")
    assert bare.publishers(1, "x") is None
    assert "another controller is running" in bare.check(a)  # nothing pinned at the start: refused
    bare.pinned = a
    assert bare.check(a) is None and "another controller is running" in bare.check(b)


# ---------------------------------------------------------------- a spoofer that sniffs the token
@pytest.mark.parametrize("mode", ["frame", "token"])
@pytest.mark.usefixtures("free_domain")
def test_spoofer_copying_the_frame_id_ends_the_run_before_any_spoofed_command(tmp_path, mode):
    """A real rclpy node answers every joint-state sample with its header.frame_id (token and
    tag, or the token alone) and F = 1e4 N, release: ``tether run`` ends with one error line,
    exit 1, and its recording holds only its own controller's commands -- bit for bit those of
    the offline loop -- and no release."""
    spoofer = subprocess.Popen([sys.executable, "-c", SPOOFER, mode], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True)
    live = tmp_path / "live.mcap"
    try:
        assert spoofer.stdout.readline().strip() == "up"
        # 80 000 steps: far more wall time than discovering a node that is already up
        r = subprocess.run([sys.executable, "-m", "tether_cli.main", "run", "backswing", "--t-end", "800",
                            "--no-progress", "-o", str(live), "--domain", os.environ["ROS_DOMAIN_ID"]],
                           capture_output=True, text=True, timeout=600)
    finally:
        out, _ = _stop_proc(spoofer)
    answered = int(out.split()[-1])
    assert answered > 0, out  # the spoofer did answer this run's samples
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr, r.stderr
    errors = _error_lines(r.stderr)
    assert len(errors) == 1 and "without its controller's tag" in errors[0], r.stderr
    rec, cmds = _commands(live)
    assert rec.metadata_value("status") == "error"
    n = len(cmds)
    assert n < 80_000
    for c in cmds:
        _, F, _, release = cdr.decode_command(c)
        assert F != 1e4 and not release
    if n:  # what was used is exactly what the offline loop computes
        off = tmp_path / "off.mcap"
        s = subprocess.run([sys.executable, "-m", "tether_cli.main", "simulate", "backswing", "--t-end",
                            f"{n * 0.01:.2f}", "--no-progress", "-o", str(off)], capture_output=True, text=True,
                           timeout=300)
        assert s.returncode == 0, s.stderr
        assert cmds == _commands(off)[1][:n]


# ---------------------------------------------------------------- second controllers
@pytest.mark.usefixtures("free_domain")
def test_second_controller_appearing_while_the_bridge_steps_ends_the_run(tmp_path):
    """A bridge started by hand (no run key) with one controller steps; a second controller
    started meanwhile ends the run as soon as the bridge's graph or one of its answers shows
    it -- not only at the start."""
    rec = tmp_path / "late.mcap"
    first = _controller()
    br = second = None
    try:
        wait_for_graph(1)
        br = subprocess.Popen([sys.executable, "-m", "tether_cli.bridge", "backswing", "--t-end", "800",
                               "--progress", "-o", str(rec)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, start_new_session=True)
        line = ""
        while not line.startswith("PROGRESS"):
            line = br.stdout.readline()
            assert line, "the bridge ended before stepping"
        second = _controller()
        _, err = br.communicate(timeout=600)
    finally:
        for p in (br, first, second):
            if p is not None:
                _stop_proc(p)
    assert br.returncode == 1, err
    assert "Traceback" not in err
    errors = _error_lines(err)
    assert len(errors) == 1 and "another controller is running" in errors[0], err
    recording, cmds = _commands(rec)
    assert recording.metadata_value("status") == "error" and 0 < len(cmds) < 80_000


@pytest.mark.usefixtures("free_domain")
def test_second_holder_of_the_run_key_ends_the_run(tmp_path):
    """Bridge and two controllers by hand with the same run token and key (a user error):
    tagged answers from a second publisher end the run (exit 1, one line)."""
    env = dict(os.environ, TETHER_RUN_KEY=os.urandom(cdr.RUN_KEY_LEN).hex())
    args = ["--ros-args", "-p", "run_token:=rtwice01"]
    ctls = [_controller(env, *args) for _ in range(2)]
    try:
        wait_for_graph(2)
        r = subprocess.run([sys.executable, "-m", "tether_cli.bridge", "backswing", "--t-end", "800",
                            "--run-token", "rtwice01", "-o", str(tmp_path / "k.mcap")], capture_output=True,
                           text=True, timeout=600, env=env)
    finally:
        for c in ctls:
            _stop_proc(c)
    assert r.returncode == 1, r.stderr
    errors = _error_lines(r.stderr)
    assert len(errors) == 1 and "second publisher holds this run's key" in errors[0], r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.usefixtures("free_domain")
def test_run_key_without_token_is_refused(tmp_path):
    env = dict(os.environ, TETHER_RUN_KEY=os.urandom(cdr.RUN_KEY_LEN).hex())
    r = subprocess.run([sys.executable, "-m", "tether_cli.bridge", "backswing", "--t-end", "1", "-o",
                        str(tmp_path / "x.mcap")], capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 1 and "TETHER_RUN_KEY is set" in r.stderr and "Traceback" not in r.stderr
    c = subprocess.run([sys.executable, "-m", "ros_nodes.controller"], capture_output=True, text=True,
                       timeout=120, env=env)
    assert c.returncode == 1 and "run_token is empty" in c.stderr and "Traceback" not in c.stderr
    assert not Path(tmp_path / "x.mcap").exists()
