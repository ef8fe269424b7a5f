"""Issue 9 hardening: bad input refused with one line, output places checked before any run,
recordings never mixed or lost, hostile recordings, strangers on the lock-step topics."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tether_cli.main import main as tether

ROOT = Path(__file__).resolve().parents[1]


def one_line_error(capsys, argv):
    rc = tether(argv)
    err = capsys.readouterr().err.strip()
    return rc, err


# ---------------------------------------------------------------- --set, --t-end, --step
@pytest.mark.parametrize("item,words", [
    ("slack=maybe", ["slack", "maybe"]),
    ("deployer=spring", ["deployer", "spring"]),
    ("M_P=nan", ["M_P", "nan"]),
    ("M_P=inf", ["M_P", "inf"]),
])
def test_set_refused_by_kind(capsys, tmp_path, item, words):
    rc, err = one_line_error(capsys, ["simulate", "backswing", "--t-end", "0.05", "--set", item, "--no-progress"])
    assert rc != 0
    assert len(err.splitlines()) == 1, err
    assert all(w in err for w in words), err


def test_set_parsed_by_kind():
    from cosim.config import parse_overrides

    assert parse_overrides(["slack=false", "deployer=brake", "M_P=200", "slack=1"]) == \
        {"slack": True, "deployer": "brake", "M_P": 200.0}
    assert parse_overrides(["slack=0"]) == {"slack": False}
    assert parse_overrides(["epoch=2027-01-01T00:00:00Z"]) == {"epoch": "2027-01-01T00:00:00Z"}


@pytest.mark.parametrize("opt,value", [("--t-end", "nan"), ("--t-end", "inf"), ("--t-end", "1e400"),
                                       ("--t-end", "0.001"), ("--step", "inf"), ("--step", "nan"),
                                       ("--step", "1e300"), ("--t-end", "-1")])
@pytest.mark.parametrize("cmd", ["simulate", "run"])
def test_time_options_refused(capsys, cmd, opt, value):
    rc, err = one_line_error(capsys, [cmd, "backswing", opt, value, "--no-progress", "-o", os.devnull + "x"])
    assert rc != 0
    assert len(err.splitlines()) == 1, err
    assert opt in err, err


# ---------------------------------------------------------------- strangers on the lock-step
JUNK = r'''
import sys, time, rclpy
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node("stray_junk")
pub = node.create_publisher(JointState, "/tether/winch/effort_command", 10)
print("up", flush=True)
k = 0
while True:
    m = JointState()
    if k % 2:  # stamp 0, no joints (malformed for the bridge)
        pass
    else:  # a well-formed command, stamped off the sample grid
        m.header.stamp.nanosec = 1 + k
        m.name, m.position, m.velocity, m.effort = ["winch"], [0.0], [0.0], [9999.0]
    pub.publish(m)
    k += 1
    time.sleep(0.02)
'''


def _criteria(text):
    return {ln.split()[0]: ln.split()[2] for ln in text.splitlines() if ln.startswith(("J_E", "J_L"))}


@pytest.mark.usefixtures("free_domain")
def test_stray_command_publisher_is_ignored(tmp_path):
    junk = subprocess.Popen([sys.executable, "-c", JUNK], stdout=subprocess.PIPE, text=True)
    try:
        assert junk.stdout.readline().strip() == "up"
        import time
        time.sleep(1.0)  # discovered by then (localhost)
        live = tmp_path / "live.mcap"
        r = subprocess.run([sys.executable, "-m", "tether_cli.main", "run", "backswing", "--t-end", "60",
                            "--no-progress", "-o", str(live)], capture_output=True, text=True, timeout=240)
        assert r.returncode == 0, r.stderr
    finally:
        junk.kill()
        junk.wait()
    off = tmp_path / "off.mcap"
    s = subprocess.run([sys.executable, "-m", "tether_cli.main", "simulate", "backswing", "--t-end", "60",
                        "--no-progress", "-o", str(off)], capture_output=True, text=True, timeout=240)
    assert s.returncode == 0, s.stderr
    from msgs_conv import topics as T
    from msgs_conv.reader import read_recording

    ra, rb = read_recording(live), read_recording(off)
    for topic in (T.EFFORT_COMMAND, T.PLANT_OUTPUTS):  # every command and criterion, bit for bit
        ma, mb = ra.messages(topic), rb.messages(topic)
        assert len(ma) == len(mb) == (6000 if topic == T.EFFORT_COMMAND else 6001)
        assert [bytes(d) for _, d in ma] == [bytes(d) for _, d in mb], topic
    assert "ignored" in r.stderr  # the junk was counted


@pytest.mark.usefixtures("free_domain")
def test_kill9_of_tether_run_leaves_no_child_and_no_temp_folder(tmp_path):
    import tempfile
    import time

    from proc_helpers import PPID, pids_where

    before = set(Path(tempfile.gettempdir()).glob("tether_run_*"))
    p = subprocess.Popen([sys.executable, "-m", "tether_cli.main", "run", "backswing", "--t-end", "400",
                          "--no-progress", "-o", str(tmp_path / "k.mcap")], stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and "matched" not in (line := p.stderr.readline()):
            assert line, "tether run ended before the controller matched"
        children = pids_where(PPID, p.pid, zombies=False)
        assert len(children) == 2, children
    finally:
        p.kill()
        p.wait()
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and any(os.path.exists(f"/proc/{c}") and
                                              open(f"/proc/{c}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"
                                              for c in children):
        time.sleep(0.2)
    alive = [c for c in children if os.path.exists(f"/proc/{c}")
             and open(f"/proc/{c}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"]
    assert alive == []
    left = set(Path(tempfile.gettempdir()).glob("tether_run_*")) - before
    assert left == set()
    # the bridge finished its recording on the way out
    from msgs_conv.reader import read_recording
    assert read_recording(tmp_path / "k.mcap").metadata_value("status") == "interrupted"


def test_run_prints_its_free_domain_and_takes_domain_option(tmp_path):
    from cosim.live import free_domain_id

    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    cmd = [sys.executable, "-m", "tether_cli.main", "run", "backswing", "--t-end", "0.05", "--no-progress",
           "--no-record"]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    import re
    m = re.search(r"ROS_DOMAIN_ID=(\d+) ros2 node list", r.stderr)
    assert m, r.stderr
    assert f"matched on ROS_DOMAIN_ID={m.group(1)} " in r.stderr
    d = free_domain_id()
    r = subprocess.run(cmd + ["--domain", str(d)], env=dict(env, ROS_DOMAIN_ID="0"), capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert f"matched on ROS_DOMAIN_ID={d} " in r.stderr and "ros2 node list" not in r.stderr


# ---------------------------------------------------------------- the ROS user's path
@pytest.mark.parametrize("name", ["controller", "bridge"])
def test_installed_ros2_run_scripts_use_the_install_interpreter(name, tmp_path):
    script = Path(sys.prefix) / "lib" / "tether_sim" / name
    assert script.is_file() and os.access(script, os.X_OK), script
    fake = tmp_path / "bin"  # a python3 first on PATH that is not the venv's
    fake.mkdir()
    (fake / "python3").write_text("#!/bin/sh\necho 'wrong python3' >&2\nexit 97\n")
    (fake / "python3").chmod(0o755)
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    env["PATH"] = f"{fake}:/usr/bin:/bin"
    r = subprocess.run([str(script), "--help"], env=env, capture_output=True, text=True, timeout=60,
                       cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "tether" in r.stdout and "usage" in r.stdout.lower()


LAW_NODE_CLIENT = r'''
import sys, time, yaml, rclpy
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
rclpy.init()
node = rclpy.create_node("law_probe")
def call(fut):
    rclpy.spin_until_future_complete(node, fut, timeout_sec=10)
    assert fut.done(), "no answer"
    return fut.result()
out = {}
for name in sys.argv[1:]:
    cl = AsyncParameterClient(node, name)
    assert cl.wait_for_services(timeout_sec=30), name
    out[name] = [call(cl.get_parameters(["law"])).values[0].string_value]
    for text in ("longitudinal", "passive", "off", "lateral", "nonlinear", "passive"):
        value = yaml.safe_load(text)  # what `ros2 param set NODE law TEXT` sends
        res = call(cl.set_parameters([Parameter("law", value=value)])).results[0]
        got = call(cl.get_parameters(["law"])).values[0].string_value
        out[name].append((text, res.successful, got))
print(repr(out))
'''


def test_every_law_value_works_unquoted_on_the_three_ros_paths(tmp_path):
    import ast

    yml = tmp_path / "p.yaml"
    yml.write_text("ctl_file:\n  ros__parameters:\n    law: passive\n    k2: 5\n")
    yml_off = tmp_path / "o.yaml"
    yml_off.write_text("ctl_off:\n  ros__parameters:\n    law: off\n")
    base = [sys.executable, "-m", "ros_nodes.controller", "--ros-args"]
    cmds = {"ctl_file": base + ["-r", "__node:=ctl_file", "--params-file", str(yml)],
            "ctl_off": base + ["-r", "__node:=ctl_off", "--params-file", str(yml_off)],
            "ctl_p": base + ["-r", "__node:=ctl_p", "-p", "law:=passive"]}
    procs = {n: subprocess.Popen(c, stderr=subprocess.PIPE, text=True) for n, c in cmds.items()}
    try:
        r = subprocess.run([sys.executable, "-c", LAW_NODE_CLIENT, *("/" + n for n in cmds)],
                           capture_output=True, text=True, timeout=120)
        dead = {n: p.poll() for n, p in procs.items() if p.poll() is not None}
        assert not dead, (dead, {n: procs[n].stderr.read() for n in dead})
        assert r.returncode == 0, r.stderr
    finally:
        for p in procs.values():
            p.terminate()
            p.wait(10)
    out = ast.literal_eval(r.stdout.strip().splitlines()[-1])
    for name, (initial, *sets) in out.items():
        assert initial == "passive", (name, initial)
        assert sets == [("longitudinal", True, "longitudinal"), ("passive", True, "passive"),
                        ("off", True, "passive"), ("lateral", True, "lateral"),
                        ("nonlinear", True, "nonlinear"), ("passive", True, "passive")], (name, sets)


def test_passive_law_and_off_alias_offline():
    from control import laws as C

    for law in ("passive", "off"):
        c = C.WinchController(law=law, k1=1e3, k2=1e3, k3=1e3, ks=1e3)
        assert c.params()["law"] == "passive"
        assert c.update(0.0, 952.5, 0.02, 0.3, 0.01, 0.05, -0.02) == 0.0


# ---------------------------------------------------------------- output places, checked first
@pytest.fixture(scope="module")
def ro_dir(tmp_path_factory):
    """A read-only folder (a read-only tmpfs when we may mount; else a path under a file)."""
    d = tmp_path_factory.mktemp("ro") / "ro"
    d.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(d)], capture_output=True)
    if r.returncode == 0:
        yield d
        subprocess.run(["umount", str(d)], capture_output=True)
    else:
        f = d / "file"
        f.write_text("x")
        yield f  # anything "under" a regular file cannot be created either


REC = str(ROOT / "recordings" / "backswing_initial.mcap")


@pytest.mark.parametrize("argv", [
    ["build-fmu", "-o", "{ro}/fmu"],
    ["run", "backswing", "--t-end", "1", "--no-progress", "-o", "{ro}/x.mcap"],
    ["simulate", "backswing", "--t-end", "1", "--no-progress", "-o", "{ro}/x.mcap"],
    ["analyse", REC, "--plots", "{ro}/figs"],
    ["optimise", "backswing", "--t-end", "5", "--workers", "0", "--maxiter", "1", "-q", "-o", "{ro}/opt"],
    ["sweep", "backswing", "--t-end", "5", "--workers", "0", "--k1n", "0:0:1", "--k2n", "10,20", "-o", "{ro}/sw"],
    ["entry", "--state", "6778137,0,0,0,7668.6,0", "--max-days", "0.01", "--plots", "{ro}/entry"],
    ["animate", REC, "--still", "10", "-o", "{ro}/still.png"],
    ["montecarlo", "static_release", "--t-end", "12", "--runs", "2", "--workers", "0", "--no-progress",
     "-o", "{ro}/mc"],
    ["optimise", "dynamic_release", "--target", "perigee=100", "--workers", "0", "--maxiter", "1", "-q",
     "-o", "{ro}/aim"],
], ids=lambda a: a[0] + ("-target" if "--target" in a else ""))
def test_unwritable_output_refused_before_any_run(ro_dir, argv):
    import time

    argv = [a.replace("{ro}", str(ro_dir)) for a in argv]
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "tether_cli.main", *argv], capture_output=True, text=True,
                       timeout=300, cwd=ROOT)
    wall = time.monotonic() - t0
    err = r.stderr.strip()
    assert r.returncode != 0
    assert len(err.splitlines()) == 1 and str(ro_dir) in err, err
    assert "Traceback" not in err
    assert wall < 20, wall  # refused before the work, not after it


@pytest.mark.parametrize("cmd", ["simulate", "run"])
def test_directory_as_recording_refused(tmp_path, cmd):
    for extra in ([], ["--overwrite"]):
        r = subprocess.run([sys.executable, "-m", "tether_cli.main", cmd, "backswing", "--t-end", "0.1",
                            "--no-progress", "-o", str(tmp_path), *extra], capture_output=True, text=True,
                           timeout=120)
        assert r.returncode != 0 and "folder" in r.stderr and "Traceback" not in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr


# ---------------------------------------------------------------- one path, one run
def _sim(out, *extra, t_end="60"):
    return [sys.executable, "-m", "tether_cli.main", "simulate", "backswing", "--t-end", t_end, "--no-progress",
            "-o", str(out), *extra]


def _wait_for(path, proc, timeout=120):
    import time

    deadline = time.monotonic() + timeout
    while not Path(path).exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.05)


def test_two_runs_on_one_path_one_is_refused(tmp_path):
    from msgs_conv.reader import read_recording

    out = tmp_path / "same.mcap"
    a = subprocess.Popen(_sim(out, t_end="200"), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        import signal
        _wait_for(str(out) + ".partial", a)
        a.send_signal(signal.SIGSTOP)  # A is mid-run while B tries
        for extra in ([], ["--overwrite"]):
            b = subprocess.run(_sim(out, *extra, t_end="1"), capture_output=True, text=True, timeout=120)
            assert b.returncode != 0
            assert len(b.stderr.strip().splitlines()) == 1 and "another run" in b.stderr, b.stderr
        assert not out.exists()  # the running one writes only its .partial
        a.send_signal(signal.SIGCONT)
        ra, ea = a.communicate(timeout=300)
        assert a.returncode == 0, ea
    finally:
        a.kill()
    rec = read_recording(out)
    assert rec.complete and rec.metadata["status"] == "ok" and rec.metadata["steps_done"] == "20000"
    assert not Path(str(out) + ".partial").exists()


def test_overwrite_killed_midway_keeps_the_old_recording(tmp_path):
    import signal

    from msgs_conv.reader import read_recording

    out = tmp_path / "r.mcap"
    assert subprocess.run(_sim(out, t_end="2"), capture_output=True, timeout=120).returncode == 0
    old = out.read_bytes()
    b = subprocess.Popen(_sim(out, "--overwrite", t_end="400"), stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    try:
        part = Path(str(out) + ".partial")
        _wait_for(part, b)
        import time
        deadline = time.monotonic() + 60
        while part.stat().st_size < 600_000 and time.monotonic() < deadline:  # a chunk or more written
            time.sleep(0.05)
        b.send_signal(signal.SIGKILL)
        b.wait(30)
    finally:
        b.kill()
    assert out.read_bytes() == old  # never a mix of two runs
    rec = read_recording(part)  # the dead run's partial recording, where the docs say
    assert not rec.complete and rec.message_count > 0
    # the next run to this path is told about the partial one
    r = subprocess.run(_sim(tmp_path / "r.mcap", t_end="1"), capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and "exists" in r.stderr


def test_disk_full_midrun_one_line_and_a_readable_recording(tmp_path):
    from msgs_conv.reader import read_recording

    d = tmp_path / "small"
    d.mkdir()
    m = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=300k", "tmpfs", str(d)], capture_output=True)
    assert m.returncode == 0, m.stderr  # root in this sandbox (see docs: ENOSPC test)
    try:
        out = d / "full.mcap"
        r = subprocess.run(_sim(out, t_end="120"), capture_output=True, text=True, timeout=300)
        assert r.returncode == 1, r.stderr
        err = r.stderr.strip()
        assert len(err.splitlines()) == 1 and "No space left" in err and "Traceback" not in err, err
        rec = read_recording(out)
        assert not rec.complete and rec.message_count > 0
        assert rec.metadata["scenario"] == "backswing"
    finally:
        subprocess.run(["umount", str(d)], capture_output=True)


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
    import resource
    import time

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


BRIDGE_PROBE = r'''
import sys, time, rclpy
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile, DurabilityPolicy, ReliabilityPolicy
from rcl_interfaces.msg import Log
rclpy.init()
node = rclpy.create_node("bridge_probe")
logs = []
node.create_subscription(Log, "/rosout", lambda m: logs.append((m.name, m.msg)),
                         QoSProfile(depth=1000, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                                    reliability=ReliabilityPolicy.RELIABLE))
def call(fut):
    rclpy.spin_until_future_complete(node, fut, timeout_sec=10)
    assert fut.done(), "no answer"
    return fut.result()
cl = AsyncParameterClient(node, "/tether_bridge")
assert cl.wait_for_services(timeout_sec=20), "no parameter services"
names = sorted(call(cl.list_parameters()).result.names)
vals = call(cl.get_parameters(["scenario", "law", "step", "k2", "use_sim_time"])).values
got = [vals[0].string_value, vals[1].string_value, vals[2].double_value, vals[3].double_value, vals[4].bool_value]
res = call(cl.set_parameters([Parameter("k2", value=1.0)])).results[0]
deadline = time.monotonic() + 10
while time.monotonic() < deadline and not any(n == "tether_bridge" for n, _ in logs):
    rclpy.spin_once(node, timeout_sec=0.1)
deadline = time.monotonic() + 10
while time.monotonic() < deadline and not {"tether_bridge", "tether_controller"} <= set(node.get_node_names()):
    rclpy.spin_once(node, timeout_sec=0.1)
nodes = node.get_node_names()
topics = [t for t, _ in node.get_topic_names_and_types()]
print(repr({"names": names, "got": got, "set_ok": res.successful, "reason": res.reason, "nodes": nodes,
            "topics": topics, "logs": [m for n, m in logs if n == "tether_bridge"]}))
'''


@pytest.mark.usefixtures("free_domain")
def test_bridge_serves_parameters_graph_and_rosout_during_the_lockstep(tmp_path):
    import ast

    run = subprocess.Popen([sys.executable, "-m", "tether_cli.main", "run", "backswing", "--t-end", "200",
                            "--k2n", "101.08", "--no-progress", "--no-record"], stderr=subprocess.PIPE, text=True)
    try:
        while "matched" not in (line := run.stderr.readline()):
            assert line, "tether run ended before the controller matched"
        r = subprocess.run([sys.executable, "-c", BRIDGE_PROBE], capture_output=True, text=True, timeout=120)
        assert run.poll() is None, "the run ended before the probe finished: the probe saw no lock-step"
        assert r.returncode == 0, r.stderr
        rest = run.communicate(timeout=300)[1]
        assert run.returncode == 0, rest
    finally:
        run.kill()
        run.wait()
    out = ast.literal_eval(r.stdout.strip().splitlines()[-1])
    assert {"scenario", "law", "step", "k1", "k2", "tau", "recording", "use_sim_time"} <= set(out["names"])
    scen, law, step, k2, sim_time = out["got"]
    assert (scen, law, step) == ("backswing", "longitudinal", 0.01) and k2 > 0
    assert out["set_ok"] is False and "read-only" in out["reason"].lower().replace("read only", "read-only")
    assert {"tether_bridge", "tether_controller"} <= set(out["nodes"]), out["nodes"]
    assert "/tether/winch/joint_states" in out["topics"] and "/tether/winch/effort_command" in out["topics"]
    assert any("matched" in m for m in out["logs"]), out["logs"]


@pytest.mark.usefixtures("free_domain")
def test_two_runs_on_one_domain_each_driven_by_its_own_controller(tmp_path):
    from msgs_conv import topics as T
    from msgs_conv.reader import read_recording

    domain = os.environ["ROS_DOMAIN_ID"]
    cases = {"a": ["--k1n", "-0.275", "--k2n", "101.08"], "b": ["--k1n", "0", "--k2n", "10"]}
    t_end = {"a": "300", "b": "20"}  # b runs while a steps (a: ~15 s of lock-step)
    base = [sys.executable, "-m", "tether_cli.main"]

    def start(n):
        return subprocess.Popen(base + ["run", "backswing", "--t-end", t_end[n], "--no-progress", "--domain", domain,
                                        "-o", str(tmp_path / f"{n}_live.mcap"), *cases[n]],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    procs, errs = {"a": start("a")}, {}
    try:
        head = ""
        while "matched" not in (line := procs["a"].stderr.readline()):
            assert line, "run a ended before its controller matched"
            head += line
        head += line
        procs["b"] = start("b")
        for n, p in procs.items():
            errs[n] = (head if n == "a" else "") + p.communicate(timeout=300)[1]
            assert p.returncode == 0, errs[n]
        assert "completed" in errs["a"]
    finally:
        for p in procs.values():
            p.kill()
            p.wait()
    for n, g in cases.items():
        off = tmp_path / f"{n}_off.mcap"
        s = subprocess.run(base + ["simulate", "backswing", "--t-end", t_end[n], "--no-progress", "-o", str(off), *g],
                           capture_output=True, text=True, timeout=300)
        assert s.returncode == 0, s.stderr
        live, ref = read_recording(tmp_path / f"{n}_live.mcap"), read_recording(off)
        assert live.complete
        for topic in (T.EFFORT_COMMAND, T.PLANT_OUTPUTS, T.JOINT_STATES):
            ma, mb = live.messages(topic), ref.messages(topic)
            assert [bytes(d) for _, d in ma] == [bytes(d) for _, d in mb], (n, topic)
    # b ran within a: b saw a's commands and said so once (a too, if b stepped while a did)
    assert errs["b"].count("without this run's token") == 1, errs["b"]
    assert all(e.count("without this run's token") <= 1 for e in errs.values()), errs
