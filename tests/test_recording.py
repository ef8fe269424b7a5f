"""RecordingWriter + msgs_conv.reader against independent readers (rosbags, mcap, mcap_ros2).

Recordings are written from a deterministic synthetic trajectory through the real StepEncoder
(no FMU needed: the writer and reader only see bytes), read back by rosbags' AnyReader and
typestore, by mcap's seeking reader with mcap_ros2's decoder, and by our fast reader.
Truncated files: a byte prefix of a real recording, and a writer process killed with SIGKILL.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from msgs_conv.reader import RecordingError, read_recording
from fmu_tether import layout as L
from msgs_conv import cdr
from msgs_conv import topics as T
from msgs_conv.convert import StepEncoder
from msgs_conv.writer import (DEFAULT_CHUNK_SIZE, METADATA_NAME, RecordingWriteError,
                                  RecordingWriter)

N_BEADS = 4
H = 0.01
K = 600
BEADS_EVERY = 10
META = {"scenario": "backswing", "step": "0.01", "fmu_guid": "{1234-abcd}", "law": "longitudinal",
        "k1": "-77.0"}


def _outputs(k: int) -> np.ndarray:
    """A deterministic, distinct output vector for step k."""
    n_out = L.n_outputs(N_BEADS)
    a = np.sin(0.001 * (k + 1) * np.arange(1, n_out + 1)) * (1.0 + np.arange(n_out)) + k
    a[L.O["beta_P"]] = 3.0 * np.sin(0.01 * k)  # angles in their ranges (-pi, pi], [-pi/2, pi/2]
    a[L.O["gamma_P"]] = 1.5 * np.cos(0.013 * k)
    return a


def _F(k: int) -> float:
    return 100.0 * np.cos(0.05 * k)


def _write(path, steps=K, chunk_size=64 * 1024, fail_at=None):
    enc = StepEncoder(N_BEADS)
    with RecordingWriter(path, META, chunk_size=chunk_size) as w:
        for k in range(steps):
            t = cdr.stamp_ns(k, H)
            if fail_at is not None and k == fail_at:
                raise RuntimeError("caller failed mid-run")
            for topic, data in enc.step(t, _outputs(k), beads=(k % BEADS_EVERY == 0)):
                w.write(topic, data, t)
            w.write(T.EFFORT_COMMAND, enc.command(t, _F(k)), t)
        w.update_metadata({"status": "completed", "steps": steps})
    return path


@pytest.fixture(scope="module")
def rec_path(tmp_path_factory):
    return _write(tmp_path_factory.mktemp("rec") / "run.mcap")


def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


# --------------------------------------------------------------- rosbags
def test_rosbags_opens_and_deserializes(rec_path):
    from rosbags.highlevel import AnyReader

    with AnyReader([Path(rec_path)], default_typestore=_typestore()) as r:
        conns = {c.topic: c for c in r.connections}
        assert {t: c.msgtype for t, c in conns.items()} == T.TOPIC_TYPES
        counts = {t: c.msgcount for t, c in conns.items()}
        assert counts[T.JOINT_STATES] == counts[T.CLOCK] == counts[T.EFFORT_COMMAND] == K
        assert counts[T.BEADS] == K // BEADS_EVERY
        for topic, c in conns.items():
            (qos,) = c.ext.offered_qos_profiles
            assert qos.reliability.name.lower() == T.TOPIC_QOS[topic].reliability
            assert qos.depth == T.TOPIC_QOS[topic].depth
            assert c.ext.serialization_format == "cdr"
        seen = {t: 0 for t in conns}
        for c, ts, raw in r.messages():
            k = seen[c.topic] * (BEADS_EVERY if c.topic in (T.BEADS, T.TF, T.MARKERS) else 1)
            seen[c.topic] += 1
            t = cdr.stamp_ns(k, H)
            assert ts == t  # log time = simulation time
            msg = r.deserialize(raw, c.msgtype)
            a = _outputs(k)
            if c.topic == T.JOINT_STATES:
                assert msg.__msgtype__ == "sensor_msgs/msg/JointState"
                assert list(msg.name) == ["winch", "tether_pitch", "tether_roll", "spool", "chord_pitch"]
                assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == divmod(t, 10**9)
                assert list(msg.position) == [a[L.O["l_S"]], a[L.O["theta_S"]], a[L.O["phi_S"]], a[L.O["L_dep"]],
                                              a[L.O["theta_P"]]]
                assert list(msg.velocity)[:4] == [a[L.O["dl_S"]], a[L.O["dtheta_S"]], a[L.O["dphi_S"]],
                                                  a[L.O["dL_dep"]]]
                assert msg.effort[0] == a[L.O["T_S"]]
            elif c.topic == T.EFFORT_COMMAND:
                assert list(msg.name) == ["winch", "release"] and list(msg.position) == [0.0, 0.0]
                assert list(msg.effort) == [_F(k), 0.0] and list(msg.velocity) == [0.0, 0.0]
            elif c.topic == T.PAYLOAD_POSE:
                assert msg.header.frame_id == T.FRAME_ORBITAL
                p = msg.pose.position  # LVLH: (x, y, z) = (u, -w, r)
                assert (p.x, p.y, p.z) == (a[L.O["u_P"]], -a[L.O["w_P"]], a[L.O["r_P"]])
                o = msg.pose.orientation
                assert (o.x, o.y, o.z, o.w) == cdr.pitch_roll_to_quaternion(
                    a[L.O["beta_P"]], a[L.O["gamma_P"]])
            elif c.topic == T.BEADS:
                assert msg.header.frame_id == T.FRAME_ORBITAL
                assert len(msg.poses) == N_BEADS
                s = L.N_SCALAR_OUT
                for i, ps in enumerate(msg.poses):  # (u[i], -w[i], r[i])
                    assert (ps.position.x, ps.position.y, ps.position.z) == (
                        a[s + N_BEADS + i], -a[s + 2 * N_BEADS + i], a[s + i])
                assert msg.poses[0].orientation.w == 1.0
            elif c.topic == T.PLANT_OUTPUTS:
                assert msg.layout.dim[0].label.split(",") == list(L.SCALAR_NAMES)
                np.testing.assert_array_equal(msg.data, a[:L.N_SCALAR_OUT])
            elif c.topic == T.CLOCK:
                assert (msg.clock.sec, msg.clock.nanosec) == divmod(t, 10**9)
        assert seen == counts


# ------------------------------------------------------------------ mcap
def test_mcap_reader_and_ros2_decoder(rec_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(rec_path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == "ros2" and header.library.startswith("tether-sim")
        summary = reader.get_summary()
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {s.name for s in summary.schemas.values()} == set(T.TOPIC_TYPES.values())
        for ch in summary.channels.values():
            assert ch.message_encoding == "cdr"
            assert set(ch.metadata) == {"offered_qos_profiles", "topic_type_hash"}
            assert ch.metadata["topic_type_hash"].startswith("RIHS01_")
            assert (yaml.safe_load(ch.metadata["offered_qos_profiles"])[0]["durability"]
                    == T.TOPIC_QOS[ch.topic].durability)
        assert summary.chunk_indexes and all(ci.compression == "zstd" for ci in summary.chunk_indexes)
        assert all(ci.message_index_offsets for ci in summary.chunk_indexes)  # message indexes
        n_msgs = 5 * K + 3 * (K // BEADS_EVERY) + 1  # beads, /tf, markers; /tf_static once
        assert summary.statistics.message_count == n_msgs
        md = [(m.name, m.metadata) for m in reader.iter_metadata()]
        ours = [m for name, m in md if name == METADATA_NAME]
        assert ours[0] == META and ours[-1] == {"status": "completed", "steps": str(K)}
        bag = [yaml.safe_load(m["serialized_metadata"]) for name, m in md if name == "rosbag2"]
        assert bag[-1]["version"] == 9 and bag[-1]["message_count"] == n_msgs
        assert bag[-1]["storage_identifier"] == "mcap" and bag[-1]["ros_distro"] == "jazzy"
        topics = {x["topic_metadata"]["name"]: x for x in bag[-1]["topics_with_message_count"]}
        assert topics[T.BEADS]["message_count"] == K // BEADS_EVERY
        assert topics[T.CLOCK]["topic_metadata"]["offered_qos_profiles"][0]["depth"] == 1
        n = 0
        for _schema, channel, message, ros in reader.iter_decoded_messages(
                topics=[T.JOINT_STATES, T.EFFORT_COMMAND]):
            assert message.log_time == message.publish_time
            k = message.sequence - 1
            assert message.log_time == cdr.stamp_ns(k, H)
            if channel.topic == T.JOINT_STATES:
                assert ros.position[0] == _outputs(k)[L.O["l_S"]]
            else:
                assert ros.effort[0] == _F(k)
            n += 1
        assert n == 2 * K


# ------------------------------------------------------------ our reader
def test_read_recording_series(rec_path):
    rec = read_recording(rec_path)
    assert rec.complete and rec.warnings == []
    assert rec.metadata["scenario"] == "backswing" and rec.metadata["status"] == "completed"
    assert rec.metadata_value("steps") == K
    assert {t: i.type for t, i in rec.topics.items()} == T.TOPIC_TYPES
    assert rec.topics[T.BEADS].count == K // BEADS_EVERY
    A = np.array([_outputs(k) for k in range(K)])
    t = np.arange(K) * H
    js = rec.series(T.JOINT_STATES)
    np.testing.assert_allclose(js["t"], t, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(js["t_ns"], [cdr.stamp_ns(k, H) for k in range(K)])
    for key in ("l_S", "dl_S", "theta_S", "dtheta_S", "phi_S", "dphi_S", "T_S"):
        np.testing.assert_array_equal(js[key], A[:, L.O[key]])
    cmd = rec.series(T.EFFORT_COMMAND)
    np.testing.assert_array_equal(cmd["F_act"], [_F(k) for k in range(K)])
    np.testing.assert_array_equal(cmd["t_ns"], js["t_ns"])
    pose = rec.series(T.PAYLOAD_POSE)
    for key in ("r_P", "u_P", "w_P"):
        np.testing.assert_array_equal(pose[key], A[:, L.O[key]])
    for key in ("beta_P", "gamma_P"):  # through the quaternion: exact to rounding
        np.testing.assert_allclose(pose[key], A[:, L.O[key]], rtol=0, atol=1e-12)
    out = rec.series(T.PLANT_OUTPUTS)
    for key in L.SCALAR_NAMES:
        np.testing.assert_array_equal(out[key], A[:, L.O[key]])
    np.testing.assert_array_equal(out["t_ns"], js["t_ns"])
    beads = rec.series(T.BEADS)
    s = L.N_SCALAR_OUT
    assert beads["r"].shape == (K // BEADS_EVERY, N_BEADS)
    np.testing.assert_array_equal(beads["r"], A[::BEADS_EVERY, s:s + N_BEADS])
    np.testing.assert_array_equal(beads["u"], A[::BEADS_EVERY, s + N_BEADS:s + 2 * N_BEADS])
    np.testing.assert_array_equal(beads["w"], A[::BEADS_EVERY, s + 2 * N_BEADS:])
    np.testing.assert_array_equal(rec.series(T.CLOCK)["t_ns"], js["t_ns"])
    # raw access equals what the writer got
    (t0, b0), = rec.messages(T.EFFORT_COMMAND)[:1]
    assert t0 == 0 and b0 == cdr.encode_effort_command(0, _F(0))


def test_read_recording_topic_filter_and_missing_topic(rec_path):
    rec = read_recording(rec_path, topics=[T.EFFORT_COMMAND])
    assert len(rec.series(T.EFFORT_COMMAND)["F_act"]) == K
    with pytest.raises(RecordingError, match="not loaded"):
        rec.series(T.JOINT_STATES)
    with pytest.raises(RecordingError, match="has no topic '/no/such'"):
        read_recording(rec_path, topics=[T.CLOCK, "/no/such"])
    with pytest.raises(RecordingError, match="has no topic '/other'"):
        rec.series("/other")


def test_foreign_layout_falls_back_to_generic_decoders(tmp_path):
    """Messages serialized by rclpy (garbage padding, trailing slack) decode the same."""
    serialization = pytest.importorskip("rclpy.serialization")
    from builtin_interfaces.msg import Time
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Header

    p = tmp_path / "foreign.mcap"
    with RecordingWriter(p, {}, topics=[T.JOINT_STATES, T.EFFORT_COMMAND]) as w:
        for k in range(50):
            t = cdr.stamp_ns(k, H)
            hdr = Header(stamp=Time(sec=t // 10**9, nanosec=t % 10**9))
            js = JointState(header=hdr, name=["winch", "tether_pitch", "tether_roll"],
                            position=[k + 0.5, 2.0, 3.0], velocity=[4.0, 5.0, 6.0],
                            effort=[7.0 * k, 0.0, 0.0])
            cmd = JointState(header=hdr, name=["winch", "release"], position=[0.0, float(k % 2)],
                             velocity=[0.25 * k, 0.0], effort=[-1.0 * k, 0.0])
            w.write(T.JOINT_STATES, bytes(serialization.serialize_message(js)), t)
            data = bytearray(serialization.serialize_message(cmd))
            for i in cdr.COMMAND_LAYOUT.padding:  # another serializer's padding bytes
                data[i] = 0xAB
            w.write(T.EFFORT_COMMAND, bytes(data), t)
    rec = read_recording(p)
    # not our bytes: the generic decoder reads them
    assert all(data != cdr.encode_command(t, -1.0 * k, 0.25 * k, k % 2 == 1)
               for k, (t, data) in enumerate(rec.messages(T.EFFORT_COMMAND)))
    c = rec.series(T.EFFORT_COMMAND)
    np.testing.assert_array_equal(c["F_act"], -np.arange(50.0))
    np.testing.assert_array_equal(c["v_reel"], 0.25 * np.arange(50.0))
    np.testing.assert_array_equal(c["release"], np.arange(50) % 2 == 1)
    s = rec.series(T.JOINT_STATES)
    np.testing.assert_array_equal(s["l_S"], np.arange(50) + 0.5)
    np.testing.assert_array_equal(s["T_S"], 7.0 * np.arange(50))
    np.testing.assert_array_equal(s["dphi_S"], np.full(50, 6.0))


def test_pose_and_beads_generic_path_matches_vectorised_path(rec_path, tmp_path):
    """Pose/beads messages of another layout (here: trailing slack bytes) take the per-message
    path; both paths map LVLH (x, y, z) = (u, -w, r) and the quaternion back to the FMU's
    r, u, w, beta, gamma."""
    fast = read_recording(rec_path, topics=[T.PAYLOAD_POSE, T.BEADS])
    p = tmp_path / "slack.mcap"
    with RecordingWriter(p, {}, topics=[T.PAYLOAD_POSE, T.BEADS]) as w:
        for topic in (T.PAYLOAD_POSE, T.BEADS):
            for t, data in fast.messages(topic):
                w.write(topic, data + bytes(8), t)
    slow = read_recording(p)
    assert len(slow.messages(T.PAYLOAD_POSE)[0][1]) == cdr.POSE_LAYOUT.size + 8
    A = np.array([_outputs(k) for k in range(K)])
    s = L.N_SCALAR_OUT
    for rec in (fast, slow):
        pose = rec.series(T.PAYLOAD_POSE)
        for key in ("r_P", "u_P", "w_P"):
            np.testing.assert_array_equal(pose[key], A[:, L.O[key]])
        for key in ("beta_P", "gamma_P"):
            np.testing.assert_allclose(pose[key], A[:, L.O[key]], rtol=0, atol=1e-12)
        beads = rec.series(T.BEADS)
        for j, key in enumerate(("r", "u", "w")):
            np.testing.assert_array_equal(
                beads[key], A[::BEADS_EVERY, s + j * N_BEADS:s + (j + 1) * N_BEADS])
    for topic in (T.PAYLOAD_POSE, T.BEADS):
        a, b = fast.series(topic), slow.series(topic)
        assert set(a) == set(b)
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])


# ------------------------------------------------------------ bad input
def test_missing_and_non_mcap_files(tmp_path):
    with pytest.raises(RecordingError, match="no such recording"):
        read_recording(tmp_path / "nope.mcap")
    txt = tmp_path / "notes.mcap"
    txt.write_text("this is not a recording\n")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        read_recording(txt)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(RecordingError, match="not an MCAP file.*empty"):
        read_recording(empty)
    assert issubclass(RecordingError, ValueError)
    # a rosbag2 bag directory with one .mcap is read; with two it is a clear error
    bag = tmp_path / "bag"
    bag.mkdir()
    _write(bag / "bag_0.mcap", steps=3)
    assert len(read_recording(bag).series(T.CLOCK)["t"]) == 3
    _write(bag / "bag_1.mcap", steps=3)
    with pytest.raises(RecordingError, match="2 .mcap files"):
        read_recording(bag)


def test_damaged_chunk_is_a_clear_error(rec_path, tmp_path):
    from mcap.reader import make_reader

    data = bytearray(Path(rec_path).read_bytes())
    with open(rec_path, "rb") as f:
        ci = make_reader(f).get_summary().chunk_indexes[0]  # inside a compressed chunk
    mid = ci.chunk_start_offset + ci.chunk_length // 2
    data[mid:mid + 64] = bytes(64)  # zero a stretch of it
    bad = tmp_path / "damaged.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(RecordingError, match="damaged"):
        read_recording(bad)


def test_truncated_copy_recovers_partial_data(rec_path, tmp_path):
    data = Path(rec_path).read_bytes()
    full = read_recording(rec_path).series(T.JOINT_STATES)
    for frac in (0.3, 0.75):
        cut = tmp_path / f"cut{frac}.mcap"
        cut.write_bytes(data[:int(len(data) * frac)])
        rec = read_recording(cut)
        assert not rec.complete
        assert rec.warnings and "incomplete" in rec.warnings[0]
        assert rec.metadata["scenario"] == "backswing"  # written at the start
        js = rec.series(T.JOINT_STATES)
        m = len(js["t"])
        assert 0 < m < K
        for key in ("t_ns", "l_S", "T_S"):  # a prefix of the full recording
            np.testing.assert_array_equal(js[key], full[key][:m])
        assert len(rec.series(T.EFFORT_COMMAND)["F_act"]) > 0
    # rosbags refuses such a file (no footer): documented in msgs_conv.writer
    from rosbags.highlevel import AnyReader, AnyReaderError

    with pytest.raises(AnyReaderError, match="end magic"):
        with AnyReader([tmp_path / "cut0.75.mcap"], default_typestore=_typestore()) as r:
            list(r.messages())


WRITER_SCRIPT = textwrap.dedent("""
    import sys
    from msgs_conv import cdr
    from msgs_conv import topics as T
    from msgs_conv.writer import RecordingWriter
    w = RecordingWriter(sys.argv[1], {"scenario": "killed"}, topics=[T.JOINT_STATES, T.CLOCK],
                        chunk_size=16 * 1024)
    k = 0
    while True:
        t = cdr.stamp_ns(k, 0.01)
        w.write(T.CLOCK, cdr.encode_clock(t), t)
        w.write(T.JOINT_STATES, cdr.encode_joint_states(t, float(k), 0.0, 0.0, 0.0, 0.0, 0.0, 1.0), t)
        k += 1
""")


def test_sigkilled_writer_leaves_a_recoverable_file(tmp_path):
    p = tmp_path / "killed.mcap"
    repo = Path(__file__).resolve().parents[1]
    env = dict(os.environ, PYTHONPATH=str(repo) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-c", WRITER_SCRIPT, str(p)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while not (p.exists() and p.stat().st_size > 200_000):
            if proc.poll() is not None:
                raise AssertionError(f"writer exited early: {proc.stderr.read().decode()[-2000:]}")
            if time.monotonic() > deadline:
                raise AssertionError("writer produced too little data within 60 s")
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    rec = read_recording(p)
    assert not rec.complete and rec.warnings
    assert rec.metadata == {"scenario": "killed"}
    js = rec.series(T.JOINT_STATES)
    m = len(js["l_S"])
    assert m > 1000
    np.testing.assert_array_equal(js["l_S"], np.arange(m, dtype=float))  # no gap, no garbage
    np.testing.assert_array_equal(js["t_ns"], [cdr.stamp_ns(k, 0.01) for k in range(m)])
    assert abs(len(rec.series(T.CLOCK)["t"]) - m) <= 1


# --------------------------------------------------------------- writer
def test_writer_finishes_on_exception_and_rejects_bad_use(tmp_path):
    from rosbags.highlevel import AnyReader

    p = tmp_path / "failed.mcap"
    with pytest.raises(RuntimeError, match="caller failed"):
        _write(p, steps=100, fail_at=40)
    rec = read_recording(p)
    assert rec.complete and len(rec.series(T.JOINT_STATES)["t"]) == 40
    assert "status" not in rec.metadata  # update_metadata was never reached
    with AnyReader([p], default_typestore=_typestore()) as r:  # a finished, valid file
        assert sum(1 for _ in r.messages()) == 40 * 5 + 4 * 3 + 1
    w = RecordingWriter(tmp_path / "x.mcap", {"a": "b"}, topics=[T.CLOCK])
    with pytest.raises(RecordingWriteError, match="not registered"):
        w.write(T.JOINT_STATES, b"", 0)
    w.close()
    w.close()  # idempotent
    with pytest.raises(RecordingWriteError, match="closed"):
        w.write(T.CLOCK, cdr.encode_clock(0), 0)
    with pytest.raises(RecordingWriteError, match="unknown topics"):
        RecordingWriter(tmp_path / "y.mcap", {}, topics=["/foo"])
    with pytest.raises(RecordingWriteError, match="cannot create"):
        RecordingWriter(tmp_path / "no_dir" / "z.mcap", {})


# ------------------------------------------- same bytes as mcap's Writer
def _replay_with_mcap_writer(path, chunk_size, compression, messages) -> bytes:
    """What ``mcap.writer.Writer`` writes for the same calls as RecordingWriter made for the file
    at ``path`` (its header, metadata records, schemas, channels taken from that file)."""
    import io

    from mcap.reader import make_reader
    from mcap.writer import CompressionType, IndexType, Writer

    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        md = [(m.name, m.metadata) for m in reader.iter_metadata()]
    out = io.BytesIO()
    comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
            "none": CompressionType.NONE}[compression]
    w = Writer(out, chunk_size=chunk_size, compression=comp, index_types=IndexType.ALL,
               repeat_channels=True, repeat_schemas=True, use_chunking=True,
               use_statistics=True, use_summary_offsets=True)
    w.start(profile=header.profile, library=header.library)
    for name, m in md[:2]:  # tether_sim + rosbag2 (initial), right after the header
        w.add_metadata(name, m)
    ids, sids = {}, set()
    for cid in sorted(summary.channels):  # the calls of RecordingWriter before this version
        c = summary.channels[cid]
        if c.schema_id not in sids:
            s = summary.schemas[c.schema_id]
            assert w.register_schema(s.name, s.encoding, s.data) == c.schema_id
            sids.add(c.schema_id)
        ids[c.topic] = w.register_channel(c.topic, c.message_encoding, c.schema_id, c.metadata)
        assert ids[c.topic] == cid
    seq = dict.fromkeys(ids, 0)
    for topic, data, t in messages:
        seq[topic] += 1
        w.add_message(ids[topic], t, data, t, seq[topic])
    for name, m in md[2:]:  # closing tether_sim (if any) + rosbag2 (final)
        w.add_metadata(name, m)
    w.finish()
    return out.getvalue()


def _messages(steps, n_beads=N_BEADS, shuffle_times=False):
    enc = StepEncoder(n_beads)
    msgs = []
    for k in range(steps):
        t = cdr.stamp_ns(k, H)
        for topic, data in enc.step(t, _outputs(k), beads=(k % BEADS_EVERY == 0)):
            msgs.append((topic, data, t))
        msgs.append((T.EFFORT_COMMAND, enc.command(t, _F(k)), t))
    if shuffle_times:  # log times out of order (across and within channels)
        rng = np.random.default_rng(7)
        msgs = [(tp, d, int(t) + int(rng.integers(-5 * 10**7, 5 * 10**7)) + 10**9)
                for tp, d, t in msgs]
    return msgs


@pytest.mark.parametrize("chunk_size, compression, topics, shuffle", [
    (64 * 1024, "zstd", None, False),
    (1024, "zstd", None, True),            # many chunks, unordered log times
    (200, "lz4", None, False),              # schemas/channels alone overflow the first chunk
    (16 * 1024, "none", [T.CLOCK, T.BEADS, T.JOINT_STATES], False),
    (512 * 1024, "zstd", [T.EFFORT_COMMAND, T.CLOCK], True),  # one chunk, written at close
])
def test_file_is_byte_identical_to_mcap_writer(tmp_path, chunk_size, compression, topics, shuffle):
    msgs = _messages(150, shuffle_times=shuffle)
    if topics is not None:
        msgs = [m for m in msgs if m[0] in topics]
        topics = list(reversed(topics))  # channel ids in the given order, not first-message order
    p = tmp_path / "ours.mcap"
    with RecordingWriter(p, META, topics=topics, chunk_size=chunk_size,
                         compression=compression) as w:
        for topic, data, t in msgs:
            w.write(topic, data, t)
        w.update_metadata({"status": "completed"})
    assert w.counts == {t: sum(1 for m in msgs if m[0] == t) for t in w.topics}
    ref = _replay_with_mcap_writer(p, chunk_size, compression, msgs)
    assert p.read_bytes() == ref
    from mcap.reader import make_reader

    with open(p, "rb") as f:
        bag = [yaml.safe_load(m.metadata["serialized_metadata"])
               for m in make_reader(f).iter_metadata() if m.name == "rosbag2"][-1]
    t0, t1 = min(m[2] for m in msgs), max(m[2] for m in msgs)  # open chunk included
    assert bag["starting_time"]["nanoseconds_since_epoch"] == t0
    assert bag["duration"]["nanoseconds"] == t1 - t0
    assert bag["files"][0]["message_count"] == bag["message_count"] == len(msgs)
    rec = read_recording(p)
    # shuffled log times are out-of-order samples: not one complete run
    assert rec.complete == (not shuffle or not rec.out_of_order) and rec.metadata["status"] == "completed"
    assert bool(rec.out_of_order) == (shuffle and any(rec.out_of_order.values()))


def test_empty_recordings_are_byte_identical_to_mcap_writer(tmp_path):
    p = tmp_path / "empty.mcap"
    with RecordingWriter(p, {"scenario": "none"}, topics=[T.CLOCK, T.JOINT_STATES]):
        pass  # no messages, no update_metadata: no chunk at all
    assert p.read_bytes() == _replay_with_mcap_writer(p, DEFAULT_CHUNK_SIZE, "zstd", [])
    rec = read_recording(p)
    assert rec.complete and rec.metadata == {"scenario": "none"}


def test_bad_message_leaves_the_chunk_intact(tmp_path):
    p = tmp_path / "bad.mcap"
    with RecordingWriter(p, {}, topics=[T.CLOCK]) as w:
        w.write(T.CLOCK, cdr.encode_clock(0), 0)
        with pytest.raises(TypeError):
            w.write(T.CLOCK, "not bytes", 10)
        with pytest.raises(RecordingWriteError, match="log time -1 .* unsigned 64-bit"):
            w.write(T.CLOCK, cdr.encode_clock(0), -1)  # log time is a u64
        w.write(T.CLOCK, cdr.encode_clock(20), 20)
    assert w.counts == {T.CLOCK: 2}
    msgs = [(T.CLOCK, cdr.encode_clock(0), 0), (T.CLOCK, cdr.encode_clock(20), 20)]
    assert p.read_bytes() == _replay_with_mcap_writer(p, DEFAULT_CHUNK_SIZE, "zstd", msgs)


def test_finished_chunks_reach_the_file_before_close(tmp_path):
    """Crash safety without killing anything: a chunk is in the file as soon as it is full."""
    from mcap.exceptions import EndOfFile
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    p = tmp_path / "open.mcap"
    w = RecordingWriter(p, {"scenario": "open"}, topics=[T.CLOCK], chunk_size=4096)
    try:
        k = 0
        while p.stat().st_size < 20_000:
            t = cdr.stamp_ns(k, H)
            w.write(T.CLOCK, cdr.encode_clock(t), t)
            k += 1
        got = []
        with open(p, "rb") as f:
            try:
                for r in StreamReader(f, skip_magic=False).records:
                    if isinstance(r, Message):
                        got.append(r.log_time)
            except EndOfFile:  # the file ends after the last finished chunk: no summary yet
                pass
        assert 0 < len(got) <= k and got == [cdr.stamp_ns(i, H) for i in range(len(got))]
        rec = read_recording(p)
        assert not rec.complete and rec.metadata == {"scenario": "open"}
        assert len(rec.series(T.CLOCK)["t"]) == len(got)
    finally:
        w.close()
    assert read_recording(p).complete
