"""tether animate: a real animation of the reference back-swing recording, read back from the file
(PIL for GIF, the imageio-ffmpeg binary for MP4), the drawn geometry against the recording read
independently by rosbags, the post-release trace, stills and bad input."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from analysis import animate as A
from tether_cli.main import main
from fmu_tether import layout as L
from msgs_conv import cdr
from msgs_conv import topics as T

ROOT = Path(__file__).resolve().parents[1]
REF = ROOT / "recordings" / "backswing_optimised.mcap"


def _rosbags(path, topic):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([Path(path)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        conns = [c for c in r.connections if c.topic == topic]
        return [(t, r.deserialize(raw, c.msgtype)) for c, t, raw in r.messages(connections=conns)]


def test_gif_of_the_reference_backswing(tmp_path, capsys):
    from PIL import Image, ImageChops

    out = tmp_path / "backswing.gif"
    assert main([
        "animate", str(REF), "--every", "32", "--dpi", "40", "--size", "8x4", "--fps", "10",
        "-o", str(out), "--no-progress"]) == 0
    n_beads = len(_rosbags(REF, T.BEADS))  # 800 bead samples, one per second
    frames = len(range(0, n_beads, 32))
    assert f"{frames} frames (320x160 px" in capsys.readouterr().out
    with Image.open(out) as im:
        assert im.format == "GIF" and im.size == (320, 160)
        assert im.n_frames == frames
        im.seek(0)
        first = im.convert("RGB")
        im.seek(frames - 1)
        last = im.convert("RGB")
        assert im.info["duration"] == pytest.approx(100, abs=10)  # 10 fps
    assert ImageChops.difference(first, last).getbbox() is not None  # the tether moved


@pytest.mark.proc  # ffmpeg
def test_mp4_frames_and_size(tmp_path):
    import imageio_ffmpeg

    data = A.load(REF, t_start=200.0, t_end=390.0, every=20)
    np.testing.assert_allclose(data.t, np.arange(200.0, 391.0, 20.0))
    out = tmp_path / "part.mp4"
    info = A.animate(data, out, fps=5, dpi=40, size=(6.0, 3.0))
    assert (info["frames"], info["width"], info["height"]) == (10, 240, 120)
    gen = imageio_ffmpeg.read_frames(str(out))
    meta = next(gen)
    assert tuple(meta["size"]) == (240, 120) and meta["fps"] == pytest.approx(5.0)
    frames = list(gen)
    assert len(frames) == 10 and len(frames[0]) == 240 * 120 * 3


def test_drawn_tether_and_axis_match_the_recording():
    data = A.load(REF, every=100)
    scene = A._Scene(data, size=(6, 3), dpi=40)
    beads = dict(_rosbags(REF, T.BEADS))
    poses = dict(_rosbags(REF, T.PAYLOAD_POSE))
    for i in (0, len(data.t) - 1):
        scene.draw(i)
        t_ns = int(round(data.t[i] * 1e9))
        b, p = beads[t_ns], poses[t_ns].pose
        tether, _, cap, axis, trace = scene.lines["u"]
        u_line, r_line = (np.asarray(v) for v in tether.get_data())
        # LVLH (x, y, z) = (u, -w, r); the line runs station -> beads -> capsule, in km
        np.testing.assert_allclose(u_line * 1e3, [0.0] + [q.position.x for q in b.poses] + [p.position.x])
        np.testing.assert_allclose(r_line * 1e3, [0.0] + [q.position.z for q in b.poses] + [p.position.z])
        w_line = np.asarray(scene.lines["w"][0].get_data()[0])
        np.testing.assert_allclose(w_line * 1e3, [0.0] + [-q.position.y for q in b.poses] + [-p.position.y])
        # the capsule axis: body -z of the recorded attitude quaternion, mapped to (u, w, r)
        o = p.orientation
        x, y, z, w = o.x, o.y, o.z, o.w
        bz = np.array([2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)])
        a = -bz
        (u0, u1), (r0, r1) = (np.asarray(v) * 1e3 for v in axis.get_data())
        d = np.array([u1 - u0, r1 - r0]) / scene.axis_len
        np.testing.assert_allclose(d, [a[0], a[2]], atol=1e-6)
        assert len(trace.get_data()[0]) == 0  # no release in this recording
    assert "deployed length   20.000 km" in scene.text.get_text()  # the recording has L_dep


def _release_recording(path, n=3, K=60, h=0.1, k_rel=30):
    """A synthetic recording with the mission outputs: the capsule released at step k_rel
    flies off ahead and down at constant speed; the beads stay hanging."""
    from msgs_conv.writer import RecordingWriter

    names = list(L.SCALAR_NAMES) + ["L_dep", "released", "t_release"]
    enc = cdr.OutputsEncoder(names)
    topics = [T.BEADS, T.PLANT_OUTPUTS]
    with RecordingWriter(path, {"scenario": "synthetic"}, topics=topics) as wr:
        for k in range(K):
            t = cdr.stamp_ns(k, h)
            v = dict.fromkeys(names, 0.0)
            rel = k >= k_rel
            v.update(r_P=1000.0 + (50.0 * (k - k_rel) if rel else 0.0),
                     u_P=(80.0 * (k - k_rel) if rel else 0.0), d_SP=1000.0, L_dep=990.0 + k,
                     released=float(rel), t_release=(k_rel * h if rel else 0.0))
            wr.write(T.PLANT_OUTPUTS, enc.encode([v[nm] for nm in names]), t)
            r = np.linspace(250.0, 750.0, n)
            wr.write(T.BEADS, cdr.encode_beads(t, r, np.zeros(n), np.zeros(n)), t)
    return path


def test_release_trace_and_length_readout(tmp_path):
    data = A.load(_release_recording(tmp_path / "rel.mcap"))
    assert data.length_label == "deployed length" and data.t_release == pytest.approx(3.0)
    assert list(data.released) == [k >= 30 for k in range(60)]
    scene = A._Scene(data, size=(6, 3), dpi=40)
    scene.draw(59)
    tether, _, cap, _, trace = scene.lines["u"]
    u_tr, r_tr = (np.asarray(v) * 1e3 for v in trace.get_data())
    np.testing.assert_allclose(u_tr, 80.0 * np.arange(30))  # the path since the release
    np.testing.assert_allclose(r_tr, 1000.0 + 50.0 * np.arange(30))
    assert len(tether.get_data()[0]) == 1 + 3  # station and beads: the capsule has left
    assert "released at t = 3.0 s" in scene.text.get_text()
    assert "deployed length    1.049 km" in scene.text.get_text()
    scene.draw(10)
    assert len(trace.get_data()[0]) == 0 and len(tether.get_data()[0]) == 5


def test_still_and_bad_input(tmp_path, capsys):
    from PIL import Image

    png = tmp_path / "still.png"
    assert main(["animate", str(REF), "--still", "300", "--dpi", "30", "--size", "6x3",
                 "-o", str(png)]) == 0
    assert "still t = 300.0 s" in capsys.readouterr().out
    with Image.open(png) as im:
        assert im.format == "PNG" and im.size == (180, 90)

    def err(*argv):
        assert main(["animate", *argv]) == 2
        e = capsys.readouterr().err.strip()
        assert e.startswith("tether animate: error: ") and "\n" not in e
        return e

    txt = tmp_path / "notes.mcap"
    txt.write_text("not a recording")
    assert "not an MCAP file" in err(str(txt), "-o", str(tmp_path / "x.gif"))
    assert "no such recording" in err(str(tmp_path / "nope.mcap"), "-o", str(tmp_path / "x.gif"))
    from msgs_conv.convert import StepEncoder
    from msgs_conv.writer import RecordingWriter

    nob = tmp_path / "nobeads.mcap"
    enc = StepEncoder(2)
    with RecordingWriter(nob, {}, topics=[T.CLOCK, T.PLANT_OUTPUTS]) as wr:
        for k in range(3):
            for topic, b in enc.step(k, np.zeros(L.n_outputs(2)), beads=False):
                if topic in wr.topics:
                    wr.write(topic, b, k)
    assert "no bead positions" in err(str(nob), "-o", str(tmp_path / "x.gif"))
    assert "unsupported output format '.avi'" in err(str(REF), "-o", str(tmp_path / "x.avi"))
    assert "no bead sample in [900, 1000]" in err(str(REF), "--t-start", "900", "--t-end", "1000",
                                                  "-o", str(tmp_path / "x.gif"))
    assert "a still is written as .png" in err(str(REF), "--still", "1", "-o", str(tmp_path / "x.gif"))
    assert not math.isnan(A.load(REF, every=400).t[-1])
