"""The 3-D view topics (/tf, /tf_static, /tether/markers): encoders against rosbags' serializer and
rclpy, and a recording made by ``tether simulate`` read back with rosbags and mcap_ros2.

Independent references: rosbags' ``serialize_cdr`` (its own CDR writer and message definitions)
must produce our bytes exactly; rclpy deserializes the MarkerArray; the frames are checked against
geometry computed here from the FMU's documented frame definitions (docs/visualisation.md, docs/model.md), and the marker
points against the separate /tether/beads and /tether/payload/pose topics of the same recording.
"""
from __future__ import annotations

import math
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
import yaml

from msgs_conv import topics as T
from msgs_conv import viz
from orbit.constants import MU_EARTH, R_EARTH

ROOT = Path(__file__).resolve().parents[1]
T_END, BEADS_EVERY, H = 3.0, 50, 0.01
N_BEAD_MSGS = int(round(T_END / H)) // BEADS_EVERY + 1  # t_0 .. t_N: the final state at t_N is recorded too


def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _q_rotate(q, v):
    """v rotated by the unit quaternion q = (x, y, z, w): v + 2 w (u x v) + 2 u x (u x v)."""
    u, w = np.asarray(q[:3], float), float(q[3])
    v = np.asarray(v, float)
    return v + 2.0 * w * np.cross(u, v) + 2.0 * np.cross(u, np.cross(u, v))


# ------------------------------------------------------------------ encoders
def test_tf_bytes_equal_rosbags_serializer():
    ts = _typestore()
    M = ts.types
    tfs = [(1_234_567_890, "earth_inertial", "station_orbital", (6.7e6, -3.5, 0.25),
            (-0.5, -0.5, 0.5, 0.5)),
           (5, "station_orbital", "capsule_body", (1.0, -2.0, 3.0), viz.payload_quaternion(0.3, -0.2))]
    ours = viz.encode_tf(tfs)
    msg = M["tf2_msgs/msg/TFMessage"](transforms=[
        M["geometry_msgs/msg/TransformStamped"](
            header=M["std_msgs/msg/Header"](
                stamp=M["builtin_interfaces/msg/Time"](sec=s // 10**9, nanosec=s % 10**9), frame_id=p),
            child_frame_id=c,
            transform=M["geometry_msgs/msg/Transform"](
                translation=M["geometry_msgs/msg/Vector3"](x=t[0], y=t[1], z=t[2]),
                rotation=M["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])))
        for s, p, c, t, q in tfs])
    assert ours == bytes(ts.serialize_cdr(msg, "tf2_msgs/msg/TFMessage"))
    back = ts.deserialize_cdr(ours, "tf2_msgs/msg/TFMessage")
    assert back.transforms[1].child_frame_id == "capsule_body"
    assert back.transforms[0].header.stamp.nanosec == 234_567_890


def test_markers_bytes_equal_rosbags_and_rclpy_reads_them():
    serialization = pytest.importorskip("rclpy.serialization")
    from visualization_msgs.msg import MarkerArray

    rng = np.random.default_rng(3)
    beads = rng.normal(size=(5, 3)) * 100.0
    cap, q = (10.0, -20.0, 3000.0), viz.payload_quaternion(0.4, 0.1)
    ours = viz.encode_markers(2_500_000_001, beads, cap, q, 30.0)
    ts = _typestore()
    dec = ts.deserialize_cdr(ours, "visualization_msgs/msg/MarkerArray")
    assert bytes(ts.serialize_cdr(dec, "visualization_msgs/msg/MarkerArray")) == ours
    m = serialization.deserialize_message(ours, MarkerArray)
    assert [k.type for k in m.markers] == [viz.LINE_STRIP, viz.SPHERE_LIST, viz.CUBE,
                                           viz.CYLINDER, viz.ARROW, viz.ARROW, viz.ARROW]
    assert all(k.header.frame_id == T.FRAME_ORBITAL and k.header.stamp.sec == 2
               and k.header.stamp.nanosec == 500_000_001 for k in m.markers)
    line = np.array([(p.x, p.y, p.z) for p in m.markers[0].points])
    np.testing.assert_array_equal(line[0], 0.0)
    np.testing.assert_array_equal(line[1:-1], beads)
    np.testing.assert_array_equal(line[-1], cap)
    # the body axes: unit vectors of the capsule attitude, from the capsule, 3 s long
    for j, mk in enumerate(m.markers[4:]):
        a, b = (np.array([p.x, p.y, p.z]) for p in mk.points)
        np.testing.assert_allclose(a, cap)
        np.testing.assert_allclose((b - a) / 90.0, _q_rotate(q, np.eye(3)[j]), atol=1e-12)
    assert m.markers[3].pose.position.z == cap[2] and m.markers[2].scale.x == 60.0


def test_orbital_frame_axes_are_lvlh():
    Om, t = 1.13e-3, 123.4
    pos, q = viz.orbital_frame(t, Om)
    rad = (MU_EARTH / Om**2) ** (1 / 3)
    th = Om * t
    np.testing.assert_allclose(pos, (rad * math.cos(th), rad * math.sin(th), 0.0), rtol=1e-14)
    e_r = np.array(pos) / np.linalg.norm(pos)
    e_n = np.array([0.0, 0.0, 1.0])
    e_t = np.cross(e_n, e_r)
    np.testing.assert_allclose(_q_rotate(q, (1, 0, 0)), e_t, atol=1e-12)   # x along-track
    np.testing.assert_allclose(_q_rotate(q, (0, 1, 0)), -e_n, atol=1e-12)  # y = -orbit normal
    np.testing.assert_allclose(_q_rotate(q, (0, 0, 1)), -e_r, atol=1e-12)  # z nadir
    for R in (np.eye(3), viz.quat_to_matrix(viz.payload_quaternion(2.9, -1.2))):
        np.testing.assert_allclose(viz.quat_to_matrix(viz.quat_from_matrix(R)), R, atol=1e-12)


# ------------------------------------------------------------------ a real recording
@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    path = tmp_path_factory.mktemp("viz") / "sim.mcap"
    p = subprocess.run([sys.executable, "-m", "tether_cli.main", "simulate", "swing3d", "--t-end",
                        str(T_END), "--beads-every", str(BEADS_EVERY), "--no-progress", "-o",
                        str(path)], cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, p.stderr
    return path


def _rosbags_messages(path):
    from rosbags.highlevel import AnyReader

    out = defaultdict(list)
    with AnyReader([Path(path)], default_typestore=_typestore()) as r:
        conns = {c.topic: c for c in r.connections}
        for c, t, raw in r.messages():
            out[c.topic].append((t, r.deserialize(raw, c.msgtype)))
    return conns, out


def test_new_topics_decode_with_rosbags_and_mcap(rec):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    conns, msgs = _rosbags_messages(rec)
    for topic in (T.TF, T.TF_STATIC, T.MARKERS):
        assert conns[topic].msgtype == T.TOPIC_TYPES[topic]
        (qos,) = conns[topic].ext.offered_qos_profiles
        assert qos.durability.name.lower() == T.TOPIC_QOS[topic].durability
    assert conns[T.TF_STATIC].ext.offered_qos_profiles[0].durability.name == "TRANSIENT_LOCAL"
    assert len(msgs[T.TF]) == len(msgs[T.MARKERS]) == len(msgs[T.BEADS]) == N_BEAD_MSGS
    assert len(msgs[T.TF_STATIC]) == 1 and msgs[T.TF_STATIC][0][0] == 0
    # mcap's reader with the ros2 decoder, from the schemas in the file alone
    seen = defaultdict(list)
    with open(rec, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, ch, m, dec in reader.iter_decoded_messages(topics=[T.TF, T.TF_STATIC, T.MARKERS]):
            seen[ch.topic].append((m.log_time, dec))
            if ch.topic == T.TF_STATIC:
                assert yaml.safe_load(ch.metadata["offered_qos_profiles"])[0]["durability"] == \
                    "transient_local"
    assert {k: len(v) for k, v in seen.items()} == {k: len(msgs[k]) for k in seen}
    # the same content through both decoders; the markers and /tf agree with beads and pose
    poses = {t: m for t, m in msgs[T.PAYLOAD_POSE]}
    beads = {t: m for t, m in msgs[T.BEADS]}
    R0 = R_EARTH + 400.0e3  # swing3d: the station starts at h_orbit = 400 km
    for (t, tf), (t2, tf_m), (t3, mk) in zip(msgs[T.TF], seen[T.TF], msgs[T.MARKERS]):
        assert t == t2 == t3 and t in beads
        orb, cap = tf.transforms
        assert (orb.header.frame_id, orb.child_frame_id) == (T.FRAME_INERTIAL, T.FRAME_ORBITAL)
        assert (cap.header.frame_id, cap.child_frame_id) == (T.FRAME_ORBITAL, T.FRAME_CAPSULE)
        assert tf_m.transforms[1].transform.translation.z == cap.transform.translation.z
        p = poses[t].pose
        assert (cap.transform.translation.x, cap.transform.translation.y,
                cap.transform.translation.z) == (p.position.x, p.position.y, p.position.z)
        assert cap.transform.rotation.w == p.orientation.w
        v = orb.transform.translation
        # the station's orbit (its ECI position, from the plant: z is the tiny out-of-plane drift)
        assert abs(math.hypot(v.x, v.y) - R0) < 100.0 and abs(v.z) < 1.0
        rq = orb.transform.rotation
        nadir = _q_rotate((rq.x, rq.y, rq.z, rq.w), (0, 0, 1))
        np.testing.assert_allclose(nadir, -np.array([v.x, v.y, v.z]) / math.sqrt(v.x**2 + v.y**2 + v.z**2),  # the frame lies in the orbit plane
                                   atol=1e-9)
        line = np.array([(q.x, q.y, q.z) for q in mk.markers[0].points])
        b = np.array([(q.position.x, q.position.y, q.position.z) for q in beads[t].poses])
        np.testing.assert_array_equal(line[1:-1], b)
        np.testing.assert_array_equal(line[-1], (p.position.x, p.position.y, p.position.z))
        assert {k.header.frame_id for k in mk.markers} == {T.FRAME_ORBITAL}
    # the orbital frame follows the station, which turns at about the recording's orbital rate
    # (the tether's pull shifts it by ~1e-8 of the angle)
    import json

    from msgs_conv.reader import read_recording

    Om = float(json.loads(read_recording(rec).metadata["orbital_rate"]))
    (t1, tf1) = msgs[T.TF][-1]
    v = tf1.transforms[0].transform.translation
    assert math.atan2(v.y, v.x) == pytest.approx(Om * t1 * 1e-9, rel=1e-6)


def test_transforms_form_one_tree(rec):
    _, msgs = _rosbags_messages(rec)
    parent = {}
    frames = set()
    for topic in (T.TF_STATIC, T.TF):
        for _, m in msgs[topic]:
            for tr in m.transforms:
                c, p = tr.child_frame_id, tr.header.frame_id
                assert parent.setdefault(c, p) == p, f"{c} has two parents"
                frames |= {c, p}
    roots = frames - set(parent)
    assert roots == {T.FRAME_INERTIAL}
    for f in frames:  # every frame reaches the root, no cycles
        seen, x = set(), f
        while x in parent:
            assert x not in seen, f"cycle through {x}"
            seen.add(x)
            x = parent[x]
        assert x == T.FRAME_INERTIAL
    assert frames == {T.FRAME_INERTIAL, T.FRAME_ORBITAL, T.FRAME_CAPSULE, T.FRAME_STATION}
    # every frame a message refers to is in the tree
    for topic in (T.MARKERS, T.BEADS, T.PAYLOAD_POSE):
        for _, m in msgs[topic]:
            ids = [k.header.frame_id for k in m.markers] if topic == T.MARKERS else [m.header.frame_id]
            assert set(ids) <= frames


# ------------------------------------------------------------------ Foxglove layout
def test_shipped_foxglove_layout_is_current_and_resolves():
    import json
    import re

    from fmu_tether import layout as L
    from msgs_conv import foxglove

    shipped = json.loads((ROOT / "config" / "foxglove_layout.json").read_text())
    assert shipped == foxglove.layout(), "regenerate: python -m msgs_conv.foxglove"
    panels = shipped["configById"]

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(shipped["layout"])) == sorted(panels)  # every panel placed once
    three_d = panels["3D!tether"]
    assert three_d["followTf"] == T.FRAME_ORBITAL and three_d["topics"][T.MARKERS]["visible"]
    labels = {}
    for _pid, cfg in panels.items():
        for s in cfg.get("paths", []):
            topic = re.match(r"(/[^.]+)\.", s["value"]).group(1)
            assert topic in T.TOPIC_TYPES, s["value"]
            m = re.fullmatch(re.escape(T.PLANT_OUTPUTS) + r"\.data\[(\d+)\]", s["value"])
            if m:  # the index names the labelled output
                assert L.SCALAR_NAMES[int(m.group(1))] == s["label"]
            labels[s["label"]] = s["value"]
    assert {"r_P", "u_P", "T_S", "W_T", "F_act"} <= set(labels)
    assert labels["r_P"].endswith("pose.position.z")  # LVLH z = depth r
