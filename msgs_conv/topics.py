"""Topics, message types, joint names and QoS: the only place these are spelled.

Everything here is plain data (no rclpy import), so the offline tools and the MCAP writer use
exactly the same names and profiles as the live nodes.

Names. The constants below are the names at the root namespace: what a recording's channels are
called (a recording holds one rig, whatever namespace it ran in; the namespace is in its
metadata, ``ros_namespace``). The nodes create their publishers and subscriptions with the
relative names (:func:`relative`: ``tether/winch/joint_states``, ``clock``, ``tf``, ...), so
``--ros-args -r __ns:=/sat1`` (``tether run --namespace sat1``) moves a whole rig to
``/sat1/tether/...``, ``/sat1/clock``, ``/sat1/tf`` and remapping rules apply as in every ROS
package; at the root namespace they resolve to these names. ``/clock`` and ``/tf`` are
relative too: every rig is its own simulation with its own time and its own frames.
``/rosout`` and ``/parameter_events`` (:data:`EVENT_TOPICS`) are ROS's own absolute topics,
recorded by ``tether run`` as ``ros2 bag record -a`` would.
"""
from __future__ import annotations

from dataclasses import dataclass

CLOCK = "/clock"
JOINT_STATES = "/tether/winch/joint_states"
EFFORT_COMMAND = "/tether/winch/effort_command"
PAYLOAD_POSE = "/tether/payload/pose"
BEADS = "/tether/beads"
PLANT_OUTPUTS = "/tether/plant/outputs"
TF = "/tf"
TF_STATIC = "/tf_static"
MARKERS = "/tether/markers"

ROSOUT = "/rosout"
PARAMETER_EVENTS = "/parameter_events"

#: topic -> ROS message type (pkg/msg/Name)
TOPIC_TYPES: dict[str, str] = {
    CLOCK: "rosgraph_msgs/msg/Clock",
    JOINT_STATES: "sensor_msgs/msg/JointState",
    EFFORT_COMMAND: "sensor_msgs/msg/JointState",
    PAYLOAD_POSE: "geometry_msgs/msg/PoseStamped",
    BEADS: "geometry_msgs/msg/PoseArray",
    PLANT_OUTPUTS: "std_msgs/msg/Float64MultiArray",
    TF: "tf2_msgs/msg/TFMessage",
    TF_STATIC: "tf2_msgs/msg/TFMessage",
    MARKERS: "visualization_msgs/msg/MarkerArray",
}

#: ROS's own topics that `tether run` records besides the rig's (absolute names, never namespaced)
EVENT_TOPIC_TYPES: dict[str, str] = {
    ROSOUT: "rcl_interfaces/msg/Log",
    PARAMETER_EVENTS: "rcl_interfaces/msg/ParameterEvent",
}
EVENT_TOPICS = tuple(EVENT_TOPIC_TYPES)
#: the service of the controller node (private: /<namespace>/tether_controller/release)
RELEASE_SERVICE = "~/release"


def relative(topic: str) -> str:
    """The name a node creates for one of the rig's topics: relative (no leading slash), so it
    resolves inside the node's namespace (``/tether/beads`` -> ``tether/beads``)."""
    if topic not in TOPIC_TYPES:
        raise KeyError(f"not one of the rig's topics: {topic!r}")
    return topic.lstrip("/")


def check_namespace(ns: str | None) -> str:
    """A ROS namespace as an absolute name (``sat1`` -> ``/sat1``; None/""/"/" -> ``/``), or
    ValueError naming the rule it breaks (rcl's: tokens of letters, digits and underscores, not
    starting with a digit, separated by single slashes)."""
    if ns is None or ns in ("", "/"):
        return "/"
    if not isinstance(ns, str):
        raise ValueError(f"a namespace must be a string, not {ns!r}")
    name = ns if ns.startswith("/") else "/" + ns
    name = name.rstrip("/") if len(name) > 1 else name
    for tok in name[1:].split("/"):
        if not tok or not (tok[0].isalpha() or tok[0] == "_") or not all(c.isalnum() and c.isascii() or c == "_" for c in tok):
            raise ValueError(f"invalid ROS namespace {ns!r}: use letters, digits and underscores, "
                             "not starting with a digit, separated by single slashes (e.g. sat1 or /rigs/sat1)")
    if "__" in name:
        raise ValueError(f"invalid ROS namespace {ns!r}: no double underscores")
    return name


#: topics the bridge publishes (and records): every topic but the controller's command,
#: joint states first
BRIDGE_TOPICS = (JOINT_STATES,) + tuple(t for t in TOPIC_TYPES if t not in (JOINT_STATES, EFFORT_COMMAND))

#: Joints of /tether/winch/joint_states: (joint, position output, velocity output).
#: The winch joint's effort is T_S.
STATE_JOINTS = (
    ("winch", "l_S", "dl_S"),
    ("tether_pitch", "theta_S", "dtheta_S"),
    ("tether_roll", "phi_S", "dphi_S"),
    ("spool", "L_dep", "dL_dep"),  # deployed unstretched length and pay-out rate
)
WINCH_EFFORT_OUTPUT = "T_S"
#: /tether/winch/effort_command: one joint, effort = F_act [N]
COMMAND_JOINT = "winch"

#: frame of the relative pose topics: right-handed LVLH of the station (REP 103),
#: x = along-track e_t, y = minus orbit normal -e_n, z = nadir -e_r (down); a point at depth r,
#: transverse u, out-of-plane w (FMU outputs) is at (x, y, z) = (u, -w, r) (see msgs_conv.cdr)
FRAME_ORBITAL = "station_orbital"
#: the transform tree (/tf, /tf_static; see msgs_conv.viz): earth_inertial (ECI, root) ->
#: station_orbital (moving, /tf) -> capsule_body (moving, /tf); station_orbital -> station_body
#: (static, /tf_static: the station's attitude is not an FMU output)
FRAME_INERTIAL = "earth_inertial"
FRAME_CAPSULE = "capsule_body"
FRAME_STATION = "station_body"

#: FMU variable names used by the loop
FMU_INPUT = "F_act"


@dataclass(frozen=True)
class QoS:
    """A QoS profile as plain data (rclpy profile built from it by the nodes)."""

    reliability: str = "reliable"  # reliable | best_effort
    durability: str = "volatile"  # volatile | transient_local
    history: str = "keep_last"
    depth: int = 10
    lifespan_ns: int | None = None  # None: infinite


LOCKSTEP_QOS = QoS(depth=10)
CLOCK_QOS = QoS(reliability="best_effort", depth=1)  # what rclpy's /clock subscriber expects
TELEMETRY_QOS = QoS(depth=10)
TF_QOS = QoS(depth=100)  # tf2_ros TransformBroadcaster
TF_STATIC_QOS = QoS(durability="transient_local", depth=1)  # tf2_ros StaticTransformBroadcaster
#: what rcl's /rosout publishers offer (rcl_qos_profile_rosout_default: lifespan 10 s)
ROSOUT_QOS = QoS(durability="transient_local", depth=1000, lifespan_ns=10_000_000_000)
#: what the parameter-event publishers offer (rmw_qos_profile_parameter_events)
PARAMETER_EVENTS_QOS = QoS(depth=1000)

TOPIC_QOS: dict[str, QoS] = {
    CLOCK: CLOCK_QOS,
    JOINT_STATES: LOCKSTEP_QOS,
    EFFORT_COMMAND: LOCKSTEP_QOS,
    PAYLOAD_POSE: TELEMETRY_QOS,
    BEADS: TELEMETRY_QOS,
    PLANT_OUTPUTS: TELEMETRY_QOS,
    TF: TF_QOS,
    TF_STATIC: TF_STATIC_QOS,
    MARKERS: TELEMETRY_QOS,
    ROSOUT: ROSOUT_QOS,
    PARAMETER_EVENTS: PARAMETER_EVENTS_QOS,
}
