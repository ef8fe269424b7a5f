"""Topics, message types, joint names and QoS: the only place these are spelled.

Everything here is plain data (no rclpy import), so the offline tools and the MCAP writer use
exactly the same names and profiles as the live nodes.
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


LOCKSTEP_QOS = QoS(depth=10)
CLOCK_QOS = QoS(reliability="best_effort", depth=1)  # what rclpy's /clock subscriber expects
TELEMETRY_QOS = QoS(depth=10)
TF_QOS = QoS(depth=100)  # tf2_ros TransformBroadcaster
TF_STATIC_QOS = QoS(durability="transient_local", depth=1)  # tf2_ros StaticTransformBroadcaster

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
}
