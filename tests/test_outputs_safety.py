"""Output files: nothing overwritten that should not be.

A failed replacement (disk full during --overwrite) keeps the old recording; -o never replaces a
device node, FIFO or link; figures and animations are never written through a planted symbolic
link nor over an existing file without --overwrite, and a dangling link as -o is refused before
any work; a path whose folder cannot be searched and a file name too long for its staged copy
are one line each, in every command."""
import os
import shutil
import stat
import subprocess
from pathlib import Path

import pytest
from cli_helpers import one_line, tether_process as tether, tether_here

ROOT = Path(__file__).resolve().parents[1]
REC = ROOT / "recordings" / "backswing_initial.mcap"




def _sim(out, t_end, *extra):
    return ("simulate", "backswing", "--t-end", t_end, "--no-progress", "-o", out, *extra)


@pytest.fixture()
def small_fs(tmp_path):
    """A 300 KiB tmpfs (root in this sandbox, as the disk-full test of the first round)."""
    d = tmp_path / "small"
    d.mkdir()
    m = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=300k", "tmpfs", str(d)], capture_output=True)
    assert m.returncode == 0, m.stderr
    try:
        yield d
    finally:
        subprocess.run(["umount", str(d)], capture_output=True)


# ---------------------------------------------------------------- a failed replacement
def test_disk_full_during_overwrite_keeps_the_old_recording(small_fs):
    from msgs_conv.reader import read_recording

    out = small_fs / "good.mcap"
    assert tether(*_sim(out, "1")).returncode == 0
    old = out.read_bytes()
    assert read_recording(out).complete
    r = tether(*_sim(out, "20", "--overwrite"))
    assert r.returncode == 1
    err = one_line(r)
    assert "No space left" in err and "left as it was" in err and ".partial" in err, err
    assert out.read_bytes() == old  # the complete old recording survived
    rec = read_recording(out)
    assert rec.complete and rec.metadata["status"] == "ok" and rec.metadata["steps_done"] == "100"
    part = read_recording(str(out) + ".partial")  # what fitted of the new run, where the line says
    assert not part.complete and part.message_count > 0 and part.metadata["n_steps"] == "2000"


def test_writer_publishes_only_a_complete_replacement(small_fs):
    """The library: a RecordingWriter whose write fails leaves an existing file alone even with
    overwrite=True; a complete one replaces it."""
    from msgs_conv.writer import RecordingWriteError, RecordingWriter

    out = small_fs / "lib.mcap"
    out.write_bytes(b"old")
    w = RecordingWriter(out, {"a": "b"}, staged=True, overwrite=True, compression="none")
    with pytest.raises(RecordingWriteError, match="left as it was"):
        for i in range(100000):
            w.write("/clock", os.urandom(64), i)
    w.close()  # the error was said once; closing publishes nothing over the old file
    assert out.read_bytes() == b"old"
    os.unlink(str(out) + ".partial")
    with RecordingWriter(out, {"a": "b"}, staged=True, overwrite=True) as w:
        w.write("/clock", b"\0" * 8, 1)
    assert out.read_bytes()[:8] == b"\x89MCAP0\r\n"


# ---------------------------------------------------------------- not a regular file
@pytest.mark.parametrize("kind", ["chardev", "fifo", "symlink", "dangling"])
@pytest.mark.parametrize("overwrite", [False, True])
def test_recording_onto_a_non_regular_file_is_refused(tmp_path, kind, overwrite):
    node = tmp_path / "mynull"
    victim = tmp_path / "victim.mcap"
    victim.write_bytes(b"precious")
    if kind == "chardev":
        os.mknod(node, 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    elif kind == "fifo":
        os.mkfifo(node)
    elif kind == "symlink":
        node.symlink_to(victim)
    else:
        node.symlink_to(tmp_path / "nowhere.mcap")
    before = os.lstat(node)
    r = tether_here(*_sim(node, "1", *(["--overwrite"] if overwrite else [])))
    assert r.returncode == 2
    err = one_line(r)
    assert str(node) in err, err
    if overwrite or kind != "dangling":
        assert "regular file" in err or "symbolic link" in err, err
    after = os.lstat(node)
    assert stat.S_IFMT(after.st_mode) == stat.S_IFMT(before.st_mode) and after.st_ino == before.st_ino
    assert victim.read_bytes() == b"precious"
    assert not (tmp_path / "nowhere.mcap").exists()


def test_planted_partial_link_is_never_written_through(tmp_path):
    """A link planted as REC.mcap.partial (a dead run's staged name): --overwrite must not
    truncate its target."""
    victim = tmp_path / "victim"
    victim.write_bytes(b"precious")
    out = tmp_path / "r.mcap"
    Path(str(out) + ".partial").symlink_to(victim)
    r = tether_here(*_sim(out, "1", "--overwrite"))
    assert r.returncode == 2
    assert "symbolic link" in one_line(r)
    assert victim.read_bytes() == b"precious"
    from msgs_conv.writer import RecordingWriteError, RecordingWriter

    with pytest.raises(RecordingWriteError, match="not a regular file"):  # the library too
        RecordingWriter(out, {}, staged=True, overwrite=True)
    assert victim.read_bytes() == b"precious"


# ---------------------------------------------------------------- figures and animations
@pytest.mark.parametrize("still", [True, False], ids=["still", "gif"])
def test_animate_never_writes_through_a_link_nor_over_a_file(tmp_path, still):
    ext = ".png" if still else ".gif"
    opts = ["--still", "10"] if still else ["--t-start", "0", "--t-end", "2", "--no-progress"]
    victim = tmp_path / "victim"
    victim.write_bytes(b"precious")
    link = tmp_path / f"link{ext}"
    link.symlink_to(victim)
    for extra in ([], ["--overwrite"]):
        r = tether_here("animate", REC, "-o", link, *opts, *extra, "--dpi", "20", "--size", "4x4")
        assert r.returncode == 2 and "symbolic link" in one_line(r), r.stderr
    assert victim.read_bytes() == b"precious" and link.is_symlink()
    # an existing file: only with --overwrite
    out = tmp_path / f"out{ext}"
    out.write_bytes(b"old")
    r = tether_here("animate", REC, "-o", out, *opts, "--dpi", "20", "--size", "4x4")
    assert r.returncode == 2 and "exists" in one_line(r)
    assert out.read_bytes() == b"old"
    r = tether("animate", REC, "-o", out, *opts, "--dpi", "20", "--size", "4x4", "--overwrite")
    assert r.returncode == 0, r.stderr
    assert out.read_bytes()[:4] in (b"\x89PNG", b"GIF8")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["victim", link.name, out.name])  # no temp left


def test_animate_dangling_link_refused_before_reading(tmp_path):
    """Refused up front: the recording given does not even exist, the error is about -o."""
    link = tmp_path / "x.gif"
    link.symlink_to(tmp_path / "nowhere.gif")
    r = tether_here("animate", tmp_path / "no_such.mcap", "-o", link)
    assert r.returncode == 2
    err = one_line(r)
    assert "symbolic link" in err and "no_such" not in err, err
    assert not (tmp_path / "nowhere.gif").exists()


def test_analyse_plots_never_write_through_a_link_nor_over_files(tmp_path):
    figs = tmp_path / "figs"
    figs.mkdir()
    victim = tmp_path / "victim"
    victim.write_bytes(b"precious")
    planted = figs / "backswing_initial_energy.png"
    planted.symlink_to(victim)
    for extra in ([], ["--overwrite"]):
        r = tether_here("analyse", REC, "--plots", figs, *extra)
        assert r.returncode == 2 and "symbolic link" in one_line(r), r.stderr
    assert victim.read_bytes() == b"precious"
    assert sorted(p.name for p in figs.iterdir()) == [planted.name]  # nothing drawn before the refusal
    planted.unlink()
    assert tether("analyse", REC, "--plots", figs).returncode == 0
    swing = figs / "backswing_initial_swing.png"
    first = swing.read_bytes()
    swing.write_bytes(b"mine")
    r = tether_here("analyse", REC, "--plots", figs)  # existing figures: only with --overwrite
    assert r.returncode == 2 and "exists" in one_line(r) and "--overwrite" in r.stderr
    assert swing.read_bytes() == b"mine"
    r = tether("analyse", REC, "--plots", figs, "--overwrite")
    assert r.returncode == 0, r.stderr
    assert swing.read_bytes() == first  # the same figure again, not a mix
    assert not [p for p in figs.iterdir() if p.name.startswith(".")]


def test_plot_library_replaces_a_link_never_its_target(tmp_path):
    from analysis import plots
    from msgs_conv.files import UnsafeOutputError

    victim = tmp_path / "victim"
    victim.write_bytes(b"precious")
    link = tmp_path / "e.png"
    link.symlink_to(victim)
    with pytest.raises(UnsafeOutputError, match="symbolic link"):
        plots.plot_energy(str(REC), link)
    assert victim.read_bytes() == b"precious"


# ---------------------------------------------------------------- paths
NOT_SEARCHABLE = ("setpriv", "--bounding-set", "-dac_override,-dac_read_search",
                  "--inh-caps", "-dac_override,-dac_read_search")


@pytest.fixture()
def closed_dir(tmp_path):
    d = tmp_path / "closed"
    d.mkdir()
    d.chmod(0)
    yield d
    d.chmod(0o755)


@pytest.mark.parametrize("argv", [
    ["simulate", "backswing", "--t-end", "1", "--no-progress", "-o", "{d}/x.mcap"],
    ["run", "backswing", "--t-end", "1", "--no-progress", "-o", "{d}/x.mcap"],
    ["animate", str(REC), "--still", "10", "-o", "{d}/x.png"],
    ["analyse", str(REC), "--plots", "{d}/figs"],
    ["entry", "--state", "6778137,0,0,0,7668.6,0", "--max-days", "0.01", "--plots", "{d}/entry"],
    ["sweep", "backswing", "--t-end", "1", "--workers", "0", "--k1n", "0,0.1", "--k2n", "10,20", "-o", "{d}/sw"],
    ["optimise", "backswing", "--t-end", "1", "--workers", "0", "--maxiter", "1", "-q", "-o", "{d}/opt"],
    ["montecarlo", "static_release", "--t-end", "12", "--runs", "2", "--workers", "0", "--no-progress",
     "-o", "{d}/mc"],
    ["build-fmu", "-o", "{d}/fmu"],
], ids=lambda a: a[0])
def test_unsearchable_folder_one_line(closed_dir, argv):
    """Path.exists() raises PermissionError for a path in a folder the user may not search
    (here: root without CAP_DAC_OVERRIDE, as a plain user would be)."""
    if shutil.which("setpriv") is None:
        pytest.fail("setpriv (util-linux) is needed for this test")
    argv = [a.replace("{d}", str(closed_dir)) for a in argv]
    r = tether(*argv, prefix=NOT_SEARCHABLE, timeout=120)
    assert r.returncode != 0
    err = one_line(r)
    assert "Permission denied" in err and str(closed_dir) in err, err


LONG = "r" * 246  # + ".mcap" = 251 bytes: fits the file system, its ".partial" (259) does not


@pytest.mark.parametrize("argv", [
    ["simulate", "backswing", "--t-end", "1", "--no-progress", "-o", "{d}/" + LONG + ".mcap"],
    ["run", "backswing", "--t-end", "1", "--no-progress", "-o", "{d}/" + LONG + ".mcap"],
    ["animate", str(REC), "--still", "10", "-o", "{d}/" + LONG + ".png"],
    ["animate", str(REC), "-o", "{d}/" + "a" * 256 + ".gif"],
    ["simulate", "backswing", "--t-end", "1", "--no-progress", "-o", "{d}/" + "a" * 300 + "/x.mcap"],
    ["analyse", str(REC), "--plots", "{d}/" + "f" * 256],
    ["sweep", "backswing", "--t-end", "1", "--workers", "0", "--k1n", "0,0.1", "--k2n", "10,20",
     "-o", "{d}/" + "s" * 256],
], ids=["simulate", "run", "still", "gif-256", "folder-300", "analyse-256", "sweep-256"])
def test_too_long_names_one_line(tmp_path, argv):
    argv = [a.replace("{d}", str(tmp_path)) for a in argv]
    r = (tether if argv[0] == "run" else tether_here)(*argv, timeout=120)  # run: in a real process
    assert r.returncode != 0
    err = one_line(r)
    assert "long" in err, err
    assert list(tmp_path.iterdir()) == []


def test_long_recording_name_analysed_with_figures(tmp_path):
    """A recording whose name fits the file system: its figures' names (name + _energy.png) may
    not; analyse --plots says so in one line before drawing."""
    rec = tmp_path / ("x" * 245 + ".mcap")
    shutil.copy(REC, rec)
    r = tether_here("analyse", rec, "--plots", tmp_path / "figs")
    assert r.returncode == 2
    assert "long" in one_line(r)


@pytest.mark.parametrize("kind", ["chardev", "symlink"])
def test_run_refuses_a_non_regular_recording_before_the_nodes(tmp_path, kind):
    """`tether run` (exit 1: its documented error code) refuses before it starts any node."""
    node = tmp_path / "rec.mcap"
    if kind == "chardev":
        os.mknod(node, 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    else:
        node.symlink_to(tmp_path / "elsewhere.mcap")
    r = tether("run", "backswing", "--t-end", "1", "--no-progress", "-o", node, "--overwrite", timeout=120)
    assert r.returncode == 1
    err = one_line(r)
    assert str(node) in err and "controller" not in err, err
    assert stat.S_IFMT(os.lstat(node).st_mode) == (stat.S_IFCHR if kind == "chardev" else stat.S_IFLNK)
