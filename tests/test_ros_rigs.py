"""Two rigs side by side on one ROS domain, as ROS users run them: `tether run --namespace sat1`
and `tether run --namespace rigs/sat2` at the same time (real bridge and controller processes
over DDS), and a third process with rclpy's own clients doing what the upstream ros2 CLI does
(`ros2 node list`, `ros2 topic list -t`, `ros2 service list`, `ros2 param set`,
`ros2 service call .../release std_srvs/srv/Trigger`, a tf2_msgs subscriber on /tf and /tf_static
as rviz's TF display has). Checked: the names resolve inside each namespace, the hand release
and the parameter change reach only sat1, each recording equals its own offline run
(`tether simulate`'s loop) up to the release, the recordings carry /rosout and /parameter_events
(read back by rosbags and mcap), `release_by: service` with the sample, and `tether analyse`
lists the parameter change; the live /tf of sat2 forms the TF tree and equals its recording."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from graph_helpers import assert_tf_tree
from msgs_conv import cdr
from msgs_conv import topics as T
from msgs_conv.reader import read_recording

pytestmark = pytest.mark.usefixtures("free_domain")

T_END = "30"
NS1, NS2 = "/sat1", "/rigs/sat2"

CLIENT = r'''
import json, sys, time
import rclpy
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger
from tf2_msgs.msg import TFMessage

NS1, NS2 = sys.argv[1], sys.argv[2]
rclpy.init()
node = rclpy.create_node("ros2cli_like_client")
clock = {NS1: [], NS2: []}
for ns in (NS1, NS2):
    node.create_subscription(Clock, ns + "/clock", lambda m, ns=ns: clock[ns].append(m.clock.sec + 1e-9 * m.clock.nanosec),
                             QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
tf, tf_static = [], []
node.create_subscription(TFMessage, NS2 + "/tf", tf.append, QoSProfile(depth=100))
node.create_subscription(TFMessage, NS2 + "/tf_static", tf_static.append,
                         QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
out = {}

def spin_until(cond, timeout):
    t0 = time.monotonic()
    while not cond():
        if time.monotonic() - t0 > timeout:
            return False
        rclpy.spin_once(node, timeout_sec=0.02)
    return True

cli = node.create_client(Trigger, NS1 + "/tether_controller/release")
assert cli.wait_for_service(timeout_sec=120), "no release service in " + NS1
assert spin_until(lambda: clock[NS1] and clock[NS2], 120), "no clocks"
# the graph, as ros2 node list / topic list -t / service list see it, once discovery has
# reported both rigs' nodes (data can flow before a participant's node names arrive)
def both_rigs_listed():
    names = set(node.get_node_names_and_namespaces())
    services = {n for n, _ in node.get_service_names_and_types()}
    return (all((nm, ns) in names for ns in (NS1, NS2) for nm in ("tether_controller", "tether_bridge"))
            and all(ns + "/tether_controller/release" in services for ns in (NS1, NS2)))
spin_until(both_rigs_listed, 60)
out["nodes"] = sorted(node.get_node_names_and_namespaces())
out["topics"] = sorted((n, t) for n, t in node.get_topic_names_and_types())
out["services"] = sorted(n for n, _ in node.get_service_names_and_types())
# ros2 param set NS1/tether_controller release_time 7.5 (no effect with the rule never)
pc = AsyncParameterClient(node, NS1 + "/tether_controller")
assert pc.wait_for_services(timeout_sec=30)
assert spin_until(lambda: clock[NS1][-1] > 3.0, 120)
out["t_set"] = clock[NS1][-1]
fut = pc.set_parameters([Parameter("release_time", Parameter.Type.DOUBLE, 7.5)])
assert spin_until(fut.done, 30)
out["set_ok"] = fut.result().results[0].successful
# ros2 service call NS1/tether_controller/release std_srvs/srv/Trigger
assert spin_until(lambda: clock[NS1][-1] > 6.0, 120)
out["t_call"] = clock[NS1][-1]
fut = cli.call_async(Trigger.Request())
assert spin_until(fut.done, 30)
out["release"] = [fut.result().success, fut.result().message]
# keep listening to NS2's /tf until its run ends (its clock stops)
last = [time.monotonic(), len(clock[NS2])]
def ended():
    if len(clock[NS2]) != last[1]:
        last[:] = [time.monotonic(), len(clock[NS2])]
    return time.monotonic() - last[0] > 3.0
spin_until(ended, 240)
out["tf"] = [[[t.header.stamp.sec, t.header.stamp.nanosec, t.header.frame_id, t.child_frame_id,
               t.transform.translation.x, t.transform.translation.y, t.transform.translation.z,
               t.transform.rotation.w] for t in m.transforms] for m in tf]
out["tf_static"] = [[[t.header.frame_id, t.child_frame_id] for t in m.transforms] for m in tf_static]
print(json.dumps(out))
node.destroy_node()
rclpy.shutdown()
'''


def tether(*args, **kw):
    return [sys.executable, "-m", "tether_cli.main", *args]


@pytest.fixture(scope="module")
def rigs(tmp_path_factory):
    d = tmp_path_factory.mktemp("rigs")
    recs = {NS1: d / "sat1.mcap", NS2: d / "sat2.mcap"}
    runs = {}
    try:
        for ns, gains in ((NS1, ["--k1n", "-0.275", "--k2n", "101.08"]), (NS2, ["--k1n", "0", "--k2n", "10"])):
            # --pace: 30 s of simulated time take 15 s of wall time, so the client below (ROS
            # discovery, then a parameter set at t > 3 s and a release at t > 6 s) acts while
            # sat1 still runs, however fast the lock-step is (as fast as it goes, the run can be
            # over before discovery is); pacing changes no result
            runs[ns] = subprocess.Popen(tether("run", "backswing", "--t-end", T_END, *gains, "-o", str(recs[ns]),
                                               "--namespace", ns.lstrip("/"), "--no-progress", "--pace", "2"),
                                        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        cl = subprocess.run([sys.executable, "-c", CLIENT, NS1, NS2], capture_output=True, text=True, timeout=400)
        res = {ns: p.communicate(timeout=400) for ns, p in runs.items()}
    finally:
        for p in runs.values():
            if p.poll() is None:
                p.kill()
                p.communicate()
    for ns, p in runs.items():
        assert p.returncode == 0, (ns, res[ns][1][-2000:])
    assert cl.returncode == 0, (cl.stdout[-2000:], cl.stderr[-3000:])
    return recs, json.loads(cl.stdout.strip().splitlines()[-1]), d


def test_names_resolve_inside_each_namespace(rigs):
    _, out, _ = rigs
    nodes = {tuple(n) for n in out["nodes"]}
    for ns in (NS1, NS2):
        assert ("tether_controller", ns) in nodes and ("tether_bridge", ns) in nodes
    topics = dict((n, t) for n, t in out["topics"])
    for ns in (NS1, NS2):
        for topic in T.BRIDGE_TOPICS + (T.EFFORT_COMMAND,):
            assert topics[ns + topic] == [T.TOPIC_TYPES[topic]], ns + topic  # /tf too: tf2_msgs is built
        assert ns + "/tether_controller/release" in out["services"]
        assert ns + "/tether_controller/get_parameters" in out["services"]
    # nothing of a rig at the root: the names are relative
    assert not [n for n in topics if n.startswith("/tether/") or n in ("/clock", "/tf", "/tf_static")]
    assert "/tether_controller/release" not in out["services"]


def test_each_rig_equals_its_offline_run_and_only_sat1_released(rigs):
    from cosim import loop as closedloop
    from cosim import plants
    from cosim.config import RunConfig

    recs, out, d = rigs
    assert out["release"][0] is True and "release requested at sample" in out["release"][1]
    for ns in (NS1, NS2):
        live = read_recording(recs[ns])
        assert live.metadata["ros_namespace"] == ns
        cfg = RunConfig.from_metadata(live.metadata)
        off_path = d / f"offline_{ns.strip('/').replace('/', '_')}.mcap"
        try:
            res = closedloop.simulate(cfg, record=off_path)
        finally:
            plants.clear_cache()
        assert not res.diverged
        off = read_recording(off_path)
        cl = live.series(T.EFFORT_COMMAND)
        k = int(np.argmax(cl["release"])) if cl["release"].any() else len(cl["t"])
        if ns == NS2:  # untouched: bit for bit its offline run, every data topic
            assert k == len(cl["t"]) and live.metadata["release_by"] == "controller"
            for topic in T.TOPIC_TYPES:
                assert [m[1] for m in live.messages(topic)] == [m[1] for m in off.messages(topic)], topic
        else:  # released by hand: identical up to the sample whose answer carried the release
            assert 0 < k < len(cl["t"]) and cl["release"][k:].all()
            t_r = cl["t"][k]
            assert t_r >= out["t_call"] - 1e-9
            assert live.metadata["release_by"] == "service"
            assert float(live.metadata["t_release_sample"]) == pytest.approx(t_r, abs=1e-12)
            rel_pos = [cdr.release_by(m[1]) for m in live.messages(T.EFFORT_COMMAND)[k:k + 3]]
            assert rel_pos == ["service"] * 3
            for topic in (T.JOINT_STATES, T.PLANT_OUTPUTS):
                a, b = live.messages(topic)[:k + 1], off.messages(topic)[:k + 1]
                assert [m[1] for m in a] == [m[1] for m in b], topic
            assert [m[1] for m in live.messages(T.EFFORT_COMMAND)[:k]] == \
                [m[1] for m in off.messages(T.EFFORT_COMMAND)[:k]]
            outs = live.series(T.PLANT_OUTPUTS)
            assert outs["released"][-1] > 0.5 and outs["t_release"][-1] == pytest.approx(t_r, abs=1e-9)


def test_recordings_hold_rosout_and_parameter_events(rigs):
    """rosbag2-conformant channels (rosbags opens and decodes them with its own Jazzy types), only
    the rig's own nodes; the parameter change of sat1 with its time, listed by tether analyse."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    recs, out, _ = rigs
    ts = get_typestore(Stores.ROS2_JAZZY)
    got = {}
    for ns in (NS1, NS2):
        got[ns] = {T.ROSOUT: [], T.PARAMETER_EVENTS: []}
        with Reader(Path(recs[ns])) as r:
            conns = [c for c in r.connections if c.topic in got[ns]]
            assert {c.msgtype for c in conns} == {"rcl_interfaces/msg/Log", "rcl_interfaces/msg/ParameterEvent"}
            for c, t, raw in r.messages(connections=conns):
                got[ns][c.topic].append((t, ts.deserialize_cdr(raw, c.msgtype)))
        logger = ns.strip("/").replace("/", ".") + ".tether_bridge"
        names = {m.name for _, m in got[ns][T.ROSOUT]}
        assert logger in names and all(n.startswith(ns.strip("/").replace("/", ".") + ".") for n in names), names
        assert any("controller matched" in m.msg for _, m in got[ns][T.ROSOUT])
    ev1 = [(t, m) for t, m in got[NS1][T.PARAMETER_EVENTS] for p in m.changed_parameters if p.name == "release_time"]
    assert len(ev1) == 1
    t_ev, m = ev1[0]
    assert m.node == NS1 + "/tether_controller"
    assert [p.value.double_value for p in m.changed_parameters if p.name == "release_time"] == [7.5]
    assert out["t_set"] - 0.5 <= t_ev * 1e-9 <= 30.0  # logged at the sample in progress when received
    assert not [m for _, m in got[NS2][T.PARAMETER_EVENTS] if m.changed_parameters]  # sat2: nothing changed
    # tether analyse lists it with its time, and says who released
    p = subprocess.run(tether("analyse", str(recs[NS1])), capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    line = [ln for ln in p.stdout.splitlines() if "release_time" in ln]
    assert line == [f"  t = {t_ev * 1e-9:.6g} s  {NS1}/tether_controller  release_time = 7.5"], p.stdout
    assert "(by service)" in p.stdout


def test_live_tf_tree_of_sat2(rigs):
    """/tf and /tf_static published live (tf2_msgs' Python type support built at set-up): one
    tree rooted at earth_inertial, and every live /tf message equals the recorded one."""
    recs, out, _ = rigs
    assert out["tf"] and out["tf_static"]
    parent = {}
    for msg in out["tf"]:
        for _sec, _nsec, frame, child, *_ in msg:
            assert parent.setdefault(child, frame) == frame, f"{child} has two parents"
    for msg in out["tf_static"]:
        for frame, child in msg:
            assert parent.setdefault(child, frame) == frame
    assert_tf_tree(parent, {T.FRAME_INERTIAL, T.FRAME_ORBITAL, T.FRAME_CAPSULE, T.FRAME_STATION}, T.FRAME_INERTIAL)
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    rec = {}
    with Reader(Path(recs[NS2])) as r:
        for c, _t, raw in r.messages(connections=[c for c in r.connections if c.topic == T.TF]):
            m = ts.deserialize_cdr(raw, c.msgtype)
            rec[(m.transforms[0].header.stamp.sec, m.transforms[0].header.stamp.nanosec)] = [
                [x.header.stamp.sec, x.header.stamp.nanosec, x.header.frame_id, x.child_frame_id,
                 x.transform.translation.x, x.transform.translation.y, x.transform.translation.z,
                 x.transform.rotation.w] for x in m.transforms]
    for msg in out["tf"]:
        assert rec[(msg[0][0], msg[0][1])] == msg


def test_without_tf2_msgs_tf_is_recorded_only_with_one_warning(tmp_path):
    """Where set-up could not build tf2_msgs (here: hidden by a package that fails to import),
    today's behaviour: /tf and /tf_static recorded, not published, said in one warning line."""
    import os

    hide = tmp_path / "hide" / "tf2_msgs"
    hide.mkdir(parents=True)
    (hide / "__init__.py").write_text("raise ImportError('not built')\n")
    rec = tmp_path / "r.mcap"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(hide.parent)] + sys.path))
    p = subprocess.run(tether("run", "backswing", "--t-end", "0.5", "--beads-every", "10", "-o", str(rec),
                              "--no-progress"), env=env, capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, p.stderr[-2000:]
    warn = [ln for ln in p.stderr.splitlines() if "warning" in ln]
    assert len(warn) == 1 and "/tf, /tf_static recorded, not published live" in warn[0], p.stderr
    r = read_recording(rec)
    assert len(r.messages(T.TF)) == 6 and len(r.messages(T.TF_STATIC)) == 1
