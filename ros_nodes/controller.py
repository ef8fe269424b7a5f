"""ROS 2 winch controller node ``tether_controller`` (console script ``tether-controller``,
``ros2 run tether_sim controller``).

Event-driven: every sample on ``tether/winch/joint_states`` (reliable, keep-last) is answered
in the subscription callback by one ``tether/winch/effort_command`` message whose
``header.stamp`` is the sample's stamp (the bridge's lock-step handshake), carrying the
controller's :class:`control.laws.Command` (winch effort F_act, velocity v_reel, joint
``release``). The control code is
:class:`control.laws.WinchController` (PT1 filter, law, saturation), called with
``t = stamp_ns * 1e-9``.

Parameters (declared with descriptors and ranges, changeable at run time, e.g. with
``ros2 param set /tether_controller k2 250.0``; invalid values are rejected with a reason and
change nothing): ``law`` (longitudinal | lateral | nonlinear | passive | deployment; ``off``, also as
the YAML boolean false, is a deprecated alias of passive), ``k1`` [N/m],
``k2`` [N s/m], ``k3``, ``k4``, ``ks``, ``tau`` [s], ``f_min``, ``f_max`` [N], ``l_ref`` [m],
the deployment law's (:mod:`control.deployment`): ``deployer`` (winch | brake), ``L_target``
[m], ``v_pay`` [m/s], ``a_stop`` [m/s^2], ``k_L`` [1/s], ``tol_L`` [m], ``brake_F0`` [N],
``k_brake`` [N s/m], ``profile_t`` [s], ``profile_L`` [m] (double arrays; or both in one,
``profile`` = [t0, L0, t1, L1, ...]: ``ros2 param set /tether_controller profile "[0.0, 500.0,
2400.0, 20000.0]"``), and the release's
``release_rule`` (never | time | vertical, :mod:`control.release`), ``release_time`` [s];
``run_token`` (read-only: set by ``tether run``, answer only samples whose ``header.frame_id``
carries it). With a run key in the environment (``TETHER_RUN_KEY``, 64 hex digits, set by
``tether run``; never a parameter, never sent) the samples must also carry the bridge's keyed
tag (others are not answered) and the answers carry the controller's (:mod:`ros_nodes.pairing`).

Release: decided per sample by :class:`control.release.ReleaseDecider` from the joints
``chord_pitch`` and ``spool`` (latched, joint ``release`` of the answer); by hand with
``ros2 service call /tether_controller/release std_srvs/srv/Trigger`` (service ``~/release``:
the next answered sample carries the release, as position 2.0 of joint ``release``: "by hand";
refused before the first sample is answered).
Names are relative (topics ``tether/...``, service ``~/release``): ``--ros-args -r __ns:=/sat1``
moves them to ``/sat1/...``; every declared parameter has a value (a complete ``ros2 param dump``).
A YAML file loads with ``--ros-args --params-file controller.yaml`` (node name
``tether_controller``). ``use_sim_time`` is true unless set otherwise.

Exit: 0 on SIGINT/SIGTERM (no traceback), 1 on invalid start-up parameters.
"""
from __future__ import annotations

import signal
import sys

from cosim.exitcodes import EXIT_ERROR, EXIT_OK

try:
    import rclpy
    import rclpy.exceptions
    from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, ParameterType, SetParametersResult
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions
    from rclpy.utilities import remove_ros_args
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger
except KeyboardInterrupt:  # Ctrl-C while the ROS libraries load: leave quietly, as on a later signal
    raise SystemExit(EXIT_OK) from None

from msgs_conv import cdr
from msgs_conv import topics as T
from control import laws as C
from control import deployment as D
from ros_nodes.pairing import RUN_KEY_ENV, run_key_from_env
from ros_nodes.qos import profile
from ros_nodes.spinner import LeanSpinner
from ros_nodes.signals import SignalFlag

NODE_NAME = "tether_controller"


def _descriptor(name: str) -> ParameterDescriptor:
    if name in C.CHOICES:
        return ParameterDescriptor(name=name, type=ParameterType.PARAMETER_STRING,
                                   description=C.DESCRIPTIONS[name],
                                   additional_constraints="one of: " + ", ".join(C.CHOICES[name]),
                                   read_only=False)
    if name in C.TEXTS:
        return ParameterDescriptor(name=name, type=ParameterType.PARAMETER_STRING, description=C.TEXTS[name],
                                   read_only=False, additional_constraints="YAML or JSON list of stages")
    if name in C.BOOLS:
        return ParameterDescriptor(name=name, type=ParameterType.PARAMETER_BOOL, description=C.BOOLS[name],
                                   read_only=False)
    if name in D.ARRAYS:
        unit, desc = D.ARRAYS[name]
        return ParameterDescriptor(name=name, type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                                   description=f"{desc} [{unit}]", read_only=False,
                                   additional_constraints="same length as the other profile array")
    r = C.PARAM_RANGES[name]
    return ParameterDescriptor(
        name=name, type=ParameterType.PARAMETER_DOUBLE, description=f"{r.description} [{r.unit}]",
        additional_constraints=f"valid {r.text()}", read_only=False,
        floating_point_range=[FloatingPointRange(from_value=r.lo, to_value=r.hi, step=0.0)])


class TetherController(Node):
    """The controller node: one :class:`WinchController` behind a joint-state subscription."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        # use_sim_time defaults to true (the bridge publishes /clock), unless given explicitly
        overrides = getattr(self, "_parameter_overrides", {})  # from --params-file / -p
        if "use_sim_time" not in overrides:
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
        law = overrides.get("law")
        self._law_given_as_off = law is not None and _is_off(law)
        for name, p in list(overrides.items()):  # `k1: 0` in a YAML file means 0.0
            overrides[name] = _coerce(p)
        # `profile` (the (t, L) pairs in one array) given at start-up stands for profile_t/profile_L
        if PROFILE in overrides and not (set(D.ARRAYS) & set(overrides)):
            try:
                t, L = split_profile(overrides[PROFILE].value)
            except (ValueError, TypeError) as e:
                raise ValueError(f"{PROFILE}: {e}") from None
            overrides["profile_t"] = Parameter("profile_t", Parameter.Type.DOUBLE_ARRAY, list(t))
            overrides["profile_L"] = Parameter("profile_L", Parameter.Type.DOUBLE_ARRAY, list(L))
        if self._law_given_as_off:
            self.get_logger().warning(DEPRECATED_OFF)
        empty = []
        for name in C.PARAM_NAMES:
            default = C.DEFAULTS[name]
            if name in D.ARRAYS:  # an empty list has no type of its own: declare the type ...
                value = list(default) if default else Parameter.Type.DOUBLE_ARRAY
                if not default and name not in overrides:
                    empty.append(name)
            elif name in C.CHOICES or name in C.TEXTS or name in C.BOOLS:
                value = default
            else:
                value = float(default)
            self.declare_parameter(name, value, _descriptor(name))
        # ... and give it its (empty) value, so that every parameter has one: rclpy answers a
        # GetParameters request (`ros2 param dump/get`) that names an unset one with nothing
        flat = _flat_profile(self._initial("profile_t"), self._initial("profile_L"))
        self.declare_parameter(PROFILE, flat or Parameter.Type.DOUBLE_ARRAY, _profile_descriptor(),
                               ignore_override=True)
        if not flat:
            empty.append(PROFILE)
        self.set_parameters([Parameter(n, Parameter.Type.DOUBLE_ARRAY, []) for n in empty])
        # run token (set by `tether run`): answer only samples whose header.frame_id carries it,
        # and echo it in the answer's frame_id, so a bridge is driven only by its own controller
        token = self.declare_parameter("run_token", "", ParameterDescriptor(
            name="run_token", type=ParameterType.PARAMETER_STRING, read_only=True,
            description="pairs the node with one bridge: 8 letters/digits, or empty (answer every sample)")).value
        self._token = cdr.check_run_token(token) if token else None
        # run key (tether run, in the environment; never a parameter, never sent): samples must carry
        # its tag, answers carry one, so nobody who only read the token can answer or be answered
        self._key = run_key_from_env()
        if self._key is not None and self._token is None:
            raise ValueError(f"{RUN_KEY_ENV} is set but run_token is empty: set both or neither")
        self.n_foreign = 0  # samples without this run's token: ignored
        self.n_forged = 0  # samples with the token but without a valid tag (keyed): ignored
        self._newest = -1  # stamp [ns] of the newest answered sample (keyed: older ones are replays)
        values = {n: self._initial(n) for n in C.PARAM_NAMES}
        self.ctrl = C.WinchController(**values)  # ValueError: e.g. tau = 0 from a YAML file
        self.add_pre_set_parameters_callback(self._coerce_ints)
        self.add_on_set_parameters_callback(self._check_params)
        self.add_post_set_parameters_callback(self._apply_params)

        # raw CDR in and out (msgs_conv.cdr): no message objects on the hot path
        # relative names: they resolve in the node's namespace (--ros-args -r __ns:=/sat1)
        self._pub = self.create_publisher(JointState, T.relative(T.EFFORT_COMMAND), profile(T.EFFORT_COMMAND))
        self._sub = self.create_subscription(JointState, T.relative(T.JOINT_STATES), self._on_sample,
                                             profile(T.JOINT_STATES), raw=True)
        # hand release: the next answered sample carries release = true
        self._release_srv = self.create_service(Trigger, T.RELEASE_SERVICE, self._on_release)
        self.n_answered = 0
        self._said_release = False
        self._stamp_last: int | None = None  # ns, stamp of the last answered sample
        self.get_logger().info(f"ready: {self._describe()}")

    def _initial(self, name: str):
        try:
            return self.get_parameter(name).value
        except rclpy.exceptions.ParameterUninitializedException:  # an array declared by type only
            return ()

    def _describe(self) -> str:
        p = self.ctrl.params()
        return ", ".join(f"{k}={p[k]!r}" if not isinstance(p[k], float) else f"{k}={p[k]:g}" for k in C.PARAM_NAMES)

    # ---- parameters
    def _coerce_ints(self, params: list[Parameter]) -> list[Parameter]:
        """Accept `ros2 param set ... k1 5` (an integer) for the double-valued parameters, warn
        once per request for the deprecated law ``off``, and keep ``profile`` and
        ``profile_t``/``profile_L`` one thing: setting ``profile`` sets both arrays, setting the
        arrays sets ``profile`` (all in the same atomic change)."""
        if any(p.name == "law" and _is_off(p) for p in params):
            self.get_logger().warning(DEPRECATED_OFF)
        out = [_coerce(p) for p in params]
        names = {p.name for p in out}
        if PROFILE in names and not (names & set(D.ARRAYS)):
            prof = next(p for p in out if p.name == PROFILE)
            try:
                t, L = split_profile(prof.value)
            except (ValueError, TypeError):
                return out  # refused with the reason by _check_params
            out += [Parameter("profile_t", Parameter.Type.DOUBLE_ARRAY, list(t)),
                    Parameter("profile_L", Parameter.Type.DOUBLE_ARRAY, list(L))]
        elif names & set(D.ARRAYS) and PROFILE not in names:
            cur = self.ctrl.params()
            new = {p.name: p.value for p in out if p.name in D.ARRAYS}
            t, L = new.get("profile_t", cur["profile_t"]), new.get("profile_L", cur["profile_L"])
            if len(t) == len(L):  # else refused by _check_params (lengths differ)
                out.append(Parameter(PROFILE, Parameter.Type.DOUBLE_ARRAY, _flat_profile(t, L)))
        return out

    def _changes(self, params: list[Parameter]) -> dict:
        return {p.name: (tuple(p.value) if p.name in D.ARRAYS else p.value)
                for p in params if p.name in C.PARAM_NAMES}

    def _check_params(self, params: list[Parameter]) -> SetParametersResult:
        try:
            for p in params:
                if p.name == PROFILE:
                    split_profile(p.value)
            C.validate_params(self.ctrl.params(), **self._changes(params))
        except (ValueError, TypeError) as e:
            return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)

    def _apply_params(self, params: list[Parameter]) -> None:
        changes = self._changes(params)
        if changes:
            self.ctrl.set_params(**changes)
            self.get_logger().info("parameters changed: " + ", ".join(f"{k}={v!r}" for k, v in changes.items()))

    def _on_release(self, request, response):
        rel = self.ctrl.release
        if rel.released:
            response.success, response.message = True, f"already released (sample t = {rel.t_decided:.9g} s)"
        elif self._stamp_last is None:  # nothing to release yet: refused, not held until t = 0
            response.success = False
            response.message = ("no sample answered yet (the run has not started): nothing to release; "
                                "call again once the run is going")
        else:
            rel.request()
            response.success = True
            response.message = (f"release requested at sample t = {C.stamp_to_time(self._stamp_last):.9g} s: "
                                "the next answered sample carries it")
        self.get_logger().info(f"release service: {response.message}")
        return response

    # ---- the control step
    def _on_sample(self, data: bytes) -> None:
        token, key = self._token, self._key
        if key is not None:
            status, data = cdr.open_run_tag(data, token, key, cdr.TAG_SAMPLE)
            if status == "stranger":
                self.n_foreign += 1
                return
            if status == "forged":  # the run's token without its bridge's tag: not answered
                self.n_forged += 1
                if self.n_forged == 1:
                    self.get_logger().error("a joint-state sample carrying this run's token without the "
                                            "bridge's tag: not answered (another node is on the domain)")
                return
        elif token is not None:
            data = cdr.strip_run_token(data, token)
            if data is None:  # another run's sample, or a stranger's
                self.n_foreign += 1
                return
        try:
            stamp_ns, pos, vel, _ = cdr.decode_joint_states(data)
            if key is not None:
                if stamp_ns < self._newest:  # a replay of an older sample of this run: not answered
                    self.n_forged += 1
                    return
                self._newest = stamp_ns
            cmd = self.ctrl.command(C.stamp_to_time(stamp_ns), float(pos[0]), float(vel[0]), float(pos[1]),
                                    float(vel[1]), float(pos[2]), float(vel[2]), float(pos[3]), float(vel[3]),
                                    float(pos[4]))
        except ValueError as e:  # CdrError (a foreign or broken message) or a non-finite sample
            self.get_logger().error(f"joint-state sample not answered: {e}")
            return
        c = self.ctrl
        if c.extended:  # stages or the tether cut: the law's status and the cut travel too
            if cmd.release:
                self._release_answer(stamp_ns, cmd)  # says who released, once
            answer = cdr.encode_command_status(stamp_ns, cmd.F_act, cmd.v_reel, cmd.release, cmd.cut_tether,
                                               *c.status(), by_service=c.release.by == "service")
        elif cmd.release:  # by hand or by the rule: the answer says which (release joint position 2 or 1)
            answer = self._release_answer(stamp_ns, cmd)
        else:
            answer = cdr.encode_command(stamp_ns, cmd.F_act, cmd.v_reel, False)
        if key is not None:
            self._pub.publish(cdr.with_run_tag(answer, token, key, cdr.TAG_COMMAND))
        else:
            self._pub.publish(answer if token is None else cdr.with_run_token(answer, token))
        self.n_answered += 1
        self._stamp_last = stamp_ns

    def _release_answer(self, stamp_ns: int, cmd) -> bytes:
        by_service = self.ctrl.release.by == "service"
        if not self._said_release:
            self._said_release = True
            self.get_logger().info(f"release at sample t = {C.stamp_to_time(stamp_ns):.9g} s (by "
                                   + ("the release service)" if by_service else f"rule {self.ctrl.release.rule})"))
        return cdr.encode_release_command(stamp_ns, cmd.F_act, cmd.v_reel, by_service)


PROFILE = "profile"
DEPRECATED_OFF = "law 'off' is deprecated: use 'passive' (a bare off is the YAML boolean false)"


def split_profile(flat) -> tuple[tuple, tuple]:
    """``profile`` = [t0, L0, t1, L1, ...] (s, m: the (t, L) table in one double array, so
    ``ros2 param set /tether_controller profile "[0.0, 500.0, 2400.0, 20000.0]"`` sets the
    whole table in one call) -> (profile_t, profile_L); ValueError for an odd length."""
    flat = [float(v) for v in flat]
    if len(flat) % 2:
        raise ValueError(f"profile holds (t [s], L [m]) pairs: t0, L0, t1, L1, ...; got {len(flat)} numbers")
    return tuple(flat[0::2]), tuple(flat[1::2])


def _flat_profile(t, L) -> list:
    t, L = tuple(t or ()), tuple(L or ())
    if len(t) != len(L):
        return []
    return [float(v) for pair in zip(t, L) for v in pair]


def _profile_descriptor() -> ParameterDescriptor:
    return ParameterDescriptor(
        name=PROFILE, type=ParameterType.PARAMETER_DOUBLE_ARRAY, read_only=False,
        description="deployment law: the (t [s], L [m]) table in one array t0, L0, t1, L1, ... "
                    "(sets profile_t and profile_L together; empty = stages profile)",
        additional_constraints="an even number of entries; t increasing, L non-decreasing")


def _is_off(p: Parameter) -> bool:
    """``law`` given as the deprecated ``off`` (the string, or the YAML boolean false)."""
    return (p.type_ == Parameter.Type.BOOL and p.value is False) or (
        p.type_ == Parameter.Type.STRING and p.value in C.LAW_ALIASES)


def _coerce(p: Parameter) -> Parameter:
    """An integer (array) given for a double (array) parameter, as doubles (`k1: 0` means 0.0);
    ``law`` off (a bare ``off`` is the YAML boolean false, e.g. ``ros2 param set ... law off``)
    as the string ``passive``."""
    if p.name == "law" and (p.type_ == Parameter.Type.STRING or (p.type_ == Parameter.Type.BOOL and p.value is False)):
        law = C.law_name(p.value)
        if law != p.value or p.type_ == Parameter.Type.BOOL:
            return Parameter(p.name, Parameter.Type.STRING, law)
        return p
    if p.name in C.PARAM_RANGES and p.type_ == Parameter.Type.INTEGER:
        return Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
    if (p.name in D.ARRAYS or p.name == PROFILE) and p.type_ == Parameter.Type.INTEGER_ARRAY:
        return Parameter(p.name, Parameter.Type.DOUBLE_ARRAY, [float(v) for v in p.value])
    return p


def spin_until_signal(node: Node, stop: SignalFlag, poll: float = 0.1) -> None:
    """Serve ``node``'s callbacks until SIGINT/SIGTERM (checked at least every ``poll`` s).

    The subscriptions (joint states first) go through :class:`ros_nodes.spinner.LeanSpinner`;
    parameter services and events through a SingleThreadedExecutor.
    """
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    subs = [node._sub] + [s for s in node.subscriptions if s is not node._sub]
    spinner = LeanSpinner(node, subs, executor=executor, services=list(node.services), track_node=True)
    try:
        while stop.signum is None and rclpy.ok(context=node.context):
            spinner.spin_once(poll)
    finally:
        executor.shutdown(timeout_sec=0.0)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    extra = remove_ros_args(args=argv)[1:]
    if any(a in ("-h", "--help") for a in extra):
        print("usage: tether-controller [--ros-args [--params-file FILE] [-p NAME:=VALUE] ...]\n")
        print(__doc__)
        return EXIT_OK
    if extra:
        print(f"tether-controller: error: unknown arguments {extra} (parameters go after --ros-args, "
              "e.g. --ros-args -p k2:=250.0)", file=sys.stderr)
        return EXIT_ERROR
    stop = SignalFlag()
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        try:
            node = TetherController()
        except (ValueError, rclpy.exceptions.ParameterException, TypeError) as e:
            print(f"tether-controller: invalid parameters: {e}", file=sys.stderr)
            return EXIT_ERROR
        spin_until_signal(node, stop)
        node.get_logger().info(f"shutting down after {node.n_answered} samples"
                               + (f" ({signal.Signals(stop.signum).name})" if stop.signum else ""))
        return EXIT_OK
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        stop.restore()


if __name__ == "__main__":
    sys.exit(main())
