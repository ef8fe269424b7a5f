"""Strangers on the lock-step's DDS domain: a node that reads the run token from the joint states
and answers with it, a second controller that shows up while the bridge steps, a second holder
of the run key. Real rclpy processes over DDS; the outcome is decided by the graph and by the
sender of every answer, never by how long anything took (see docs/ros.md, "Strangers on the
domain")."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from msgs_conv import cdr
from msgs_conv import topics as T
from graph_helpers import wait_for_graph
from ros_nodes.pairing import AnswerGate

pytestmark = pytest.mark.usefixtures("free_domain")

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

def _stop(p, sig=signal.SIGINT):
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
        out, _ = _stop(spoofer)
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
def test_second_controller_appearing_while_the_bridge_steps_ends_the_run(tmp_path):
    """A bridge started by hand (no run key) with one controller steps; a second controller
    started meanwhile ends the run as soon as the bridge's graph or one of its answers shows
    it -- not only at the start."""
    rec = tmp_path / "late.mcap"
    first = _controller()
    br = second = None
    try:
        wait_for_graph(1)
        br = subprocess.Popen([sys.executable, "-m", "ros_nodes.bridge", "backswing", "--t-end", "800",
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
                _stop(p)
    assert br.returncode == 1, err
    assert "Traceback" not in err
    errors = _error_lines(err)
    assert len(errors) == 1 and "another controller is running" in errors[0], err
    recording, cmds = _commands(rec)
    assert recording.metadata_value("status") == "error" and 0 < len(cmds) < 80_000


def test_second_holder_of_the_run_key_ends_the_run(tmp_path):
    """Bridge and two controllers by hand with the same run token and key (a user error):
    tagged answers from a second publisher end the run (exit 1, one line)."""
    env = dict(os.environ, TETHER_RUN_KEY=os.urandom(cdr.RUN_KEY_LEN).hex())
    args = ["--ros-args", "-p", "run_token:=rtwice01"]
    ctls = [_controller(env, *args) for _ in range(2)]
    try:
        wait_for_graph(2)
        r = subprocess.run([sys.executable, "-m", "ros_nodes.bridge", "backswing", "--t-end", "800",
                            "--run-token", "rtwice01", "-o", str(tmp_path / "k.mcap")], capture_output=True,
                           text=True, timeout=600, env=env)
    finally:
        for c in ctls:
            _stop(c)
    assert r.returncode == 1, r.stderr
    errors = _error_lines(r.stderr)
    assert len(errors) == 1 and "second publisher holds this run's key" in errors[0], r.stderr
    assert "Traceback" not in r.stderr


def test_run_key_without_token_is_refused(tmp_path):
    env = dict(os.environ, TETHER_RUN_KEY=os.urandom(cdr.RUN_KEY_LEN).hex())
    r = subprocess.run([sys.executable, "-m", "ros_nodes.bridge", "backswing", "--t-end", "1", "-o",
                        str(tmp_path / "x.mcap")], capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 1 and "TETHER_RUN_KEY is set" in r.stderr and "Traceback" not in r.stderr
    c = subprocess.run([sys.executable, "-m", "ros_nodes.controller"], capture_output=True, text=True,
                       timeout=120, env=env)
    assert c.returncode == 1 and "run_token is empty" in c.stderr and "Traceback" not in c.stderr
    assert not Path(tmp_path / "x.mcap").exists()
