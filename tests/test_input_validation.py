"""Bad input refused up front with one line on stderr and a documented exit code: deployment
parameter files of the wrong shape or types, unknown keys, oversized tables; Monte Carlo entry
options; animation frame options; sweep grids out of the controller's ranges; --scheduler
addresses that are no Dask scheduler (an HTTP server, one that never answers, a refused port)."""
import socket
import threading
import time
from pathlib import Path

import pytest
import cli_helpers
from cli_helpers import one_line

ROOT = Path(__file__).resolve().parents[1]
REC = ROOT / "recordings" / "backswing_initial.mcap"


def tether(*argv, timeout=300):
    """In a fresh interpreter (tests/cli_helpers.py)."""
    return cli_helpers.tether_process(*argv, timeout=timeout, cwd=ROOT)


def tether_here(*argv):
    """In this process (tests/cli_helpers.py): the cases refused before any work."""
    return cli_helpers.tether_here(*argv, cwd=ROOT)


# ---------------------------------------------------------------- --deploy-params
HOSTILE_PARAMS = {
    "node-list": ("tether_controller: [1, 2]\n", "tether_controller"),
    "node-string": ("tether_controller: hello\n", "tether_controller"),
    "params-list": ("tether_controller:\n  ros__parameters: [1, 2]\n", "ros__parameters"),
    "string": ("just a string\n", "mapping"),
    "list": ("[1, 2, 3]\n", "mapping"),
    "scalar-table": ("profile_t: 5\nprofile_L: 5\n", "profile_t"),
    "nested": ("profile_t: [[0, 1], [2]]\nprofile_L: [1, 2]\n", "profile_t"),
    "digits": ("profile_t: \"0123\"\nprofile_L: [1, 2, 3, 4]\n", "profile_t"),
    "quoted-number": ("L_target: \"5000\"\n", "L_target"),
    "bool": ("v_pay: true\n", "v_pay"),
    "unknown": ("tether_controller:\n  ros__parameters:\n    L_targt: 5000\n", "L_targt"),
    "controller-param": ("k1: 5\n", "k1"),
    "deployer": ("deployer: brake\n", "deployer"),
    "dict-table": ("profile_t: {a: 1}\nprofile_L: [1]\n", "profile_t"),
}


@pytest.mark.parametrize("case", sorted(HOSTILE_PARAMS))
def test_deploy_params_hostile_shapes_library(tmp_path, case):
    from cosim.config import deployment_from_yaml

    text, word = HOSTILE_PARAMS[case]
    f = tmp_path / "p.yaml"
    f.write_text(text)
    with pytest.raises(ValueError) as ei:
        deployment_from_yaml(f)
    msg = str(ei.value)
    assert word in msg and str(f) in msg and "\n" not in msg, msg


@pytest.mark.parametrize("cmd", ["simulate", "run", "optimise"])
@pytest.mark.parametrize("case", ["node-list", "scalar-table", "digits", "unknown"])
def test_deploy_params_hostile_shapes_cli(tmp_path, cmd, case):
    text, word = HOSTILE_PARAMS[case]
    f = tmp_path / "p.yaml"
    f.write_text(text)
    extra = {"simulate": ["--no-progress"], "run": ["--no-progress", "--no-record"],
             "optimise": ["--workers", "0", "--maxiter", "1", "-q", "-o", tmp_path / "opt"]}[cmd]
    r = (tether if cmd == "run" else tether_here)(cmd, "deployment", "--t-end", "2", "--deploy-params", f, *extra)
    assert r.returncode == 2 if cmd != "run" else r.returncode != 0
    assert word in one_line(r)
    assert not (tmp_path / "opt").exists() or not any((tmp_path / "opt").iterdir())


def test_deploy_params_good_file_still_reads():
    from cosim.config import deployment_from_yaml

    d = deployment_from_yaml(ROOT / "config" / "deployment_profile.yaml")
    assert len(d["profile_t"]) == len(d["profile_L"]) == 12 and d["L_target"] == 20000.0


def test_profile_size_bounded_with_the_reason(tmp_path):
    """A 10^6-point table (a 75 s, 1.7 GB simulate of 2 s, then a controller that missed its
    discovery time-out) is refused at once, saying the bound and why; so is a file beyond the
    parameter-file size bound, before YAML parses it."""
    from cosim.config import MAX_PROFILE_POINTS

    n = MAX_PROFILE_POINTS + 1
    f = tmp_path / "big.yaml"
    f.write_text("profile_t: [" + ", ".join(f"{i}.0" for i in range(n)) + "]\n"
                 "profile_L: [" + ", ".join(f"{500 + i}.0" for i in range(n)) + "]\n")
    for cmd, extra in (("simulate", ["--no-progress"]), ("run", ["--no-progress", "--no-record"])):
        r = (tether if cmd == "run" else tether_here)(cmd, "deployment", "--t-end", "2", "--deploy-params", f,
                                                      *extra)
        assert r.returncode != 0
        err = one_line(r)
        assert str(MAX_PROFILE_POINTS) in err and "points" in err and "discover" not in err, err
    huge = tmp_path / "huge.yaml"
    huge.write_text("profile_t: [" + "0.0, " * 400_000 + "1.0]\n")
    r = tether_here("simulate", "deployment", "--t-end", "2", "--deploy-params", huge, "--no-progress")
    assert r.returncode == 2 and "KiB" in one_line(r)


def test_profile_at_the_bound_flies(tmp_path):
    from cosim.config import MAX_PROFILE_POINTS

    n = MAX_PROFILE_POINTS
    f = tmp_path / "ok.yaml"
    f.write_text("profile_t: [" + ", ".join(f"{0.5 * i}" for i in range(n)) + "]\n"
                 "profile_L: [" + ", ".join(f"{500 + 0.1 * i}" for i in range(n)) + "]\n")
    r = tether("simulate", "deployment", "--t-end", "2", "--deploy-params", f, "--no-progress", timeout=120)
    assert r.returncode == 0, r.stderr


# ---------------------------------------------------------------- montecarlo entry options
@pytest.mark.parametrize("opt,value,word", [
    ("--atmosphere", "bogus", "--atmosphere"), ("--beta", "0", "--beta"), ("--beta", "nan", "--beta"),
    ("--max-days", "-1", "--max-days"), ("--max-days", "inf", "--max-days"),
])
def test_montecarlo_entry_options_validated_up_front(tmp_path, opt, value, word):
    out = tmp_path / "mc"
    r = tether_here("montecarlo", "static_release", "--t-end", "12", "--runs", "2", "--workers", "0",
                    "--no-progress", opt, value, "-o", out)
    assert r.returncode == 2
    assert word in one_line(r)
    assert not out.exists()  # refused before the output folder and any run


def test_entry_refuses_the_same_values():
    """The same values `tether entry` refuses (the reference for montecarlo's checks)."""
    for opt, value in (("--beta", "0"), ("--max-days", "-1"), ("--atmosphere", "bogus")):
        r = tether_here("entry", "--state", "6778137,0,0,0,7668.6,0", opt, value)
        assert r.returncode == 2  # (--atmosphere by argparse's choices: usage, then the error line)
        last = r.stderr.strip().splitlines()[-1]
        assert "Traceback" not in r.stderr and opt.strip("-").replace("-", "_")[:4] in last.replace("-", "_"), last


# ---------------------------------------------------------------- animate frame options
@pytest.mark.parametrize("extra,word", [
    (["--fps", "nan"], "--fps"), (["--fps", "inf"], "--fps"), (["--fps", "0"], "--fps"),
    (["--size", "1000x1000"], "--size"), (["--dpi", "100000"], "--dpi"), (["--dpi", "5"], "--dpi"),
    (["--size", "80x80", "--dpi", "200"], "px"), (["--size", "0.1x0.1"], "px"),
])
def test_animate_frame_options_bounded(tmp_path, extra, word):
    out = tmp_path / "a.gif"
    r = tether_here("animate", REC, "-o", out, "--no-progress", *extra)
    assert r.returncode == 2
    assert word in one_line(r)
    assert not out.exists()


def test_animate_largest_frame_draws(tmp_path):
    """The bound is not too tight: a still at the largest allowed side (8192 px) is drawn."""
    out = tmp_path / "s.png"
    r = tether("animate", REC, "-o", out, "--still", "5", "--size", "81.92x10", "--dpi", "100", timeout=300)
    assert r.returncode == 0, r.stderr
    assert "8192x1000 px" in r.stdout


# ---------------------------------------------------------------- sweep grids
def test_sweep_gains_out_of_range_refused_before_the_sweep(tmp_path):
    out = tmp_path / "sw"
    r = tether_here("sweep", "backswing", "--k1n", "0,0.1", "--k2n", "-5,2", "--t-end", "1", "--workers", "0",
                    "-o", out)
    assert r.returncode == 2
    err = one_line(r)
    assert "k2" in err and "-5" in err and "range" in err, err
    assert "runs on" not in r.stdout  # no run started
    assert not out.exists()


# ---------------------------------------------------------------- --scheduler
class _Server:
    """A local TCP server on 127.0.0.1 that accepts and then either answers like an HTTP server
    (after reading a request) or never answers; stopped by the test."""

    def __init__(self, mode: str):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.mode = mode
        self.stop = threading.Event()
        self.conns = []
        self.t = threading.Thread(target=self._serve, daemon=True)
        self.t.start()

    def _serve(self):
        while not self.stop.is_set():
            try:
                c, _ = self.sock.accept()
            except OSError:
                continue
            self.conns.append(c)
            if self.mode == "http":
                threading.Thread(target=self._http, args=(c,), daemon=True).start()

    def _http(self, c):
        c.settimeout(30)
        try:
            c.recv(65536)
            c.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\nConnection: close\r\n\r\n")
        except OSError:
            pass

    def close(self):
        self.stop.set()
        self.t.join(5)
        for c in self.conns:
            c.close()
        self.sock.close()


@pytest.mark.parametrize("mode", ["http", "silent"])
@pytest.mark.parametrize("cmd", ["montecarlo", "sweep"])
def test_scheduler_that_is_no_dask_one_line_within_the_timeout(tmp_path, mode, cmd):
    from optimisation.executor import PROBE_TIMEOUT

    srv = _Server(mode)
    try:
        argv = {"montecarlo": ["montecarlo", "static_release", "--t-end", "12", "--runs", "2", "--no-progress"],
                "sweep": ["sweep", "backswing", "--t-end", "1", "--k1n", "0,0.1", "--k2n", "10,20"]}[cmd]
        t0 = time.monotonic()
        r = tether(*argv, "--scheduler", f"tcp://127.0.0.1:{srv.port}", "-o", tmp_path / "o",
                   timeout=60 + 4 * PROBE_TIMEOUT)  # the old code hung (540 s seen): bounded here
        wall = time.monotonic() - t0
    finally:
        srv.close()
    assert r.returncode != 0
    err = one_line(r)
    assert "Dask" in err and str(srv.port) in err, err
    assert f"{PROBE_TIMEOUT:g} s" in err or mode == "http", err
    print(f"{cmd} {mode}: refused in {wall:.1f} s")


def test_scheduler_refused_port_one_line():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens there now
    from optimisation.executor import probe_scheduler

    with pytest.raises(RuntimeError, match="refused"):
        probe_scheduler(f"tcp://127.0.0.1:{port}", timeout=30)  # refused at once, whatever the timeout
    r = tether("montecarlo", "static_release", "--t-end", "12", "--runs", "2", "--no-progress",
               "--scheduler", f"127.0.0.1:{port}", "-o", "/tmp/never_written_mc", timeout=120)
    assert r.returncode == 2
    assert "refused" in one_line(r)


def test_probe_accepts_a_real_dask_scheduler():
    """The probe reads what Dask's scheduler really sends first (its handshake)."""
    import asyncio

    from distributed import Scheduler

    from optimisation.executor import probe_scheduler

    async def main():
        async with Scheduler(host="127.0.0.1", port=0, dashboard_address=None) as s:
            await asyncio.get_running_loop().run_in_executor(None, probe_scheduler, s.address, 10.0)

    asyncio.run(main())
