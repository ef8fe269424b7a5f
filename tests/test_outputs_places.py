"""Output places, checked before any run (unwritable folders, a directory as the recording), and
one path, one run: two runs on one recording path (one is refused), an overwrite killed midway
keeps the old recording, a full disk mid-run gives one line and a readable recording."""
import subprocess
import sys
from pathlib import Path

import pytest


ROOT = Path(__file__).resolve().parents[1]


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
