"""ROS 2 bridge node ``tether_bridge`` (console script ``tether-bridge``,
``ros2 run tether_sim bridge``): steps the plant FMU in lock-step with the controller and
records every topic to an MCAP file.

The loop (identical, message for message, to ``analysis.closedloop.simulate``): for
k = 0 .. N-1 with ``stamp = k * round(h * 1e9)`` ns and FMU time k*h:

1. read the plant's outputs at t_k;
2. publish ``/tether/winch/joint_states`` stamped t_k (first, so the controller starts at
   once), then ``/clock`` = t_k, ``/tether/payload/pose``, ``/tether/plant/outputs`` and, every
   ``beads_every`` steps, ``/tether/beads``, ``/tf`` and ``/tether/markers`` (``/tf_static`` once,
   with step 0); write them to the recording (log time = t_k). The publishers follow
   ``msgs_conv.topics.BRIDGE_TOPICS``; ``/tf`` and ``/tf_static`` are recorded only, since
   ``tf2_msgs`` has no Python wheel here;
3. wait for ``/tether/winch/effort_command`` stamped t_k (other stamps are ignored); write
   the received bytes to the recording (log time t_k). No command within ``--timeout`` s is an
   error that ends the run (exit 1); ``/clock`` is never used for the handshake;
4. hold F_act over [t_k, t_k + h]: ``plant.step(F_act, h)``; a refused step (fmi2Discard)
   ends the run as diverged (exit 3).

Before step 0 the bridge waits (``--discovery-timeout``) until a controller has matched both
lock-step topics. Exit codes: 0 done, 1 error (timeout, FMU/parameter error, missing FMU),
3 diverged, 130 SIGINT (143 SIGTERM). The recording is finished on every path.

Configuration: the run options of ``tether run`` (scenario, ``--t-end``, ``--step``, gains,
``--set``...), or ``--config run.json`` holding a :class:`analysis.options.RunConfig` as JSON
(what ``tether run`` passes). Progress: ``--progress`` prints ``PROGRESS <k> <N>`` lines on
stdout (at most every 0.2 s).
"""
from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import signal
import sys
import time
from dataclasses import dataclass, fields
from pathlib import Path

from ros_nodes.signals import SignalFlag

NODE_NAME = "tether_bridge"
SOURCE = "tether run"

EXIT_OK, EXIT_ERROR, EXIT_DIVERGED, EXIT_SIGINT, EXIT_SIGTERM = 0, 1, 3, 130, 143


class BridgeError(RuntimeError):
    """A run that cannot go on (timeout, FMU error): exit 1 with this message."""


class Diverged(RuntimeError):
    """The plant refused a step: exit 3."""


class Interrupted(RuntimeError):
    def __init__(self, signum: int):
        self.signum = signum
        super().__init__(f"interrupted by {signal.Signals(signum).name}")


@dataclass
class BridgeOptions:
    output: str | None  # MCAP path; None = no recording
    timeout: float = 5.0  # s, wait for each command
    discovery_timeout: float = 30.0  # s, wait for the controller before step 0
    progress: bool = False  # PROGRESS lines on stdout
    resend: float = 1.0  # s, re-publish an unanswered sample after this long (duplicates are harmless)


@dataclass
class BridgeResult:
    steps: int
    n_steps: int
    wall: float  # s, loop wall time
    t: float  # s, simulation time reached
    message: str
    rc: int
    cpu: float = 0.0  # s, CPU time of the bridge process over the loop (DDS threads included)
    rec: float = 0.0  # s, wall time spent in the recording's write calls
    duplicates: int = 0  # extra commands for already answered samples (e.g. two controllers)


def _msg_class(type_name: str):
    pkg, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


class _RecordedOnly:
    """Stands in for the publisher of a topic whose message package has no Python wheel here
    (``tf2_msgs``: ``/tf``, ``/tf_static``): the topic is recorded, not published live."""

    def __init__(self, topic: str):
        self.topic = topic

    def publish(self, data) -> None:
        pass


def recording_metadata(cfg, plant, source: str = SOURCE) -> dict[str, str]:
    """The metadata record: the same keys as ``tether simulate`` writes
    (:func:`analysis.options.recording_metadata`)."""
    from analysis.options import recording_metadata as _recording_metadata

    return _recording_metadata(cfg, plant, source)


class _Signals(SignalFlag):
    """SIGINT/SIGTERM set a flag that the loop checks (rclpy's own handlers are off)."""

    def check(self):
        if self.signum is not None:
            raise Interrupted(self.signum)


class TetherBridge:
    """The bridge's ROS side: raw publishers of every topic, the command subscription."""

    def __init__(self, context=None):
        import rclpy
        from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
        from rclpy.executors import SingleThreadedExecutor

        from msgs_conv import topics as T
        from ros_nodes.qos import LeanSpinner, profile

        from msgs_conv import cdr

        self.T = T
        self._decode = cdr.decode_effort_command
        self.node = rclpy.create_node(NODE_NAME, context=context, start_parameter_services=False)
        self.pub_matched = 0
        self.sub_matched = 0
        self.pubs = {}
        self.recorded_only = []  # topics without a message class in this environment
        for topic in T.BRIDGE_TOPICS:  # joint states first
            kw = {}
            if topic == T.JOINT_STATES:
                kw["event_callbacks"] = PublisherEventCallbacks(matched=self._on_pub_matched)
            try:
                cls = _msg_class(T.TOPIC_TYPES[topic])
            except (ImportError, AttributeError):
                self.pubs[topic] = _RecordedOnly(topic)
                self.recorded_only.append(topic)
                continue
            self.pubs[topic] = self.node.create_publisher(cls, topic, profile(topic), **kw)
        self.sub = self.node.create_subscription(
            _msg_class(T.TOPIC_TYPES[T.EFFORT_COMMAND]), T.EFFORT_COMMAND, self._on_command,
            profile(T.EFFORT_COMMAND), raw=True,
            event_callbacks=SubscriptionEventCallbacks(matched=self._on_sub_matched))
        self.executor = SingleThreadedExecutor(context=self.node.context)
        self.executor.add_node(self.node)
        self.spinner = LeanSpinner(self.node, [self.sub])
        self.want = None  # stamp [ns] of the sample waiting for its command
        self.reply = None  # (F_act, bytes) of the command for `want`
        self.duplicates = 0
        self.bad = 0
        self.last_bad = ""
        self.result_steps = 0  # steps completed (for messages on every exit path)

    # ---- callbacks
    def _on_pub_matched(self, info) -> None:
        self.pub_matched = info.current_count

    def _on_sub_matched(self, info) -> None:
        self.sub_matched = info.current_count

    def _on_command(self, data: bytes) -> None:
        try:
            stamp, F = self._decode(data)
        except ValueError as e:
            self.bad += 1
            self.last_bad = str(e)
            return
        if stamp == self.want and self.reply is None:
            self.reply = (F, data)
        else:
            self.duplicates += 1  # a stale or repeated answer: ignored

    # ---- waiting
    def spin(self, timeout: float) -> None:
        """Wait up to timeout s for commands (lean wait set on the command subscription only)."""
        self.spinner.spin_once(timeout)

    def wait_for_controller(self, timeout: float, signals: _Signals) -> float:
        """Block until a controller has matched both lock-step topics; return the wait [s]."""
        t0 = time.monotonic()
        while not (self.pub_matched > 0 and self.sub_matched > 0):
            signals.check()
            waited = time.monotonic() - t0
            if waited > timeout:
                domain = os.environ.get("ROS_DOMAIN_ID", "0")
                raise BridgeError(
                    f"no controller discovered within {timeout:g} s on ROS_DOMAIN_ID={domain} "
                    f"(subscribers of {self.T.JOINT_STATES}: {self.pub_matched}, publishers of "
                    f"{self.T.EFFORT_COMMAND}: {self.sub_matched}); is tether-controller running?")
            self.executor.spin_once(timeout_sec=0.05)  # matched events are executor waitables
        settle = time.monotonic() + 0.3  # let a second controller, if any, show up too
        while time.monotonic() < settle:
            self.executor.spin_once(timeout_sec=0.05)
        if self.sub_matched > 1:
            domain = os.environ.get("ROS_DOMAIN_ID", "0")
            raise BridgeError(f"{self.sub_matched} publishers of {self.T.EFFORT_COMMAND} on ROS_DOMAIN_ID={domain}: "
                              "another controller is running there; stop it or use another domain")
        return time.monotonic() - t0

    def close(self) -> None:
        try:
            self.executor.shutdown(timeout_sec=0.0)
        finally:
            self.node.destroy_node()


def run_lockstep(bridge: TetherBridge, plant, cfg, writer, opts: BridgeOptions, signals: _Signals,
                 out=sys.stdout) -> BridgeResult:
    """The lock-step loop (module docstring). Raises BridgeError / Diverged / Interrupted;
    returns a BridgeResult when all steps are done."""
    from msgs_conv import cdr
    from msgs_conv.convert import StepEncoder

    T = bridge.T
    h = float(cfg.step)
    N = cfg.n_steps()
    enc = StepEncoder(plant.n)
    beads_every = int(cfg.beads_every)
    pub = {t: p.publish for t, p in bridge.pubs.items()}
    pub_js = pub[T.JOINT_STATES]
    write = writer.write if writer is not None else None
    spin = bridge.spin
    stamp_ns = cdr.stamp_ns
    timeout, resend = float(opts.timeout), float(opts.resend)
    last_progress = 0.0
    perf = time.perf_counter
    t_rec = 0.0  # s spent writing the recording
    t0 = time.perf_counter()
    c0 = time.process_time()
    bridge.result_steps = 0
    resends = 0
    for k in range(N):
        stamp = stamp_ns(k, h)
        outputs = plant.outputs()
        msgs = enc.step(stamp, outputs, beads=(k % beads_every == 0))
        bridge.want, bridge.reply = stamp, None
        js = None
        for topic, data in msgs:  # joint states first, the rest while the controller works
            if topic == T.JOINT_STATES:
                js = data
                pub_js(data)
                break
        if js is None:
            raise BridgeError("the step encoder produced no joint-state message")
        for topic, data in msgs:
            if topic != T.JOINT_STATES:
                pub[topic](data)
        if write is not None:
            tw = perf()
            for topic, data in msgs:
                write(topic, data, stamp)
            t_rec += perf() - tw
        # wait for the answer
        t_wait = time.monotonic()
        t_resend = t_wait + resend
        while bridge.reply is None:
            spin(0.1)
            if bridge.reply is not None:
                break
            signals.check()
            now = time.monotonic()
            if now - t_wait > timeout:
                bridge.result_steps = k
                extra = f"; {bridge.bad} malformed commands ({bridge.last_bad})" if bridge.bad else ""
                raise BridgeError(f"no effort command for the sample at t = {stamp * 1e-9:.6g} s (step {k}) "
                                  f"within {timeout:g} s: the controller stopped answering{extra}")
            if now > t_resend:
                pub_js(js)
                resends += 1
                t_resend = now + resend
        if bridge.duplicates > resends + 3:  # each re-sent sample may be answered twice, no more
            bridge.result_steps = k
            domain = os.environ.get("ROS_DOMAIN_ID", "0")
            raise BridgeError(f"{bridge.duplicates} extra commands by step {k}: more than one controller is "
                              f"answering on ROS_DOMAIN_ID={domain}; stop the others or use another domain")
        F, data = bridge.reply
        if write is not None:
            tw = perf()
            write(T.EFFORT_COMMAND, data, stamp)
            t_rec += perf() - tw
        if not math.isfinite(F):
            bridge.result_steps = k
            raise Diverged(f"the controller answered a non-finite force at t = {stamp * 1e-9:.6g} s")
        if not plant.step(F, h):
            bridge.result_steps = k
            raise Diverged(f"the plant diverged in the step from t = {stamp * 1e-9:.6g} s "
                           f"(fmi2Discard; F_act = {F:.6g} N)")
        bridge.result_steps = k + 1
        if opts.progress:
            now = time.perf_counter()
            if now - last_progress > 0.2:
                last_progress = now
                print(f"PROGRESS {k + 1} {N}", file=out, flush=True)
        if signals.signum is not None:
            signals.check()
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    if opts.progress:
        print(f"PROGRESS {N} {N}", file=out, flush=True)
    return BridgeResult(steps=N, n_steps=N, wall=wall, cpu=cpu, rec=t_rec, t=N * h, rc=EXIT_OK, duplicates=bridge.duplicates,
                        message=f"completed {N} steps of {h:g} s to t = {N * h:g} s")


# ---------------------------------------------------------------- config and CLI
def load_config(path: str):
    """A RunConfig from a JSON file (the ``config`` metadata format); ValueError if invalid."""
    from analysis.options import RunConfig

    try:
        d = json.loads(Path(path).read_text())
    except OSError as e:
        raise ValueError(f"cannot read config {path}: {e.strerror}") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"config {path} is not valid JSON: {e}") from None
    if not isinstance(d, dict):
        raise ValueError(f"config {path} must hold a JSON object")
    known = {f.name for f in fields(RunConfig)}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f"config {path}: unknown keys {unknown}; known: {sorted(known)}")
    try:
        cfg = RunConfig(**d)
    except TypeError as e:
        raise ValueError(f"config {path}: {e}") from None
    return cfg.validate()


def build_parser() -> argparse.ArgumentParser:
    from analysis.options import add_run_arguments
    from fmu_tether import params as P

    p = argparse.ArgumentParser(
        prog="tether-bridge",
        description="Bridge node: steps the TetherPlant FMU in lock-step with tether-controller over "
                    "ROS 2 and records every topic to an MCAP file. Give a scenario and run options, "
                    "or --config run.json (a RunConfig as JSON, what `tether run` passes). "
                    "ROS arguments go after --ros-args.",
        epilog="exit codes: 0 done, 1 error (timeout, FMU or parameter error), 3 plant diverged, "
               "130 SIGINT, 143 SIGTERM",
    )
    p.add_argument("scenario", nargs="?", choices=sorted(P.SCENARIOS), help="the paper's case (unless --config)")
    p.add_argument("--config", help="RunConfig JSON file (instead of a scenario and run options)")
    add_run_arguments(p, scenario_positional=False)
    p.add_argument("-o", "--output", help="MCAP recording to write (default <scenario>_live.mcap)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing recording")
    p.add_argument("--no-record", action="store_true", help="write no recording (benchmarks)")
    p.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for each command (default 5)")
    p.add_argument("--discovery-timeout", type=float, default=30.0,
                   help="seconds to wait for the controller before step 0 (default 30)")
    p.add_argument("--progress", action="store_true", help="print 'PROGRESS k N' lines on stdout")
    return p


def config_and_options(argv: list[str]):
    """Parse the non-ROS arguments into (RunConfig, BridgeOptions); ValueError if invalid."""
    from analysis.options import config_from_args

    parser = build_parser()
    args = parser.parse_args(argv)
    if args.config:
        if args.scenario:
            raise ValueError("give a scenario or --config, not both")
        cfg = load_config(args.config)
    else:
        if not args.scenario:
            parser.error("a scenario (or --config) is required")
        cfg = config_from_args(args)
    if not (args.timeout > 0 and args.discovery_timeout > 0):
        raise ValueError("--timeout and --discovery-timeout must be > 0 s")
    out = None if args.no_record else (args.output or f"{cfg.scenario}_live.mcap")
    if out is not None and Path(out).exists() and not args.overwrite:
        raise ValueError(f"{out} exists; choose another -o/--output or pass --overwrite")
    if out is not None and not Path(out).resolve().parent.is_dir():
        raise ValueError(f"the directory of {out} does not exist")
    return cfg, BridgeOptions(output=out, timeout=args.timeout, discovery_timeout=args.discovery_timeout,
                              progress=args.progress)


def load_plant(cfg):
    """PlantFMU for cfg (cfg.fmu or the cached build); ValueError/BridgeError with a reason."""
    from fmu_tether.host import PlantError, PlantFMU, ensure_fmu
    from fmu_tether.params import ParameterError

    if cfg.fmu:
        path = Path(cfg.fmu)
        if not path.is_file():
            raise BridgeError(f"FMU not found: {path}")
    else:
        path = Path(ensure_fmu(n=cfg.n))
    try:
        plant = PlantFMU(str(path), scenario=cfg.scenario, overrides=dict(cfg.overrides), instance_name="plant")
    except ParameterError:
        raise
    except PlantError as e:
        raise BridgeError(f"cannot load the FMU {path}: {e}") from None
    except Exception as e:  # noqa: BLE001 - e.g. not a zip file, not an FMU: one clear message
        raise BridgeError(f"cannot load the FMU {path}: {type(e).__name__}: {e}") from None
    if plant.n != cfg.n:
        n = plant.n
        plant.close()
        raise BridgeError(f"{path} was built for n = {n} beads, the run asks for n = {cfg.n}")
    return plant



def run_bridge(cfg, opts: BridgeOptions, ros_args: list[str] | None = None, out=sys.stdout,
               err=sys.stderr) -> int:
    """Load the plant, start the node, run the loop, finish the recording; return the exit code.

    The recording gets a second metadata record ``status`` (ok | diverged | error |
    interrupted), ``steps_done`` and ``message`` when it is closed.
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from fmu_tether.host import PlantError
    from msgs_conv.recording import RecordingWriteError, RecordingWriter

    signals = _Signals()
    plant = writer = bridge = None
    ctx = None
    status, message, rc = "error", "", EXIT_ERROR

    def say(msg: str) -> None:
        print(f"tether-bridge: {msg}", file=err, flush=True)

    try:
        try:
            plant = load_plant(cfg)
            if opts.output is not None:
                writer = RecordingWriter(opts.output, recording_metadata(cfg, plant))
        except (BridgeError, ValueError, RecordingWriteError) as e:
            say(f"error: {e}")
            return EXIT_ERROR
        ctx = rclpy.Context()
        rclpy.init(args=ros_args, context=ctx, signal_handler_options=SignalHandlerOptions.NO)
        bridge = TetherBridge(context=ctx)
        N = cfg.n_steps()
        try:
            waited = bridge.wait_for_controller(opts.discovery_timeout, signals)
            say(f"controller matched after {waited:.2f} s; running {N} steps of {cfg.step:g} s "
                f"({cfg.scenario}, law {cfg.law}) -> {opts.output or '(no recording)'}")
            res = run_lockstep(bridge, plant, cfg, writer, opts, signals, out=out)
            status, rc = "ok", EXIT_OK
            message = res.message + (f"; ignored {res.duplicates} repeated commands" if res.duplicates else "")
            per = 1e6 / max(res.steps, 1)
            say(message + f" in {res.wall:.2f} s wall ({res.wall * per:.0f} us/step; "
                f"bridge CPU {res.cpu * per:.0f} us/step; recording {res.rec * per:.1f} us/step)")
        except Interrupted as e:
            status, rc = "interrupted", (EXIT_SIGINT if e.signum == signal.SIGINT else EXIT_SIGTERM)
            message = f"{e} at step {bridge.result_steps} of {N}"
            say(message + "; recording finished")
        except Diverged as e:
            status, rc, message = "diverged", EXIT_DIVERGED, str(e)
            say(f"diverged: {e}; the recording holds the run up to that step")
        except (BridgeError, PlantError, RecordingWriteError, OSError) as e:
            status, rc = "error", EXIT_ERROR
            message = (f"FMU error at step {bridge.result_steps}: {e}" if isinstance(e, PlantError) else
                       f"recording failed at step {bridge.result_steps}: {e}" if isinstance(e, (RecordingWriteError, OSError))
                       else str(e))
            say(f"error: {message}; the recording holds the run up to that step")
        return rc
    finally:
        try:
            if writer is not None:
                writer.update_metadata({"status": status, "message": message,
                                        "steps_done": str(bridge.result_steps if bridge else 0)})
                writer.close()
        finally:
            if bridge is not None:
                bridge.close()
            if ctx is not None:
                rclpy.try_shutdown(context=ctx)
            if plant is not None:
                plant.close()
            signals.restore()


def main(argv: list[str] | None = None) -> int:
    from rclpy.utilities import remove_ros_args

    argv = sys.argv if argv is None else argv
    ros_argv = list(argv)
    try:
        try:
            cfg, opts = config_and_options(remove_ros_args(args=argv)[1:])
        except ValueError as e:
            print(f"tether-bridge: error: {e}", file=sys.stderr)
            return EXIT_ERROR
        return run_bridge(cfg, opts, ros_args=ros_argv)
    except KeyboardInterrupt:  # Ctrl-C while starting (before the signal handlers are in place)
        print("tether-bridge: interrupted while starting", file=sys.stderr)
        return EXIT_SIGINT


def console_main() -> None:
    """Entry point of ``tether-bridge`` / ``ros2 run tether_sim bridge``: :func:`main`, then
    :func:`fmu_tether.host.exit_process` (the bridge ran the FMU, see there)."""
    from fmu_tether.host import exit_process

    exit_process(main())


if __name__ == "__main__":
    console_main()
