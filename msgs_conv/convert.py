"""FMU outputs -> ROS messages: the single place mapping FMU variables to message fields.

=============================  ==================================================================
topic                          fields (FMU output names, :mod:`fmu_tether.layout`)
=============================  ==================================================================
``/clock``                     ``clock`` = sample time t_k
``/tether/winch/joint_states`` ``header.stamp`` = t_k; joints ``winch`` (position ``l_S``,
                               velocity ``dl_S``, effort ``T_S``), ``tether_pitch`` (``theta_S``,
                               ``dtheta_S``, 0), ``tether_roll`` (``phi_S``, ``dphi_S``, 0),
                               ``spool`` (``L_dep``, ``dL_dep``, 0), ``chord_pitch``
                               (``theta_P``, its rate from ``x_P..vz_S``: :func:`chord_rate`, 0)
``/tether/winch/effort_command`` ``header.stamp`` = t_k of the answered sample; joint ``winch``,
                               effort = FMU input ``F_act``, velocity = ``v_reel``; joint
                               ``release``, position 1.0/0.0 = input ``release``
``/tether/payload/pose``       frame ``station_orbital`` (LVLH); position (x, y, z) = (``u_P``,
                               ``-w_P``, ``r_P``), orientation ``q_y(-beta_P) q_x(gamma_P)``
                               (see :mod:`msgs_conv.cdr`)
``/tether/beads``              frame ``station_orbital``; pose i = (``u[i]``, ``-w[i]``,
                               ``r[i]``), identity orientation
``/tether/plant/outputs``      every scalar output (``layout.SCALAR_NAMES`` order), names in
                               the label of the single dimension
``/tf_static``                 once, with the first step: ``station_orbital`` -> ``station_body``
``/tf``, ``/tether/markers``   with the beads: the transform tree and the tether's 3-D markers
                               (:mod:`msgs_conv.viz`)
=============================  ==================================================================

Outputs are given as an array in ``layout.output_names(n)`` order (what the kernel and the FMU
wrapper produce) or as a mapping name -> value.
"""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from fmu_tether import layout as L

from . import cdr, topics, viz


def chord_rate(X, V, XP, VP) -> float:
    """Rate [rad/s] of the chord angle theta_P = atan2(d.e_t, -d.e_r) (d = X_P - X_S, e_r =
    X_S/|X_S|, e_t = e_n x e_r, e_n along X_S x V_S) from the station's (X, V) and the capsule's
    (XP, VP) ECI states [m, m/s] (3-tuples), taking the station's orbit normal as constant over
    the instant. Plain float arithmetic."""
    X0, X1, X2 = X
    V0, V1, V2 = V
    d0, d1, d2 = XP[0] - X0, XP[1] - X1, XP[2] - X2
    w0, w1, w2 = VP[0] - V0, VP[1] - V1, VP[2] - V2
    rX = math.sqrt(X0 * X0 + X1 * X1 + X2 * X2)
    h0, h1, h2 = X1 * V2 - X2 * V1, X2 * V0 - X0 * V2, X0 * V1 - X1 * V0
    rh = math.sqrt(h0 * h0 + h1 * h1 + h2 * h2)
    if not (rX > 0.0 and rh > 0.0):  # no orbit (e.g. an all-zero output vector): no chord frame
        return 0.0
    r0, r1, r2 = X0 / rX, X1 / rX, X2 / rX
    n0, n1, n2 = h0 / rh, h1 / rh, h2 / rh
    t0, t1, t2 = n1 * r2 - n2 * r1, n2 * r0 - n0 * r2, n0 * r1 - n1 * r0
    vr = V0 * r0 + V1 * r1 + V2 * r2
    dr0, dr1, dr2 = (V0 - vr * r0) / rX, (V1 - vr * r1) / rX, (V2 - vr * r2) / rX  # de_r/dt
    dt0, dt1, dt2 = n1 * dr2 - n2 * dr1, n2 * dr0 - n0 * dr2, n0 * dr1 - n1 * dr0  # de_t/dt
    a = d0 * t0 + d1 * t1 + d2 * t2
    b = -(d0 * r0 + d1 * r1 + d2 * r2)
    da = w0 * t0 + w1 * t1 + w2 * t2 + d0 * dt0 + d1 * dt1 + d2 * dt2
    db = -(w0 * r0 + w1 * r1 + w2 * r2 + d0 * dr0 + d1 * dr1 + d2 * dr2)
    q = a * a + b * b
    return (b * da - a * db) / q if q > 0.0 else 0.0


class StepEncoder:
    """Encode one communication step's messages for a plant with n beads."""

    def __init__(self, n: int):
        self.n = int(n)
        self.names = tuple(L.output_names(self.n))
        self.n_outputs = len(self.names)
        O = L.O
        self._i_state = [O[k] for k in ("l_S", "dl_S", "theta_S", "dtheta_S", "phi_S", "dphi_S",
                                        "T_S")]
        self._i_mission = [O[k] for k in ("L_dep", "dL_dep", "theta_P")]
        self._i_eci = [O[k] for k in ("x_S", "y_S", "z_S", "vx_S", "vy_S", "vz_S",
                                      "x_P", "y_P", "z_P", "vx_P", "vy_P", "vz_P")]
        self._i_pose = [O[k] for k in ("r_P", "u_P", "w_P", "beta_P", "gamma_P")]
        s = L.N_SCALAR_OUT
        self._sl_r = slice(s, s + self.n)
        self._sl_u = slice(s + self.n, s + 2 * self.n)
        self._sl_w = slice(s + 2 * self.n, s + 3 * self.n)
        self._outputs_enc = cdr.OutputsEncoder(L.SCALAR_NAMES)
        self._beads_enc = cdr.BeadsEncoder(self.n)
        self._index = {nm: i for i, nm in enumerate(self.names)}
        self._viz = viz.VizEncoder(O)
        self._static_done = False  # /tf_static goes out once, with the first step

    # ------------------------------------------------------------- inputs
    def as_array(self, outputs) -> np.ndarray:
        """Outputs as a float array in ``output_names(n)`` order (from an array or a mapping)."""
        if isinstance(outputs, Mapping):
            missing = [nm for nm in self.names if nm not in outputs]
            if missing:
                raise KeyError(f"outputs lack {missing[:5]}{'...' if len(missing) > 5 else ''}")
            return np.array([float(outputs[nm]) for nm in self.names])
        a = np.asarray(outputs, dtype=float)
        if a.shape != (self.n_outputs,):
            raise ValueError(f"expected {self.n_outputs} outputs for n={self.n}, got shape {a.shape}")
        return a

    # ----------------------------------------------------------- messages
    def clock(self, stamp_ns: int) -> bytes:
        return cdr.encode_clock(stamp_ns)

    def state(self, stamp_ns: int, outputs) -> bytes:
        """/tether/winch/joint_states for sample time stamp_ns [ns]."""
        return self._state(stamp_ns, self._scalars(outputs))

    def _scalars(self, outputs) -> list:
        if isinstance(outputs, np.ndarray):
            return outputs[:L.N_SCALAR_OUT].tolist()
        if isinstance(outputs, Mapping):
            return [float(outputs[nm]) for nm in L.SCALAR_NAMES]
        return [float(v) for v in outputs[:L.N_SCALAR_OUT]]

    def _state(self, stamp_ns: int, s: list) -> bytes:
        i = self._i_state
        m = self._i_mission
        e = [s[j] for j in self._i_eci]
        return cdr.encode_joint_states(stamp_ns, s[i[0]], s[i[1]], s[i[2]], s[i[3]], s[i[4]],
                                       s[i[5]], s[i[6]], s[m[0]], s[m[1]], s[m[2]],
                                       chord_rate(e[0:3], e[3:6], e[6:9], e[9:12]))

    def _pose(self, stamp_ns: int, s: list) -> bytes:
        i = self._i_pose
        return cdr.encode_payload_pose(stamp_ns, s[i[0]], s[i[1]], s[i[2]], s[i[3]], s[i[4]])

    def command(self, stamp_ns: int, F_act: float, v_reel: float = 0.0, release: bool = False) -> bytes:
        """/tether/winch/effort_command answering the sample stamped stamp_ns (winch effort
        F_act [N], velocity v_reel [m/s]; joint ``release`` position 1/0)."""
        return cdr.encode_command(stamp_ns, float(F_act), float(v_reel), bool(release))

    def pose(self, stamp_ns: int, outputs) -> bytes:
        """/tether/payload/pose."""
        return self._pose(stamp_ns, self._scalars(outputs))

    def beads(self, stamp_ns: int, outputs) -> bytes:
        """/tether/beads (needs the array form)."""
        a = outputs if isinstance(outputs, np.ndarray) else self.as_array(outputs)
        return self._beads_enc.encode(stamp_ns, a[self._sl_r], a[self._sl_u], a[self._sl_w])

    def outputs(self, outputs) -> bytes:
        """/tether/plant/outputs: the scalar outputs (Float64MultiArray has no stamp: the
        recording's log time is the sample time)."""
        a = outputs if isinstance(outputs, np.ndarray) else self.as_array(outputs)
        return self._outputs_enc.encode(a[:L.N_SCALAR_OUT])

    def step(self, stamp_ns: int, outputs, beads: bool = True) -> list[tuple[str, bytes]]:
        """All plant-side messages of one step as (topic, bytes): clock, joint states, pose,
        outputs and (if ``beads``) the bead positions, ``/tf`` and ``/tether/markers``; the first
        call also yields ``/tf_static``."""
        a = outputs if isinstance(outputs, np.ndarray) else self.as_array(outputs)
        if a.shape != (self.n_outputs,):
            raise ValueError(f"expected {self.n_outputs} outputs for n={self.n}, got shape {a.shape}")
        sc = a[:L.N_SCALAR_OUT]
        s = sc.tolist()
        msgs = [(topics.CLOCK, cdr.encode_clock(stamp_ns)),
                (topics.JOINT_STATES, self._state(stamp_ns, s)),
                (topics.PAYLOAD_POSE, self._pose(stamp_ns, s)),
                (topics.PLANT_OUTPUTS, self._outputs_enc.encode(sc))]
        if not self._static_done:
            msgs += self._viz.static(stamp_ns)
            self._static_done = True
        if beads:
            msgs.append((topics.BEADS, self.beads(stamp_ns, a)))
            msgs += self._viz.step(stamp_ns, s, a[self._sl_r], a[self._sl_u], a[self._sl_w])
        return msgs


__all__ = ["StepEncoder", "chord_rate"]
