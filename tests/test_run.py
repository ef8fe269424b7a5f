"""`tether run`: controller and bridge as real processes over DDS, real MCAP recordings read
back by two independent readers (mcap, rosbags), faults and signals."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from msgs_conv import cdr
from proc_helpers import PPID, pids_where
from msgs_conv import topics as T

H_NS = 10_000_000  # 0.01 s
PAPER = ["--k1n", "-0.275", "--k2n", "101.08"]


#: every test here on a ROS domain no other DDS participant uses (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("free_domain")


def tether_run(*args, timeout=240):
    cmd = [sys.executable, "-m", "tether_cli.main", "run", *args, "--no-progress"]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def read_mcap(path):
    """{topic: [(log_time, publish_time, data)]}, merged tether_sim metadata (mcap reader)."""
    from mcap.reader import make_reader

    out, md = {}, {}
    with open(path, "rb") as f:
        rd = make_reader(f)
        for _, ch, msg in rd.iter_messages(log_time_order=False):
            out.setdefault(ch.topic, []).append((msg.log_time, msg.publish_time, bytes(msg.data)))
        for m in rd.iter_metadata():
            if m.name == "tether_sim":
                md.update(m.metadata)
    return out, md


def read_rosbags(path):
    """{topic: [deserialized messages]} with the rosbags library (independent reader)."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    out = {}
    with Reader(Path(path)) as r:
        for c, t, raw in r.messages():
            out.setdefault(c.topic, []).append((t, ts.deserialize_cdr(raw, c.msgtype)))
    return out


def children_of(pid):
    """PIDs whose parent is pid (from /proc)."""
    return pids_where(PPID, pid)


def alive(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
        return state != "Z"
    except OSError:
        return False


def reap(p, kids):
    """Kill what a fault test started, whatever happened: the launcher's process group, and
    any child seen alive (so no node outlives a failed assertion)."""
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
    for k in kids:
        if alive(k):
            os.kill(k, signal.SIGKILL)


def cmdline(pid):
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode()
    except OSError:
        return ""


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("run")
    recs, results = [], []
    for i in range(2):
        rec = d / f"backswing_{i}.mcap"
        res = tether_run("backswing", "--t-end", "20", *PAPER, "-o", str(rec))
        assert res.returncode == 0, res.stderr
        recs.append(rec)
        results.append(res)
    return recs, results[0]


def test_run_records_one_message_per_step(two_runs):
    (rec, _), res = two_runs
    assert "completed" in res.stderr and str(rec) in res.stderr
    msgs, md = read_mcap(rec)
    js, cmd = msgs[T.JOINT_STATES], msgs[T.EFFORT_COMMAND]
    assert len(js) == 2001 and len(cmd) == 2000  # the state at t_N has no command after it
    for topic in (T.CLOCK, T.PAYLOAD_POSE, T.PLANT_OUTPUTS):
        assert len(msgs[topic]) == 2001, topic
    assert len(msgs[T.BEADS]) == 21  # every 100 steps, t_N included
    assert cdr.decode_joint_states(js[-1][2])[0] == js[-1][0] == 2000 * H_NS
    for k, ((lt_s, pt_s, s), (lt_c, pt_c, c)) in enumerate(zip(js, cmd)):
        stamp_s = cdr.decode_joint_states(s)[0]
        stamp_c, F = cdr.decode_effort_command(c)
        assert stamp_s == stamp_c == lt_s == pt_s == lt_c == pt_c == k * H_NS
        assert np.isfinite(F)
    assert [cdr.decode_clock(m[2]) for m in msgs[T.CLOCK]] == [k * H_NS for k in range(2001)]
    # the force is not trivially zero with the paper's gains
    assert max(abs(cdr.decode_effort_command(c)[1]) for _, _, c in cmd) > 0.1
    # self-describing: scenario, gains, FMU GUID, source, outcome
    assert md["source"] == "tether run" and md["scenario"] == "backswing" and md["fmu_guid"]
    assert md["status"] == "ok" and md["steps_done"] == "2000"
    assert '"k1/c1": -0.275' in md["gains_normalised"]


def test_run_recording_readable_by_rosbags(two_runs):
    (rec, _), _ = two_runs
    msgs = read_rosbags(rec)
    js, cmd = msgs[T.JOINT_STATES], msgs[T.EFFORT_COMMAND]
    assert len(js) == 2001 and len(cmd) == 2000
    for (t_s, s), (t_c, c) in zip(js, cmd):
        assert t_s == t_c
        assert (s.header.stamp.sec, s.header.stamp.nanosec) == (c.header.stamp.sec, c.header.stamp.nanosec)
        assert list(s.name) == ["winch", "tether_pitch", "tether_roll", "spool", "chord_pitch"]
        assert list(c.name) == ["winch", "release"]
        assert len(c.effort) == 2 and c.velocity[0] == 0.0 and c.position[1] == 0.0
    l_S = np.array([m.position[0] for _, m in js])
    assert np.all(np.isfinite(l_S)) and 900 < l_S.min() < l_S.max() < 1100  # segment 0 of 20 km / 21
    assert msgs[T.PAYLOAD_POSE][0][1].header.frame_id == T.FRAME_ORBITAL


def test_two_runs_give_identical_payloads(two_runs):
    (a, b), _ = two_runs
    ma, _ = read_mcap(a)
    mb, _ = read_mcap(b)
    assert ma.keys() == mb.keys()
    assert T.ROSOUT in ma  # the bridge's log lines (they hold wall times: not compared)
    for topic in T.TOPIC_TYPES:
        assert [m[2] for m in ma[topic]] == [m[2] for m in mb[topic]], topic
        assert [m[0] for m in ma[topic]] == [m[0] for m in mb[topic]], topic


def test_live_run_equals_offline_closed_loop(two_runs, tmp_path):
    """The offline loop (tether simulate's library function) mirrors the bridge exactly."""
    from cosim import loop as closedloop
    from cosim import plants
    from cosim.config import RunConfig

    (rec, _), _ = two_runs
    live, md = read_mcap(rec)
    cfg = RunConfig.from_metadata(md)
    off_path = tmp_path / "offline.mcap"
    try:
        res = closedloop.simulate(cfg, record=off_path)
    finally:
        plants.clear_cache()  # free the FMU instance now, not at interpreter exit
    assert not res.diverged, res.message
    offline, _ = read_mcap(off_path)
    for topic in (T.JOINT_STATES, T.EFFORT_COMMAND, T.PLANT_OUTPUTS):
        assert [m[2] for m in live[topic]] == [m[2] for m in offline[topic]], topic
    names, last = cdr.decode_outputs(live[T.PLANT_OUTPUTS][-1][2])
    _, last_off = cdr.decode_outputs(offline[T.PLANT_OUTPUTS][-1][2])
    i = names.index("J_E")
    assert abs(last[i] - last_off[i]) <= 1e-9 * abs(last_off[i])


def test_paper_gains_stable_on_backswing(tmp_path):
    rec = tmp_path / "stable.mcap"
    res = tether_run("backswing", "--t-end", "120", *PAPER, "-o", str(rec), "--beads-every", "1000")
    assert res.returncode == 0, res.stderr
    msgs, _ = read_mcap(rec)
    assert len(msgs[T.JOINT_STATES]) == 12001
    st = np.array([np.r_[cdr.decode_joint_states(m[2])[1][:3], cdr.decode_joint_states(m[2])[3][:1]]
                   for m in msgs[T.JOINT_STATES]])
    l_S, T_S = st[:, 0], st[:, 3]
    F = np.array([cdr.decode_effort_command(m[2])[1] for m in msgs[T.EFFORT_COMMAND]])
    assert np.all(np.isfinite(st)) and np.all(np.isfinite(F))
    assert 900 < l_S.min() and l_S.max() < 1000  # bounded around the ~952 m equilibrium segment
    assert T_S.min() >= 0 and T_S.max() < 100  # N; the equilibrium tension is a few N
    assert np.abs(F).max() < 1000
    # the longitudinal vibration decays: l_S spread over the last 20 s < over the first 20 s
    assert np.ptp(l_S[-2000:]) < np.ptp(l_S[:2000])


def _written(rec) -> int:
    """Bytes written so far by a running recording: it grows as REC.mcap.partial (staged) and
    becomes REC.mcap when closed."""
    for p in (rec.with_name(rec.name + ".partial"), rec):
        try:
            return p.stat().st_size
        except FileNotFoundError:
            pass
    return 0


def test_controller_death_ends_run_with_error_and_finished_recording(tmp_path):
    rec = tmp_path / "killed.mcap"
    # 3000 s = 300 000 steps, so the kill always lands mid-run, however fast the machine
    cmd = [sys.executable, "-m", "tether_cli.main", "run", "backswing", "--t-end", "3000", *PAPER,
           "-o", str(rec), "--timeout", "2", "--no-progress"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    kids = []
    try:
        t0 = time.monotonic()
        ctl = None
        while time.monotonic() - t0 < 60 and ctl is None:
            kids = children_of(p.pid)
            ctl = next((k for k in kids if "ros_nodes.controller" in cmdline(k)), None)
            time.sleep(0.1)
        assert ctl is not None, "controller process not found"
        while time.monotonic() - t0 < 60 and _written(rec) <= 200_000:
            time.sleep(0.1)  # the run is under way
        os.kill(ctl, signal.SIGKILL)
        out, err = p.communicate(timeout=120)
    finally:
        reap(p, kids)
    assert p.returncode == 1, err
    assert "no effort command" in err and "stopped answering" in err and "within 2 s" in err
    msgs, md = read_mcap(rec)  # finished: readable with a summary
    n_js, n_cmd = len(msgs[T.JOINT_STATES]), len(msgs[T.EFFORT_COMMAND])
    assert 0 < n_cmd < 300000 and n_js == n_cmd + 1  # everything up to the unanswered sample
    assert md["status"] == "error" and int(md["steps_done"]) == n_cmd
    assert len(read_rosbags(rec)[T.EFFORT_COMMAND]) == n_cmd
    assert not any(alive(k) for k in kids)


def test_sigint_exits_130_without_stray_processes(tmp_path):
    rec = tmp_path / "interrupted.mcap"
    # 3000 s = 300 000 steps: far longer than the wait below even on a quiet machine
    # (~130 us per step), so the interrupt always lands mid-run
    cmd = [sys.executable, "-m", "tether_cli.main", "run", "backswing", "--t-end", "3000", *PAPER,
           "-o", str(rec)]  # with the progress bar
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    kids = []
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 60 and _written(rec) <= 100_000:
            kids = children_of(p.pid) or kids
            time.sleep(0.1)
        kids = children_of(p.pid) or kids
        assert len(kids) >= 2, kids
        assert any("tether_cli.bridge" in cmdline(k) for k in kids)
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
    finally:
        reap(p, kids)
    assert p.returncode == 130, err
    assert not [k for k in kids if alive(k)], "stray processes"
    assert "Traceback" not in err
    msgs, md = read_mcap(rec)
    assert md["status"] == "interrupted"
    n = len(msgs[T.EFFORT_COMMAND])
    assert 0 < n < 300000 and len(msgs[T.JOINT_STATES]) in (n, n + 1)


def test_missing_and_invalid_fmu_are_clear_errors(tmp_path):
    res = tether_run("backswing", "--t-end", "1", "--fmu", str(tmp_path / "nope.fmu"), "-o", str(tmp_path / "a.mcap"),
                     "--discovery-timeout", "5", timeout=60)
    assert res.returncode == 1
    assert "FMU not found" in res.stderr and "nope.fmu" in res.stderr
    bad = tmp_path / "bad.fmu"
    bad.write_text("not a zip")
    res = tether_run("backswing", "--t-end", "1", "--fmu", str(bad), "-o", str(tmp_path / "b.mcap"),
                     "--discovery-timeout", "5", timeout=60)
    assert res.returncode == 1
    assert "bad.fmu" in res.stderr and "FMU" in res.stderr
    assert "Traceback" not in res.stderr


def test_diverging_plant_is_reported_exit_3(tmp_path):
    rec = tmp_path / "div.mcap"
    res = tether_run("backswing", "--t-end", "50", "--step", "0.5", "--set", "max_step=0.5", *PAPER, "-o", str(rec))
    assert res.returncode == 3, res.stderr
    assert "diverged" in res.stderr
    msgs, md = read_mcap(rec)
    assert md["status"] == "diverged"
    n = len(msgs[T.EFFORT_COMMAND])
    assert 0 < n < 100 and len(msgs[T.JOINT_STATES]) == n
    # every recorded value is finite (a diverged step is never committed)
    for _, _, data in msgs[T.PLANT_OUTPUTS]:
        assert np.all(np.isfinite(cdr.decode_outputs(data)[1]))


def test_bad_input_loses_nothing(tmp_path):
    rec = tmp_path / "keep.mcap"
    rec.write_bytes(b"precious")
    res = tether_run("backswing", "--t-end", "1", "-o", str(rec), timeout=60)
    assert res.returncode == 1 and "exists" in res.stderr
    assert rec.read_bytes() == b"precious"
    res = tether_run("backswing", "--t-end", "1", "--set", "EA_T=-5", "-o", str(tmp_path / "x.mcap"), timeout=60)
    assert res.returncode == 1 and "EA_T" in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "x.mcap").exists()
    # a gain outside the controller's parameter range: refused before any process starts
    res = tether_run("backswing", "--t-end", "1", "--k2", "2e5", "-o", str(tmp_path / "y.mcap"), timeout=60)
    assert res.returncode == 1 and "k2" in res.stderr and "range" in res.stderr
    assert not (tmp_path / "y.mcap").exists()


def test_isolated_environment_and_free_domain(monkeypatch):
    import random
    import socket

    from cosim import live

    env = live.run_environment({"ROS_DOMAIN_ID": "42", "PATH": "/bin"})
    assert env["ROS_DOMAIN_ID"] == "42" and env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    env = live.run_environment({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"})
    assert 1 <= int(env["ROS_DOMAIN_ID"]) <= 101 and env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
    # a domain whose DDS port range is in use is never chosen
    busy = None
    for d in range(60, 101):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind(("127.0.0.1", 7400 + 250 * d + 123))
            busy = d
            break
        except OSError:
            s.close()
    assert busy is not None
    try:
        picks = {live.free_domain_id(random.Random(i)) for i in range(300)}
        assert busy not in picks and len(picks) > 10
    finally:
        s.close()


def test_controller_params_file_from_config(tmp_path):
    import yaml

    from cosim import live
    from cosim.config import RunConfig

    cfg = RunConfig(scenario="backswing", tau=0.5).with_normalised_gains(-0.275, 101.08)
    p = yaml.safe_load(live.write_controller_yaml(cfg, tmp_path / "c.yaml").read_text())
    params = p["tether_controller"]["ros__parameters"]
    assert params["k1"] == cfg.gains["k1"] and params["k2"] == cfg.gains["k2"]
    assert params["l_ref"] == cfg.reference_length() and params["tau"] == 0.5
    assert all(isinstance(params[k], float) for k in ("k1", "k2", "k3", "k4", "ks", "tau", "f_min", "f_max", "l_ref"))
