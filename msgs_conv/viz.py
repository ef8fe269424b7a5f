"""The 3-D view of a run: the transform tree (``/tf``, ``/tf_static``) and the tether as a
``visualization_msgs/MarkerArray`` (``/tether/markers``), hand-written CDR like :mod:`msgs_conv.cdr`.

Frames (one tree, REP 105 style names):

=================== ================ ================================================================
frame               parent           what
=================== ================ ================================================================
``earth_inertial``  (root)           ECI frame N of the plant: origin at Earth's centre, X through
                                     the station's initial position, Z along the orbit normal
``station_orbital`` earth_inertial   the station's right-handed LVLH frame (``/tf``): x = along-track
                                     e_t, y = -e_n, z = nadir -e_r (:mod:`msgs_conv.cdr`)
``capsule_body``    station_orbital  the payload (``/tf``): position (u_P, -w_P, r_P), attitude
                                     ``q_y(-beta_P) q_x(gamma_P)`` (the ``/tether/payload/pose``)
``station_body``    station_orbital  static (``/tf_static``, identity): the station's attitude is
                                     not an FMU output
=================== ================ ================================================================

Where the station is in ECI. The FMU has no station ECI output, so the orbital frame is derived
from the circular reference orbit: angle ``theta = Omega_orb * t`` about Z, position
``R_S (cos theta, sin theta, 0)`` with ``R_S = (mu / Omega_orb^2)^(1/3)``, the radius of the circular
orbit of the equilibrium rate (the FMU starts the station at 6371 km + ``h_orbit``; with the
station's 415 t against a capsule of a few hundred kg the two differ by metres). If the plant ever
reports ``x_S``, ``y_S``, ``z_S`` [m] (station ECI position), those are used instead, and the
frame's axes follow that position (orbit normal kept along Z).

Markers (all in ``station_orbital``, namespace ``tether``; sizes scale with the station-capsule
distance ``d_SP`` so that they are visible at any tether length: ``s = max(d_SP, 1 m) / 100``):

== ============ ======================================================================
id type         what
== ============ ======================================================================
0  LINE_STRIP   the tether: station attachment (origin), the n beads, the capsule
1  SPHERE_LIST  the beads
2  CUBE         the station (edge 2 s)
3  CYLINDER     the capsule (diameter s, height 1.5 s; its axis is the capsule's symmetry axis)
4  ARROW        capsule body x axis (red), 3 s long
5  ARROW        capsule body y axis (green)
6  ARROW        capsule body z axis (blue; the symmetry axis points along -z, up to the station)
== ============ ======================================================================
"""
from __future__ import annotations

import math
import struct

import numpy as np

from orbit.constants import MU_EARTH

from . import topics as T
from .cdr import ENCAPSULATION, NS_PER_S

# Marker types and action (visualization_msgs/Marker constants)
ARROW, CUBE, SPHERE, CYLINDER, LINE_STRIP, SPHERE_LIST = 0, 1, 2, 3, 4, 7
ADD = 0
MARKER_NS = "tether"

_I32 = struct.Struct("<i").pack
_U32 = struct.Struct("<I").pack
_STAMP = struct.Struct("<iI").pack


class _Out:
    """A little-endian CDR (XCDR1) writer: primitives aligned to their size from the body start."""

    __slots__ = ("b",)

    def __init__(self):
        self.b = bytearray(ENCAPSULATION)

    def align(self, n: int) -> None:
        pad = (4 - len(self.b)) % n
        if pad:
            self.b += bytes(pad)

    def u32(self, v: int) -> None:
        self.align(4)
        self.b += _U32(v)

    def i32(self, v: int) -> None:
        self.align(4)
        self.b += _I32(v)

    def u8(self, v: int) -> None:
        self.b.append(v & 0xFF)

    def f64(self, *v) -> None:
        self.align(8)
        self.b += struct.pack(f"<{len(v)}d", *v)

    def f32(self, *v) -> None:
        self.align(4)
        self.b += struct.pack(f"<{len(v)}f", *v)

    def string(self, s: str) -> None:
        e = s.encode("utf-8")
        self.u32(len(e) + 1)
        self.b += e + b"\x00"

    def header(self, sec: int, nsec: int, frame: str) -> None:
        self.align(4)
        self.b += _STAMP(sec, nsec)
        self.string(frame)

    def points(self, xyz: np.ndarray) -> None:
        """sequence<geometry_msgs/Point> from an (k, 3) array."""
        k = len(xyz)
        self.u32(k)
        if k:
            self.align(8)
            self.b += np.ascontiguousarray(xyz, "<f8").tobytes()


# ------------------------------------------------------------------ geometry
def quat_from_matrix(R) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix (Shepperd's method, w >= 0)."""
    m00, m01, m02 = R[0]
    m10, m11, m12 = R[1]
    m20, m21, m22 = R[2]
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = ((m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s)
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = (0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s)
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = ((m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = ((m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s)
    if q[3] < 0.0:
        q = tuple(-c for c in q)
    return q


def quat_to_matrix(q) -> np.ndarray:
    """Rotation matrix of a unit quaternion (x, y, z, w)."""
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def orbital_frame(t: float, Omega: float, R_S=None):
    """Pose of ``station_orbital`` in ``earth_inertial`` at time t [s]: (position [m], quaternion).

    ``R_S``: the station's ECI position [m] (3 values) if known, else the circular reference
    orbit of rate Omega [rad/s] (module docstring). The LVLH axes in ECI are the columns
    (e_t, -e_n, -e_r) with e_r = R_S/|R_S|, e_n = Z, e_t = e_n x e_r.
    """
    if R_S is None:
        rad = (MU_EARTH / (Omega * Omega)) ** (1.0 / 3.0) if Omega > 0.0 else 0.0
        th = Omega * t
        pos = (rad * math.cos(th), rad * math.sin(th), 0.0)
        er = (math.cos(th), math.sin(th), 0.0)
    else:
        pos = tuple(float(c) for c in R_S)
        nr = math.hypot(pos[0], pos[1]) or 1.0
        er = (pos[0] / nr, pos[1] / nr, 0.0)
    et = (-er[1], er[0], 0.0)  # Z x e_r
    R = ((et[0], 0.0, -er[0]),
         (et[1], 0.0, -er[1]),
         (0.0, -1.0, 0.0))
    return pos, quat_from_matrix(R)


def payload_quaternion(beta: float, gamma: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of ``q_y(-beta) q_x(gamma)`` (as :func:`msgs_conv.cdr.encode_payload_pose`)."""
    cb, sb = math.cos(0.5 * beta), math.sin(0.5 * beta)
    cg, sg = math.cos(0.5 * gamma), math.sin(0.5 * gamma)
    return (cb * sg, -sb * cg, sb * sg, cb * cg)


# ------------------------------------------------------------------ messages
def encode_tf(transforms) -> bytes:
    """tf2_msgs/TFMessage of ``transforms``: (stamp_ns, parent, child, (x, y, z), (qx, qy, qz, qw))."""
    o = _Out()
    o.u32(len(transforms))
    for stamp, parent, child, p, q in transforms:
        sec, nsec = divmod(int(stamp), NS_PER_S)
        o.header(sec, nsec, parent)
        o.string(child)
        o.f64(*p, *q)
    return bytes(o.b)


def _marker_trailer() -> bytes:
    """The constant fields after ``points`` (empty colors, texture, uv coordinates, text, mesh),
    which start 4-aligned and hold only 4-byte and 1-byte fields: one constant run of bytes."""
    o = _Out()
    o.u32(0)  # colors
    o.string("")  # texture_resource
    o.header(0, 0, "")  # texture: sensor_msgs/CompressedImage
    o.string("")  # format
    o.u32(0)  # data
    o.u32(0)  # uv_coordinates
    o.string("")  # text
    o.string("")  # mesh_resource
    o.string("")  # mesh_file.filename
    o.u32(0)  # mesh_file.data
    o.u8(0)  # mesh_use_embedded_materials
    return bytes(o.b[4:])


_TRAILER = _marker_trailer()
_FRAME_NS = None  # frame_id + ns strings, encoded once (both end 4-aligned from a 4-aligned start)
#: color (4 f32), lifetime (sec i32, nanosec u32 = 0: forever), frame_locked, padding, points count
_MID = struct.Struct("<4fiIB3xI").pack


def _marker(o: _Out, sec: int, nsec: int, mid: int, mtype: int, pose, scale, color,
            points=None) -> None:
    global _FRAME_NS
    if _FRAME_NS is None:
        f = _Out()
        f.string(T.FRAME_ORBITAL)
        f.string(MARKER_NS)
        _FRAME_NS = bytes(f.b[4:])
    o.align(4)
    o.b += _STAMP(sec, nsec)
    o.b += _FRAME_NS
    o.align(4)
    o.b += struct.pack("<3i", mid, mtype, ADD)
    o.f64(*pose, *scale)  # position, orientation, scale
    k = 0 if points is None else len(points)
    o.b += _MID(*color, 0, 0, 0, k)
    if k:
        o.align(8)
        o.b += np.ascontiguousarray(points, "<f8").tobytes()
    o.b += _TRAILER


_IDENT = (0.0, 0.0, 0.0, 1.0)
TETHER_COLOR = (1.0, 0.85, 0.2, 1.0)
BEAD_COLOR = (1.0, 0.6, 0.1, 1.0)
STATION_COLOR = (0.7, 0.7, 0.75, 1.0)
CAPSULE_COLOR = (0.9, 0.9, 0.95, 1.0)
AXIS_COLORS = ((1.0, 0.1, 0.1, 1.0), (0.1, 0.9, 0.1, 1.0), (0.2, 0.4, 1.0, 1.0))


def encode_markers(stamp_ns: int, beads_xyz: np.ndarray, capsule_xyz, capsule_q,
                   scale: float) -> bytes:
    """visualization_msgs/MarkerArray of the tether (module docstring) in ``station_orbital``.

    beads_xyz: (n, 3) bead positions [m] in LVLH; capsule_xyz, capsule_q: the capsule's position
    [m] and attitude (x, y, z, w); scale: the size unit s [m]."""
    sec, nsec = divmod(int(stamp_ns), NS_PER_S)
    s = float(scale)
    cx, cy, cz = (float(c) for c in capsule_xyz)
    q = tuple(float(c) for c in capsule_q)
    line = np.empty((len(beads_xyz) + 2, 3))
    line[0] = 0.0
    line[1:-1] = beads_xyz
    line[-1] = (cx, cy, cz)
    o = _Out()
    o.u32(7)
    _marker(o, sec, nsec, 0, LINE_STRIP, (0.0, 0.0, 0.0) + _IDENT, (0.15 * s, 0.0, 0.0),
            TETHER_COLOR, line)
    _marker(o, sec, nsec, 1, SPHERE_LIST, (0.0, 0.0, 0.0) + _IDENT, (0.4 * s,) * 3, BEAD_COLOR,
            beads_xyz)
    _marker(o, sec, nsec, 2, CUBE, (0.0, 0.0, 0.0) + _IDENT, (2 * s, 2 * s, 2 * s), STATION_COLOR)
    _marker(o, sec, nsec, 3, CYLINDER, (cx, cy, cz) + q, (s, s, 1.5 * s), CAPSULE_COLOR)
    R = quat_to_matrix(q)
    start = np.array([cx, cy, cz])
    for j in range(3):
        pts = np.array([start, start + 3.0 * s * R[:, j]])
        _marker(o, sec, nsec, 4 + j, ARROW, (0.0, 0.0, 0.0) + _IDENT, (0.15 * s, 0.35 * s, 0.6 * s),
                AXIS_COLORS[j], pts)
    return bytes(o.b)


class VizEncoder:
    """The 3-D view messages of one sample from the FMU outputs (scalars by name index ``O``,
    bead arrays r, u, w). ``static()`` once at the start, ``step()`` at the beads' rate."""

    def __init__(self, scalar_index: dict[str, int]):
        O = scalar_index
        self._i = [O[k] for k in ("r_P", "u_P", "w_P", "beta_P", "gamma_P", "d_SP", "Omega_orb")]
        self._i_RS = [O[k] for k in ("x_S", "y_S", "z_S")] if all(
            k in O for k in ("x_S", "y_S", "z_S")) else None

    @staticmethod
    def static(stamp_ns: int = 0) -> list[tuple[str, bytes]]:
        """/tf_static: station_orbital -> station_body (identity)."""
        return [(T.TF_STATIC, encode_tf([(stamp_ns, T.FRAME_ORBITAL, T.FRAME_STATION,
                                          (0.0, 0.0, 0.0), _IDENT)]))]

    def step(self, stamp_ns: int, scalars, r, u, w) -> list[tuple[str, bytes]]:
        """/tf (earth_inertial -> station_orbital -> capsule_body) and /tether/markers."""
        i = self._i
        rP, uP, wP, beta, gamma, d_SP, Om = (float(scalars[k]) for k in i)
        R_S = None if self._i_RS is None else [scalars[k] for k in self._i_RS]
        pos, q_orb = orbital_frame(stamp_ns * 1e-9, Om, R_S)
        q_P = payload_quaternion(beta, gamma)
        cap = (uP, -wP, rP)
        tf = encode_tf([(stamp_ns, T.FRAME_INERTIAL, T.FRAME_ORBITAL, pos, q_orb),
                        (stamp_ns, T.FRAME_ORBITAL, T.FRAME_CAPSULE, cap, q_P)])
        beads = np.column_stack((u, -np.asarray(w), r))
        scale = max(abs(d_SP), 1.0) / 100.0
        return [(T.TF, tf), (T.MARKERS, encode_markers(stamp_ns, beads, cap, q_P, scale))]


__all__ = ["VizEncoder", "encode_tf", "encode_markers", "orbital_frame", "payload_quaternion",
           "quat_from_matrix", "quat_to_matrix"]
