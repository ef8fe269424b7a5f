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
    a_P = np.array(P.PAYLOAD_ATTACH)
    X[-1] = X[-1] - R_P @ a_P  # CM below the attachment point
    Om = np.array([0.0, 0.0, eq.Omega])
    V = np.cross(Om[None, :], X)
    y[L.off_x(n):L.off_v(n)] = X.ravel()
    y[L.off_v(n):L.off_q_s(n)] = V.ravel()
    # station: body (x, y, z) = (e_r, e_t, e_n): min inertia radial, max normal (stable)
    y[L.off_q_s(n):L.off_q_s(n) + 4] = (1.0, 0.0, 0.0, 0.0)
    y[L.off_w_s(n):L.off_w_s(n) + 3] = Om  # body = N at t = 0
    y[L.off_q_p(n):L.off_q_p(n) + 4] = mat_to_quat(R_P)
    y[L.off_w_p(n):L.off_w_p(n) + 3] = R_P.T @ Om
    return y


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
        ms = self.values["max_step"]
        self._h_nsub = (None, 1)  # (h, substeps(h)) of the last advance
        self.max_step = ms if ms > 0.0 else dyn.auto_max_step(self.p, n)
        self.y = initial_state(self.values, n, self.eq)
        self._y_try = self.y.copy()
        self.buf = dyn.make_buffers(n)
        self.out = np.zeros(L.n_outputs(n))
        self.F_act = 0.0
        self.time = 0.0
        self.refresh_outputs()

    @property
    def orbital_rate(self) -> float:
        return self.eq.Omega

    def refresh_outputs(self) -> np.ndarray:
        dyn.compute_outputs(self.y, self.p, self.F_act, self.n, self.l_S_eq, self.out)
        return self.out

    @property
    def max_step(self) -> float:
        """Largest internal RK4 step [s]."""
        return self._max_step

    @max_step.setter
    def max_step(self, value: float) -> None:
        self._max_step = float(value)
        self._h_nsub = (None, 1)

    def substeps(self, h: float) -> int:
        """Number of RK4 steps (of equal length <= max_step) over a communication step h [s]."""
        return max(1, int(math.ceil(h / self._max_step - 1e-9)))

    def advance(self, h: float, F_act: float | None = None, sensors_out: np.ndarray | None = None) -> bool:
        """Integrate over a communication step h [s] holding F_act [N]; on failure (the
        state becomes non-finite) the state is left as it was and False is returned.
        With ``sensors_out`` the winch sensors (outputs 0 .. ``dynamics.N_SENSOR_OUT``-1)
        of the new state are written into it in the same kernel call."""
        if F_act is not None:
            self.F_act = float(F_act)
        F = self.F_act
        if not math.isfinite(F):
            return False
        h_last, nsub = self._h_nsub
        if h != h_last:
            nsub = self.substeps(h)
            self._h_nsub = (h, nsub)
        yt = self._y_try
        if sensors_out is None:
            st = dyn.rk4_try(self.y, yt, self.p, F, self.n, h, nsub, self.buf)
        else:
            st = dyn.rk4_try_sensors(self.y, yt, self.p, F, self.n, h, nsub, self.buf, sensors_out, self.l_S_eq)
        if st != 0:
            return False
        self.y, self._y_try = yt, self.y
        self.time += h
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
        self.refresh_outputs()
