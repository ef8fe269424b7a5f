"""The plant as a plain Python object: initial conditions, stepping, outputs, state snapshots.

No FMI here: the pythonfmu slave (:mod:`fmu_tether.slave`) is a thin layer over
:class:`TetherModel`, and tests or tools can use it directly.
"""
from __future__ import annotations

import math
import struct

import numpy as np

from . import dynamics as dyn
from . import layout as L
from . import params as P


def mat_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (body -> N)."""
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    return q / np.linalg.norm(q)


def initial_state(values: dict, n: int, eq: P.Equilibrium | None = None) -> np.ndarray:
    """State at t = 0: rigid rotation about +Z at the equilibrium rate with the tether at its
    quasi-static stretch, straight at (theta_0, phi_0) from the local vertical, each segment
    stretched by a further ``strain_0``.

    ECI frame: X through the station, Z the orbit normal, so at t = 0 the orbital frame is
    e_r = X, e_t = Y, e_n = Z.
    """
    eq = eq or P.equilibrium(values, n)
    l0 = values["L_T"] / (n + 1)
    seg = eq.seg_len + values["strain_0"] * l0
    th, ph = values["theta_0"], values["phi_0"]
    e_r, e_t, e_n = np.eye(3)
    down = math.cos(ph) * (-math.cos(th) * e_r + math.sin(th) * e_t) + math.sin(ph) * e_n
    X_S = eq.rho[0] * e_r
    y = np.zeros(L.state_size(n))
    s = np.concatenate(([0.0], np.cumsum(seg)))  # arc length to S, beads, payload attachment
    X = X_S[None, :] + s[:, None] * down[None, :]
    # payload: body z along the tether towards the station, body x as close to e_t as possible
    z_b = -down
    x_b = e_t - np.dot(e_t, z_b) * z_b
    x_b /= np.linalg.norm(x_b)
    y_b = np.cross(z_b, x_b)
    R_P = np.column_stack([x_b, y_b, z_b])
    a_P = np.array([0.0, 0.0, values["a_P"]])
    X[-1] = X[-1] - R_P @ a_P  # CM below the attachment point
    Om = np.array([0.0, 0.0, eq.Omega])
    if values.get("e_orbit", 0.0) > 0.0:
        # eccentric orbit: the station on its Kepler orbit at true anomaly nu0 (radial and
        # transverse velocity), everything else moving rigidly with the station's orbital
        # frame (rate v_t/r about +Z)
        from .environment import station_orbit

        _r, v_r, v_t, w = station_orbit(values)
        Om = np.array([0.0, 0.0, w])
        V = np.array([v_r, v_t, 0.0])[None, :] + np.cross(Om[None, :], X - X_S[None, :])
    else:
        V = np.cross(Om[None, :], X)
    # ejection: the capsule moves down the tether at v_eject, the beads in proportion
    frac = np.concatenate((s / s[-1], [1.0]))[:n + 2]
    frac[-1] = 1.0
    V = V + values["v_eject"] * frac[:, None] * down[None, :]
    y[L.off_x(n):L.off_v(n)] = X.ravel()
    y[L.off_v(n):L.off_q_s(n)] = V.ravel()
    # station: body (x, y, z) = (e_r, e_t, e_n): min inertia radial, max normal (stable)
    y[L.off_q_s(n):L.off_q_s(n) + 4] = (1.0, 0.0, 0.0, 0.0)
    y[L.off_w_s(n):L.off_w_s(n) + 3] = Om  # body = N at t = 0
    y[L.off_q_p(n):L.off_q_p(n) + 4] = mat_to_quat(R_P)
    y[L.off_w_p(n):L.off_w_p(n) + 3] = R_P.T @ Om
    y[L.off_dep(n) + L.DEP_L] = values["L_T"]
    # winch: the rate is set from v_reel on every step; brake: the spool turns with the ejection
    y[L.off_dep(n) + L.DEP_LDOT] = max(values["v_eject"], 0.0) if values["deployer"] == "brake" else 0.0
    y[L.off_dsc(n) + L.DSC_RELEASED] = 0.0
    y[L.off_dsc(n) + L.DSC_T_RELEASE] = -1.0
    y[L.off_dsc(n) + L.DSC_SNAPPED] = 0.0
    return y


def chord_angle(y: np.ndarray, n: int) -> float:
    """In-plane angle [rad] of the station-capsule chord from the local vertical (positive
    ahead, +e_t), in the station's orbital frame: atan2(u_P, r_P). Plain float arithmetic (it
    runs at every communication point of rule ``vertical``)."""
    iv = L.off_v(n)
    ip = 3 * (n + 1)
    X0, X1, X2, V0, V1, V2 = y[0:3].tolist() + y[iv:iv + 3].tolist()
    d0, d1, d2 = (y[ip:ip + 3] - y[0:3]).tolist()
    h0, h1, h2 = X1 * V2 - X2 * V1, X2 * V0 - X0 * V2, X0 * V1 - X1 * V0
    # e_t is along h x X (positive scale factors do not change atan2)
    t0, t1, t2 = h1 * X2 - h2 * X1, h2 * X0 - h0 * X2, h0 * X1 - h1 * X0
    rX = math.sqrt(X0 * X0 + X1 * X1 + X2 * X2)
    rt = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
    return math.atan2((d0 * t0 + d1 * t1 + d2 * t2) / rt, -(d0 * X0 + d1 * X1 + d2 * X2) / rX)


_STATE_MAGIC = b"TPS1"
_STATE_HEAD = "<4sidd"


def snapshot_header(blob: bytes) -> tuple[int, float, float]:
    """(n, time [s], F_act [N]) of a :meth:`TetherModel.snapshot` blob; ValueError if it is not one."""
    hs = struct.calcsize(_STATE_HEAD)
    if len(blob) < hs:
        raise ValueError("FMU state blob too short")
    magic, n, t, F = struct.unpack(_STATE_HEAD, blob[:hs])
    if magic != _STATE_MAGIC:
        raise ValueError("not a TetherPlant FMU state (bad magic)")
    if len(blob) != hs + 8 * L.state_size(n):
        raise ValueError("FMU state blob has the wrong size")
    return n, t, F


class TetherModel:
    """The plant: parameters resolved and validated, state, fixed-step RK4 stepping."""

    def __init__(self, values: dict, n: int):
        self.values = P.validate(values, n)
        self.n = n
        self.eq = P.equilibrium(self.values, n)
        self.p = P.kernel_params(self.values, n, self.eq.Omega)
        self.l_S_eq = float(self.eq.seg_len[0])
        #: the kernel's environment argument: None (vacuum, point-mass Earth: the kernel compiled
        #: without those terms) or the parameter vector (gravity = j2 or an atmosphere)
        self.env = self.p if (self.p[L.P_GRAV] > 0.5 or self.p[L.P_ATM] > 0.5) else None
        ms = self.values["max_step"]
        self.buf = dyn.make_buffers(n)
        #: the internal step of :func:`dynamics.advance_step`: [choice (0 given, 1 automatic, 2
        #: automatic RK4 only), sub-steps, RKC2 stages, locate (1.0/0.0), internal step [s]]
        self._ch = np.zeros(5)
        self._no_out = np.zeros(0)  # advance_step without sensors
        #: stabilised (RKC2) steps for overdamped short tethers (automatic step only)
        self.stabilised = True
        self._i_L = L.off_dep(n) + L.DEP_L
        self._i_rel, self._i_cut = L.off_dsc(n) + L.DSC_RELEASED, L.off_dsc(n) + L.DSC_CUT
        self.max_step = ms if ms > 0.0 else dyn.auto_max_step(self.p, n)
        self._v = 0.0  # v_reel [m/s]
        self.y = initial_state(self.values, n, self.eq)
        self._y_try = self.y.copy()
        self.out = np.zeros(L.n_outputs(n))
        self.u = np.zeros(L.N_INPUT)  # kernel inputs: F_act [N], v_reel [m/s]
        self.F_act = 0.0
        self.release_cmd = False  # the latched release input
        self.cut_cmd = False  # the latched cut_tether input (effective once released)
        self.time = 0.0
        self.rule = self.values["release_rule"]
        self._chord = (None, 0.0)  # (time, chord angle) at the last communication point
        self.refresh_outputs()

    @property
    def orbital_rate(self) -> float:
        return self.eq.Omega

    def refresh_outputs(self) -> np.ndarray:
        dyn.compute_outputs_work(self.y, self.p, self.F_act, self.n, self.l_S_eq, self.out, dyn.OUT_ALL,
                                 self.buf[5])
        return self.out

    # ---- deployment and release
    @property
    def L_dep(self) -> float:
        """Deployed unstretched length [m]."""
        return float(self.y[L.off_dep(self.n) + L.DEP_L])

    @property
    def dL_dep(self) -> float:
        """Pay-out rate [m/s]."""
        return float(self.y[L.off_dep(self.n) + L.DEP_LDOT])

    @property
    def released(self) -> bool:
        return bool(self.y[L.off_dsc(self.n) + L.DSC_RELEASED] > 0.5)

    @property
    def t_release(self) -> float:
        """Release time [s], -1 before the release."""
        return float(self.y[L.off_dsc(self.n) + L.DSC_T_RELEASE])

    def release_now(self, t: float | None = None) -> None:
        """Cut the capsule free at time t [s] (default: now): from then on the last segment
        (bead n to the capsule) carries no force; the tether's free end stays with the station."""
        if self.released:
            return
        i = L.off_dsc(self.n)
        self.y[i + L.DSC_RELEASED] = 1.0
        self.y[i + L.DSC_T_RELEASE] = self.time if t is None else float(t)

    @property
    def tether_cut(self) -> bool:
        """True once the tether was cut at the deployer."""
        return bool(self.y[L.off_dsc(self.n) + L.DSC_CUT] > 0.5)

    def cut_now(self) -> None:
        """Cut the tether at the deployer (only after the release: before it the command waits,
        latched): from then on segment 0 (station to bead 1) carries nothing, the station no
        longer feels the tether, the beads fly free as a chain, the spool stops."""
        if self.tether_cut or not self.released:
            return
        self.y[L.off_dsc(self.n) + L.DSC_CUT] = 1.0
        self.y[L.off_dep(self.n) + L.DEP_LDOT] = 0.0

    def vertical_armed(self) -> bool:
        """Rule ``vertical`` is armed once pay-out has stopped (dL_dep == 0) after a pay-out
        (L differs from its initial value) or with the tether fully deployed (L == L_max)."""
        Ld = self.L_dep
        return self.dL_dep == 0.0 and (Ld != self.values["L_T"] or Ld >= self.p[L.P_LMAX])

    @property
    def max_step(self) -> float:
        """Largest internal step [s] (RK4, or RKC2 with :attr:`s_rkc` stages): the user's
        ``max_step``, else the automatic choice of the last step (before the first: RK4's at L_T)."""
        return float(self._ch[4])

    @max_step.setter
    def max_step(self, value: float) -> None:
        ch = self._ch
        ch[4] = float(value)
        ch[2] = 0.0  # RK4 unless the automatic choice says otherwise (RKC2 stages)
        # beyond RK4's stability limit (a user max_step) slack switches are not located: an
        # unstable run must still diverge (and be discarded), not be kept finite by the
        # switches that cut its steps into pieces
        L_dep = float(self.y[self._i_L]) if hasattr(self, "y") else float(self.p[L.P_LT])
        unstable = ch[4] * dyn.highest_rate(self.p, self.n, L_dep) > dyn.RK4_STABILITY_LIMIT
        ch[3] = 0.0 if unstable else 1.0  # slack-event location

    @property
    def s_rkc(self) -> int:
        """RKC2 stages of the last step's internal steps (0: RK4)."""
        return int(self._ch[2])

    def substeps(self, h: float) -> int:
        """Number of internal steps (of equal length <= max_step) over a communication step h [s]."""
        return max(1, int(math.ceil(h / self.max_step - 1e-9)))

    def advance(self, h: float, F_act: float | None = None, sensors_out: np.ndarray | None = None,
                v_reel: float | None = None, release: bool | None = None, cut: bool | None = None) -> bool:
        """Integrate over a communication step h [s] holding F_act [N] and v_reel [m/s]; on
        failure (the state becomes non-finite) the state is left as it was and False is returned.
        With ``sensors_out`` the winch sensors (outputs 0 .. ``dynamics.N_SENSOR_OUT``-1)
        of the new state are written into it in the same kernel call.

        Release: the ``release`` input (latched) releases at the start of the step; rule
        ``time`` splits the step at ``release_time``; rule ``vertical`` is checked at the end
        of the step (a communication point): the chord angle went from > 0 to <= 0 while
        :meth:`vertical_armed`.

        Cut: the ``cut`` input (latched) cuts the tether at the start of the first step that
        begins after the release (:meth:`cut_now`)."""
        if cut:
            self.cut_cmd = True
        y = self.y
        released = y[self._i_rel] > 0.5
        if self.cut_cmd and released and not y[self._i_cut] > 0.5:
            self.cut_now()
        if F_act is not None:
            self.F_act = F = float(F_act)
        else:
            F = self.F_act
        if v_reel is not None:
            self._v = v = float(v_reel)
        else:
            v = self._v
        if release:
            self.release_cmd = True
        if not (math.isfinite(F) and math.isfinite(v)):
            return False
        u = self.u
        u[0] = F
        u[1] = v
        t0 = self.time
        if released or (self.rule == "never" and not self.release_cmd):  # no event to watch
            # (_advance_raw written out: the common path, once per communication step)
            ch = self._ch
            ch[0] = 0.0 if self.values["max_step"] > 0.0 else (1.0 if self.stabilised else 2.0)
            yt = self._y_try
            if dyn.advance_step(y, yt, self.p, u, self.n, h, self.buf,
                                self._no_out if sensors_out is None else sensors_out, self.l_S_eq, t0, ch,
                                self.env) != 0:
                return False
            self.y, self._y_try = yt, y
            self.time = t0 + h
            return True
        if self.release_cmd:
            self.release_now()
            return self.advance(h, None, sensors_out, None, None, None)
        rule = self.rule
        if rule == "time" and self.values["release_time"] <= t0 + h:
            t_r = self.values["release_time"]
            if t0 < t_r < t0 + h:  # split the step at the release time
                y_save = self.y.copy()
                if not self._advance_raw(t_r - t0, None, t0):
                    return False
                self.release_now(t_r)
                if not self._advance_raw(t0 + h - t_r, sensors_out, t_r):
                    self.y[:] = y_save  # nothing is committed on failure
                    return False
                self.time = t0 + h
                return True
            if t_r <= t0:
                self.release_now(t0)
                return self.advance(h, None, sensors_out)
            if not self._advance_raw(h, sensors_out, t0):  # t_r at the end of this step
                return False
            self.time = t0 + h
            self.release_now(self.time)
            return True
        th_prev = 0.0
        if rule == "vertical":  # the angle at this communication point (cached from the last step)
            t_c, th_prev = self._chord
            if t_c != t0:
                th_prev = chord_angle(self.y, self.n)
        if not self._advance_raw(h, sensors_out, t0):
            return False
        self.time = t0 + h
        if rule == "vertical":
            th = chord_angle(self.y, self.n)
            self._chord = (self.time, th)
            if th_prev > 0.0 and th <= 0.0 and self.vertical_armed():
                self.release_now(self.time)
        return True

    def _advance_raw(self, h: float, sensors_out, t0: float) -> bool:
        """One kernel call (:func:`dynamics.advance_step`): the internal step chosen there
        (automatic: from the shortest deployed length over the coming step, see
        :func:`dynamics.step_choice`; a user ``max_step`` as set), the step, and with
        ``sensors_out`` the mission sensors of the new state."""
        ch = self._ch
        ch[0] = 0.0 if self.values["max_step"] > 0.0 else (1.0 if self.stabilised else 2.0)
        yt = self._y_try
        if dyn.advance_step(self.y, yt, self.p, self.u, self.n, h, self.buf,
                            self._no_out if sensors_out is None else sensors_out, self.l_S_eq, t0, ch,
                            self.env) != 0:
            return False
        self.y, self._y_try = yt, self.y
        return True

    # ---- state snapshots (get/set/serialize FMU state): raw float64, never pickle
    def snapshot(self) -> bytes:
        head = struct.pack("<4sidd", _STATE_MAGIC, self.n, self.time, self.F_act)
        return head + self.y.astype("<f8").tobytes()

    def restore(self, blob: bytes) -> None:
        hs = struct.calcsize("<4sidd")
        if len(blob) < hs:
            raise ValueError("FMU state blob too short")
        magic, n, t, F = struct.unpack("<4sidd", blob[:hs])
        if magic != _STATE_MAGIC or n != self.n:
            raise ValueError("FMU state blob does not belong to this model")
        y = np.frombuffer(blob[hs:], dtype="<f8")
        if y.shape[0] != self.y.shape[0]:
            raise ValueError("FMU state blob has the wrong size")
        if not (np.all(np.isfinite(y)) and math.isfinite(t) and math.isfinite(F)):
            raise ValueError("FMU state blob contains non-finite values")
        self.y[:] = y
        self.time, self.F_act = t, F
        self._chord = (None, 0.0)
        # the latched release input belongs to the state: a rewind to before the release
        # un-latches it (release_cmd is only ever true together with the released flag in y)
        self.release_cmd = self.released
        self.cut_cmd = self.tether_cut
        self.refresh_outputs()
