"""msgs_conv.cdr / schemas / convert against the real ROS 2 serializer (rclpy) and rosbags.

rclpy's ``serialize_message`` (rmw_fastrtps) leaves alignment padding uninitialised (it may
hold bytes of earlier messages) and sizes the buffer with its estimator, which reserves 4
alignment bytes for every *empty* float64 sequence (8 extra trailing bytes for the command).
So "byte-exact" is checked as: our buffer equals rclpy's first len(ours) bytes with rclpy's
padding bytes zeroed, rclpy deserializes ours to the same message, and rosbags' serializer
(zero padding, exact size) produces exactly our bytes.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from msgs_conv import cdr, schemas
from msgs_conv import topics as T

serialization = pytest.importorskip("rclpy.serialization")
from builtin_interfaces.msg import Time  # noqa: E402
from geometry_msgs.msg import Point, Pose, PoseArray, PoseStamped, Quaternion  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, Header, MultiArrayDimension, MultiArrayLayout  # noqa: E402

STAMPS = [0, 10_000_000, 1_234_567_890_123, 16_633 * 10**9 + 999_999_999]
RNG = np.random.default_rng(7)


def _time(ns: int) -> Time:
    sec, nsec = divmod(ns, 10**9)
    return Time(sec=sec, nanosec=nsec)


def _assert_exact(ours: bytes, msg, padding) -> None:
    """ours == rclpy's serialization with its (undefined) padding bytes zeroed."""
    ref = bytes(serialization.serialize_message(msg))
    assert len(ref) >= len(ours)
    head = bytearray(ref[:len(ours)])
    for p in padding:
        head[p] = 0
    assert bytes(head) == ours, f"\nours {ours.hex()}\nrclpy {bytes(head).hex()}"
    # and rclpy reads our bytes back as the same message
    back = serialization.deserialize_message(ours, type(msg))
    assert back == msg


def _rosbags_bytes(typename: str, msg) -> bytes:
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    return bytes(ts.serialize_cdr(_to_rosbags(ts, msg), typename))


def _to_rosbags(ts, msg):
    """Convert an rclpy message to the equivalent rosbags message object (recursively)."""
    cls = ts.types[_rclpy_type_name(msg)]
    kwargs = {}
    for name in msg.get_fields_and_field_types():
        v = getattr(msg, name)
        if hasattr(v, "get_fields_and_field_types"):
            v = _to_rosbags(ts, v)
        elif isinstance(v, list) and v and hasattr(v[0], "get_fields_and_field_types"):
            v = [_to_rosbags(ts, x) for x in v]
        elif hasattr(v, "typecode"):  # array.array of float64
            v = np.array(v, dtype=np.float64)
        kwargs[name] = v
    return cls(**kwargs)


def _rclpy_type_name(msg) -> str:
    mod = type(msg).__module__.split(".")[0]
    return f"{mod}/msg/{type(msg).__name__}"


def _joint_state_msg(stamp, l_S, dl_S, theta, dtheta, phi, dphi, T_S, L_dep=0.0, dL_dep=0.0, theta_P=0.0,
                     dtheta_P=0.0) -> JointState:
    return JointState(header=Header(stamp=_time(stamp), frame_id=""),
                      name=["winch", "tether_pitch", "tether_roll", "spool", "chord_pitch"],
                      position=[l_S, theta, phi, L_dep, theta_P], velocity=[dl_S, dtheta, dphi, dL_dep, dtheta_P],
                      effort=[T_S, 0.0, 0.0, 0.0, 0.0])


# --------------------------------------------------------------- byte-exact
@pytest.mark.parametrize("t", STAMPS)
def test_clock_exact(t):
    ours = cdr.encode_clock(t)
    _assert_exact(ours, Clock(clock=_time(t)), cdr.CLOCK_LAYOUT.padding)
    assert cdr.decode_clock(ours) == t


@pytest.mark.parametrize("t", STAMPS)
def test_joint_states_exact_and_round_trip(t):
    v = RNG.normal(size=11) * [1e3, 1, 1, 0.1, 1, 0.1, 1e4, 2e4, 8, 0.6, 1e-3]
    ours = cdr.encode_joint_states(t, *v)
    msg = _joint_state_msg(t, *v)
    _assert_exact(ours, msg, cdr.STATE_LAYOUT.padding)
    assert _rosbags_bytes("sensor_msgs/msg/JointState", msg) == ours
    stamp, pos, vel, eff = cdr.decode_joint_states(ours)
    assert stamp == t
    assert list(pos) == [v[0], v[2], v[4], v[7], v[9]]
    assert list(vel) == [v[1], v[3], v[5], v[8], v[10]]
    assert list(eff) == [v[6], 0.0, 0.0, 0.0, 0.0]


@pytest.mark.parametrize("t", STAMPS)
def test_command_exact_and_round_trip(t):
    """The command (winch effort F_act, velocity v_reel, joint release) is byte for byte
    what rclpy and rosbags serialise, and decodes to the same floats."""
    F, v = float(RNG.normal() * 100), float(RNG.normal())
    for release in (False, True):
        ours = cdr.encode_command(t, F, v, release)
        msg = JointState(header=Header(stamp=_time(t)), name=["winch", "release"],
                         position=[0.0, 1.0 if release else 0.0], velocity=[v, 0.0], effort=[F, 0.0])
        _assert_exact(ours, msg, cdr.COMMAND_LAYOUT.padding)
        assert _rosbags_bytes("sensor_msgs/msg/JointState", msg) == ours
        assert cdr.decode_command(ours) == (t, F, v, release)
        assert cdr.decode_effort_command(ours) == (t, F)
    assert cdr.encode_effort_command(t, F) == cdr.encode_command(t, F, 0.0, False)


def test_command_of_old_recordings_decodes():
    """A command with the winch joint only (recordings made before v_reel/release) reads as
    no pay-out, no release, the same F_act bits."""
    F = -1234.5678901234567
    old = bytes(serialization.serialize_message(JointState(header=Header(stamp=_time(10**7)), name=["winch"],
                                                           effort=[F])))
    assert cdr.decode_command(old) == (10**7, F, 0.0, False)
    assert cdr.decode_effort_command(old) == (10**7, F)


def test_decoders_accept_rclpy_buffers_with_slack_and_garbage_padding():
    # rclpy's buffer: trailing estimator slack, padding possibly non-zero
    for k in range(20):
        F = float(k) - 3.5
        ref = bytes(serialization.serialize_message(
            JointState(header=Header(stamp=_time(k * 10**7)), name=["winch", "release"], position=[0.0, 1.0],
                       velocity=[0.5, 0.0], effort=[F, 0.0])))
        assert cdr.decode_effort_command(ref) == (k * 10**7, F)
        assert cdr.decode_command(ref) == (k * 10**7, F, 0.5, True)
        garbage = bytearray(ref)
        for p in cdr.COMMAND_LAYOUT.padding:
            garbage[p] = 0xAB  # another serializer's padding: must take the generic path
        assert cdr.decode_effort_command(bytes(garbage)) == (k * 10**7, F)
        assert cdr.decode_command(bytes(garbage)) == (k * 10**7, F, 0.5, True)
    # joints in another order and another command layout (position/velocity given too)
    msg = JointState(header=Header(stamp=_time(5)), name=["tether_roll", "winch", "tether_pitch"],
                     position=[3.0, 1.0, 2.0], velocity=[6.0, 4.0, 5.0], effort=[9.0, 7.0, 8.0])
    t, pos, vel, eff = cdr.decode_joint_states(bytes(serialization.serialize_message(msg)))
    # (a foreign message without the mission joints spool/chord_pitch: zeros for them)
    assert t == 5 and list(pos) == [1, 2, 3, 0, 0] and list(vel) == [4, 5, 6, 0, 0] and list(eff) == [7, 8, 9, 0, 0]
    cmd = JointState(header=Header(stamp=_time(7)), name=["other", "winch"],
                     position=[0.0, 0.0], velocity=[0.0, 0.0], effort=[1.0, -2.5])
    assert cdr.decode_effort_command(bytes(serialization.serialize_message(cmd))) == (7, -2.5)


def test_decoders_reject_bad_buffers_clearly():
    with pytest.raises(cdr.CdrError, match="too short"):
        cdr.decode_effort_command(b"\x00")
    with pytest.raises(cdr.CdrError, match="truncated"):
        cdr.decode_joint_states(cdr.encode_joint_states(1, *range(7))[:100])
    with pytest.raises(cdr.CdrError, match="no joint 'winch'"):
        cdr.decode_effort_command(bytes(serialization.serialize_message(
            JointState(name=["x"], effort=[1.0]))))
    with pytest.raises(ValueError):  # CdrError is a ValueError
        cdr.decode_clock(b"\x01\x00\x00\x00" + bytes(8))  # big-endian encapsulation


# ------------------------------------------------- station_orbital = LVLH frame
def _lvlh_in_orbital() -> np.ndarray:
    """Rows: the basis vectors x, y, z of ``station_orbital`` in orbital components (e_r, e_t,
    e_n), read off the encoder. A displacement with orbital components (d_r, d_t, d_n) has
    depth r = -d_r, transverse u = d_t, out-of-plane w = d_n; the encoded position is M @ d."""
    cols = []
    for r, u, w in [(-1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)]:  # e_r, e_t, e_n
        _, _, p, _ = cdr.decode_pose_stamped(cdr.encode_payload_pose(0, r, u, w, 0.0, 0.0))
        cols.append(p)
    return np.array(cols).T


def _R(q) -> np.ndarray:
    qx, qy, qz, qw = q
    return np.array([
        [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
        [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
        [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)]])


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def test_station_orbital_is_right_handed_lvlh():
    M = _lvlh_in_orbital()
    # x = e_t, y = -e_n, z = -e_r (REP 103 LVLH: along-track, minus orbit normal, nadir)
    np.testing.assert_array_equal(M, [[0, 1, 0], [0, 0, -1], [-1, 0, 0]])
    np.testing.assert_array_equal(M @ M.T, np.eye(3))
    assert np.linalg.det(M) == pytest.approx(1.0)  # right-handed: det = +1
    np.testing.assert_array_equal(np.cross(M[0], M[1]), M[2])
    # in inertial space, for an orbital frame built like fmu_tether.dynamics
    for _ in range(5):
        X, V = RNG.normal(size=3) * 7e6, RNG.normal(size=3) * 7e3
        er = X / np.linalg.norm(X)
        en = np.cross(X, V) / np.linalg.norm(np.cross(X, V))
        et = np.cross(en, er)
        O = np.array([er, et, en])  # rows: orbital basis in inertial components
        assert np.linalg.det(O) == pytest.approx(1.0)
        B = M @ O  # rows: LVLH basis in inertial components
        assert np.linalg.det(B) == pytest.approx(1.0)
        np.testing.assert_allclose(np.cross(B[0], B[1]), B[2], atol=1e-15)
        # a payload displaced by d: r, u, w as the FMU computes them, and back from the message
        d = RNG.normal(size=3) * 1e3
        r, u, w = -d @ er, d @ et, d @ en
        _, _, p, _ = cdr.decode_pose_stamped(cdr.encode_payload_pose(0, r, u, w, 0.0, 0.0))
        np.testing.assert_allclose(np.asarray(p) @ B, d, rtol=0, atol=1e-9)
        np.testing.assert_allclose(p, [u, -w, r], rtol=0, atol=0)


def test_quaternion_convention_reproduces_the_fmu_angles():
    M = _lvlh_in_orbital()
    betas = np.concatenate([[0.0, 0.4, 0.0, 1.2, -2.5], RNG.uniform(-3.1, 3.1, 200)])
    gammas = np.concatenate([[0.0, 0.0, -0.25, 0.6, 1.3], RNG.uniform(-1.55, 1.55, 200)])
    for beta, gamma in zip(betas, gammas):
        q = cdr.pitch_roll_to_quaternion(beta, gamma)
        assert math.isclose(sum(c * c for c in q), 1.0)
        R = _R(q)
        cb, sb, cg, sg = math.cos(beta), math.sin(beta), math.cos(gamma), math.sin(gamma)
        Ry = np.array([[cb, 0, -sb], [0, 1, 0], [sb, 0, cb]])  # R_y(-beta)
        Rx = np.array([[1, 0, 0], [0, cg, -sg], [0, sg, cg]])  # R_x(gamma)
        np.testing.assert_allclose(R, Ry @ Rx, atol=1e-14)
        # the capsule axis (-z at rest) in LVLH, then in orbital components (e_r, e_t, e_n)
        a = R @ [0.0, 0.0, -1.0]
        np.testing.assert_allclose(a, [cg * sb, sg, -cg * cb], atol=1e-14)
        zr, zt, zn = M.T @ a
        # fmu_tether.dynamics: beta_P = atan2(zt, zr), gamma_P = atan2(-zn, hypot(zr, zt))
        assert _wrap(math.atan2(zt, zr) - beta) == pytest.approx(0.0, abs=1e-12)
        assert math.atan2(-zn, math.hypot(zr, zt)) == pytest.approx(gamma, abs=1e-12)
        b2, g2 = cdr.quaternion_to_pitch_roll(*q)
        assert _wrap(b2 - beta) == pytest.approx(0.0, abs=1e-12)
        assert g2 == pytest.approx(gamma, abs=1e-12)
        # -q and a scaled q are the same attitude
        b3, g3 = cdr.quaternion_to_pitch_roll(*(-2.5 * np.asarray(q)))
        assert _wrap(b3 - beta) == pytest.approx(0.0, abs=1e-12)
        assert g3 == pytest.approx(gamma, abs=1e-12)
    # vectorised (how msgs_conv.reader uses it)
    Q = np.array([cdr.pitch_roll_to_quaternion(b, g) for b, g in zip(betas, gammas)])
    B, G = cdr.quaternion_to_pitch_roll(Q[:, 0], Q[:, 1], Q[:, 2], Q[:, 3])
    assert B.shape == G.shape == betas.shape
    np.testing.assert_allclose(_wrap(B - betas), 0.0, atol=1e-12)
    np.testing.assert_allclose(G, gammas, atol=1e-12)


def test_quaternion_identity_and_rotation_senses():
    assert cdr.pitch_roll_to_quaternion(0.0, 0.0) == (0.0, 0.0, 0.0, 1.0)
    _, _, _, q = cdr.decode_pose_stamped(cdr.encode_payload_pose(0, 1.0, 2.0, 3.0, 0.0, 0.0))
    assert q == (0.0, 0.0, 0.0, 1.0)
    M = _lvlh_in_orbital()
    np.testing.assert_array_equal(M.T @ [0.0, 0.0, -1.0], [1.0, 0.0, 0.0])  # -z = e_r (up)
    # +beta (right-handed about +e_n) tilts the axis ahead (+e_t = +x)
    a = _R(cdr.pitch_roll_to_quaternion(0.1, 0.0)) @ [0.0, 0.0, -1.0]
    assert a[0] > 0 and abs(a[1]) < 1e-15
    # +gamma (right-handed about +e_t) tilts it towards -e_n (+y)
    a = _R(cdr.pitch_roll_to_quaternion(0.0, 0.1)) @ [0.0, 0.0, -1.0]
    assert a[1] > 0 and abs(a[0]) < 1e-15
    # the roll is a rotation about x = e_t, the pitch about -y = e_n (right-handed)
    np.testing.assert_allclose(cdr.pitch_roll_to_quaternion(0.0, 0.6),
                               (math.sin(0.3), 0.0, 0.0, math.cos(0.3)), atol=1e-16)
    np.testing.assert_allclose(cdr.pitch_roll_to_quaternion(0.6, 0.0),
                               (0.0, -math.sin(0.3), 0.0, math.cos(0.3)), atol=1e-16)


@pytest.mark.parametrize("t", STAMPS[:2])
def test_payload_pose_exact_and_round_trip(t):
    r, u, w, beta, gamma = 20_000.0, -512.25, 33.5, 0.7, -0.3
    ours = cdr.encode_payload_pose(t, r, u, w, beta, gamma)
    qx, qy, qz, qw = cdr.pitch_roll_to_quaternion(beta, gamma)
    msg = PoseStamped(header=Header(stamp=_time(t), frame_id=T.FRAME_ORBITAL),
                      pose=Pose(position=Point(x=u, y=-w, z=r),
                                orientation=Quaternion(x=qx, y=qy, z=qz, w=qw)))
    _assert_exact(ours, msg, cdr.POSE_LAYOUT.padding)
    assert _rosbags_bytes("geometry_msgs/msg/PoseStamped", msg) == ours
    t2, r2, u2, w2, b2, g2 = cdr.decode_payload_pose(ours)
    assert (t2, r2, u2, w2) == (t, r, u, w)
    assert b2 == pytest.approx(beta, abs=1e-14) and g2 == pytest.approx(gamma, abs=1e-14)


def test_payload_pose_round_trip_random():
    for _ in range(200):
        r, u, w = RNG.normal(size=3) * [1e4, 1e3, 1e2]
        beta, gamma = RNG.uniform(-3.1, 3.1), RNG.uniform(-1.55, 1.55)
        buf = cdr.encode_payload_pose(5, r, u, w, beta, gamma)
        _, _, p, q = cdr.decode_pose_stamped(buf)
        assert p == (u, -w, r)
        assert q == cdr.pitch_roll_to_quaternion(beta, gamma)
        t2, r2, u2, w2, b2, g2 = cdr.decode_payload_pose(buf)
        assert (t2, r2, u2, w2) == (5, r, u, w)
        assert _wrap(b2 - beta) == pytest.approx(0.0, abs=1e-12)
        assert g2 == pytest.approx(gamma, abs=1e-12)
        assert cdr.position_to_ruw(*cdr.ruw_to_position(r, u, w)) == (r, u, w)


@pytest.mark.parametrize("n", [1, 20, 50])
def test_beads_exact_and_round_trip(n):
    r, u, w = (RNG.normal(size=n) * s for s in (1e4, 1e2, 10))
    t = 123_456_789_000
    ours = cdr.encode_beads(t, r, u, w)
    msg = PoseArray(header=Header(stamp=_time(t), frame_id=T.FRAME_ORBITAL),
                    poses=[Pose(position=Point(x=float(b), y=-float(c), z=float(a)),
                                orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))
                           for a, b, c in zip(r, u, w)])
    _assert_exact(ours, msg, cdr.BeadsEncoder(n).prefix_layout.padding)
    assert _rosbags_bytes("geometry_msgs/msg/PoseArray", msg) == ours
    _, frame, poses = cdr.decode_pose_array(ours)
    assert frame == T.FRAME_ORBITAL
    np.testing.assert_array_equal(poses[:, :3], np.column_stack([u, -w, r]))
    t2, r2, u2, w2 = cdr.decode_beads(ours)
    assert t2 == t
    np.testing.assert_array_equal(r2, r)
    np.testing.assert_array_equal(u2, u)
    np.testing.assert_array_equal(w2, w)


@pytest.mark.parametrize("names", [["a"], ["l_S", "dl_S", "W_T"], None])
def test_outputs_exact_and_round_trip(names):
    from fmu_tether import layout as L

    names = list(L.SCALAR_NAMES) if names is None else names
    vals = RNG.normal(size=len(names))
    enc = cdr.OutputsEncoder(names)
    ours = enc.encode(vals)
    assert ours == enc.encode(list(vals)) == cdr.encode_outputs(vals, names)
    msg = Float64MultiArray(
        layout=MultiArrayLayout(dim=[MultiArrayDimension(label=",".join(names), size=len(names),
                                                         stride=len(names))], data_offset=0),
        data=list(vals))
    _assert_exact(ours, msg, enc.prefix_layout.padding)
    assert _rosbags_bytes("std_msgs/msg/Float64MultiArray", msg) == ours
    n2, v2 = cdr.decode_outputs(ours)
    assert n2 == names
    np.testing.assert_array_equal(v2, vals)
    with pytest.raises(ValueError, match="expected"):
        enc.encode(vals[:-1])


def test_time_helpers():
    assert cdr.stamp_ns(0, 0.01) == 0
    assert cdr.stamp_ns(3, 0.01) == 30_000_000
    assert cdr.stamp_ns(80_000, 0.01) == 800 * 10**9  # no float drift at the end of backswing
    assert cdr.stamp_ns(16_633, 1.0) == 16_633 * 10**9
    assert cdr.stamp_ns(7, 0.1) == 7 * 100_000_000
    assert cdr.ns_to_msg_time(1_500_000_001) == (1, 500_000_001)
    assert cdr.msg_time_to_ns(*cdr.ns_to_msg_time(987_654_321_012)) == 987_654_321_012


# ------------------------------------------------------------------ schemas
def test_message_definitions_as_rosbag2_writes_them():
    from mcap_ros2._dynamic import generate_dynamic
    from rosbags.typesys import get_types_from_msg

    for type_name in sorted(set(T.TOPIC_TYPES.values()) | set(T.EVENT_TOPIC_TYPES.values())):
        text = schemas.message_definition(type_name)
        parts = text.split("\n" + "=" * 80 + "\n")
        pkg, _, name = type_name.split("/")
        src = Path(sys.prefix) / "share" / pkg / "msg" / f"{name}.msg"
        if not src.exists():  # tf2_msgs not built at set-up: the embedded copy
            src = schemas._EMBEDDED / f"{pkg}__{name}.msg"
        assert parts[0] == src.read_text()
        deps = [p.split("\n", 1)[0] for p in parts[1:]]
        assert all(d.startswith("MSG: ") for d in deps)
        deps = [d[5:] for d in deps]
        assert len(deps) == len(set(deps)), deps  # each dependency once
        for p in parts[1:]:  # every section parses as a .msg
            dep = p.split("\n", 1)[0][5:]
            dpkg, dname = dep.split("/")[0], dep.split("/")[-1]
            assert get_types_from_msg(p.split("\n", 1)[1], f"{dpkg}/msg/{dname}")
        # mcap's own ros2msg parser builds a decoder from it
        assert generate_dynamic(type_name, text)
    js = schemas.message_definition("sensor_msgs/msg/JointState")
    assert schemas.dependency_types("sensor_msgs/msg/JointState") == [
        "std_msgs/Header", "builtin_interfaces/Time"]
    assert js.startswith(schemas.msg_text("sensor_msgs/msg/JointState"))
    assert schemas.dependency_types("geometry_msgs/msg/PoseArray") == [
        "geometry_msgs/Pose", "geometry_msgs/Point", "geometry_msgs/Quaternion",
        "std_msgs/Header", "builtin_interfaces/Time"]


def test_embedded_copies_match_the_installed_packages():
    for type_name in sorted(set(T.TOPIC_TYPES.values()) | set(T.EVENT_TOPIC_TYPES.values())):
        for t in [type_name] + schemas.dependency_types(type_name):
            pkg, name = t.split("/")[0], t.split("/")[-1]
            emb = (schemas._EMBEDDED / f"{pkg}__{name}.msg").read_text()
            assert emb == schemas.msg_text(t)
        assert schemas.EMBEDDED_TYPE_HASHES[type_name] == schemas.topic_type_hash(type_name)


def test_type_hashes_are_rihs01_and_from_the_packages():
    import json

    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    for type_name in sorted(set(T.TOPIC_TYPES.values()) | set(T.EVENT_TOPIC_TYPES.values())):
        h = schemas.topic_type_hash(type_name)
        assert h.startswith("RIHS01_") and len(h) == 7 + 64
        assert h == ts.hash_rihs01(type_name)  # rosbags computes it from its own definitions
        pkg, ns, name = type_name.split("/")
        src = Path(sys.prefix) / "share" / pkg / ns / f"{name}.json"
        if src.exists():  # tf2_msgs: only where set-up built it
            assert h == json.loads(src.read_text())["type_hashes"][0]["hash_string"]
    assert schemas.topic_type_hash("sensor_msgs/msg/JointState") != schemas.topic_type_hash(
        "rosgraph_msgs/msg/Clock")
    with pytest.raises(schemas.SchemaError):
        schemas.topic_type_hash("no_such_pkg/msg/Nothing")


def test_qos_yaml_has_every_key_and_parses_with_rosbags():
    from rosbags.rosbag2.metadata import parse_qos

    keys = {"history", "depth", "reliability", "durability", "deadline", "lifespan",
            "liveliness", "liveliness_lease_duration", "avoid_ros_namespace_conventions"}
    for topic, q in T.TOPIC_QOS.items():
        text = schemas.channel_metadata(topic)["offered_qos_profiles"]
        (item,) = yaml.safe_load(text)
        assert set(item) == keys
        assert item["reliability"] == q.reliability and item["depth"] == q.depth
        assert item["deadline"] == {"sec": 9223372036, "nsec": 854775807}
        (parsed,) = parse_qos(text)
        assert parsed.reliability.name.lower() == q.reliability
        assert parsed.durability.name.lower() == q.durability
        assert parsed.history.name.lower() == q.history


# ------------------------------------------------------------------ convert
def test_step_encoder_maps_fmu_outputs_to_fields():
    from fmu_tether import layout as L
    from msgs_conv.convert import StepEncoder

    n = 5
    names = L.output_names(n)
    a = np.arange(1.0, len(names) + 1) * 1.5
    a[L.O["beta_P"]], a[L.O["gamma_P"]] = 0.3, -0.2
    val = dict(zip(names, a))
    enc = StepEncoder(n)
    t = cdr.stamp_ns(12, 0.01)
    msgs = dict(enc.step(t, a))
    assert set(msgs) == {T.CLOCK, T.JOINT_STATES, T.PAYLOAD_POSE, T.PLANT_OUTPUTS, T.BEADS,
                         T.TF, T.MARKERS, T.TF_STATIC}  # /tf_static with the first step only
    del msgs[T.TF_STATIC]
    assert dict(enc.step(t, val)) == msgs  # mapping input gives the same bytes
    assert set(dict(enc.step(t, a, beads=False))) == set(msgs) - {T.BEADS, T.TF, T.MARKERS}
    assert cdr.decode_clock(msgs[T.CLOCK]) == t
    stamp, pos, vel, eff = cdr.decode_joint_states(msgs[T.JOINT_STATES])
    assert stamp == t
    assert list(pos) == [val["l_S"], val["theta_S"], val["phi_S"], val["L_dep"], val["theta_P"]]
    assert list(vel)[:4] == [val["dl_S"], val["dtheta_S"], val["dphi_S"], val["dL_dep"]]
    assert eff[0] == val["T_S"]
    tp, r, u, w, beta, gamma = cdr.decode_payload_pose(msgs[T.PAYLOAD_POSE])
    assert (tp, r, u, w) == (t, val["r_P"], val["u_P"], val["w_P"])
    assert beta == pytest.approx(0.3, abs=1e-14) and gamma == pytest.approx(-0.2, abs=1e-14)
    _, frame, p, q = cdr.decode_pose_stamped(msgs[T.PAYLOAD_POSE])
    assert frame == T.FRAME_ORBITAL
    assert p == (val["u_P"], -val["w_P"], val["r_P"])
    assert q == cdr.pitch_roll_to_quaternion(0.3, -0.2)
    onames, ovals = cdr.decode_outputs(msgs[T.PLANT_OUTPUTS])
    assert onames == list(L.SCALAR_NAMES)
    assert list(ovals) == [val[k] for k in L.SCALAR_NAMES]
    tb, br, bu, bw = cdr.decode_beads(msgs[T.BEADS])
    assert tb == t
    assert list(br) == [val[f"r[{i}]"] for i in range(1, n + 1)]
    assert list(bu) == [val[f"u[{i}]"] for i in range(1, n + 1)]
    assert list(bw) == [val[f"w[{i}]"] for i in range(1, n + 1)]
    _, _, poses = cdr.decode_pose_array(msgs[T.BEADS])
    assert poses[:, :3].tolist() == [[val[f"u[{i}]"], -val[f"w[{i}]"], val[f"r[{i}]"]]
                                     for i in range(1, n + 1)]
    assert cdr.decode_effort_command(enc.command(t, -42.0)) == (t, -42.0)
    with pytest.raises(ValueError, match="expected"):
        enc.step(t, a[:-1])
    with pytest.raises(KeyError):
        enc.step(t, {"l_S": 1.0})
