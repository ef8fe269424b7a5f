"""FMU outputs -> ROS messages: the single place mapping FMU variables to message fields.

=============================  ==================================================================
topic                          fields (FMU output names, :mod:`fmu_tether.layout`)
=============================  ==================================================================
``/clock``                     ``clock`` = sample time t_k
``/tether/winch/joint_states`` ``header.stamp`` = t_k; joints ``winch`` (position ``l_S``,
                               velocity ``dl_S``, effort ``T_S``), ``tether_pitch`` (``theta_S``,
                               ``dtheta_S``, 0), ``tether_roll`` (``phi_S``, ``dphi_S``, 0),
                               ``spool`` (``L_dep``, ``dL_dep``, 0)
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

from collections.abc import Mapping

import numpy as np

from fmu_tether import layout as L

from . import cdr, topics, viz


class StepEncoder:
    """Encode one communication step's messages for a plant with n beads."""

    def __init__(self, n: int):
        self.n = int(n)
        self.names = tuple(L.output_names(self.n))
        self.n_outputs = len(self.names)
        O = L.O
        self._i_state = [O[k] for k in ("l_S", "dl_S", "theta_S", "dtheta_S", "phi_S", "dphi_S",
                                        "T_S", "L_dep", "dL_dep")]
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
        return cdr.encode_joint_states(stamp_ns, s[i[0]], s[i[1]], s[i[2]], s[i[3]], s[i[4]],
                                       s[i[5]], s[i[6]], s[i[7]], s[i[8]])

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


__all__ = ["StepEncoder"]
