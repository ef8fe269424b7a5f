"""The plant in this process: :class:`ModelPlant`, the FMU's own model
(:class:`fmu_tether.model.TetherModel`, the same sources the FMU bundles) behind the interface of
:class:`fmu_tether.host.PlantFMU`, without the FMI layer.

A closed-loop step through the FMU crosses pythonfmu three times (``fmi2GetReal`` of the sensors,
``fmi2SetReal`` of the inputs, ``fmi2DoStep``), each a ctypes call into pythonfmu's C++ layer and
back into the slave's Python: ~12 us of a ~30 us step on a long tether, where the kernel itself
takes ~8 us. :class:`ModelPlant` calls the model the slave calls, with the same arguments in the
same order, so its outputs are the FMU's bit for bit (``tests/test_plant_engines.py`` compares
whole recordings of the two), for ``tether simulate``, the optimiser, the Monte Carlo and the
mission tools (``--plant model``, their default). The FMU stays the plant of ``tether run`` (the
bridge) and of every FMI tool; ``--plant fmu`` runs the offline tools through it.

What the FMU glue does, done here the same way (see :mod:`fmu_tether.slave` and
:class:`fmu_tether.host.PlantFMU`):

* parameters: :func:`fmu_tether.params.resolve` (the host's check) and the model's own
  validation, so a bad one raises :class:`fmu_tether.params.ParameterError` naming it;
* time: integer nanoseconds; the model is stepped from its own time and set afterwards to
  ``t_ns/1e9 + h_ns/1e9`` (the slave's ``currentCommunicationPoint + communicationStepSize``);
* inputs: ``F_act`` and ``v_reel`` held over the step, ``release`` and ``cut_tether`` as the
  FMU's Boolean inputs (kept across a rewind, like an FMU's inputs);
* outputs: the mission sensors come out of the stepping kernel call, everything else is computed
  from the state when asked (all outputs at once);
* state: the model's raw snapshot, the host's serialisation format (never pickle);
* the GUID is the one the FMU built from these sources for this ``n`` has
  (:func:`fmu_tether.build.fmu_guid`), so a recording names the plant the same way.
"""
from __future__ import annotations

import collections

import numpy as np

from . import dynamics as dyn
from . import layout as L
from . import params as P
from .build import fmu_guid
from .host import (MISSION_SENSOR_NAMES, SENSOR_NAMES, PlantClock, PlantError, PlantState, pack_state,
                   unpack_state)
from .model import TetherModel

__all__ = ["ModelPlant"]


class ModelPlant(PlantClock):
    """The tether plant in this process, stepped like a :class:`fmu_tether.host.PlantFMU` (module doc)."""

    #: what :func:`cosim.config.recording_metadata` and the tools call this plant
    engine = "model"

    def __init__(self, scenario: str = P.DEFAULT_SCENARIO, overrides: dict | None = None,
                 n: int | None = None, instance_name: str = "plant"):
        if n is None:
            n = P.SCENARIOS[scenario]["_n"] if scenario in P.SCENARIOS else 20
        self.scenario = scenario
        self.params = P.resolve(scenario, overrides, n)  # ParameterError naming the parameter
        self.n = int(n)
        self.instance_name = instance_name
        self.guid = fmu_guid(self.n)
        self.messages: collections.deque = collections.deque(maxlen=100)  # an FMU's log; none here
        self.output_names = L.output_names(self.n)
        self._m = TetherModel(dict(self.params), self.n)
        names = list(self.output_names)
        self._i_sens = np.array([names.index(s) for s in SENSOR_NAMES], dtype=np.intp)
        self._i_msens = np.array([names.index(s) for s in MISSION_SENSOR_NAMES], dtype=np.intp)
        self._i_beads = slice(L.N_SCALAR_OUT, len(names))
        self._t_ns, self._h, self._h_ns, self._h_s = 0, None, 0, 0.0
        self._release = False  # the Boolean inputs (kept across a rewind, as in the FMU)
        self._cut = False
        self._fresh = 2  # outputs up to date: 0 none, 1 the mission sensors, 2 all
        self._alive = True
        self._m.refresh_outputs()
        sc = self._m.out
        self.orbital_rate = float(sc[L.O["Omega_orb"]])
        self.l_S_eq = float(sc[L.O["l_S_eq"]])

    # ------------------------------------------------------------------ stepping
    def step(self, F_act: float, h: float, v_reel: float = 0.0, release: bool = False, cut: bool = False) -> bool:
        """Hold F_act [N], v_reel [m/s] and the ``release``/``cut_tether`` inputs over [t, t+h]
        and advance (:meth:`fmu_tether.host.PlantFMU.step`). False: the step diverged (the
        FMU's fmi2Discard; the state is unchanged)."""
        if not self._alive:
            raise PlantError("the plant is closed")
        if h != self._h:
            self._set_step(h)
        self._release, self._cut = bool(release), bool(cut)
        m = self._m
        t_ns = self._t_ns
        # the slave's doStep: the model steps from its own time, then takes the host's
        if m.advance(self._h_s, float(F_act), m.out, float(v_reel), self._release, self._cut):
            m.time = t_ns / 1e9 + self._h_s
            self._t_ns = t_ns + self._h_ns
            self._fresh = 1
            return True
        self.messages.append((2, f"doStep diverged over [{t_ns / 1e9:g}, {t_ns / 1e9 + self._h_s:g}] s "
                                 f"(F_act = {float(F_act):g} N)"))
        return False

    # ------------------------------------------------------------------ outputs
    def _all(self) -> np.ndarray:
        if self._fresh < 2:
            self._m.refresh_outputs()
            self._fresh = 2
        return self._m.out

    def _mission(self) -> np.ndarray:
        if self._fresh < 1:
            m = self._m
            dyn.compute_outputs_work(m.y, m.p, m.F_act, self.n, m.l_S_eq, m.out, dyn.OUT_MISSION, m.buf[5])
            self._fresh = 1
        return self._m.out

    def sensors(self) -> tuple:
        """(l_S, dl_S, theta_S, dtheta_S, phi_S, dphi_S, T_S): the winch sensors."""
        return tuple(self._mission()[self._i_sens].tolist())

    def mission_sensors(self) -> tuple:
        """The winch sensors, L_dep [m], dL_dep [m/s], theta_P [rad]
        (:meth:`fmu_tether.host.PlantFMU.mission_sensors`)."""
        return tuple(self._mission()[self._i_msens].tolist())

    def scalars(self) -> np.ndarray:
        """The :data:`fmu_tether.layout.SCALAR_NAMES` outputs."""
        return self._all()[:L.N_SCALAR_OUT].copy()

    def outputs(self) -> np.ndarray:
        """All outputs in :attr:`output_names` (layout) order."""
        return self._all().copy()

    def beads(self) -> np.ndarray:
        """Shape (3, n): r, u, w [m] of beads 1..n."""
        return self._all()[self._i_beads].reshape(3, self.n).copy()

    # ------------------------------------------------------------------ state
    def get_state(self) -> PlantState:
        """The current state (the model's raw snapshot); restore with :meth:`set_state`."""
        return PlantState(self._m.snapshot(), self._t_ns)

    def set_state(self, s: PlantState) -> None:
        self._m.restore(s.handle)
        self._t_ns = s.t_ns
        self._fresh = 0

    def serialize_state(self) -> bytes:
        """The state as bytes, in the host's format (host time + the FMU's serialisation)."""
        return pack_state(self._t_ns, self._m.snapshot())

    def deserialize_state(self, data: bytes) -> None:
        """Restore :meth:`serialize_state` bytes (or a raw FMU serialisation; the FMU's own
        format). ValueError for bytes that are not a state of this plant (nothing changes)."""
        self.set_state(PlantState(*unpack_state(data, self.n)))

    # ------------------------------------------------------------------ life cycle
    @property
    def closed(self) -> bool:
        """True once :meth:`close` has been called (a closed plant refuses to step)."""
        return not self._alive

    def close(self) -> None:
        self._alive = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
