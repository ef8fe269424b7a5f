"""Recordings that are not what they say: cut short, metadata claiming another run, NaN outputs,
a release during the pay-out; analyse and entry say so in words (never "complete yes", never
"nan", never a silent "never released"); animate draws no more frames than the source has. The recordings are made by the command in a
fresh interpreter; the analyses of them run its main() in this process (tests/cli_helpers.py)."""
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import tether_process as tether, tether_here

ROOT = Path(__file__).resolve().parents[1]
REC = ROOT / "recordings" / "backswing_initial.mcap"




@pytest.fixture(scope="module")
def release_rec(tmp_path_factory):
    """static_release for 12 s: the controller releases at t = 10 s."""
    out = tmp_path_factory.mktemp("rel") / "sr.mcap"
    r = tether("simulate", "static_release", "--t-end", "12", "--no-progress", "-o", out)
    assert r.returncode == 0, r.stderr
    return out


def _rewrite(src, dst, metadata=None, outputs=None):
    """A copy of recording ``src`` through the project's writer, with ``metadata`` entries
    changed and the plant outputs mapped by ``outputs(names, values, i)``."""
    from msgs_conv import cdr
    from msgs_conv.reader import read_recording
    from msgs_conv.writer import RecordingWriter

    rec = read_recording(src)
    md = dict(rec.metadata)
    md.update(metadata or {})
    msgs = sorted(((t, topic, data) for topic in rec.topics for t, data in rec.messages(topic)),
                  key=lambda m: m[0])
    with RecordingWriter(dst, md) as w:
        for i, (t, topic, data) in enumerate(msgs):
            if outputs is not None and topic == "/tether/plant/outputs":
                names, values = cdr.decode_outputs(data)
                data = cdr.encode_outputs(outputs(names, np.array(values, float), i), names)
            w.write(topic, bytes(data), t)
    return dst


def _cut(src, dst, fraction):
    data = Path(src).read_bytes()
    Path(dst).write_bytes(data[:int(len(data) * fraction)])
    return dst


# ---------------------------------------------------------------- truncated
def test_entry_of_a_truncated_recording_says_truncated(release_rec, tmp_path):
    cut = _cut(release_rec, tmp_path / "half.mcap", 0.5)  # before the release at t = 10 s
    r = tether_here("entry", cut, "--max-days", "0.01")
    assert r.returncode == 2
    err = r.stderr.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert "never released" in err and "truncated" in err and "of t_end = 12 s" in err, err


def test_entry_of_a_mostly_complete_recording_warns(release_rec, tmp_path):
    cut = _cut(release_rec, tmp_path / "most.mcap", 0.9)  # after the release: the entry flies, with a warning
    r = tether_here("entry", cut, "--max-days", "0.01")
    assert r.returncode == 0, r.stderr
    assert "warning" in r.stderr and "truncated" in r.stderr, r.stderr
    assert "release:" in r.stdout


def test_analyse_of_a_truncated_recording_says_truncated(release_rec, tmp_path):
    cut = _cut(release_rec, tmp_path / "cut.mcap", 0.75)
    r = tether_here("analyse", cut, "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)["recordings"][0]
    assert doc["complete"] is False
    assert any("truncated" in w and "t_end = 12 s" in w for w in doc["warnings"]), doc["warnings"]


# ---------------------------------------------------------------- metadata that lies
@pytest.mark.parametrize("change,word", [
    ({"n": "30"}, "n = 30"),
    ({"step": "0.02"}, "step"),
    ({"n_steps": "160000"}, "truncated"),
])
def test_metadata_claiming_another_run_is_not_complete(tmp_path, change, word):
    bad = _rewrite(REC, tmp_path / "lies.mcap", metadata=change)
    r = tether_here("analyse", bad)
    assert r.returncode == 0, r.stderr
    assert "warning" in r.stderr and word in r.stderr, r.stderr
    complete = [ln for ln in r.stdout.splitlines() if ln.startswith("complete")]
    assert complete and "yes" not in complete[0], complete


def test_nan_outputs_warned_and_never_printed(tmp_path):
    def poison(names, v, i):
        if 100 <= i <= 104:  # a few samples of W_T and T_S
            v[names.index("W_T")] = np.nan
            v[names.index("T_S")] = np.nan
        return v

    bad = _rewrite(REC, tmp_path / "poisoned.mcap", outputs=poison)
    r = tether_here("analyse", bad)
    assert r.returncode == 0, r.stderr
    assert "non-finite" in r.stderr and "W_T" in r.stderr and "T_S" in r.stderr, r.stderr
    complete = [ln for ln in r.stdout.splitlines() if ln.startswith("complete")]
    assert "yes" not in complete[0]
    assert "nan" not in r.stdout.lower().replace("nanoseconds", ""), r.stdout


def test_the_untouched_reference_stays_complete():
    """The checks do not fire on a good recording."""
    r = tether_here("analyse", REC)
    assert r.returncode == 0 and "warning" not in r.stderr, r.stderr
    complete = [ln for ln in r.stdout.splitlines() if ln.startswith("complete")]
    assert complete[0].split()[-1] == "yes"


# ---------------------------------------------------------------- release during the pay-out
def test_release_during_payout_stops_the_payout_and_is_reported(tmp_path):
    from msgs_conv.reader import read_recording

    out = tmp_path / "early.mcap"
    r = tether("simulate", "deployment", "--release-rule", "time", "--release-time", "20", "--t-end", "30",
               "--no-progress", "-o", out)
    assert r.returncode == 0, r.stderr
    o = read_recording(out).series("/tether/plant/outputs")
    t, L, rel = np.asarray(o["t"]), np.asarray(o["L_dep"]), np.asarray(o["released"]) > 0.5
    i = int(np.argmax(rel))
    assert rel.any() and 19.9 < t[i] < 20.2
    assert L[i] > L[0] + 100  # it was paying out (8 m/s from 500 m)
    # the pay-out stops at the release: the spool holds from the release on (within one step)
    assert float(np.ptp(L[i + 2:])) < 1e-6, (L[i], L[-1])
    cmd = read_recording(out).series("/tether/winch/effort_command")
    assert cmd is not None
    a = tether_here("analyse", out)
    assert a.returncode == 0, a.stderr
    assert "released at t = 20" in a.stderr and "paying out" in a.stderr, a.stderr
    assert "nan" not in a.stdout, a.stdout
    lines = [ln for ln in a.stdout.splitlines() if "deployed length" in ln or ln.startswith("L start")]
    assert len(lines) == 1, lines  # one deployed-length line
    dep = [ln for ln in a.stdout.splitlines() if ln.startswith("deployment time")]
    assert "released during the pay-out" in dep[0], dep


def test_controller_holds_the_spool_from_the_release():
    from control import laws as C

    c = C.WinchController(law="deployment", release_rule="time", release_time=1.0, l_ref=900.0)
    before = c.command(0.5, 900.0, 0.0, 0.0, 0.0, L_dep=600.0, dL_dep=8.0)
    assert before.v_reel > 0 and not before.release
    at = c.command(1.0, 900.0, 0.0, 0.0, 0.0, L_dep=604.0, dL_dep=8.0)
    assert at.release and at.v_reel == 0.0
    after = c.command(1.5, 900.0, 0.0, 0.0, 0.0, L_dep=604.0, dL_dep=0.0)
    assert after.release and after.v_reel == 0.0


# ---------------------------------------------------------------- animate: frames bounded by the source
def test_animate_draws_no_more_frames_than_the_source(tmp_path):
    """Bead samples repeated (same stamp, 37 times each): one frame per distinct sample, and a
    warning (the old code drew every copy: 777 frames from a 21-frame source)."""
    from msgs_conv.reader import read_recording
    from msgs_conv.writer import RecordingWriter

    rec = read_recording(REC)
    md = dict(rec.metadata)
    beads = rec.messages("/tether/beads")[:21]
    t_last = beads[-1][0]
    out_msgs = [(t, d) for t, d in rec.messages("/tether/plant/outputs") if t <= t_last]
    bad = tmp_path / "rep.mcap"
    with RecordingWriter(bad, md, topics=["/tether/beads", "/tether/plant/outputs"]) as w:
        oi = 0
        for t, d in beads:
            while oi < len(out_msgs) and out_msgs[oi][0] <= t:
                w.write("/tether/plant/outputs", out_msgs[oi][1], out_msgs[oi][0])
                oi += 1
            for _ in range(37):
                w.write("/tether/beads", d, t)
    gif = tmp_path / "a.gif"
    r = tether_here("animate", bad, "-o", gif, "--no-progress", "--dpi", "20", "--size", "4x4")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("21 frames"), r.stdout
    assert "warning" in r.stderr and "repeated" in r.stderr, r.stderr


def test_animate_frames_capped(monkeypatch):
    from analysis import animate as A

    monkeypatch.setattr(A, "MAX_FRAMES", 100)
    d = A.load(REC)
    assert d.n_frames <= 100 and any("more than 100" in w for w in d.warnings)


# ---------------------------------------------------------------- streamed reading
def test_streamed_reading_gives_the_eager_series(monkeypatch, release_rec):
    from msgs_conv import reader as R

    monkeypatch.setattr(R, "STREAM_BATCH_BYTES", 50_000)  # many batches even in a small file
    for path in (REC, release_rec):
        a, b = R.read_recording(path), R.read_recording(path, stream=True)
        assert a.message_count == b.message_count and a.t_end == b.t_end and a.complete == b.complete
        for topic in ("/tether/plant/outputs", "/tether/beads", "/tether/winch/joint_states"):
            sa, sb = a.series(topic), b.series(topic)
            assert sa.keys() == sb.keys()
            for k in sa:
                assert np.array_equal(sa[k], sb[k]), (topic, k)
        with pytest.raises(R.RecordingError, match="stream"):
            b.messages("/tether/beads")


@pytest.mark.proc  # the bench's measure() starts the reading process
def test_streamed_reading_memory_bound(tmp_path):
    """A synthetic ~27 MB (uncompressed) recording read in a fresh process: the streamed peak
    stays within the documented bound (imports + 2 x decoded + batch + chunk, with 30 MB of
    slack). The eager-vs-streamed figures at 0.3 and 1 GB are bench/bench_recording_memory.py's
    (at this size both peaks are the imports')."""
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        import bench_recording_memory as B
    finally:
        sys.path.pop(0)
    path = tmp_path / "big.mcap"
    info = B.make_recording(path, 40)  # (about 27 MB: whole copies of the reference)
    assert info["uncompressed_MB"] > 25
    streamed = B.measure(path, True)
    assert streamed["samples"] == info["output_samples"]
    bound = 70 + 2 * streamed["decoded_MB"] + 8.5 + 30
    assert streamed["peak_rss_MB"] < bound, (streamed, bound)
