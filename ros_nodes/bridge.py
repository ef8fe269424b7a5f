"""ROS 2 bridge node ``tether_bridge`` (its command line: :mod:`tether_cli.bridge`, the console
script ``tether-bridge``, ``ros2 run tether_sim bridge``): steps the plant FMU in lock-step with the controller over
DDS and records every topic to an MCAP file.

A thin shell: the loop is :func:`cosim.loop.run_loop` (the same loop ``tether simulate``
runs), with :class:`DdsTransport` reaching the controller node. Per sample t_k
(``k * round(h*1e9)`` ns, the plant's own time) the transport publishes
``/tether/winch/joint_states`` first (so the controller starts at once), then ``/clock``,
``/tether/payload/pose``, ``/tether/plant/outputs`` and (every ``beads_every`` steps)
``/tether/beads``, ``/tf`` and ``/tether/markers`` (``/tf_static`` once, with step 0; the
publishers follow ``msgs_conv.topics.BRIDGE_TOPICS``; ``/tf``/``/tf_static`` are published
live when ``tf2_msgs`` imports -- scripts/setup.sh builds it from its .msg files -- and only
recorded otherwise, said in one warning line), and waits for ``/tether/winch/effort_command``
stamped t_k (other stamps are ignored; an unanswered sample is re-published after ``resend`` s).
All these names are relative (``msgs_conv.topics.relative``): at the root namespace they are the
names above, with ``--ros-args -r __ns:=/sat1`` they are ``/sat1/tether/...``, ``/sat1/clock``,
``/sat1/tf``; the recording keeps the root names and says ``ros_namespace``.

The recording also holds ``/rosout`` and ``/parameter_events`` as received (the rig's nodes
only, when in a namespace), logged at the simulation time of the sample in progress, and at the
end who released: ``release_by`` (``controller`` by its rule, ``service`` by hand) and
``t_release_sample`` (the sample whose answer carried the release) from the commands. The received bytes
are what the recording holds; the decoded command (F_act, v_reel, release) is what the plant
gets. No command within ``--timeout`` s is an error that ends the run (exit 1); ``/clock`` is
never used for the handshake. A refused step (fmi2Discard) ends the run as diverged (exit 3).

Before step 0 the bridge waits (``--discovery-timeout``) until a controller has matched both
lock-step topics. Exit codes: 0 done, 1 error (timeout, FMU/parameter error, missing FMU),
3 diverged, 130 SIGINT (143 SIGTERM). The recording is finished on every path.

Configuration: a :class:`cosim.config.RunConfig` and :class:`BridgeOptions`, from the command
line (:mod:`tether_cli.bridge`: the run options of ``tether run``, or ``--config run.json``, what
``tether run`` passes) or from a caller (:func:`run_bridge`). Progress: ``opts.progress`` prints
``PROGRESS <k> <N>`` lines on stdout (at most every 0.2 s).
"""
from __future__ import annotations

import importlib
import os
import shutil
import signal
import sys
import time
from dataclasses import dataclass

from cosim.exitcodes import EXIT_ERROR, EXIT_SIGINT, EXIT_SIGTERM, EXIT_USAGE, STATUS_CODES

try:
    import rclpy
    from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
    from rcl_interfaces.msg import Log, ParameterDescriptor, ParameterEvent
    from rclpy.serialization import deserialize_message
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions
except KeyboardInterrupt:  # Ctrl-C while the ROS libraries load
    raise SystemExit(EXIT_SIGINT) from None

from cosim.config import step_ns
from cosim.liveview import LiveOptions, LiveView, start_server
from cosim.loop import run_loop
from cosim.plants import load_plant
from cosim.recorder import Recorder
from cosim.transport import Transport, TransportError
from msgs_conv import cdr
from msgs_conv import topics as T
from msgs_conv.writer import RecordingWriteError
from control.laws import Command
from ros_nodes.pairing import AnswerGate, CommandTaker, hidden_from_executors, publishers_of
from ros_nodes.qos import profile, to_rclpy
from ros_nodes.spinner import LeanSpinner
from ros_nodes.signals import SignalFlag

NODE_NAME = "tether_bridge"
SOURCE = "tether run"



class BridgeError(TransportError):
    """A run that cannot go on (timeout, several controllers): exit 1 with this message."""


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
    overwrite: bool = False  # replace an existing recording
    run_token: str | None = None  # pairs the bridge with its controller (header.frame_id)
    run_key: bytes | None = None  # the run's secret (TETHER_RUN_KEY): tags samples, checks answers
    remove_when_matched: str | None = None
    live: LiveOptions | None = None  # the live view (--live, --pace), None: none
    service_every: float = 0.05  # s of wall time between servicing the node's services during the run  # a folder (tether run's temp files) removed once matched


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


class _Signals(SignalFlag):
    """SIGINT/SIGTERM set a flag that the loop checks (rclpy's own handlers are off)."""

    def check(self):
        if self.signum is not None:
            raise Interrupted(self.signum)


class TetherBridge:
    """The bridge's ROS side: raw publishers of every topic, the command subscription."""

    def __init__(self, context=None, describe: dict | None = None, token: str | None = None,
                 key: bytes | None = None):
        self.T = T
        self.token = cdr.check_run_token(token) if token else None
        if key is not None and self.token is None:
            raise ValueError("a run key needs a run token (--run-token)")
        self.key = key
        self.fatal = None  # the reason that ends the run (a foreign answer), set by _on_command
        self.strangers = 0  # commands without this run's token (another run's controller, junk)
        self.warned_stranger = False
        self._decode = cdr.decode_command_cut
        self.node = rclpy.create_node(NODE_NAME, context=context)
        # read-only parameters that describe the run (``ros2 param get /tether_bridge law``)
        for name, value in (describe or {}).items():
            self.node.declare_parameter(name, value, ParameterDescriptor(
                name=name, read_only=True, description="the run's configuration (read-only)"))
        self.pub_matched = 0
        self.sub_matched = 0
        self.pubs = {}
        self.recorded_only = []  # topics without a message class in this environment
        self.namespace = self.node.get_namespace()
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
            self.pubs[topic] = self.node.create_publisher(cls, T.relative(topic), profile(topic), **kw)
        # commands are taken only by the CommandTaker (with their publisher's GID), never by the executor
        self.sub = self.node.create_subscription(
            _msg_class(T.TOPIC_TYPES[T.EFFORT_COMMAND]), T.relative(T.EFFORT_COMMAND), self._on_command,
            profile(T.EFFORT_COMMAND), raw=True, callback_group=hidden_from_executors(),
            event_callbacks=SubscriptionEventCallbacks(matched=self._on_sub_matched))
        self.js_name = self.pubs[T.JOINT_STATES].topic_name  # resolved, for messages
        self.cmd_name = self.sub.topic_name
        # /rosout and /parameter_events, recorded as received (event_subs: drained by service())
        self.events: list[tuple[str, bytes]] = []
        self.event_subs = [self.node.create_subscription(
            cls, topic, (lambda data, topic=topic: self._on_event(topic, data)), to_rclpy(T.TOPIC_QOS[topic]),
            raw=True) for topic, cls in ((T.ROSOUT, Log), (T.PARAMETER_EVENTS, ParameterEvent))]
        self._event_spinner = LeanSpinner(self.node, self.event_subs)
        self.executor = SingleThreadedExecutor(context=self.node.context)
        self.executor.add_node(self.node)
        self.spinner = CommandTaker(self.node, self.sub, self._on_command)
        self.cmd_topic = self.sub.topic_name  # as resolved (namespace, remapping)
        self.domain = os.environ.get("ROS_DOMAIN_ID", "0")
        self._names: dict[bytes, str] = {}
        self.gate = AnswerGate(keyed=key is not None, topic=self.cmd_topic, domain=self.domain,
                               names=self._node_of)
        self.want = None  # stamp [ns] of the sample waiting for its command
        self.reply = None  # (Command, bytes) of the command for `want`
        self.duplicates = 0  # extra answers to the awaited stamp
        self.foreign = 0  # commands stamped for no awaited sample (stale, or a stranger's): ignored
        self.late = 0  # of these: answers to the sample before the awaited one (a second controller?)
        self.prev = None  # stamp [ns] of the previous sample
        self.bad = 0
        self.last_bad = ""

    # ---- callbacks
    def _on_event(self, topic: str, data: bytes) -> None:
        if self.namespace != "/" and not self._own_event(topic, data):
            return  # another rig's node on the same domain
        self.events.append((topic, data))

    def _own_event(self, topic: str, data: bytes) -> bool:
        """True if a /rosout or /parameter_events message comes from a node in this rig's namespace."""
        try:
            if topic == T.ROSOUT:  # logger names: sat1.tether_controller for /sat1/tether_controller
                return deserialize_message(data, Log).name.startswith(self.namespace[1:].replace("/", ".") + ".")
            return deserialize_message(data, ParameterEvent).node.startswith(self.namespace + "/")
        except Exception:  # not decodable: not recorded
            return False

    def spin_events(self, timeout: float) -> None:
        """Wait up to timeout s for /rosout and /parameter_events messages (kept for take_events)."""
        self._event_spinner.spin_once(timeout)

    def take_events(self) -> list[tuple[str, bytes]]:
        """The /rosout and /parameter_events messages received since the last call (taken now)."""
        self._event_spinner.spin_once(0.0)
        ev, self.events = self.events, []
        return ev

    def _on_pub_matched(self, info) -> None:
        self.pub_matched = info.current_count

    def _on_sub_matched(self, info) -> None:
        self.sub_matched = info.current_count

    def _node_of(self, gid: bytes) -> str:
        if not self._names.get(gid):
            self._names.update(publishers_of(self.node, self.cmd_topic))
        return self._names.get(gid, "")

    def _publisher_counts(self) -> int:
        """Publishers of the command topic: the larger of the graph's and the matched count."""
        return max(self.node.count_publishers(self.cmd_topic), self.sub.get_publisher_count())

    def _on_command(self, data: bytes, gid: bytes | None = None) -> None:
        """One received command (``gid``: its publisher's) -- see :mod:`ros_nodes.pairing`."""
        if self.fatal is not None:
            return  # the run ends: nothing more is used
        if self.key is None:  # without a key the bridge must be alone with its controller: every answer
            self.fatal = self.gate.publishers(self._publisher_counts(), "at an answer") or self.gate.check(gid)
            if self.fatal is not None:
                return
            own = data if self.token is None else cdr.strip_run_token(data, self.token)
        else:
            status, own = cdr.open_run_tag(data, self.token, self.key, cdr.TAG_COMMAND)
            if status == "forged":  # this run's token without its key: a node answering for the controller
                self.fatal = self.gate.forged(gid)
                return
            if status == "own":  # the first tagged answer's publisher is the controller, and only it
                self.fatal = self.gate.check(gid)
                if self.fatal is not None:
                    return
        if own is None:  # not from this run's controller: never enters the loop or the recording
            self.strangers += 1
            if not self.warned_stranger:
                self.warned_stranger = True
                self.warn(f"warning: commands without this run's token on {self.cmd_topic} "
                          f"(ROS_DOMAIN_ID={self.domain}): another controller or run is there; ignored")
            return
        data = own  # the controller's answer as it encoded it (frame_id "")
        try:
            stamp, F, v_reel, release, cut = self._decode(data)
        except ValueError as e:
            self.bad += 1
            self.last_bad = str(e)
            return
        if stamp != self.want:
            self.foreign += 1  # a stale answer or a stranger's message: ignored, whatever the rate
            if stamp == self.prev:
                self.late += 1  # a (second) answer to the previous sample
        elif self.reply is None:
            self.reply = (Command(F, v_reel, release, cut), data)
        else:
            self.duplicates += 1  # a repeated answer to the awaited sample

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
                    f"(subscribers of {self.js_name}: {self.pub_matched}, publishers of "
                    f"{self.cmd_name}: {self.sub_matched}); is tether-controller running"
                    + ("" if self.namespace == "/" else f" in namespace {self.namespace}") + "?")
            self.executor.spin_once(timeout_sec=0.05)  # matched events are executor waitables
        if self.key is None:  # alone with one controller: the graph lists exactly its publisher
            while True:
                pubs = publishers_of(self.node, self.cmd_topic)
                n = max(len(pubs), self.sub.get_publisher_count(), self.sub_matched)
                fatal = self.gate.publishers(n, "at the start")
                if fatal is not None:
                    raise BridgeError(fatal)
                if len(pubs) == 1:
                    self._names.update(pubs)
                    self.gate.pinned = next(iter(pubs))
                    break
                signals.check()
                if time.monotonic() - t0 > timeout:
                    raise BridgeError(f"the graph lists no publisher of {self.cmd_topic} within {timeout:g} s "
                                      f"on ROS_DOMAIN_ID={self.domain}, though one matched")
                self.executor.spin_once(timeout_sec=0.02)
        elif self.sub_matched > 1:  # another run or a stranger: only tagged answers are used
            self.warn(f"warning: {self.sub_matched} publishers of {self.cmd_topic} on ROS_DOMAIN_ID={self.domain}; "
                      "only this run's controller's tagged answers are used")
        return time.monotonic() - t0

    def warn(self, msg: str) -> None:
        print(f"tether-bridge: {msg}", file=sys.stderr, flush=True)
        self.node.get_logger().warning(msg)

    def service(self) -> None:
        """Serve parameter, type-description and graph requests and QoS events now (no wait)."""
        self.executor.spin_once(timeout_sec=0.0)

    def close(self) -> None:
        try:
            self.executor.shutdown(timeout_sec=0.0)
        finally:
            self.spinner.close()
            self.node.destroy_node()


class DdsTransport(Transport):
    """The controller over DDS: publish the sample's messages, wait for the answer."""

    needs_messages = True

    def __init__(self, bridge: TetherBridge, opts: BridgeOptions, signals: _Signals, recorder=None):
        self.bridge = bridge
        self.recorder = recorder  # where /rosout and /parameter_events go (None: nowhere)
        self.release_by: str | None = None  # who released: "controller" | "service" (from the commands)
        self.t_release_ns: int | None = None  # stamp of the sample whose answer carried the release
        self.signals = signals
        self.timeout, self.resend = float(opts.timeout), float(opts.resend)
        # the first answer may take as long as discovery: what matched may be another run's nodes
        self.first_timeout = max(self.timeout, float(opts.discovery_timeout))
        self.pub = {t: p.publish for t, p in bridge.pubs.items()}
        pub_js = self.pub[T.JOINT_STATES]
        token, key = bridge.token, bridge.key
        if key is not None:
            self.pub_js = lambda data: pub_js(cdr.with_run_tag(data, token, key, cdr.TAG_SAMPLE))
        else:
            self.pub_js = pub_js if token is None else (lambda data: pub_js(cdr.with_run_token(data, token)))
        self.resends = 0
        self.k = 0  # samples answered
        self.service_every = float(opts.service_every)  # s of wall time between services
        self._next_service = time.monotonic() + self.service_every

    def answer(self, stamp: int, plant, msgs):
        bridge, pub_js = self.bridge, self.pub_js
        bridge.prev, bridge.want, bridge.reply = bridge.want, stamp, None
        js = None
        for topic, data in msgs:  # joint states first, the rest while the controller works
            if topic == T.JOINT_STATES:
                js = data
                pub_js(data)
                break
        if js is None:
            raise BridgeError("the step encoder produced no joint-state message")
        pub = self.pub
        for topic, data in msgs:
            if topic != T.JOINT_STATES:
                pub[topic](data)
        t_wait = time.monotonic()
        t_resend = t_wait + self.resend
        spin = bridge.spin
        while bridge.reply is None:
            spin(0.1)
            if bridge.fatal is not None:  # a foreign answer: the run ends before it is used
                raise BridgeError(bridge.fatal)
            if bridge.reply is not None:
                break
            self.signals.check()
            now = time.monotonic()
            limit = self.timeout if self.k else self.first_timeout
            if now - t_wait > limit:
                extra = f"; {bridge.bad} malformed commands ({bridge.last_bad})" if bridge.bad else ""
                what = "the controller stopped answering" if self.k else "no controller answered"
                raise BridgeError(f"no effort command for the sample at t = {stamp * 1e-9:.6g} s (step {self.k}) "
                                  f"within {limit:g} s: {what}{extra}")
            if now > t_resend:
                pub_js(js)
                self.resends += 1
                t_resend = now + self.resend
        extra = bridge.duplicates + bridge.late
        if extra > self.resends + 3:  # each re-sent sample may be answered twice, no more
            domain = os.environ.get("ROS_DOMAIN_ID", "0")
            raise BridgeError(f"{extra} extra commands by step {self.k}: more than one controller is "
                              f"answering on ROS_DOMAIN_ID={domain}; stop the others or use another domain")
        self.k += 1
        cmd = bridge.reply[0]
        if cmd[2] and self.release_by is None:  # the first release: by the rule or by hand?
            self.release_by, self.t_release_ns = cdr.release_by(bridge.reply[1]), stamp
        if time.monotonic() >= self._next_service:
            bridge.service()  # parameters, type description, QoS events: ~20 Hz of wall time
            self.record_events(stamp)
            self._next_service = time.monotonic() + self.service_every
        if bridge.fatal is not None:
            raise BridgeError(bridge.fatal)
        return cmd

    def record_events(self, stamp: int) -> None:
        """Write the /rosout and /parameter_events messages received so far, logged at ``stamp``."""
        events = self.bridge.take_events()
        if self.recorder is not None:
            for topic, data in events:
                self.recorder.event(topic, data, stamp)

    def closing_metadata(self) -> dict:
        """The recording's closing entries of the transport: who released, at which sample."""
        if self.release_by is None:
            return {}
        return {"release_by": self.release_by, "t_release_sample": repr(self.t_release_ns * 1e-9)}

    def request_release(self) -> str | None:
        """Hand release through the controller's ``std_srvs/srv/Trigger`` (as ``ros2 service
        call``): called between samples, it waits for the answer, so the next sample's command
        carries the release."""
        from std_srvs.srv import Trigger

        bridge = self.bridge
        if getattr(bridge, "release_client", None) is None:
            bridge.release_client = bridge.node.create_client(Trigger, "tether_controller/release")  # relative: the rig's namespace
        cli = bridge.release_client
        if not cli.wait_for_service(timeout_sec=self.timeout):
            raise BridgeError(f"the controller's release service did not appear within {self.timeout:g} s")
        fut = cli.call_async(Trigger.Request())
        bridge.executor.spin_until_future_complete(fut, timeout_sec=self.timeout)
        if not fut.done() or fut.result() is None:
            raise BridgeError(f"the controller's release service did not answer within {self.timeout:g} s")
        msg = fut.result().message
        return msg if msg.startswith("already") else None

    def message(self, stamp: int, cmd) -> bytes:
        """The received bytes of the last answer: what the recording holds."""
        return self.bridge.reply[1]


# ---------------------------------------------------------------- the run
def describe(cfg, opts: BridgeOptions) -> dict:
    """The bridge's read-only parameters: the run's scenario, step, horizon, law, gains, PT1
    time constant, force limits, beads and recording path."""
    d = {"scenario": cfg.scenario, "step": float(cfg.step), "t_end": float(cfg.horizon()),
         "n_steps": int(cfg.n_steps()), "n": int(cfg.n), "law": cfg.law, "tau": float(cfg.tau),
         "f_min": float(cfg.f_min), "f_max": float(cfg.f_max), "recording": opts.output or ""}
    d.update({k: float(v) for k, v in cfg.gains.items()})
    return d


def run_bridge(cfg, opts: BridgeOptions, ros_args: list[str] | None = None, out=sys.stdout,
               err=sys.stderr) -> int:
    """Load the plant, start the node, run :func:`cosim.loop.run_loop` over DDS, finish the
    recording; return the exit code.

    The recording gets a second metadata record ``status`` (ok | diverged | error |
    interrupted), ``steps_done`` and ``message`` when it is closed.
    """
    signals = _Signals()
    plant = rec = bridge = ctx = transport = server = None
    steps = 0
    in_loop = False

    def remove_folder() -> None:
        if opts.remove_when_matched:
            shutil.rmtree(opts.remove_when_matched, ignore_errors=True)

    def say(msg: str) -> None:
        print(f"tether-bridge: {msg}", file=err, flush=True)
        if bridge is not None:  # and to /rosout; one call site per severity (rclpy refuses a change)
            if msg.startswith("error"):
                bridge.node.get_logger().error(msg)
            else:
                bridge.node.get_logger().info(msg)

    def closing(status: str, message: str) -> None:
        if rec is not None:
            rec.writer.update_metadata({"status": status, "message": message, "steps_done": str(steps)})

    try:
        try:
            plant = load_plant(cfg, engine="fmu")  # the live system steps the FMU (plant_engine = fmu)
            if opts.live is not None:  # before the recording: an address in use leaves no file
                server = start_server(opts.live, prog="tether-bridge", err=err)
            if opts.output is not None:
                rec = Recorder(opts.output, cfg, plant, SOURCE, overwrite=opts.overwrite,
                               extra_topics=T.EVENT_TOPIC_TYPES)
        except (ValueError, RecordingWriteError) as e:  # PlantLoadError, ParameterError, bad path
            say(f"error: {e}")
            return EXIT_ERROR
        ctx = rclpy.Context()
        # our messages go to stderr (say) and /rosout (the node's logger), not twice to stderr
        ros_args = list(ros_args or ["tether-bridge"]) + ["--ros-args", "--disable-stdout-logs"]
        rclpy.init(args=ros_args, context=ctx, signal_handler_options=SignalHandlerOptions.NO)
        bridge = TetherBridge(context=ctx, describe=describe(cfg, opts), token=opts.run_token, key=opts.run_key)
        if bridge.recorded_only:
            say(f"warning: no Python type support of tf2_msgs here (scripts/setup.sh builds it): "
                f"{', '.join(bridge.recorded_only)} recorded, not published live")
        if rec is not None and bridge.namespace != "/":
            rec.writer.update_metadata({"ros_namespace": bridge.namespace})
        transport = DdsTransport(bridge, opts, signals, rec)
        N = cfg.n_steps()
        last = [0.0]

        def progress(k: int) -> None:
            nonlocal steps
            steps = k
            if opts.progress:
                now = time.perf_counter()
                if now - last[0] > 0.2 or k == N:
                    last[0] = now
                    print(f"PROGRESS {k} {N}", file=out, flush=True)

        try:
            waited = bridge.wait_for_controller(opts.discovery_timeout, signals)
            remove_folder()
            say(f"controller matched on ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')} after {waited:.2f} s; running {N} steps of {cfg.step:g} s "
                f"({cfg.scenario}, law {cfg.law}) -> {opts.output or '(no recording)'}")
            in_loop = True  # from here on the loop finishes the recording on every path
            transport.record_events(0)  # the nodes' start-up (/rosout is transient local)
            observer = LiveView(server, opts.live.pace, opts.live.rate) if opts.live is not None else None
            res = run_loop(cfg, plant, transport, rec, progress=progress, check=signals.check,
                           observer=observer)
        except Interrupted as e:
            message = f"{e} at step {steps} of {N}"
            if not in_loop:
                closing("interrupted", message)
            say(message + "; recording finished")
            return EXIT_SIGINT if e.signum == signal.SIGINT else EXIT_SIGTERM
        except BridgeError as e:  # before the loop: no controller
            closing("error", str(e))
            say(f"error: {e}; the recording holds the run up to that step")
            return EXIT_ERROR
        except (RecordingWriteError, OSError) as e:
            say(f"error: recording failed at step {steps}: {e}")
            return EXIT_ERROR
        rc = STATUS_CODES[res.status]
        if res.status == "ok":
            dup = bridge.duplicates + bridge.foreign + bridge.strangers
            per = 1e6 / max(res.steps, 1)
            say(res.message + (f"; ignored {dup} repeated commands" if dup else "")
                + f" in {res.wall:.2f} s wall ({res.wall * per:.0f} us/step; "
                f"bridge CPU {res.cpu * per:.0f} us/step; recording {res.rec * per:.1f} us/step)")
        elif res.status == "diverged":
            say(f"diverged: {res.message}; the recording holds the run up to that step")
        else:
            say(f"error: {res.message}; the recording holds the run up to that step")
        return rc
    finally:
        try:
            if server is not None:
                server.close()
            if rec is not None and transport is not None:
                try:
                    rec.writer.update_metadata(transport.closing_metadata())
                    t_end = time.monotonic() + 0.3  # the last log lines (ours above) reach /rosout
                    while time.monotonic() < t_end:
                        bridge.spin_events(0.05)
                    transport.record_events(steps * step_ns(cfg.step))
                except (RecordingWriteError, OSError):
                    pass  # the recording has failed already: said above
            if rec is not None:
                rec.close()
        finally:
            if bridge is not None:
                bridge.close()
            if ctx is not None:
                rclpy.try_shutdown(context=ctx)
            if plant is not None:
                plant.close()
            signals.restore()
            remove_folder()


if __name__ == "__main__":  # the command line is the CLI package's (above this one in the package graph)
    print("the bridge's command line is tether-bridge (python -m tether_cli.bridge, ros2 run tether_sim bridge)",
          file=sys.stderr)
    sys.exit(EXIT_USAGE)
