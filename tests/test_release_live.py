"""A hand release during a live run: `tether run` (bridge + controller as ROS 2 processes over
DDS) with the controller's rule `never`, and an rclpy service client calling
std_srvs/srv/Trigger on /tether_controller/release once the simulation clock passes 20 s. The
recording (real MCAP, read back) shows the release in the command answering the next sample and
the plant's `released` output flipping at the sample after it."""
import subprocess
import sys

import numpy as np
import pytest

from msgs_conv import topics as T
from msgs_conv.reader import read_recording

pytestmark = pytest.mark.usefixtures("free_domain")
#: s, the hand-release run's length
T_END = 60.0

CLIENT = r'''
import sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

rclpy.init()
node = rclpy.create_node("release_client")
seen = []
node.create_subscription(Clock, "/clock", lambda m: seen.append(m.clock.sec + 1e-9 * m.clock.nanosec),
                         QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
cli = node.create_client(Trigger, "/tether_controller/release")
if not cli.wait_for_service(timeout_sec=90):
    print("no service"); sys.exit(3)
t0 = time.monotonic()
while (not seen or seen[-1] < 20.0) and time.monotonic() - t0 < 120:
    rclpy.spin_once(node, timeout_sec=0.05)
if not seen:
    print("no clock"); sys.exit(4)
t_call = seen[-1]
fut = cli.call_async(Trigger.Request())
rclpy.spin_until_future_complete(node, fut, timeout_sec=30)
r = fut.result()
print(f"{t_call!r} {r.success} {r.message}")
node.destroy_node()
rclpy.shutdown()
'''


def test_hand_release_by_service_during_a_live_run(tmp_path):
    rec = tmp_path / "hand.mcap"
    # paced (--pace 2): the 60 s take at least 30 s of wall time, so the client's discovery and its
    # call after t = 20 s fall within the run on any machine (an unpaced 150 s took ~8 s quiet)
    run = subprocess.Popen([sys.executable, "-m", "tether_cli.main", "run", "static_release", "--t-end", str(T_END),
                            "--pace", "2", "--law", "passive", "--release-rule", "never", "-o", str(rec),
                            "--no-progress"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        cl = subprocess.run([sys.executable, "-c", CLIENT], capture_output=True, text=True, timeout=240)
        out, err = run.communicate(timeout=300)
    finally:
        if run.poll() is None:
            run.kill()
            run.communicate()
    assert run.returncode == 0, err[-2000:]
    assert cl.returncode == 0, (cl.stdout, cl.stderr[-2000:])
    t_call, ok = cl.stdout.split()[:2]
    t_call = float(t_call)
    assert ok == "True"
    r = read_recording(rec)
    cmd = r.series(T.EFFORT_COMMAND)
    rel = cmd["release"]
    assert rel.any(), "no command carried the hand release"
    k = int(np.argmax(rel))
    t_r = cmd["t"][k]
    assert rel[k:].all() and not rel[:k].any()  # latched from that sample on
    assert t_r >= t_call - 1e-9  # the sample after the call (the bridge runs on meanwhile)
    assert t_r < T_END
    outs = r.series(T.PLANT_OUTPUTS)
    t_o, released, t_rel = outs["t"], outs["released"], outs["t_release"]
    assert not released[t_o <= t_r + 1e-9].any()  # the plant's output at that sample: still attached
    assert released[t_o > t_r + 1e-9].all()  # ... and released from the next sample on
    assert t_rel[-1] == pytest.approx(t_r, abs=1e-9)
    # recorded as a hand release, with the sample that carried it
    assert r.metadata["release_by"] == "service"
    assert float(r.metadata["t_release_sample"]) == pytest.approx(t_r, abs=1e-12)


def test_live_release_equals_offline_bit_for_bit(tmp_path):
    """static_release with the controller's rule `time` (10 s): the live run over DDS and the
    offline loop release at the same sample, and the plant outputs after it are identical."""
    recs = {}
    for cmd in ("run", "simulate"):
        recs[cmd] = tmp_path / f"{cmd}.mcap"
        extra = ["--no-progress"] if cmd == "run" else []
        p = subprocess.run([sys.executable, "-m", "tether_cli.main", cmd, "static_release", "--t-end", "12",
                            "--k1n", "-0.275", "--k2n", "101.08", "-o", str(recs[cmd]), *extra],
                           capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, p.stderr[-2000:]
    live, off = (read_recording(recs[c]) for c in ("run", "simulate"))
    cl, co = live.series(T.EFFORT_COMMAND), off.series(T.EFFORT_COMMAND)
    k = int(np.argmax(cl["release"]))
    assert cl["t"][k] == pytest.approx(10.0, abs=1e-9)
    assert np.array_equal(cl["release"], co["release"]) and np.array_equal(cl["F_act"], co["F_act"])
    ol, oo = live.series(T.PLANT_OUTPUTS), off.series(T.PLANT_OUTPUTS)
    for name in ("released", "t_release", "x_P", "vx_P", "perigee_alt_P", "T_S"):
        assert np.array_equal(ol[name], oo[name]), name
