"""The live closed loop behind ``tether run``: controller and bridge as two ROS 2 processes.

:func:`run_live` starts ``ros_nodes.controller`` (parameters from a generated YAML file:
law, gains, ``tau``, limits and ``l_ref = RunConfig.reference_length()``) and
``tether_cli.bridge`` (the bridge node, the run as a RunConfig JSON file), each in its own process group, on an
isolated DDS domain: a free ``ROS_DOMAIN_ID`` unless the caller's environment sets one, and
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless set. It follows the bridge's ``PROGRESS``
lines (a tqdm bar over simulation time), returns the bridge's exit code, and stops both
children on every path: SIGINT/SIGTERM to the launcher are forwarded to both (then 130/143),
a second Ctrl-C kills them; a controller that exits before the run started ends the run with
exit 1. Children are killed if they do not stop within a grace period.

``namespace`` (``tether run --namespace sat1``): both nodes start with ``-r __ns:=/sat1`` (and
``-r /clock:=clock``, so the controller's ROS time follows its own rig's clock), so several rigs
run side by side on one domain: ``/sat1/tether/...``, ``/sat1/tether_controller/release``.
"""
from __future__ import annotations

import contextlib
import os
import queue
import random
import secrets
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import yaml
from tqdm import tqdm

from cosim.config import RunConfig, controller_parameters, write_config
from cosim.exitcodes import EXIT_DIVERGED, EXIT_ERROR, EXIT_OK, EXIT_SIGINT, EXIT_SIGTERM
from msgs_conv.topics import check_namespace
from msgs_conv.cdr import RUN_KEY_ENV, RUN_KEY_LEN

#: Fast DDS ports of domain d: 7400 + 250*d .. +249 (discovery and user traffic, RTPS spec)
_PB, _DG = 7400, 250
DOMAIN_RANGE = (1, 101)  # domain ids safe on Linux with the default port mapping



def _udp_ports_in_use() -> set[int]:
    ports = set()
    for name in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            with open(name) as f:
                next(f)
                for line in f:
                    local = line.split()[1]
                    ports.add(int(local.rsplit(":", 1)[1], 16))
        except (OSError, StopIteration, ValueError, IndexError):
            continue
    return ports


def free_domain_id(rng: random.Random | None = None) -> int:
    """A ROS_DOMAIN_ID in 1..101 whose DDS port range no process on this machine uses."""
    rng = rng or random.Random()
    used = _udp_ports_in_use()
    ids = list(range(DOMAIN_RANGE[0], DOMAIN_RANGE[1] + 1))
    rng.shuffle(ids)
    for d in ids:
        base = _PB + _DG * d
        if not any(base <= p < base + _DG for p in used):
            return d
    raise RuntimeError("no free ROS_DOMAIN_ID in 1..101 (every DDS port range is in use)")


def run_environment(env: dict | None = None, domain: int | None = None) -> dict:
    """The children's environment: the caller's, plus ``ROS_DOMAIN_ID`` = ``domain`` if given,
    else a free one unless already set, and localhost discovery unless already set."""
    env = dict(os.environ if env is None else env)
    if domain is not None:
        if not (0 <= int(domain) <= 232):
            raise ValueError(f"--domain must be a ROS domain id in 0..232, not {domain}")
        env["ROS_DOMAIN_ID"] = str(int(domain))
    elif not env.get("ROS_DOMAIN_ID"):
        env["ROS_DOMAIN_ID"] = str(free_domain_id())
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def write_controller_yaml(cfg: RunConfig, path, run_token: str | None = None, namespace: str = "/") -> Path:
    """A ``--params-file`` for ``tether_controller`` with the run's law, gains and l_ref
    (:func:`cosim.config.controller_parameters`, plus ``use_sim_time`` and the run token);
    in a namespace the node is named fully (``/sat1/tether_controller``), as rcl matches it."""
    path = Path(path)
    params = dict(controller_parameters(cfg), use_sim_time=True)
    if run_token:
        params["run_token"] = run_token
    key = "tether_controller" if namespace == "/" else f"{namespace}/tether_controller"
    path.write_text(yaml.safe_dump({key: {"ros__parameters": params}}, sort_keys=False))
    return path


def namespace_args(namespace: str) -> list[str]:
    """The ROS arguments that put a node into ``namespace`` (none at the root)."""
    if namespace == "/":
        return []
    return ["-r", f"__ns:={namespace}", "-r", "/clock:=clock"]


class _StartupFiles:
    """Files for the children: memfd files (``path(name)`` = ``/proc/self/fd/N``, the same N in a
    child given ``pass_fds=fds_of(path)``), or, without memfd, files in a temporary folder."""

    def __init__(self, stack: contextlib.ExitStack):
        self.fds: dict[str, int] = {}
        self.folder = None
        self._stack = stack
        self._memfd = hasattr(os, "memfd_create") and Path("/proc/self/fd").is_dir()
        stack.callback(self.close)

    def path(self, name: str) -> str:
        if self._memfd:
            try:
                fd = os.memfd_create(name)
            except OSError:
                self._memfd = False
            else:
                path = f"/proc/self/fd/{fd}"
                self.fds[path] = fd
                return path
        if self.folder is None:
            self.folder = self._stack.enter_context(
                tempfile.TemporaryDirectory(prefix="tether_run_", ignore_cleanup_errors=True))
        return str(Path(self.folder) / name)

    def fds_of(self, path) -> tuple[int, ...]:
        fd = self.fds.get(str(path))
        return () if fd is None else (fd,)

    def close(self) -> None:
        for fd in self.fds.values():
            try:
                os.close(fd)
            except OSError:
                pass
        self.fds = {p: -1 for p in self.fds}


@dataclass
class LiveResult:
    rc: int
    steps: int  # steps reported done by the bridge
    n_steps: int
    wall: float  # s, wall time of the whole run (start-up included)
    output: str | None
    message: str

    def summary_line(self, step: float) -> str:
        """The line ``tether run`` prints on stderr at the end (``step``: the run's step [s])."""
        h = step
        return (f"tether run: {self.message}: {self.steps}/{self.n_steps} steps of {h:g} s "
                f"({self.steps * h:g} s simulated) in {self.wall:.1f} s wall"
                + (f"; recording {self.output}" if self.output else "") + f" [exit {self.rc}]")


def die_with_parent() -> None:
    """``preexec_fn`` of the children: SIGTERM when the launcher dies, even by SIGKILL
    (PR_SET_PDEATHSIG; the bridge then finishes its recording, the controller exits)."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG
        if os.getppid() == 1:  # the parent died before prctl
            os._exit(1)
    except (OSError, AttributeError):  # pragma: no cover - no prctl
        pass


def _kill_group(proc: subprocess.Popen, sig: int) -> None:
    try:
        os.killpg(proc.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass


def _stop(proc: subprocess.Popen | None, grace: float, sig: int = signal.SIGINT) -> int | None:
    """Signal proc (its process group), wait up to grace s, then SIGKILL; return its exit code."""
    if proc is None:
        return None
    if proc.poll() is None:
        _kill_group(proc, sig)
        try:
            proc.wait(grace)
        except subprocess.TimeoutExpired:
            _kill_group(proc, signal.SIGKILL)
            proc.wait()
    # stray grandchildren in the group, if any
    _kill_group(proc, signal.SIGKILL)
    return proc.returncode


def run_live(cfg: RunConfig, output: str | os.PathLike | None, *, timeout: float = 5.0,
             discovery_timeout: float = 30.0, progress: bool = True, overwrite: bool = False,
             env: dict | None = None, controller_log_level: str = "warn", grace: float = 10.0,
             domain: int | None = None, namespace: str | None = None, out=sys.stdout,
             err=sys.stderr, bridge_args: list[str] | tuple = ()) -> LiveResult:
    """Run ``cfg`` live (module docstring); ``output`` None = no recording (benchmarks).

    ``bridge_args``: further options of the bridge (the live view's ``--live``, ``--pace``...:
    :meth:`cosim.liveview.LiveOptions.argv`).

    Returns a LiveResult whose ``rc`` is the bridge's exit code (0 ok, 1 error, 3 diverged,
    130/143 interrupted). Raises ValueError for an invalid configuration before anything starts.
    """
    if not (timeout > 0 and discovery_timeout > 0):
        raise ValueError("--timeout and --discovery-timeout must be > 0 s")
    cfg.validate()
    controller_parameters(cfg)  # ValueError for parameters the controller would refuse
    namespace = check_namespace(namespace)
    n_steps = cfg.n_steps()
    h = float(cfg.step)
    chosen = domain is None and not (env if env is not None else os.environ).get("ROS_DOMAIN_ID")
    env = run_environment(env, domain)
    if output is not None:
        output = str(output)
        if Path(output).exists() and not overwrite:
            raise ValueError(f"{output} exists; choose another -o/--output or pass --overwrite")
        if not Path(output).resolve().parent.is_dir():
            raise ValueError(f"the directory of {output} does not exist")
    signals_seen: list[int] = []
    ctl = br = None
    bar = None
    t_start = time.monotonic()
    steps = 0
    message = ""
    old = {}

    def forward(signum):
        for p in (br, ctl):
            if p is not None and p.poll() is None:
                _kill_group(p, signal.SIGKILL if len(signals_seen) > 1 else signum)

    def on_signal(signum, frame):
        signals_seen.append(signum)
        forward(signum)

    if chosen:
        d = env["ROS_DOMAIN_ID"]
        print(f"tether run: on free ROS_DOMAIN_ID={d} (see the nodes: ROS_DOMAIN_ID={d} ros2 node list)",
              file=err, flush=True)
    # the two start-up files (the controller's params, the run's JSON) live in memory (memfd): a child
    # reads its own as /proc/self/fd/N; nothing is on disk, so a launcher killed at any moment leaves
    # nothing behind. Without memfd (not Linux): a temporary folder that the bridge removes once the
    # controller matched and when it ends (a launcher killed before that leaves it)
    token = "r" + secrets.token_hex(4)[:7]  # pairs bridge and controller; a letter first: never a YAML number
    env[RUN_KEY_ENV] = secrets.token_hex(RUN_KEY_LEN)  # the run's secret: tags samples and answers
    with contextlib.ExitStack() as stack:
        files = _StartupFiles(stack)
        params = write_controller_yaml(cfg, files.path("controller.yaml"), token, namespace)
        config = write_config(cfg, files.path("run.json"))
        ctl_cmd = [sys.executable, "-m", "ros_nodes.controller", "--ros-args", "--params-file", str(params),
                   "--log-level", controller_log_level] + namespace_args(namespace)
        br_cmd = [sys.executable, "-m", "tether_cli.bridge", "--config", str(config), "--progress",
                  "--timeout", repr(float(timeout)), "--discovery-timeout", repr(float(discovery_timeout)),
                  "--run-token", token]
        if files.folder is not None:
            br_cmd += ["--remove-when-matched", files.folder]
        br_cmd += (["-o", output] + (["--overwrite"] if overwrite else [])) if output is not None else ["--no-record"]
        br_cmd += [str(a) for a in bridge_args]
        if namespace != "/":
            br_cmd += ["--ros-args"] + namespace_args(namespace)
        try:
            for s in (signal.SIGINT, signal.SIGTERM):
                old[s] = signal.signal(s, on_signal)
            ctl = subprocess.Popen(ctl_cmd, env=env, start_new_session=True, stdin=subprocess.DEVNULL,
                                   preexec_fn=die_with_parent, pass_fds=files.fds_of(params))
            br = subprocess.Popen(br_cmd, env=env, start_new_session=True, stdin=subprocess.DEVNULL,
                                  preexec_fn=die_with_parent, pass_fds=files.fds_of(config),
                                  stdout=subprocess.PIPE, text=True, bufsize=1)
            files.close()  # the children hold their own copies
            lines: queue.Queue = queue.Queue()

            def reader():
                for line in br.stdout:
                    lines.put(line)
                lines.put(None)

            threading.Thread(target=reader, daemon=True).start()
            if signals_seen:  # arrived while the children were starting
                forward(signals_seen[0])
            if progress:
                bar = tqdm(total=round(n_steps * h, 6), unit="s", desc=f"run {cfg.scenario}", file=err,
                           mininterval=0.3, bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s sim [{elapsed}<{remaining}]")
            ctl_dead = False
            eof = False
            while not eof:
                try:
                    line = lines.get(timeout=0.2)
                except queue.Empty:
                    line = ""
                if line is None:
                    eof = True
                elif line.startswith("PROGRESS "):
                    try:
                        steps = int(line.split()[1])
                    except (IndexError, ValueError):
                        pass
                    if bar is not None:
                        bar.n = round(steps * h, 6)
                        bar.refresh()
                elif line:
                    print(line, end="", file=out, flush=True)
                if not ctl_dead and ctl.poll() is not None and not signals_seen:
                    ctl_dead = True
                    if steps == 0 and br.poll() is None:
                        message = (f"the controller exited with code {ctl.returncode} before the run started")
                        _stop(br, grace, signal.SIGTERM)
            rc = br.wait()
            if message and rc in (EXIT_SIGTERM, -signal.SIGTERM):
                rc = EXIT_ERROR
            if not message and not signals_seen and rc == EXIT_ERROR and ctl.poll() is not None and ctl.returncode < 0:
                message = f"failed: the controller was killed by {signal.Signals(-ctl.returncode).name} during the run"
            if signals_seen:
                rc = EXIT_SIGINT if signals_seen[0] == signal.SIGINT else EXIT_SIGTERM
        finally:
            if bar is not None:
                bar.close()
            _stop(br, grace)
            _stop(ctl, grace)
            for s, hdl in old.items():
                signal.signal(s, hdl)
    if rc < 0:  # killed by a signal
        rc = 128 - rc
    if not message:
        message = {EXIT_OK: "completed", EXIT_DIVERGED: "the plant diverged", EXIT_SIGINT: "interrupted",
                   EXIT_SIGTERM: "terminated"}.get(rc, "failed (see the bridge's message above)")
    return LiveResult(rc=rc, steps=steps, n_steps=n_steps, wall=time.monotonic() - t_start,
                      output=output, message=message)
