"""Benchmark: CDR encoding, recording writing and reading, each against a baseline measured in
the same run.

* encode: ``msgs_conv.cdr.encode_joint_states`` vs rclpy (fill a ``sensor_msgs/JointState`` and
  ``rclpy.serialization.serialize_message`` it, and serialize-only of a ready message);
  also ``StepEncoder.step`` (all plant topics of one step);
* write: ``RecordingWriter.write`` of pre-encoded messages vs the bare ``mcap`` writer
  (``Writer.add_message``, same chunk size and zstd); also without compression (the
  per-message path alone: the zstd cost is per chunk, the same in both);
* read: ``msgs_conv.reader.read_recording`` + ``series`` of the fixed-layout topics
  (clock, joint states, effort command, payload pose) vs rosbags (``AnyReader`` raw messages +
  typestore ``deserialize_cdr`` into the same arrays) and vs raw iteration with rosbags and
  mcap. (The previous reader with its own MCAP record parser measured the same speed as this one:
  docs/recordings.md; it is no longer kept.)

Usage: ``python bench/bench_recording.py [--steps 20000] [--repeat 3]`` (best of ``repeat``).
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from msgs_conv.reader import read_recording  # noqa: E402
from fmu_tether import layout as L  # noqa: E402
from msgs_conv import cdr  # noqa: E402
from msgs_conv import topics as T  # noqa: E402
from msgs_conv.convert import StepEncoder  # noqa: E402
from msgs_conv.writer import RecordingWriter  # noqa: E402

FIXED = (T.CLOCK, T.JOINT_STATES, T.EFFORT_COMMAND, T.PAYLOAD_POSE)


def best(fn, repeat: int) -> float:
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return min(ts)


def row(label: str, n: int, dt: float, base: float | None = None) -> None:
    rate = n / dt
    extra = f"   x{base / dt:6.1f} vs baseline" if base is not None else ""
    print(f"  {label:<58s} {rate:12,.0f} msg/s  {dt / n * 1e6:8.2f} us/msg{extra}")


def bench_encode(n: int, repeat: int) -> None:
    from builtin_interfaces.msg import Time
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Header

    vals = np.random.default_rng(1).normal(size=(n, 7)).tolist()
    stamps = [cdr.stamp_ns(k, 0.01) for k in range(n)]

    def rclpy_fill_and_serialize():
        msg = JointState(header=Header(stamp=Time()), name=["winch", "tether_pitch", "tether_roll"])
        for t, v in zip(stamps, vals):
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, 1_000_000_000)
            msg.position = [v[0], v[2], v[4]]
            msg.velocity = [v[1], v[3], v[5]]
            msg.effort = [v[6], 0.0, 0.0]
            serialize_message(msg)

    ready = JointState(header=Header(stamp=Time(sec=1)), name=["winch", "tether_pitch", "tether_roll"],
                       position=[1.0, 2.0, 3.0], velocity=[4.0, 5.0, 6.0], effort=[7.0, 0.0, 0.0])

    def rclpy_serialize_only():
        for _ in range(n):
            serialize_message(ready)

    enc = cdr.encode_joint_states

    def ours():
        for t, v in zip(stamps, vals):
            enc(t, v[0], v[1], v[2], v[3], v[4], v[5], v[6])

    step = StepEncoder(20)
    a = np.random.default_rng(2).normal(size=L.n_outputs(20))

    def step_all():
        for t in stamps:
            step.step(t, a, beads=False)

    base = best(rclpy_fill_and_serialize, repeat)
    base2 = best(rclpy_serialize_only, repeat)
    print(f"encode sensor_msgs/JointState (3 joints), {n} messages")
    row("rclpy: fill message + serialize_message (baseline)", n, base)
    row("rclpy: serialize_message of a ready message", n, base2)
    row("msgs_conv.cdr.encode_joint_states", n, best(ours, repeat), base)
    dt = best(step_all, repeat)
    print(f"  {'StepEncoder(20).step (clock+state+pose+outputs), per step':<58s} "
          f"{n / dt:12,.0f} step/s  {dt / n * 1e6:8.2f} us/step")


def make_messages(steps: int, beads_every: int = 10):
    enc = StepEncoder(20)
    rng = np.random.default_rng(3)
    msgs = []
    for k in range(steps):
        t = cdr.stamp_ns(k, 0.01)
        a = rng.normal(size=L.n_outputs(20))
        for topic, data in enc.step(t, a, beads=(k % beads_every == 0)):
            msgs.append((topic, data, t))
        msgs.append((T.EFFORT_COMMAND, enc.command(t, float(a[0])), t))
    return msgs


def bench_write(msgs, path: str, repeat: int) -> None:
    from mcap.writer import Writer

    def ours(compression="zstd"):
        with RecordingWriter(path, {"bench": "1"}, compression=compression) as w:
            write = w.write
            for topic, data, t in msgs:
                write(topic, data, t)

    def bare():
        with open(path, "wb") as f:
            w = Writer(f, chunk_size=512 * 1024)
            w.start(profile="ros2")
            sid = w.register_schema("x", "ros2msg", b"")
            ids = {tp: w.register_channel(tp, "cdr", sid) for tp in T.TOPIC_TYPES}
            add = w.add_message
            for topic, data, t in msgs:
                add(ids[topic], t, data, t)
            w.finish()

    n = len(msgs)
    plain = best(lambda: ours("none"), repeat)
    base = best(bare, repeat)
    zstd = best(ours, repeat)  # last: bench_read reads this (zstd) file
    print(f"write {n} pre-encoded messages (zstd chunks, indexes)")
    row("bare mcap.writer.Writer.add_message (baseline)", n, base)
    row("msgs_conv.writer.RecordingWriter.write", n, zstd, base)
    row("RecordingWriter.write, compression='none'", n, plain, base)


def bench_read(path: str, repeat: int) -> None:
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    counts = {}

    def ours():
        rec = read_recording(path, topics=FIXED)
        for t in FIXED:
            counts[t] = len(rec.series(t)["t"])

    def rosbags_decode():
        out = {}
        with AnyReader([Path(path)], default_typestore=ts) as r:
            conns = [c for c in r.connections if c.topic in FIXED]
            rows = {t: [] for t in FIXED}
            for c, _t, raw in r.messages(connections=conns):
                m = ts.deserialize_cdr(raw, c.msgtype)
                if c.topic == T.JOINT_STATES:
                    rows[c.topic].append((m.header.stamp.sec, m.header.stamp.nanosec,
                                          *m.position, *m.velocity, m.effort[0]))
                elif c.topic == T.EFFORT_COMMAND:
                    rows[c.topic].append((m.header.stamp.sec, m.header.stamp.nanosec, m.effort[0]))
                elif c.topic == T.PAYLOAD_POSE:
                    p, q = m.pose.position, m.pose.orientation
                    rows[c.topic].append((m.header.stamp.sec, m.header.stamp.nanosec,
                                          p.x, p.y, p.z, q.x, q.y, q.z, q.w))
                else:
                    rows[c.topic].append((m.clock.sec, m.clock.nanosec))
            for t, v in rows.items():
                out[t] = np.array(v)
        return out

    def rosbags_raw():
        with AnyReader([Path(path)], default_typestore=ts) as r:
            conns = [c for c in r.connections if c.topic in FIXED]
            for _ in r.messages(connections=conns):
                pass

    def mcap_raw():
        with open(path, "rb") as f:
            for _ in make_reader(f).iter_messages(topics=list(FIXED)):
                pass

    ours()
    n = sum(counts.values())
    base = best(rosbags_decode, repeat)
    print(f"read the fixed-layout topics {', '.join(FIXED)}: {n} messages "
          f"({os.path.getsize(path) / 1e6:.1f} MB file)")
    row("rosbags AnyReader + deserialize_cdr into arrays (baseline)", n, base)
    row("rosbags AnyReader raw messages, no decoding", n, best(rosbags_raw, repeat), base)
    row("mcap make_reader().iter_messages raw, no decoding", n, best(mcap_raw, 1), base)
    row("msgs_conv.reader.read_recording + series (decoded arrays)", n, best(ours, repeat), base)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=20000, help="communication steps (default 20000)")
    ap.add_argument("--repeat", type=int, default=3, help="repetitions, best taken (default 3)")
    args = ap.parse_args(argv)
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} cores; best of {args.repeat}")
    bench_encode(args.steps, args.repeat)
    msgs = make_messages(args.steps)
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "bench.mcap")
        bench_write(msgs, path, args.repeat)
        bench_read(path, args.repeat)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
