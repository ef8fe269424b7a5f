"""The live view (``--live``, ``tether replay``): a real client of the Foxglove WebSocket protocol
(tests/foxglove_client.py: websockets + google.protobuf on the advertised schemas) against real
``tether simulate`` / ``tether run`` / ``tether replay`` processes on free ports, checked against
the run's MCAP recording read back by the project's reader."""
from __future__ import annotations

import json
import re
import socket
import subprocess
import sys

import numpy as np
import pytest
from foxglove_client import FoxgloveClient, live_url
from graph_helpers import assert_tf_tree

from fmu_tether import layout as L
from msgs_conv import cdr
from msgs_conv import topics as T
from msgs_conv.live import TOPIC_OUTPUTS, TOPIC_SCENE, TOPIC_TF
from msgs_conv.reader import read_recording

pytest.importorskip("foxglove")
pytest.importorskip("google.protobuf")

TOPICS = [TOPIC_SCENE, TOPIC_TF, TOPIC_OUTPUTS]
FRAMES = {T.FRAME_INERTIAL, T.FRAME_ORBITAL, T.FRAME_CAPSULE, T.FRAME_STATION}
CLI = [sys.executable, "-m", "tether_cli.main"]


def start(*args) -> subprocess.Popen:
    return subprocess.Popen([*CLI, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def finish(p: subprocess.Popen, timeout: float = 240) -> tuple[int, str, str]:
    try:
        out, err = p.communicate(timeout=timeout)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    return p.returncode, out, err


def commands(path) -> list[tuple[int, float, float, bool]]:
    """(stamp [ns], F_act, v_reel, release) of every recorded command."""
    rec = read_recording(path, topics=[T.EFFORT_COMMAND])
    return [cdr.decode_command(d) for _, d in rec.messages(T.EFFORT_COMMAND)]


def by_stamp(msgs, topic):
    return {m.log_time: m.data for m in msgs if m.topic == topic}


def check_sample(scene, outputs, stamp_ns, rec_series):
    """The scene's tether line and the named outputs of one sample against the recording."""
    beads, pose, outs = rec_series
    n = beads["r"].shape[1]
    ents = {e.id: e for e in scene.entities}
    assert set(ents) == {"tether", "station", "capsule"}
    tether = ents["tether"]
    assert tether.frame_id == T.FRAME_ORBITAL
    assert tether.timestamp.seconds * 10**9 + tether.timestamp.nanos == stamp_ns
    (line,) = tether.lines
    pts = np.array([(p.x, p.y, p.z) for p in line.points])
    assert pts.shape == (n + 2, 3)
    i = int(np.flatnonzero(beads["t_ns"] == stamp_ns)[0])
    r, u, w = beads["r"][i], beads["u"][i], beads["w"][i]
    assert np.array_equal(pts[0], [0.0, 0.0, 0.0])  # the station's attachment point
    assert np.array_equal(pts[1:-1], np.column_stack((u, -w, r)))  # exactly the plant's beads
    j = int(np.flatnonzero(pose["t_ns"] == stamp_ns)[0])
    assert np.array_equal(pts[-1], [pose["u_P"][j], -pose["w_P"][j], pose["r_P"][j]])
    # the named outputs of the same sample: every scalar and the bead arrays, bit for bit
    k = int(np.flatnonzero(outs["t_ns"] == stamp_ns)[0])
    assert outputs["t"] == stamp_ns * 1e-9
    for nm in L.SCALAR_NAMES:  # an output the recording predates streams as null
        assert outputs[nm] == (outs[nm][k] if nm in outs else None), nm
    assert outputs["r"] == r.tolist() and outputs["u"] == u.tolist() and outputs["w"] == w.tolist()


def check_tree(ft, scene):
    """The transforms form one tree rooted at earth_inertial holding every entity's frame."""
    parent = {}
    for tf in ft.transforms:
        assert tf.child_frame_id not in parent, f"{tf.child_frame_id} has two parents"
        parent[tf.child_frame_id] = tf.parent_frame_id
    assert_tf_tree(parent, FRAMES, T.FRAME_INERTIAL)
    assert {e.frame_id for e in scene.entities} <= FRAMES


@pytest.fixture(scope="module")
def watched_run(tmp_path_factory):
    """One ``tether simulate --live`` run watched by two clients (the second one joins while the
    run is paused and leaves while it runs), and the same run without ``--live``."""
    d = tmp_path_factory.mktemp("live")
    a, b = d / "live.mcap", d / "plain.mcap"
    common = ["simulate", "backswing", "--t-end", "6", "--beads-every", "1", "--no-progress"]
    p = start(*common, "-o", str(a), "--live", "127.0.0.1:0", "--start-paused", "--pace", "3")
    lines = []
    try:
        url = live_url(p, lines=lines)
        c1 = FoxgloveClient(url)
        c1.wait_advertised(TOPICS, ["release", "pause", "resume"])
        c1.subscribe(TOPICS)
        c1.pump(lambda: {m.topic for m in c1.messages} == set(TOPICS))  # the held sample t = 0
        held0 = [m.log_time for m in c1.messages]
        r1 = c1.call("resume")
        c1.pump(lambda: any(m.log_time > 0 for m in c1.messages))
        r2 = c1.call("pause")
        c2 = FoxgloveClient(url)
        c2.wait_advertised(TOPICS)
        c2.subscribe([TOPIC_SCENE, TOPIC_OUTPUTS])
        c2.pump(lambda: len(c2.messages) >= 2)  # the held state, re-sent for late joiners
        n_held = len(c2.messages)
        r3 = c1.call("resume")
        c2.pump(lambda: len(c2.messages) > n_held + 2)  # it runs again; then c2 leaves mid-run
        c2.close()
        c1.drain()
    finally:
        rc, out, err = finish(p)
    assert rc == 0, "".join(lines) + err
    q = subprocess.run([*CLI, *common, "-o", str(b)], capture_output=True, text=True, timeout=240)
    assert q.returncode == 0, q.stderr
    return dict(a=a, b=b, c1=c1, c2=c2, held0=held0, answers=(r1, r2, r3), out=out, plain_out=q.stdout)


def test_channels_are_advertised_with_schemas(watched_run):
    c = watched_run["c1"]
    assert c.server_info["name"] == "tether-sim"
    assert {"services", "time"} <= set(c.server_info["capabilities"])
    ch = {x["topic"]: x for x in c.channels.values()}
    assert ch[TOPIC_SCENE]["schemaName"] == "foxglove.SceneUpdate" and ch[TOPIC_SCENE]["encoding"] == "protobuf"
    assert ch[TOPIC_TF]["schemaName"] == "foxglove.FrameTransforms" and ch[TOPIC_TF]["encoding"] == "protobuf"
    out = ch[TOPIC_OUTPUTS]
    assert out["encoding"] == "json" and out["schemaEncoding"] == "jsonschema"
    props = json.loads(out["schema"])["properties"]
    assert set(L.SCALAR_NAMES) | {"t", "r", "u", "w"} == set(props)
    assert "[N]" in props["T_S"]["description"]
    assert {s["type"] for s in c.services.values()} == {"std_srvs/srv/Trigger"}


def test_messages_match_the_recording_sample_by_sample(watched_run):
    """Every streamed sample: the line through n + 2 points is the plant's beads of that sample,
    the named outputs are the recorded outputs; the frames form one tree."""
    c = watched_run["c1"]
    rec = read_recording(watched_run["a"], topics=[T.BEADS, T.PAYLOAD_POSE, T.PLANT_OUTPUTS])
    series = (rec.series(T.BEADS), rec.series(T.PAYLOAD_POSE), rec.series(T.PLANT_OUTPUTS))
    scenes, outs, tfs = (by_stamp(c.messages, t) for t in (TOPIC_SCENE, TOPIC_OUTPUTS, TOPIC_TF))
    stamps = sorted(set(scenes) & set(outs) & set(tfs))
    assert len(stamps) >= 10, len(stamps)  # 2 s of paced run at 20 Hz, the held and final states
    assert stamps[0] == 0 and stamps[-1] == 6 * 10**9  # the held first and the final state
    for s in stamps:
        check_sample(scenes[s], outs[s], s, series)
        check_tree(tfs[s], scenes[s])
    # the orbital frame sits at the station's ECI position, as the recordings' /tf puts it
    for s in stamps:
        tf = {x.child_frame_id: x for x in tfs[s].transforms}[T.FRAME_ORBITAL].translation
        o = outs[s]
        assert (tf.x, tf.y, tf.z) == (o["x_S"], o["y_S"], o["z_S"])
    assert c.times and max(c.times) == 6 * 10**9  # the server's clock is the simulation clock


def test_pause_holds_the_run_and_late_clients_see_the_held_state(watched_run):
    r1, r2, r3 = watched_run["answers"]
    assert r1["success"] and r1["message"] == "resumed at the sample t = 0 s"
    m = re.fullmatch(r"paused at the sample t = (\S+) s", r2["message"])
    assert r2["success"] and m, r2
    t_held = int(round(float(m.group(1)) * 1e9))
    c2 = watched_run["c2"]
    assert c2.messages[0].log_time == t_held  # the late client's first message: the held sample
    assert r3["message"] == f"resumed at the sample t = {m.group(1)} s"
    assert max(x.log_time for x in c2.messages) > t_held  # and it saw the run go on before it left


def test_results_equal_the_run_without_live_bit_for_bit(watched_run):
    """Two clients, one leaving mid-run, pause and resume: the recording is the plain run's."""
    a = read_recording(watched_run["a"])
    b = read_recording(watched_run["b"])
    assert set(a.topics) == set(b.topics)
    for topic in b.topics:
        assert a.messages(topic) == b.messages(topic), topic
    summary = [ln for ln in watched_run["out"].splitlines() if ln.startswith(("J_E", "J_L", "F_act"))]
    plain = [ln for ln in watched_run["plain_out"].splitlines() if ln.startswith(("J_E", "J_L", "F_act"))]
    assert len(summary) == 3 and summary == plain


def test_hand_release_through_the_client_service_acts_at_the_next_sample(tmp_path):
    rec = tmp_path / "rel.mcap"
    p = start("simulate", "backswing", "--t-end", "8", "--no-progress", "-o", str(rec),
              "--live", "127.0.0.1:0", "--start-paused", "--pace", "4")
    try:
        c = FoxgloveClient(live_url(p))
        c.wait_advertised(TOPICS, ["release", "pause", "resume"])
        c.subscribe([TOPIC_OUTPUTS])
        c.call("resume")
        c.pump(lambda: any(m.log_time > 0 for m in c.messages))
        paused = c.call("pause")
        t_held = float(re.fullmatch(r"paused at the sample t = (\S+) s", paused["message"]).group(1))
        rel = c.call("release")
        assert rel["success"] and rel["message"].startswith(f"release requested: the held sample t = {t_held:.9g} s")
        c.call("resume")
        again = c.call("release")
        c.drain()
    finally:
        rc, _, err = finish(p)
    assert rc == 0, err
    assert again["message"] == f"already released (sample t = {t_held:.9g} s)"
    cmds = commands(rec)
    k = int(round(t_held * 100))
    assert cmds[k][0] == k * 10_000_000
    assert [c[3] for c in cmds] == [False] * k + [True] * (len(cmds) - k)  # from the held sample on
    outs = read_recording(rec, topics=[T.PLANT_OUTPUTS]).series(T.PLANT_OUTPUTS)
    released = outs["released"]
    assert released[k] == 0.0 and released[k + 1] == 1.0  # the plant let go in the step after t_k
    # the streamed outputs say so too
    assert any(m.data["released"] == 1.0 for m in c.messages)


def test_replay_streams_a_recording_sample_by_sample():
    path = "recordings/backswing_optimised.mcap"
    p = start("replay", path, "--live", "127.0.0.1:0", "--pace", "400", "--live-rate", "1000",
              "--start-paused")
    try:
        c = FoxgloveClient(live_url(p))
        c.wait_advertised(TOPICS, ["pause", "resume"])
        assert "release" not in c.services  # a recording has no controller
        c.subscribe(TOPICS)
        c.pump(lambda: len(c.messages) >= 3)
        c.call("resume")
        c.drain()
    finally:
        rc, _, err = finish(p)
    assert rc == 0, err
    rec = read_recording(path, topics=[T.BEADS, T.PAYLOAD_POSE, T.PLANT_OUTPUTS])
    series = (rec.series(T.BEADS), rec.series(T.PAYLOAD_POSE), rec.series(T.PLANT_OUTPUTS))
    scenes, outs, tfs = (by_stamp(c.messages, t) for t in (TOPIC_SCENE, TOPIC_OUTPUTS, TOPIC_TF))
    assert len(scenes) >= 20 and set(scenes) <= set(series[0]["t_ns"].tolist())
    assert max(scenes) == series[0]["t_ns"][-1]  # the last recorded sample is always sent
    for s in sorted(set(scenes) & set(outs) & set(tfs)):
        check_sample(scenes[s], outs[s], s, series)
        check_tree(tfs[s], scenes[s])


def test_bad_live_options_are_one_line_errors(tmp_path):
    bad = tmp_path / "not.mcap"
    bad.write_text("no recording")
    with socket.socket() as s:  # a port someone else listens on
        s.bind(("127.0.0.1", 0))
        s.listen()
        busy = s.getsockname()[1]
        cases = [
            (["simulate", "backswing", "--t-end", "1", "--pace", "0"], "--pace must be"),
            (["simulate", "backswing", "--t-end", "1", "--start-paused"], "--start-paused needs --live"),
            (["simulate", "backswing", "--t-end", "1", "--live", "127.0.0.1:70000"], "the port must be"),
            (["simulate", "backswing", "--t-end", "1", "--live", f"127.0.0.1:{busy}"], "cannot serve the live view"),
            (["replay", str(bad), "--live", "127.0.0.1:0"], "tether replay: error:"),
        ]
        for args, text in cases:
            r = subprocess.run([*CLI, *args, *(["--no-progress"] if args[0] == "simulate" else [])],
                               capture_output=True, text=True, timeout=120)
            lines = r.stderr.strip().splitlines()
            assert r.returncode == 2 and len(lines) == 1 and text in lines[0], (args, r.stderr)


@pytest.mark.usefixtures("free_domain")
def test_tether_run_live_streams_from_the_bridge_and_releases_through_the_trigger(tmp_path):
    """``tether run --live``: the bridge process serves the view; the client's release goes to the
    controller node's std_srvs/srv/Trigger and the next answered sample carries it."""
    rec = tmp_path / "run.mcap"
    p = start("run", "backswing", "--t-end", "6", "--no-progress", "-o", str(rec), "--beads-every", "1",
              "--live", "127.0.0.1:0", "--start-paused", "--pace", "3")
    try:
        c = FoxgloveClient(live_url(p, timeout=180))
        c.wait_advertised(TOPICS, ["release", "pause", "resume"])
        c.subscribe(TOPICS)
        c.pump(lambda: {m.topic for m in c.messages} == set(TOPICS), timeout=120)  # held at t = 0
        c.call("resume")
        c.pump(lambda: any(m.log_time >= 10**9 for m in c.messages))
        rel = c.call("release")  # while it runs
        c.drain()
    finally:
        rc, _, err = finish(p)
    assert rc == 0, err
    m = re.fullmatch(r"released with the sample t = (\S+) s", rel["message"])
    assert rel["success"] and m, rel
    k = int(round(float(m.group(1)) * 100))
    cmds = commands(rec)
    assert [c_[3] for c_ in cmds] == [False] * k + [True] * (len(cmds) - k)
    r = read_recording(rec, topics=[T.BEADS, T.PAYLOAD_POSE, T.PLANT_OUTPUTS])
    series = (r.series(T.BEADS), r.series(T.PAYLOAD_POSE), r.series(T.PLANT_OUTPUTS))
    scenes, outs, tfs = (by_stamp(c.messages, t) for t in (TOPIC_SCENE, TOPIC_OUTPUTS, TOPIC_TF))
    stamps = sorted(set(scenes) & set(outs) & set(tfs))
    assert len(stamps) >= 5
    for s in stamps:
        check_sample(scenes[s], outs[s], s, series)
        check_tree(tfs[s], scenes[s])


def test_shipped_live_layout_is_current_and_names_what_the_server_serves():
    from pathlib import Path

    from msgs_conv import foxglove
    from msgs_conv.live import SERVICES, outputs_schema

    shipped = json.loads((Path(__file__).resolve().parents[1] / "config" / "foxglove_live_layout.json").read_text())
    assert shipped == foxglove.live_layout(), "regenerate: python -m msgs_conv.foxglove --live"
    panels = shipped["configById"]

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(shipped["layout"])) == sorted(panels)
    assert set(panels["3D!live"]["topics"]) == {TOPIC_SCENE, TOPIC_TF}
    assert panels["3D!live"]["followTf"] == T.FRAME_ORBITAL
    props = outputs_schema()["properties"]
    paths = [s["value"] for cfg in panels.values() for s in cfg.get("paths", [])]
    assert len(paths) >= 10
    for v in paths:  # every plot reads a field by the name the JSON schema declares
        topic, _, field = v.partition(".")
        assert topic == TOPIC_OUTPUTS and field in props, v
    assert {cfg["serviceName"] for pid, cfg in panels.items() if pid.startswith("CallService!")} == set(SERVICES)


def test_headless_chromium_draws_the_tether_from_the_live_view(tmp_path):
    """The project's page docs/live_viewer.html (its own protocol client and protobuf decoder)
    in Debian's headless Chromium, connected to a paused live run: it decodes the scene's line
    exactly as google.protobuf does and draws it (the screenshot shows the tether's colour)."""
    import chromium_page

    exe = chromium_page.chromium()
    if exe is None:
        pytest.skip("chromium is not installed (apt-get install chromium): the page test did not run")
    p = start("simulate", "backswing", "--t-end", "3", "--no-progress", "--live", "127.0.0.1:0", "--start-paused")
    try:
        url = live_url(p)
        c = FoxgloveClient(url)
        c.wait_advertised(TOPICS)
        c.subscribe([TOPIC_SCENE])
        c.pump(lambda: len(c.messages) >= 1)
        info = chromium_page.view(url, tmp_path / "page.png", exe=exe)
        c.call("resume")
        c.drain()
    finally:
        rc, _, err = finish(p)
    assert rc == 0, err
    assert info["t"] == 0.0 and info["points"] == 22 and "22 points on the tether line" in info["status"]
    line = next(e for e in c.messages[0].data.entities if e.id == "tether").lines[0]
    assert info["xyz"] == [(q.x, q.y, q.z) for q in line.points]  # the page decoded the same doubles
    from PIL import Image

    img = np.asarray(Image.open(tmp_path / "page.png").convert("RGB")).astype(int)
    yellow = (abs(img[..., 0] - 255) < 30) & (abs(img[..., 1] - 217) < 30) & (img[..., 2] < 110)
    orange = (abs(img[..., 0] - 255) < 30) & (abs(img[..., 1] - 153) < 30) & (img[..., 2] < 80)
    assert yellow.sum() > 300 and orange.sum() > 20 * 20  # the line and the 20 beads are drawn


@pytest.mark.usefixtures("free_domain")
def test_tether_run_with_an_address_in_use_fails_before_the_run_and_writes_nothing(tmp_path):
    rec = tmp_path / "busy.mcap"
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        r = subprocess.run([*CLI, "run", "backswing", "--t-end", "1", "--no-progress", "-o", str(rec),
                            "--live", f"127.0.0.1:{s.getsockname()[1]}"], capture_output=True, text=True, timeout=240)
    assert r.returncode == 1, r.stderr
    assert "tether-bridge: error: cannot serve the live view on 127.0.0.1:" in r.stderr
    assert not rec.exists() and not list(tmp_path.iterdir())  # no recording, no partial one


def test_simulate_calls_the_observer_at_every_sample_and_keeps_the_results():
    """In process: the loop's hook sees every sample in order and the end; a pace-only LiveView
    (no server) and a recording observer leave the result bit-identical."""
    from cosim import loop as C
    from cosim.config import RunConfig
    from cosim.liveview import LiveView

    class Recorder:
        def __init__(self):
            self.seen, self.ended = [], None

        def bind(self, plant, transport, check):
            self.n = plant.n
            return lambda k, stamp: self.seen.append((k, stamp)) and False

        def end(self, stamp):
            self.ended = stamp

    cfg = RunConfig(scenario="backswing", t_end=0.5, step=0.01).validate()
    plain = C.simulate(cfg)
    obs = Recorder()
    watched = C.simulate(cfg, observer=obs)
    paced = C.simulate(cfg, observer=LiveView(None, pace=1000.0))
    assert obs.seen == [(k, k * 10_000_000) for k in range(50)] and obs.ended == 50 * 10_000_000
    for r in (watched, paced):
        assert (r.J_E, r.J_L, r.F_min, r.F_max, r.steps) == (plain.J_E, plain.J_L, plain.F_min, plain.F_max, 50)
