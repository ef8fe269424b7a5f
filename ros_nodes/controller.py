"""ROS 2 winch controller node ``tether_controller`` (console script ``tether-controller``,
``ros2 run tether_sim controller``).

Event-driven: every sample on ``/tether/winch/joint_states`` (reliable, keep-last) is answered
in the subscription callback by one ``/tether/winch/effort_command`` message whose
``header.stamp`` is the sample's stamp (the bridge's lock-step handshake), carrying the
controller's :class:`ros_nodes.control.Command` (winch effort F_act, velocity v_reel, joint
``release``). The control code is
:class:`ros_nodes.control.WinchController` (PT1 filter, law, saturation), called with
``t = stamp_ns * 1e-9``.

Parameters (declared with descriptors and ranges, changeable at run time, e.g. with
``ros2 param set /tether_controller k2 250.0``; invalid values are rejected with a reason and
change nothing): ``law`` (longitudinal | lateral | nonlinear | passive; ``off``, also as the YAML
boolean false, is a deprecated alias of passive), ``k1`` [N/m], ``k2``
[N s/m], ``k3``, ``k4``, ``ks``, ``tau`` [s], ``f_min``, ``f_max`` [N], ``l_ref`` [m]; ``run_token``
(read-only: set by ``tether run``, answer only samples whose ``header.frame_id`` carries it).
A YAML file loads with ``--ros-args --params-file controller.yaml`` (node name
``tether_controller``). ``use_sim_time`` is true unless set otherwise.

Exit: 0 on SIGINT/SIGTERM (no traceback), 1 on invalid start-up parameters.
"""
from __future__ import annotations

import signal
import sys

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
except KeyboardInterrupt:  # Ctrl-C while the ROS libraries load: leave quietly, as on a later signal
    raise SystemExit(0) from None

from msgs_conv import cdr
from msgs_conv import topics as T
from ros_nodes import control as C
from ros_nodes.qos import LeanSpinner, profile
from ros_nodes.signals import SignalFlag

NODE_NAME = "tether_controller"


def _descriptor(name: str) -> ParameterDescriptor:
    if name == "law":
        return ParameterDescriptor(name=name, type=ParameterType.PARAMETER_STRING,
                                   description=C.LAW_DESCRIPTION,
                                   additional_constraints="one of: " + ", ".join(C.LAWS),
                                   read_only=False)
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
        for name, p in list(overrides.items()):  # `k1: 0` in a YAML file means 0.0
            if name in C.PARAM_RANGES and p.type_ == Parameter.Type.INTEGER:
                overrides[name] = Parameter(name, Parameter.Type.DOUBLE, float(p.value))
            if name == "law" and p.type_ == Parameter.Type.BOOL and p.value is False:  # `law: off`
                overrides[name] = Parameter(name, Parameter.Type.STRING, C.law_name(False))
        for name in C.PARAM_NAMES:
            default = C.DEFAULTS[name]
            self.declare_parameter(name, default if name == "law" else float(default), _descriptor(name))
        # run token (set by `tether run`): answer only samples whose header.frame_id carries it,
        # and echo it in the answer's frame_id, so a bridge is driven only by its own controller
        token = self.declare_parameter("run_token", "", ParameterDescriptor(
            name="run_token", type=ParameterType.PARAMETER_STRING, read_only=True,
            description="pairs the node with one bridge: 8 letters/digits, or empty (answer every sample)")).value
        self._token = cdr.check_run_token(token) if token else None
        self.n_foreign = 0  # samples without this run's token: ignored
        values = {n: self.get_parameter(n).value for n in C.PARAM_NAMES}
        self.ctrl = C.WinchController(**values)  # ValueError: e.g. tau = 0 from a YAML file
        self.add_pre_set_parameters_callback(self._coerce_ints)
        self.add_on_set_parameters_callback(self._check_params)
        self.add_post_set_parameters_callback(self._apply_params)

        # raw CDR in and out (msgs_conv.cdr): no message objects on the hot path
        self._pub = self.create_publisher(JointState, T.EFFORT_COMMAND, profile(T.EFFORT_COMMAND))
        self._sub = self.create_subscription(JointState, T.JOINT_STATES, self._on_sample,
                                             profile(T.JOINT_STATES), raw=True)
        self.n_answered = 0
        self.get_logger().info(f"ready: {self._describe()}")

    def _describe(self) -> str:
        p = self.ctrl.params()
        return ", ".join(f"{k}={p[k]!r}" if k == "law" else f"{k}={p[k]:g}" for k in C.PARAM_NAMES)

    # ---- parameters
    def _coerce_ints(self, params: list[Parameter]) -> list[Parameter]:
        """Accept `ros2 param set ... k1 5` (an integer) for the double-valued parameters."""
        out = []
        for p in params:
            if p.name in C.PARAM_RANGES and p.type_ == Parameter.Type.INTEGER:
                p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
            if p.name == "law" and p.type_ in (Parameter.Type.BOOL, Parameter.Type.STRING):
                law = C.law_name(p.value)  # `ros2 param set ... law off` sends false
                if law != p.value or p.type_ == Parameter.Type.BOOL:
                    p = Parameter(p.name, Parameter.Type.STRING, law)
            out.append(p)
        return out

    def _changes(self, params: list[Parameter]) -> dict:
        return {p.name: p.value for p in params if p.name in C.PARAM_NAMES}

    def _check_params(self, params: list[Parameter]) -> SetParametersResult:
        try:
            C.validate_params(self.ctrl.params(), **self._changes(params))
        except ValueError as e:
            return SetParametersResult(successful=False, reason=str(e))
        return SetParametersResult(successful=True)

    def _apply_params(self, params: list[Parameter]) -> None:
        changes = self._changes(params)
        if changes:
            self.ctrl.set_params(**changes)
            self.get_logger().info("parameters changed: " + ", ".join(f"{k}={v!r}" for k, v in changes.items()))

    # ---- the control step
    def _on_sample(self, data: bytes) -> None:
        token = self._token
        if token is not None:
            data = cdr.strip_run_token(data, token)
            if data is None:  # another run's sample, or a stranger's
                self.n_foreign += 1
                return
        try:
            stamp_ns, pos, vel, _ = cdr.decode_joint_states(data)
            cmd = self.ctrl.command(C.stamp_to_time(stamp_ns), float(pos[0]), float(vel[0]), float(pos[1]),
                                    float(vel[1]), float(pos[2]), float(vel[2]))
        except ValueError as e:  # CdrError (a foreign or broken message) or a non-finite sample
            self.get_logger().error(f"joint-state sample not answered: {e}")
            return
        answer = cdr.encode_command(stamp_ns, cmd.F_act, cmd.v_reel, cmd.release)
        self._pub.publish(answer if token is None else cdr.with_run_token(answer, token))
        self.n_answered += 1


def spin_until_signal(node: Node, stop: SignalFlag, poll: float = 0.1) -> None:
    """Serve ``node``'s callbacks until SIGINT/SIGTERM (checked at least every ``poll`` s).

    The subscriptions (joint states first) go through :class:`ros_nodes.qos.LeanSpinner`;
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
        return 0
    if extra:
        print(f"tether-controller: error: unknown arguments {extra} (parameters go after --ros-args, "
              "e.g. --ros-args -p k2:=250.0)", file=sys.stderr)
        return 1
    stop = SignalFlag()
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        try:
            node = TetherController()
        except (ValueError, rclpy.exceptions.ParameterException, TypeError) as e:
            print(f"tether-controller: invalid parameters: {e}", file=sys.stderr)
            return 1
        spin_until_signal(node, stop)
        node.get_logger().info(f"shutting down after {node.n_answered} samples"
                               + (f" ({signal.Signals(stop.signum).name})" if stop.signum else ""))
        return 0
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        stop.restore()


if __name__ == "__main__":
    sys.exit(main())
