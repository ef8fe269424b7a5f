"""Hand-written CDR encoders/decoders for exactly the messages of the tether-sim topics.

Encoding: XCDR1 little-endian, i.e. the 4-byte encapsulation header ``00 01 00 00`` followed by
the plain CDR body, every primitive aligned to its size relative to the start of the body (as
Fast-CDR / rmw_fastrtps and rosbag2 produce it). Padding bytes are written as zeros.

All names and frame ids are constant, so every message except ``PoseArray`` and
``Float64MultiArray`` has a fixed layout: it is compiled once, at import, into one
``struct.Struct`` whose constant runs (encapsulation header, string lengths, names, sequence
counts, padding) are passed as pre-encoded ``bytes``. An encode is then one ``divmod`` and one
``Struct.pack`` (about 1 us for a JointState). The same layouts give the byte offsets of every
variable field (:data:`LAYOUTS`), which the recording reader uses to decode many messages at once
with numpy.

Messages (the topics of docs/ros.md; their names, types and QoS: :mod:`msgs_conv.topics`):

* ``rosgraph_msgs/Clock``: :func:`encode_clock`
* ``sensor_msgs/JointState`` state, joints ``winch`` (position ``l_S`` [m], velocity ``dl_S``
  [m/s], effort ``T_S`` [N]), ``tether_pitch`` (``theta_S`` [rad], ``dtheta_S`` [rad/s], effort 0),
  ``tether_roll`` (``phi_S`` [rad], ``dphi_S`` [rad/s], effort 0): :func:`encode_joint_states`
  (the pitch/roll joints are free pivots, so their effort is exactly zero, and JointState wants
  equally long arrays), and the mission joints ``spool`` (``L_dep`` [m], ``dL_dep`` [m/s],
  effort 0) and ``chord_pitch`` (``theta_P`` [rad], its rate [rad/s], effort 0)
* ``sensor_msgs/JointState`` command: joint ``winch`` (effort ``F_act`` [N], velocity
  ``v_reel`` [m/s], position 0), joint ``release`` (position 0.0 = hold, 1.0 = release by the
  controller's rule, 2.0 = release by hand, the controller's release service: :func:`release_by`):
  :func:`encode_command` (decoded by :func:`decode_command`; commands of older recordings with
  the ``winch`` joint only decode with v_reel = 0, release = False)
* ``geometry_msgs/PoseStamped`` payload pose in frame ``station_orbital``:
  :func:`encode_payload_pose`
* ``geometry_msgs/PoseArray`` bead positions in ``station_orbital``: :func:`encode_beads`
* ``std_msgs/Float64MultiArray`` every scalar FMU output, names in the single dimension's label:
  :class:`OutputsEncoder`

Frame ``station_orbital``: the right-handed LVLH frame of the station (REP 103), expressed in the
FMU's orbital frame (e_r radial out, e_t = e_n x e_r along-track, e_n orbit normal):

* x = e_t (along-track, ahead), y = -e_n (minus orbit normal), z = -e_r (nadir, down);
  e_t x (-e_n) = -e_r, so (x, y, z) is right-handed.
* A point at depth r below the station (positive down), in-plane transverse offset u (ahead) and
  out-of-plane offset w (along +e_n) -- the FMU's ``r``, ``u``, ``w`` outputs -- has the position
  ``(x, y, z) = (u, -w, r)`` (:func:`ruw_to_position`, inverse :func:`position_to_ruw`).

Attitude of the payload pose: the capsule frame at rest coincides with LVLH (identity quaternion
at ``beta = gamma = 0``, the capsule's symmetry axis along -z, i.e. up to the station). With the
FMU's ``beta_P`` (right-handed pitch about +e_n = -y) and ``gamma_P`` (right-handed roll about
+e_t = x) the quaternion (x, y, z, w) is ``q = q_y(-beta) * q_x(gamma)`` (Hamilton product),
i.e. ``R = R_y(-beta) R_x(gamma)``. The symmetry axis is then ``a = R (0, 0, -1) =
(cos g sin b, sin g, -cos g cos b)`` in LVLH, i.e. ``(zr, zt, zn) = (cos g cos b, cos g sin b,
-sin g)`` in the orbital frame, which is exactly how the FMU defines ``beta_P = atan2(zt, zr)``
and ``gamma_P = atan2(-zn, hypot(zr, zt))``. :func:`quaternion_to_pitch_roll` inverts it from
the axis: ``beta = atan2(a_x, -a_z)``, ``gamma = atan2(a_y, hypot(a_x, a_z))``. Foxglove / RViz
therefore show positions and attitudes unmirrored.

Time: ``stamp_ns(k, h) = k * round(h * 1e9)`` integer nanoseconds for step k; the header stamp
is ``(sec, nanosec) = divmod(stamp_ns, 10**9)`` (:func:`ns_to_msg_time`).
"""
from __future__ import annotations

import hashlib
import hmac
import math
import struct
from dataclasses import dataclass, field

import numpy as np

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR_LE, options 0
NS_PER_S = 1_000_000_000

STATE_JOINT_NAMES = ("winch", "tether_pitch", "tether_roll", "spool", "chord_pitch")
#: the joints a foreign joint-state message must carry (the mission joints default to 0)
REQUIRED_STATE_JOINTS = STATE_JOINT_NAMES[:3]
COMMAND_JOINT_NAME = "winch"
#: the joints of the command: ``winch`` (effort F_act, velocity v_reel) and ``release``
#: (position 0.0 = hold, RELEASE_BY_RULE = released by the controller's rule, RELEASE_BY_SERVICE
#: = released by hand through the controller's release service; > 0.5 is a release)
COMMAND_JOINT_NAMES = (COMMAND_JOINT_NAME, "release")
RELEASE_BY_RULE = 1.0
RELEASE_BY_SERVICE = 2.0
#: the command with the controller's status (stages or the tether cut set): also ``cut_tether``
#: (position 1.0 = cut) and ``deploy_stage`` (position = stage index, ``len(stages)`` once
#: finished; velocity = reference pay-out rate v_ref [m/s]; effort = tracking error
#: dL_dep - v_ref [m/s])
COMMAND_STATUS_JOINT_NAMES = COMMAND_JOINT_NAMES + ("cut_tether", "deploy_stage")
FRAME_ORBITAL = "station_orbital"
JOINT_STATES_FRAME = ""  # joint states carry no spatial frame


class CdrError(ValueError):
    """A buffer that is not a valid CDR message of the expected type."""


# ------------------------------------------------------------------ time helpers
def stamp_ns(k: int, h: float) -> int:
    """Integer sample time [ns] of communication step k with step h [s]: ``k * round(h*1e9)``."""
    return int(k) * int(round(h * 1e9))


def ns_to_msg_time(t_ns: int) -> tuple[int, int]:
    """(sec, nanosec) of a builtin_interfaces/Time for t_ns [ns] (floor division, nanosec >= 0)."""
    return divmod(int(t_ns), NS_PER_S)


def msg_time_to_ns(sec: int, nanosec: int) -> int:
    """Inverse of :func:`ns_to_msg_time`."""
    return int(sec) * NS_PER_S + int(nanosec)


# ------------------------------------------------------------- layout compiler
def _cdr_string(s: str) -> bytes:
    b = s.encode("utf-8") + b"\x00"
    return struct.pack("<I", len(b)) + b


@dataclass
class FixedLayout:
    """A fixed CDR layout compiled into one ``struct.Struct``.

    ``offsets`` maps each variable field to its byte offset in the full buffer (encapsulation
    header included), ``formats`` to its struct code; ``padding`` lists the offsets of padding
    bytes; ``consts`` are the constant runs in pack order.
    """

    name: str
    tokens: list = field(default_factory=list)  # ("c", bytes) | ("v", code, field name)
    body: int = 0  # current offset in the CDR body (after the encapsulation header)
    padding: list = field(default_factory=list)
    offsets: dict = field(default_factory=dict)
    formats: dict = field(default_factory=dict)

    def const(self, b: bytes) -> "FixedLayout":
        if self.tokens and self.tokens[-1][0] == "c":
            self.tokens[-1] = ("c", self.tokens[-1][1] + b)
        else:
            self.tokens.append(("c", b))
        self.body += len(b)
        return self

    def align(self, n: int) -> "FixedLayout":
        pad = (-self.body) % n
        if pad:
            self.padding += [4 + self.body + i for i in range(pad)]
            self.const(b"\x00" * pad)
        return self

    def var(self, code: str, name: str) -> "FixedLayout":
        size = struct.calcsize("<" + code)
        self.align(size)
        self.offsets[name] = 4 + self.body
        self.formats[name] = code
        self.tokens.append(("v", code, name))
        self.body += size
        return self

    def u32(self, value: int) -> "FixedLayout":
        self.align(4)
        return self.const(struct.pack("<I", value))

    def string(self, s: str) -> "FixedLayout":
        self.align(4)
        return self.const(_cdr_string(s))

    def string_seq(self, names) -> "FixedLayout":
        self.u32(len(names))
        for s in names:
            self.string(s)
        return self

    def f64_seq(self, names) -> "FixedLayout":
        self.u32(len(names))
        for nm in names:  # an empty sequence adds no alignment (Fast-CDR)
            self.var("d", nm)
        return self

    def header(self, frame_id: str) -> "FixedLayout":
        self.var("i", "sec").var("I", "nanosec")
        return self.string(frame_id)

    # compiled artefacts
    @property
    def size(self) -> int:
        return 4 + self.body

    def compile(self):
        fmt = "<4s" + "".join(f"{len(t[1])}s" if t[0] == "c" else t[1] for t in self.tokens)
        consts = tuple(t[1] for t in self.tokens if t[0] == "c")
        st = struct.Struct(fmt)
        assert st.size == self.size, (self.name, st.size, self.size)
        return st, consts

    def pack_order(self) -> list[str]:
        """Argument order of the compiled Struct: 'HDR', constant indices 'C<i>', field names."""
        order, ci = ["HDR"], 0
        for t in self.tokens:
            if t[0] == "c":
                order.append(f"C{ci}")
                ci += 1
            else:
                order.append(t[2])
        return order

    def dtype(self) -> np.dtype:
        """numpy structured dtype of the variable fields (itemsize = message size)."""
        names = list(self.offsets)
        return np.dtype({
            "names": names,
            "formats": ["<" + {"d": "f8", "i": "i4", "I": "u4"}[self.formats[n]] for n in names],
            "offsets": [self.offsets[n] for n in names],
            "itemsize": self.size,
        })

    def const_mask(self) -> np.ndarray:
        """Boolean mask of the constant non-padding bytes (what must match in every message)."""
        mask = np.zeros(self.size, bool)
        mask[:4] = True
        body = 0
        for t in self.tokens:
            n = len(t[1]) if t[0] == "c" else struct.calcsize("<" + t[1])
            if t[0] == "c":
                mask[4 + body: 4 + body + n] = True
            body += n
        mask[self.padding] = False
        return mask

    def template(self) -> bytes:
        """A message of this layout with every variable field zero."""
        st, consts = self.compile()
        args, ci = [ENCAPSULATION], 0
        for t in self.tokens:
            if t[0] == "c":
                args.append(consts[ci])
                ci += 1
            else:
                args.append(0 if t[1] in "iI" else 0.0)
        return st.pack(*args)


def _clock_layout() -> FixedLayout:
    return FixedLayout("rosgraph_msgs/msg/Clock").var("i", "sec").var("I", "nanosec")


def _state_layout() -> FixedLayout:
    lay = FixedLayout("sensor_msgs/msg/JointState").header(JOINT_STATES_FRAME)
    lay.string_seq(STATE_JOINT_NAMES)
    lay.f64_seq(("l_S", "theta_S", "phi_S", "L_dep", "theta_P"))
    lay.f64_seq(("dl_S", "dtheta_S", "dphi_S", "dL_dep", "dtheta_P"))
    lay.f64_seq(("T_S", "effort_pitch", "effort_roll", "effort_spool", "effort_chord"))
    return lay


def _command_layout() -> FixedLayout:
    lay = FixedLayout("sensor_msgs/msg/JointState").header(JOINT_STATES_FRAME)
    lay.string_seq(COMMAND_JOINT_NAMES)
    lay.f64_seq(("position_winch", "release")).f64_seq(("v_reel", "velocity_release"))
    lay.f64_seq(("F_act", "effort_release"))
    return lay


def _command_status_layout() -> FixedLayout:
    lay = FixedLayout("sensor_msgs/msg/JointState").header(JOINT_STATES_FRAME)
    lay.string_seq(COMMAND_STATUS_JOINT_NAMES)
    lay.f64_seq(("position_winch", "release", "cut", "stage")).f64_seq(("v_reel", "velocity_release",
                                                                           "velocity_cut", "v_ref"))
    lay.f64_seq(("F_act", "effort_release", "effort_cut", "err"))
    return lay


def _pose_layout() -> FixedLayout:
    lay = FixedLayout("geometry_msgs/msg/PoseStamped").header(FRAME_ORBITAL)
    for nm in ("x", "y", "z", "qx", "qy", "qz", "qw"):
        lay.var("d", nm)
    return lay


def _beads_prefix_layout(n: int) -> FixedLayout:
    lay = FixedLayout("geometry_msgs/msg/PoseArray").header(FRAME_ORBITAL)
    lay.u32(n).align(8)
    return lay


CLOCK_LAYOUT = _clock_layout()
STATE_LAYOUT = _state_layout()
COMMAND_LAYOUT = _command_layout()
COMMAND_STATUS_LAYOUT = _command_status_layout()
POSE_LAYOUT = _pose_layout()
#: fixed layouts by role, for the reader and the tests
LAYOUTS = {"clock": CLOCK_LAYOUT, "state": STATE_LAYOUT, "command": COMMAND_LAYOUT,
           "pose": POSE_LAYOUT}

_CLOCK, _CLOCK_C = CLOCK_LAYOUT.compile()
_STATE, _STATE_C = STATE_LAYOUT.compile()
_CMD, _CMD_C = COMMAND_LAYOUT.compile()
_POSE, _POSE_C = POSE_LAYOUT.compile()

# the hand-written pack calls below rely on these argument orders
assert CLOCK_LAYOUT.pack_order() == ["HDR", "sec", "nanosec"]
assert STATE_LAYOUT.pack_order() == [
    "HDR", "sec", "nanosec", "C0", "l_S", "theta_S", "phi_S", "L_dep", "theta_P", "C1", "dl_S", "dtheta_S",
    "dphi_S", "dL_dep", "dtheta_P", "C2", "T_S", "effort_pitch", "effort_roll", "effort_spool",
    "effort_chord"], STATE_LAYOUT.pack_order()
assert COMMAND_LAYOUT.pack_order() == ["HDR", "sec", "nanosec", "C0", "position_winch", "release", "C1",
                                       "v_reel", "velocity_release", "C2", "F_act", "effort_release"]
assert POSE_LAYOUT.pack_order() == ["HDR", "sec", "nanosec", "C0", "x", "y", "z",
                                    "qx", "qy", "qz", "qw"]
_SC0, _SC1, _SC2 = _STATE_C
_CC0, _CC1, _CC2 = _CMD_C
(_PC0,) = _POSE_C
_pack_clock = _CLOCK.pack
_pack_state = _STATE.pack
_pack_cmd = _CMD.pack
_CMDS, (_CS0, _CS1, _CS2) = COMMAND_STATUS_LAYOUT.compile()
_pack_cmd_status = _CMDS.pack
_pack_pose = _POSE.pack
_HDR = ENCAPSULATION


# ------------------------------------------------------------------ encoders
def encode_clock(t_ns: int) -> bytes:
    """rosgraph_msgs/Clock for simulation time t_ns [ns]."""
    sec, nsec = divmod(t_ns, NS_PER_S)
    return _pack_clock(_HDR, sec, nsec)


def encode_joint_states(stamp_ns: int, l_S: float, dl_S: float, theta_S: float,
                        dtheta_S: float, phi_S: float, dphi_S: float, T_S: float,
                        L_dep: float = 0.0, dL_dep: float = 0.0, theta_P: float = 0.0,
                        dtheta_P: float = 0.0) -> bytes:
    """sensor_msgs/JointState of the winch sensors, ``header.stamp`` = stamp_ns [ns].

    Joints ``winch`` (l_S [m], dl_S [m/s], T_S [N]), ``tether_pitch`` (theta_S [rad],
    dtheta_S [rad/s], 0), ``tether_roll`` (phi_S [rad], dphi_S [rad/s], 0), ``spool``
    (L_dep [m], dL_dep [m/s], 0), ``chord_pitch`` (theta_P [rad], dtheta_P [rad/s], 0).
    """
    sec, nsec = divmod(stamp_ns, NS_PER_S)
    return _pack_state(_HDR, sec, nsec, _SC0, l_S, theta_S, phi_S, L_dep, theta_P, _SC1, dl_S, dtheta_S,
                       dphi_S, dL_dep, dtheta_P, _SC2, T_S, 0.0, 0.0, 0.0, 0.0)


def encode_command(stamp_ns: int, F_act: float, v_reel: float = 0.0, release: bool = False) -> bytes:
    """sensor_msgs/JointState command answering the sample stamped stamp_ns [ns]: joint
    ``winch`` with effort F_act [N] and velocity v_reel [m/s] (pay-out rate), joint
    ``release`` with position 1.0 (release, :data:`RELEASE_BY_RULE`) or 0.0 (hold); the other
    entries are 0. (:func:`encode_release_command`: a release that says who released.)"""
    sec, nsec = divmod(stamp_ns, NS_PER_S)
    return _pack_cmd(_HDR, sec, nsec, _CC0, 0.0, 1.0 if release else 0.0, _CC1, v_reel, 0.0, _CC2, F_act, 0.0)


def encode_release_command(stamp_ns: int, F_act: float, v_reel: float, by_service: bool) -> bytes:
    """:func:`encode_command` of a release, joint ``release`` at :data:`RELEASE_BY_SERVICE` (a hand
    release through the controller's service) or :data:`RELEASE_BY_RULE` (its rule)."""
    sec, nsec = divmod(stamp_ns, NS_PER_S)
    pos = RELEASE_BY_SERVICE if by_service else RELEASE_BY_RULE
    return _pack_cmd(_HDR, sec, nsec, _CC0, 0.0, pos, _CC1, v_reel, 0.0, _CC2, F_act, 0.0)


def encode_command_status(stamp_ns: int, F_act: float, v_reel: float, release: bool, cut: bool,
                          stage: float, v_ref: float, err: float, by_service: bool = False) -> bytes:
    """:func:`encode_command` with the controller's status: joints ``cut_tether`` (position
    1.0 = cut the tether) and ``deploy_stage`` (position = stage index, velocity = v_ref [m/s],
    effort = tracking error [m/s]); see :data:`COMMAND_STATUS_JOINT_NAMES`. A release is
    recorded at :data:`RELEASE_BY_SERVICE` when ``by_service`` (by hand), else :data:`RELEASE_BY_RULE`."""
    sec, nsec = divmod(stamp_ns, NS_PER_S)
    pos = (RELEASE_BY_SERVICE if by_service else RELEASE_BY_RULE) if release else 0.0
    return _pack_cmd_status(_HDR, sec, nsec, _CS0, 0.0, pos, 1.0 if cut else 0.0, float(stage),
                            _CS1, v_reel, 0.0, 0.0, float(v_ref), _CS2, F_act, 0.0, 0.0, float(err))


def decode_command_cut(buf) -> tuple[int, float, float, bool, bool]:
    """JointState command -> (stamp_ns, F_act, v_reel, release, cut_tether): what the plant
    takes from a command (:func:`decode_command`, plus joint ``cut_tether``; absent: False)."""
    if len(buf) >= _CMD_SIZE and _is_our_command(buf):
        t, F, v, rel = decode_command(buf)
        return t, F, v, rel, False
    r = decode_command_status(buf)
    return r[0], r[1], r[2], r[3], r[4]


def decode_command_status(buf) -> tuple:
    """JointState command -> (stamp_ns, F_act, v_reel, release, cut_tether, stage, v_ref, err):
    :func:`decode_command` plus the joints ``cut_tether`` and ``deploy_stage`` (absent: False,
    stage NaN, v_ref 0, err 0)."""
    t, F, v, rel = decode_command(buf)
    _, _, names, pos, vel, eff = decode_joint_state_msg(buf)
    cut = False
    if "cut_tether" in names:
        j = names.index("cut_tether")
        cut = j < len(pos) and float(pos[j]) > 0.5
    stage, v_ref, err = math.nan, 0.0, 0.0
    if "deploy_stage" in names:
        j = names.index("deploy_stage")
        stage = float(pos[j]) if j < len(pos) else math.nan
        v_ref = float(vel[j]) if j < len(vel) else 0.0
        err = float(eff[j]) if j < len(eff) else 0.0
    return t, F, v, rel, cut, stage, v_ref, err


def encode_effort_command(stamp_ns: int, F_act: float) -> bytes:
    """:func:`encode_command` with no pay-out and no release."""
    sec, nsec = divmod(stamp_ns, NS_PER_S)
    return _pack_cmd(_HDR, sec, nsec, _CC0, 0.0, 0.0, _CC1, 0.0, 0.0, _CC2, F_act, 0.0)


def ruw_to_position(r, u, w):
    """Position (x, y, z) in ``station_orbital`` (LVLH) of depth r, transverse u, out-of-plane w:
    ``(u, -w, r)``. Works elementwise on numpy arrays."""
    return u, -w, r


def position_to_ruw(x, y, z):
    """Inverse of :func:`ruw_to_position`: (r, u, w) = ``(z, x, -y)``; elementwise on arrays."""
    return z, x, -y


def pitch_roll_to_quaternion(beta: float, gamma: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of ``q_y(-beta) * q_x(gamma)``: the payload attitude in LVLH for the FMU's
    pitch beta [rad] (about +e_n = -y) and roll gamma [rad] (about +e_t = x), module docstring."""
    cb, sb = math.cos(0.5 * beta), math.sin(0.5 * beta)
    cg, sg = math.cos(0.5 * gamma), math.sin(0.5 * gamma)
    return (cb * sg, -sb * cg, sb * sg, cb * cg)


def quaternion_to_pitch_roll(qx: float, qy: float, qz: float, qw: float) -> tuple[float, float]:
    """Inverse of :func:`pitch_roll_to_quaternion`: (beta, gamma) [rad] from the capsule's
    symmetry axis ``a = R(q) (0, 0, -1)``, ``beta = atan2(a_x, -a_z)`` in (-pi, pi],
    ``gamma = atan2(a_y, hypot(a_x, a_z))`` in [-pi/2, pi/2] (any rotation about the symmetry
    axis is ignored; the quaternion need not be normalised). Works elementwise on numpy arrays."""
    # a = -(third column of R(q)), in the homogeneous form (scaled by |q|^2, atan2 ignores it)
    ax = -2.0 * (qx * qz + qy * qw)
    ay = 2.0 * (qx * qw - qy * qz)
    maz = qw * qw - qx * qx - qy * qy + qz * qz  # -a_z
    return np.arctan2(ax, maz), np.arctan2(ay, np.hypot(ax, maz))


def encode_payload_pose(stamp_ns: int, r: float, u: float, w: float, beta: float,
                        gamma: float) -> bytes:
    """geometry_msgs/PoseStamped of the payload in ``station_orbital`` (LVLH): position
    (x, y, z) = (u, -w, r) [m], orientation ``q_y(-beta) q_x(gamma)`` from pitch beta and roll
    gamma [rad] (module docstring)."""
    sec, nsec = divmod(stamp_ns, NS_PER_S)
    cb, sb = math.cos(0.5 * beta), math.sin(0.5 * beta)
    cg, sg = math.cos(0.5 * gamma), math.sin(0.5 * gamma)
    return _pack_pose(_HDR, sec, nsec, _PC0, u, -w, r, cb * sg, -sb * cg, sb * sg, cb * cg)


class BeadsEncoder:
    """geometry_msgs/PoseArray of n bead positions (identity orientations) in ``station_orbital``
    (LVLH): pose i has position (x, y, z) = (u[i], -w[i], r[i]).

    The header, count and the orientation columns are prepared once; ``encode`` fills the
    position columns of a preallocated (n, 7) array.
    """

    def __init__(self, n: int):
        self.n = int(n)
        lay = self.prefix_layout = _beads_prefix_layout(self.n)
        self._prefix_struct, (c0,) = lay.compile()
        assert lay.pack_order() == ["HDR", "sec", "nanosec", "C0"]
        self._c0 = c0
        self.prefix_size = lay.size
        self.size = lay.size + 56 * self.n
        self._poses = np.zeros((self.n, 7), "<f8")
        self._poses[:, 6] = 1.0

    def encode(self, stamp_ns: int, r, u, w) -> bytes:
        """r, u, w: bead depth, transverse and out-of-plane coordinates [m], each of length n
        (written as x = u, y = -w, z = r)."""
        sec, nsec = divmod(stamp_ns, NS_PER_S)
        p = self._poses
        p[:, 0] = u
        np.negative(w, out=p[:, 1])
        p[:, 2] = r
        return self._prefix_struct.pack(_HDR, sec, nsec, self._c0) + p.tobytes()


_BEADS_ENCODERS: dict[int, BeadsEncoder] = {}


def encode_beads(stamp_ns: int, r, u, w) -> bytes:
    """geometry_msgs/PoseArray of bead positions (r, u, w) [m], written as (x, y, z) =
    (u, -w, r) in ``station_orbital`` (see :class:`BeadsEncoder`)."""
    n = len(r)
    enc = _BEADS_ENCODERS.get(n)
    if enc is None:
        enc = _BEADS_ENCODERS[n] = BeadsEncoder(n)
    return enc.encode(stamp_ns, r, u, w)


OUTPUTS_LABEL_SEP = ","


class OutputsEncoder:
    """std_msgs/Float64MultiArray of FMU outputs in a fixed order.

    Layout: one dimension, ``label`` = the output names joined by ``","``, ``size = stride =
    len(names)``, ``data_offset = 0``. The prefix (layout, data count, padding) is encoded once.
    """

    def __init__(self, names):
        self.names = tuple(names)
        for nm in self.names:
            if OUTPUTS_LABEL_SEP in nm:
                raise ValueError(f"output name {nm!r} contains the label separator ','")
        k = len(self.names)
        lay = self.prefix_layout = FixedLayout("std_msgs/msg/Float64MultiArray")
        lay.u32(1).string(OUTPUTS_LABEL_SEP.join(self.names)).u32(k).u32(k)  # dim
        lay.u32(0)  # data_offset
        lay.u32(k).align(8)
        self.prefix = ENCAPSULATION + lay.compile()[1][0]
        self.prefix_size = len(self.prefix)
        self.size = self.prefix_size + 8 * k
        self._k = k
        self._pack = struct.Struct(f"<{k}d").pack

    def encode(self, values) -> bytes:
        """values: sequence or array of len(names) floats, in ``names`` order."""
        if isinstance(values, np.ndarray):
            if values.shape != (self._k,):
                raise ValueError(f"expected {self._k} output values, got shape {values.shape}")
            return self.prefix + values.astype("<f8", copy=False).tobytes()
        if len(values) != self._k:
            raise ValueError(f"expected {self._k} output values, got {len(values)}")
        return self.prefix + self._pack(*values)


_OUTPUTS_ENCODERS: dict[tuple, OutputsEncoder] = {}


def encode_outputs(values, names) -> bytes:
    """std_msgs/Float64MultiArray of ``values`` labelled with ``names`` (cached encoder)."""
    key = tuple(names)
    enc = _OUTPUTS_ENCODERS.get(key)
    if enc is None:
        enc = _OUTPUTS_ENCODERS[key] = OutputsEncoder(key)
    return enc.encode(values)


# ------------------------------------------------------------------ decoders
class _Cursor:
    """Minimal little-endian CDR reader over a bytes-like buffer."""

    __slots__ = ("buf", "pos", "end")

    def __init__(self, buf, what: str):
        self.buf = memoryview(buf).cast("B") if not isinstance(buf, (bytes, bytearray)) else buf
        self.end = len(buf)
        if self.end < 4:
            raise CdrError(f"{what}: buffer of {self.end} bytes is too short for CDR")
        if bytes(self.buf[:2]) != b"\x00\x01":
            raise CdrError(f"{what}: not little-endian CDR (encapsulation {bytes(self.buf[:4]).hex()})")
        self.pos = 4

    def _take(self, size: int, align: int) -> int:
        p = self.pos
        p += (-(p - 4)) % align
        if p + size > self.end:
            raise CdrError(f"truncated CDR buffer ({self.end} bytes, need {p + size})")
        self.pos = p + size
        return p

    def u32(self) -> int:
        return struct.unpack_from("<I", self.buf, self._take(4, 4))[0]

    def i32(self) -> int:
        return struct.unpack_from("<i", self.buf, self._take(4, 4))[0]

    def string(self) -> str:
        n = self.u32()
        if n == 0:
            return ""
        p = self._take(n, 1)
        return bytes(self.buf[p:p + n - 1]).decode("utf-8")

    def strings(self) -> list[str]:
        return [self.string() for _ in range(self.u32())]

    def f64s(self) -> np.ndarray:
        n = self.u32()
        if n == 0:
            return np.zeros(0)
        p = self._take(8 * n, 8)
        return np.frombuffer(self.buf, "<f8", n, p).copy()

    def f64(self, k: int = 1):
        p = self._take(8 * k, 8)
        return struct.unpack_from(f"<{k}d", self.buf, p)

    def stamp_ns(self) -> int:
        sec = self.i32()
        return sec * NS_PER_S + self.u32()


def decode_clock(buf) -> int:
    """rosgraph_msgs/Clock -> time [ns]."""
    return _Cursor(buf, "Clock").stamp_ns()


def decode_joint_state_msg(buf):
    """Generic sensor_msgs/JointState -> (stamp_ns, frame_id, names, position, velocity, effort)."""
    c = _Cursor(buf, "JointState")
    t = c.stamp_ns()
    frame = c.string()
    names = c.strings()
    return t, frame, names, c.f64s(), c.f64s(), c.f64s()


_STATE_SIZE = STATE_LAYOUT.size


_STATE_FIX = struct.Struct("<iI")
_STATE_P = struct.Struct(f"<{len(STATE_JOINT_NAMES)}d")
_SP, _SV, _SE = (STATE_LAYOUT.offsets[k] for k in ("l_S", "dl_S", "T_S"))


def decode_joint_states(buf):
    """JointState state -> (stamp_ns, pos(5), vel(5), eff(5)) in the joint order
    ``winch``, ``tether_pitch``, ``tether_roll``, ``spool``, ``chord_pitch`` (any joint order in
    the buffer is accepted; a foreign message without the mission joints ``spool`` and
    ``chord_pitch`` decodes with zeros for them).

    pos/vel/eff are tuples on the fast path (our own layout) and arrays otherwise."""
    if len(buf) >= _STATE_SIZE and _is_our_state(buf):
        sec, nsec = _STATE_FIX.unpack_from(buf, 4)
        return (sec * NS_PER_S + nsec, _STATE_P.unpack_from(buf, _SP),
                _STATE_P.unpack_from(buf, _SV), _STATE_P.unpack_from(buf, _SE))
    t, _, names, pos, vel, eff = decode_joint_state_msg(buf)
    names = list(names)
    if any(j not in names for j in REQUIRED_STATE_JOINTS):
        raise CdrError(f"JointState joints {names} lack one of {REQUIRED_STATE_JOINTS}")
    for label, a in (("position", pos), ("velocity", vel), ("effort", eff)):
        if len(a) != len(names):
            raise CdrError(f"JointState {label} has {len(a)} entries, expected {len(names)}")
    if names != list(STATE_JOINT_NAMES):
        idx = [names.index(j) if j in names else -1 for j in STATE_JOINT_NAMES]
        pos, vel, eff = (np.array([a[i] if i >= 0 else 0.0 for i in idx]) for a in (pos, vel, eff))
    return t, pos, vel, eff


_CMD_SIZE = COMMAND_LAYOUT.size
_CMD_FIX = struct.Struct("<iI")
_CMD_F = COMMAND_LAYOUT.offsets["F_act"]
_CMD_V = COMMAND_LAYOUT.offsets["v_reel"]
_CMD_R = COMMAND_LAYOUT.offsets["release"]
_f64_at = struct.Struct("<d").unpack_from


def _const_runs(layout: FixedLayout):
    """(start, end, bytes) of each run of constant bytes (padding included, as zeros) after the
    stamp. A buffer matching them all is exactly our layout; anything else (e.g. another
    serializer's non-zero padding) takes the generic parser, which is always correct."""
    runs, body = [], 0
    tmpl = layout.template()
    for t in layout.tokens:
        n = len(t[1]) if t[0] == "c" else struct.calcsize("<" + t[1])
        if t[0] == "c":
            runs.append((4 + body, 4 + body + n, tmpl[4 + body:4 + body + n]))
        body += n
    return tuple(runs)


def _run_checker(runs):
    """A function buf -> bool comparing the constant runs (unrolled: no per-call generator)."""
    if len(runs) == 1:
        ((a0, b0, v0),) = runs
        return lambda buf: buf[a0:b0] == v0
    if len(runs) == 3:
        (a0, b0, v0), (a1, b1, v1), (a2, b2, v2) = runs
        return lambda buf: buf[a0:b0] == v0 and buf[a1:b1] == v1 and buf[a2:b2] == v2
    return lambda buf: all(buf[a:b] == v for a, b, v in runs)


_CMD_CONST_RUNS = _const_runs(COMMAND_LAYOUT)
_STATE_CONST_RUNS = _const_runs(STATE_LAYOUT)
_is_our_command = _run_checker(_CMD_CONST_RUNS)
_is_our_state = _run_checker(_STATE_CONST_RUNS)


def decode_command(buf) -> tuple[int, float, float, bool]:
    """JointState command -> (stamp_ns, F_act [N], v_reel [m/s], release): the effort and
    velocity of joint ``winch`` and the position of joint ``release`` (> 0.5: release).
    A command without velocities or without the ``release`` joint (recordings made before
    they existed) reads as v_reel = 0, release = False."""
    # fast path: our own layout (rclpy may append estimator slack at the end, ignored)
    if len(buf) >= _CMD_SIZE and _is_our_command(buf):
        sec, nsec = _CMD_FIX.unpack_from(buf, 4)
        return (sec * NS_PER_S + nsec, _f64_at(buf, _CMD_F)[0], _f64_at(buf, _CMD_V)[0],
                _f64_at(buf, _CMD_R)[0] > 0.5)
    t, _, names, pos, vel, eff = decode_joint_state_msg(buf)
    if COMMAND_JOINT_NAME not in names:
        raise CdrError(f"effort command has no joint {COMMAND_JOINT_NAME!r} (joints {names})")
    i = names.index(COMMAND_JOINT_NAME)
    if i >= len(eff):
        raise CdrError(f"effort command has {len(eff)} efforts for joints {names}")
    v_reel = float(vel[i]) if i < len(vel) else 0.0
    release = False
    if "release" in names:
        j = names.index("release")
        release = j < len(pos) and float(pos[j]) > 0.5
    return t, float(eff[i]), v_reel, release


def release_by(buf) -> str | None:
    """Who released in a command (:func:`encode_command`): ``"service"`` (a hand release),
    ``"controller"`` (the controller's rule) or None (no release)."""
    if len(buf) >= _CMD_SIZE and _is_our_command(buf):
        pos = _f64_at(buf, _CMD_R)[0]
    else:
        _, _, names, p, _, _ = decode_joint_state_msg(buf)
        j = names.index("release") if "release" in names else len(p)
        pos = float(p[j]) if j < len(p) else 0.0
    if pos <= 0.5:
        return None
    return "service" if pos > 1.5 else "controller"


def decode_effort_command(buf) -> tuple[int, float]:
    """JointState command -> (stamp_ns, F_act [N]): the effort of joint ``winch``."""
    if len(buf) >= _CMD_SIZE and _is_our_command(buf):
        sec, nsec = _CMD_FIX.unpack_from(buf, 4)
        return sec * NS_PER_S + nsec, _f64_at(buf, _CMD_F)[0]
    t, F, _, _ = decode_command(buf)
    return t, F


def decode_pose_stamped(buf):
    """geometry_msgs/PoseStamped -> (stamp_ns, frame_id, (x, y, z), (qx, qy, qz, qw))."""
    c = _Cursor(buf, "PoseStamped")
    t = c.stamp_ns()
    frame = c.string()
    v = c.f64(7)
    return t, frame, v[:3], v[3:]


def decode_payload_pose(buf):
    """PoseStamped of the payload -> (stamp_ns, r, u, w, beta, gamma): r = z, u = x, w = -y."""
    t, _, (x, y, z), q = decode_pose_stamped(buf)
    beta, gamma = quaternion_to_pitch_roll(*q)
    return t, z, x, -y, float(beta), float(gamma)


def decode_pose_array(buf):
    """geometry_msgs/PoseArray -> (stamp_ns, frame_id, poses (k, 7): x y z qx qy qz qw)."""
    c = _Cursor(buf, "PoseArray")
    t = c.stamp_ns()
    frame = c.string()
    k = c.u32()
    if k == 0:
        return t, frame, np.zeros((0, 7))
    p = c._take(56 * k, 8)
    return t, frame, np.frombuffer(c.buf, "<f8", 7 * k, p).reshape(k, 7).copy()


def decode_beads(buf):
    """PoseArray of the beads -> (stamp_ns, r, u, w), each an array of length n
    (r = z, u = x, w = -y)."""
    t, _, poses = decode_pose_array(buf)
    return t, poses[:, 2].copy(), poses[:, 0].copy(), -poses[:, 1]


def decode_float64_multiarray(buf):
    """std_msgs/Float64MultiArray -> (dims [(label, size, stride)], data_offset, data)."""
    c = _Cursor(buf, "Float64MultiArray")
    dims = []
    for _ in range(c.u32()):
        label = c.string()
        dims.append((label, c.u32(), c.u32()))
    off = c.u32()
    return dims, off, c.f64s()


def decode_outputs(buf):
    """Float64MultiArray of FMU outputs -> (names, values): names from the label."""
    dims, off, data = decode_float64_multiarray(buf)
    if len(dims) != 1:
        raise CdrError(f"outputs array has {len(dims)} dimensions, expected 1")
    names = dims[0][0].split(OUTPUTS_LABEL_SEP) if dims[0][0] else []
    values = data[off:off + dims[0][1]]
    if len(names) != len(values):
        raise CdrError(f"outputs label names {len(names)} outputs but the data holds {len(values)}")
    return names, values


__all__ = [
    "CdrError", "ENCAPSULATION", "FixedLayout", "LAYOUTS", "BeadsEncoder", "OutputsEncoder",
    "stamp_ns", "ns_to_msg_time", "msg_time_to_ns",
    "encode_clock", "encode_joint_states", "encode_command", "encode_effort_command", "encode_payload_pose",
    "encode_beads", "encode_outputs", "pitch_roll_to_quaternion", "quaternion_to_pitch_roll",
    "ruw_to_position", "position_to_ruw",
    "decode_clock", "decode_joint_state_msg", "decode_joint_states", "decode_command", "decode_effort_command",
    "decode_pose_stamped", "decode_payload_pose", "decode_pose_array", "decode_beads",
    "decode_float64_multiarray", "decode_outputs",
]


# ------------------------------------------------------------------ run tokens
#: length of a run token (fixed, so tokenized messages keep the 8-byte alignment of the body)
RUN_TOKEN_LEN = 8
_EMPTY_FRAME = b"\x01\x00\x00\x00\x00\x00\x00\x00"  # frame_id "" (u32 1, NUL) + 3 padding bytes
_TOKEN_FRAME_LEN = struct.pack("<I", RUN_TOKEN_LEN + 1)


def check_run_token(token: str) -> bytes:
    """The bytes of a run token: exactly RUN_TOKEN_LEN ASCII letters/digits (ValueError else)."""
    if not (isinstance(token, str) and len(token) == RUN_TOKEN_LEN and token.isascii() and token.isalnum()):
        raise ValueError(f"a run token is {RUN_TOKEN_LEN} ASCII letters or digits, not {token!r}")
    return token.encode("ascii")


def with_run_token(buf: bytes, token: bytes) -> bytes:
    """A stamped message whose ``header.frame_id`` is "" (our joint states and commands) with
    ``frame_id`` = the run token: the pairing of a bridge and its controller. The body after the
    header moves by 8 bytes, so every 8-byte alignment is kept."""
    return b"".join((buf[:12], _TOKEN_FRAME_LEN, token, b"\x00\x00\x00\x00", buf[20:]))


def strip_run_token(buf, token: bytes):
    """The message as :func:`with_run_token` got it (frame_id ""), or None unless its
    ``frame_id`` is exactly ``token`` (a stranger's message, or another run's)."""
    if len(buf) < 28 or buf[12:16] != _TOKEN_FRAME_LEN or buf[16:24] != token or buf[24] != 0:
        return None
    return b"".join((buf[:12], _EMPTY_FRAME, buf[28:]))


# ------------------------------------------------------------------ run keys (keyed tags)
#: bytes of a run key (a per-run secret shared by one bridge and its controller, never sent)
RUN_KEY_LEN = 32
#: environment variable that hands the run key (hex) to the two nodes of `tether run`
RUN_KEY_ENV = "TETHER_RUN_KEY"
#: hex characters of the keyed tag that follows the run token in ``header.frame_id``
RUN_TAG_HEX = 32
#: what a tag signs: a joint-state sample (bridge -> controller) or a command (controller -> bridge)
TAG_SAMPLE, TAG_COMMAND = b"S", b"C"
_TAGGED_FRAME_LEN = struct.pack("<I", RUN_TOKEN_LEN + RUN_TAG_HEX + 1)
_TAGGED_END = 16 + RUN_TOKEN_LEN + RUN_TAG_HEX + 4  # the body after a tagged frame_id (NUL + 3 padding)


def check_run_key(key_hex: str) -> bytes:
    """The bytes of a run key given as 2 * RUN_KEY_LEN hex digits (ValueError else)."""
    try:
        key = bytes.fromhex(key_hex) if isinstance(key_hex, str) else b""
    except ValueError:
        key = b""
    if len(key) != RUN_KEY_LEN:
        raise ValueError(f"a run key is {2 * RUN_KEY_LEN} hex digits ({RUN_KEY_LEN} random bytes)")
    return key


def run_tag(key: bytes, kind: bytes, plain) -> bytes:
    """The keyed tag of a message as encoded (frame_id ""): keyed BLAKE2b (a MAC, RFC 7693;
    3x faster here than HMAC-SHA256 through OpenSSL) over ``kind`` + the message, 16 bytes, as
    RUN_TAG_HEX ASCII hex digits."""
    return hashlib.blake2b(kind + bytes(plain), key=key, digest_size=RUN_TAG_HEX // 2).hexdigest().encode("ascii")


def with_run_tag(buf: bytes, token: bytes, key: bytes, kind: bytes) -> bytes:
    """A stamped message whose ``frame_id`` is "" with ``frame_id`` = the run token followed by
    :func:`run_tag` of the message: the token says which run the message belongs to (a label,
    public), the tag that the holder of the run's key wrote it. The body moves by 40 bytes (its
    8-byte alignment is kept)."""
    return b"".join((buf[:12], _TAGGED_FRAME_LEN, token, run_tag(key, kind, buf), b"\x00\x00\x00\x00", buf[20:]))


def open_run_tag(buf, token: bytes, key: bytes, kind: bytes):
    """Classify a received message against this run's token and key: ``("stranger", None)``
    unless its ``frame_id`` starts with ``token`` (another run's, or anybody's message),
    ``("forged", None)`` if it carries the token without a valid tag of ``kind`` (copied token,
    wrong key, altered body), else ``("own", message as encoded with frame_id "")``."""
    if len(buf) < 24 or buf[16:24] != token or buf[12:16] not in (_TOKEN_FRAME_LEN, _TAGGED_FRAME_LEN):
        return "stranger", None
    if buf[12:16] != _TAGGED_FRAME_LEN or len(buf) < _TAGGED_END or buf[_TAGGED_END - 4] != 0:
        return "forged", None
    plain = b"".join((buf[:12], _EMPTY_FRAME, buf[_TAGGED_END:]))
    tag = bytes(buf[24:24 + RUN_TAG_HEX])
    if not hmac.compare_digest(tag, run_tag(key, kind, plain)):
        return "forged", None
    return "own", plain
