"""Hostile recordings: a zstd bomb is refused fast and small, duplicate and out-of-order samples
make a recording incomplete."""
import subprocess
import sys
from pathlib import Path

import pytest

from tether_cli.main import main as tether

ROOT = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------- hostile recordings
def _bomb_file(path, claimed, data, footer):
    """An MCAP file by mcap's own record classes: header, one zstd chunk of ``data`` claiming
    ``claimed`` bytes uncompressed, then (``footer``) a summary indexing it, else nothing."""
    from mcap.data_stream import RecordBuilder
    from mcap.records import Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Schema
    from mcap.writer import MCAP0_MAGIC

    def rec(*records):
        rb = RecordBuilder()
        for r in records:
            r.write(rb)
        return bytes(rb.end())

    out = MCAP0_MAGIC + rec(Header(profile="ros2", library="hostile"))
    start = len(out)
    out += rec(Chunk(message_start_time=0, message_end_time=0, uncompressed_size=claimed, uncompressed_crc=0,
                     compression="zstd", data=data))
    chunk_len = len(out) - start
    if footer:
        out += rec(DataEnd(data_section_crc=0))
        summary_start = len(out)
        out += rec(Schema(id=1, name="sensor_msgs/msg/JointState", encoding="ros2msg", data=b""),
                   Channel(id=1, topic="/tether/winch/joint_states", message_encoding="cdr", schema_id=1,
                           metadata={}),
                   ChunkIndex(message_start_time=0, message_end_time=0, chunk_start_offset=start,
                              chunk_length=chunk_len, message_index_offsets={}, message_index_length=0,
                              compression="zstd", compressed_size=len(data), uncompressed_size=claimed),
                   Footer(summary_start=summary_start, summary_offset_start=0, summary_crc=0))
        out += MCAP0_MAGIC
    Path(path).write_bytes(out)
    return len(out)


def _zero_frames(total):
    """zstd frames that decompress to ``total`` zero bytes (64 MiB frames repeated), small."""
    import zstandard

    frame = zstandard.ZstdCompressor(level=3).compress(bytes(64 << 20))
    return frame * (total // (64 << 20))


@pytest.mark.parametrize("footer", [True, False], ids=["indexed", "recovered"])
@pytest.mark.parametrize("lie", [False, True], ids=["honest", "lying"])
def test_zstd_bomb_is_refused_fast_and_small(tmp_path, footer, lie):

    data = _zero_frames(4 << 30)  # 4 GiB of zeros in ~ 130 kB
    claimed = 1000 if lie else 4 << 30
    p = tmp_path / "bomb.mcap"
    size = _bomb_file(p, claimed, data, footer)
    code = f"""
import resource, sys, time
from msgs_conv.reader import read_recording, RecordingError
t0 = time.perf_counter()
try:
    rec = read_recording({str(p)!r})
    print("READ", rec.complete, rec.message_count, "|".join(rec.warnings))
except RecordingError as e:
    print("REFUSED", str(e))
print("WALL", time.perf_counter() - t0)
# the peak RSS of this process image (VmHWM, kB): ru_maxrss would also count the forked
# test process's pages from before the exec
print("RSS", next(int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM:")))
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    lines = dict(ln.split(" ", 1) for ln in r.stdout.strip().splitlines())
    wall, rss_mb = float(lines["WALL"]), int(lines["RSS"]) / 1024
    print(f"bomb {size} B ({'footer' if footer else 'no footer'}, {'lying' if lie else 'honest'}): "
          f"{wall:.3f} s, max RSS {rss_mb:.0f} MB")
    assert wall < 5 and rss_mb < 400, (wall, rss_mb)
    if "REFUSED" in lines:
        assert "refused" in lines["REFUSED"] or "implausible" in lines["REFUSED"]
    else:
        complete = lines["READ"].split()[0]
        assert complete == "False" and ("implausible" in lines["READ"] or "refused" in lines["READ"]), lines


def test_duplicate_and_out_of_order_samples_make_a_recording_incomplete(tmp_path, capsys):
    import json

    from mcap.reader import make_reader

    from msgs_conv import topics as T
    from msgs_conv.reader import read_recording
    from msgs_conv.writer import RecordingWriter

    good, bad = tmp_path / "good.mcap", tmp_path / "bad.mcap"
    assert tether(["simulate", "backswing", "--t-end", "0.5", "--no-progress", "-o", str(good)]) == 0
    capsys.readouterr()
    h = 10_000_000
    with open(good, "rb") as f:
        rd = make_reader(f)
        md = {}
        for m in rd.iter_metadata():
            if m.name == "tether_sim":
                md.update(m.metadata)
        msgs = [(ch.topic, bytes(m.data), m.log_time) for _, ch, m in rd.iter_messages(log_time_order=False)]
    with RecordingWriter(bad, md) as w:
        for topic, data, t in msgs:
            w.write(topic, data, t)
            if t == 20 * h and topic in (T.JOINT_STATES, T.PLANT_OUTPUTS):
                w.write(topic, data, t)  # a duplicate sample
                w.write(topic, data, t)  # and another
            if t == 30 * h and topic == T.JOINT_STATES:
                w.write(topic, msgs[0][1], 10 * h)  # a stale sample, out of order
    g, b = read_recording(good), read_recording(bad)
    assert g.complete and not g.duplicates and not g.out_of_order
    assert not b.complete
    assert b.duplicates == {T.JOINT_STATES: 2, T.PLANT_OUTPUTS: 2}
    assert b.out_of_order == {T.JOINT_STATES: 1, T.PLANT_OUTPUTS: 0}
    assert any("2 duplicate and 1 out-of-order" in w for w in b.warnings)
    # tether analyse says so: the table and --json
    assert tether(["analyse", str(good), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    run = doc["recordings"][0]
    assert run["complete"] is True and run["duplicates"] == 0
    tether(["analyse", str(bad), "--json"])
    out, err = capsys.readouterr()
    doc = json.loads(out)
    run = doc["recordings"][0]
    assert run["complete"] is False and run["duplicates"] == 4 and run["out_of_order"] == 1
    assert "out-of-order" in err
    tether(["analyse", str(bad)])
    out, err = capsys.readouterr()
    assert "NO (4 duplicate, 1 out-of-order samples)" in out
