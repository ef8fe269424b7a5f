"""``tether run`` when something dies under it: the controller killed by SIGKILL mid-run, the
disk full mid-run, the launcher killed by SIGKILL during its start-up. One error line on stderr,
no traceback, a documented exit code, a readable recording, nothing left in $TMPDIR."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from msgs_conv import topics as T
from msgs_conv.reader import read_recording
from proc_helpers import PPID, pids_where

pytestmark = pytest.mark.usefixtures("free_domain")
RUN = [sys.executable, "-m", "tether_cli.main", "run"]


def _error_lines(err: str) -> list[str]:
    return [ln for ln in err.splitlines() if "error" in ln.lower()]


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _with_env(marker: str) -> list[int]:
    """Live (not zombie) processes whose environment holds ``marker`` (our runs' children)."""
    found = []
    for d in os.listdir("/proc"):
        if d.isdigit() and int(d) != os.getpid():
            try:
                if marker.encode() in Path(f"/proc/{d}/environ").read_bytes():
                    stat = Path(f"/proc/{d}/stat").read_text().rsplit(")", 1)[1].split()
                    if stat[0] != "Z":
                        found.append(int(d))
            except OSError:
                pass
    return found


def test_controller_killed_mid_run_one_line_and_a_finished_recording(tmp_path):
    rec = tmp_path / "k.mcap"
    p = subprocess.Popen(RUN + ["backswing", "--t-end", "300", "--timeout", "2", "--no-progress", "-o", str(rec)],
                         stderr=subprocess.PIPE, text=True)
    try:
        head = ""
        while "matched" not in (line := p.stderr.readline()):
            assert line, "tether run ended before the controller matched:\n" + head
            head += line
        head += line
        ctl = [c for c in pids_where(PPID, p.pid, zombies=False) if "ros_nodes.controller" in _cmdline(c)]
        assert len(ctl) == 1, ctl
        partial = Path(str(rec) + ".partial")
        start = partial.stat().st_size
        while partial.stat().st_size <= start:  # the lock-step is writing chunks: mid-run
            assert p.poll() is None, "tether run ended before it stepped"
            time.sleep(0.05)
        os.kill(ctl[0], signal.SIGKILL)
        err = head + p.communicate(timeout=300)[1]
    finally:
        if p.poll() is None:
            p.kill()
        p.wait()
    assert p.returncode == 1, err
    assert "Traceback" not in err and "ValueError" not in err, err
    errors = _error_lines(err)
    assert len(errors) == 1 and "the controller stopped answering" in errors[0], err
    assert "killed by SIGKILL" in err.splitlines()[-1], err
    r = read_recording(rec)
    assert r.complete and r.metadata_value("status") == "error"
    assert "stopped answering" in r.metadata_value("message")
    n = len(r.messages(T.EFFORT_COMMAND))
    assert 0 < n < 30_000 and int(r.metadata_value("steps_done")) == n


def test_disk_full_during_run_one_line_and_a_readable_recording(tmp_path):
    d = tmp_path / "small"
    d.mkdir()
    m = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=300k", "tmpfs", str(d)], capture_output=True)
    assert m.returncode == 0, m.stderr  # root in this sandbox (as tests/test_harden.py's ENOSPC test)
    try:
        out = d / "full.mcap"
        r = subprocess.run(RUN + ["backswing", "--t-end", "120", "--no-progress", "-o", str(out)],
                           capture_output=True, text=True, timeout=600)
        assert r.returncode == 1, r.stderr
        assert "Traceback" not in r.stderr and "ValueError" not in r.stderr, r.stderr
        errors = _error_lines(r.stderr)
        assert len(errors) == 1 and "No space left on device" in errors[0], r.stderr
        rec = read_recording(out)
        assert not rec.complete and rec.message_count > 0
        assert rec.metadata["scenario"] == "backswing"
    finally:
        subprocess.run(["umount", str(d)], capture_output=True)


@pytest.mark.parametrize("when", ["children", "1.0"])
def test_kill9_of_run_during_start_up_leaves_nothing_in_tmpdir(tmp_path, when):
    """SIGKILL of ``tether run`` during its start-up -- as soon as its two children exist (they
    are still importing: the moment that used to leave ``$TMPDIR/tether_run_*``), or 1 s after
    its start: its $TMPDIR (one of its own) stays empty and its children end (the kernel sends
    them SIGTERM when it dies)."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = dict(os.environ, TMPDIR=str(tmp))
    p = subprocess.Popen(RUN + ["backswing", "--t-end", "400", "--no-progress", "-o", str(tmp_path / "k.mcap")],
                         stderr=subprocess.DEVNULL, env=env)
    if when == "children":
        while len(pids_where(PPID, p.pid, zombies=False)) < 2:
            assert p.poll() is None, "tether run ended during its start-up"
            time.sleep(0.01)
    else:
        time.sleep(float(when))  # the moment of the kill is what is under test
    p.kill()
    p.wait()
    deadline = time.monotonic() + 60
    while _with_env(f"TMPDIR={tmp}") and time.monotonic() < deadline:
        time.sleep(0.2)
    assert _with_env(f"TMPDIR={tmp}") == []
    assert sorted(os.listdir(tmp)) == []
