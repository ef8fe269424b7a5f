"""Host side of TetherPlant.fmu: :class:`PlantFMU`, a thin, fast wrapper over fmpy's
low-level ``FMU2Slave`` used by the ROS bridge and the offline closed loop.

::

    from fmu_tether.host import PlantFMU, PlantError, ensure_fmu
    with PlantFMU(ensure_fmu(20), scenario="backswing", overrides={"D_T": 0.0}) as plant:
        while plant.time < 800.0 - 1e-9:
            l_S, dl_S, theta_S, dtheta_S, phi_S, dphi_S, T_S = plant.sensors()
            if not plant.step(F_act, 0.01):
                ...  # fmi2Discard: diverged, state unchanged

Parameters are validated with :func:`fmu_tether.params.resolve` before the FMU is touched
(:class:`~fmu_tether.params.ParameterError`); a missing/invalid FMU file or an FMI error
status raises :class:`PlantError` with the FMU's own messages. The hot path (``step``,
``sensors``) calls the FMI functions through pre-built ctypes arrays. Time is integer
nanoseconds: the communication point of a step is ``t_ns/1e9`` with ``t_ns`` the sum of
the whole-ns steps taken, the same number the ROS header stamps carry, so stamps and FMU time
never drift apart. ``fmi2DoStep`` is called with ``noSetFMUStatePriorCommunicationPoint =
fmi2False`` because callers rewind with :meth:`PlantFMU.set_state`.

pythonfmu instances are freed with ``fmi2FreeInstance`` but the shared library stays loaded
for the life of the process (unloading and reloading it is not safe); an instance that
reported ``fmi2Error``/``fmi2Fatal`` is abandoned, never freed.
"""
from __future__ import annotations

import atexit
import collections
import ctypes
import math
import shutil
import struct
import tempfile
import zipfile
from ctypes import POINTER, byref, c_double
from math import copysign as _copysign
from pathlib import Path

import numpy as np

from . import layout as L
from . import params as P
from .build import ensure_fmu  # noqa: F401  (re-exported: part of this module's interface)
from .model import snapshot_header

__all__ = ["PlantFMU", "PlantError", "PlantState", "ensure_fmu"]

SENSOR_NAMES = ("l_S", "dl_S", "theta_S", "dtheta_S", "phi_S", "dphi_S", "T_S")
#: :meth:`PlantFMU.mission_sensors`: the winch sensors, the spool's (deployed length L_dep, rate
#: dL_dep) and the chord angle theta_P: what the deployment law and the release rules read
MISSION_SENSOR_NAMES = SENSOR_NAMES + ("L_dep", "dL_dep", "theta_P")
_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")
_HOST_MAGIC = b"TPH2"
_HOST_HEAD = "<4sq"  # magic, host time [ns]
#: the hot FMI calls (fmi2SetReal/GetReal, fmi2DoStep) as ctypes prototypes that keep the GIL
#: (``PYFUNCTYPE``): a pythonfmu FMU takes it at once in its C++ layer (``PyGILState_Ensure``,
#: nested when the caller holds it), so the release and re-acquisition around every call (fmpy's
#: ``CDLL`` functions) are saved; the arguments are the same.
_PROTO_REAL = ctypes.PYFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p)
_PROTO_DOSTEP = ctypes.PYFUNCTYPE(ctypes.c_int, ctypes.c_void_p, c_double, c_double, ctypes.c_int)


class PlantError(RuntimeError):
    """The FMU could not be loaded, or an FMI call returned fmi2Error / fmi2Fatal."""


def pack_state(t_ns: int, blob: bytes) -> bytes:
    """A plant state as bytes: the host's time [ns] in front of the FMU's raw serialisation
    (:meth:`PlantFMU.serialize_state`; the in-process plant writes the same)."""
    return struct.pack(_HOST_HEAD, _HOST_MAGIC, int(t_ns)) + blob


def unpack_state(data: bytes, n: int) -> tuple[bytes, int]:
    """(the FMU's raw serialisation, host time [ns]) of :func:`pack_state` bytes or of a raw
    serialisation (time from its header). ValueError for bytes that are not a state of an
    ``n``-bead plant."""
    data = bytes(data)
    hs = struct.calcsize(_HOST_HEAD)
    if data[:4] == _HOST_MAGIC:
        if len(data) < hs:
            raise ValueError("state bytes too short")
        _, t_ns = struct.unpack(_HOST_HEAD, data[:hs])
        blob = data[hs:]
    else:
        blob, t_ns = data, None
    n_blob, t, _F = snapshot_header(blob)  # ValueError on garbage
    if n_blob != n:
        raise ValueError(f"state of an n = {n_blob} plant, this plant has n = {n}")
    return blob, (round(t * 1e9) if t_ns is None else t_ns)


class PlantClock:
    """A plant's time in integer nanoseconds and its communication step, shared by
    :class:`PlantFMU` and :class:`fmu_tether.inprocess.ModelPlant` (``_t_ns``, ``_h``,
    ``_h_ns``, ``_h_s`` are set by the plant)."""

    @property
    def time(self) -> float:
        """Current simulation time [s]: ``time_ns / 1e9`` (correctly rounded), the FMU's
        communication point."""
        return self._t_ns / 1e9

    @property
    def time_ns(self) -> int:
        """Current simulation time [ns] (an integer: the sum of whole-ns steps)."""
        return self._t_ns

    def _set_step(self, h: float) -> None:
        h_ns = round(h * 1e9) if math.isfinite(h) else 0
        if h_ns <= 0 or abs(h * 1e9 - h_ns) > 1e-3:
            raise ValueError(f"communication step h = {h!r} s is not a positive whole number of nanoseconds")
        self._h, self._h_ns, self._h_s = h, h_ns, h_ns / 1e9


class PlantState:
    """An FMU state taken by :meth:`PlantFMU.get_state` (valid until the plant is closed)."""

    __slots__ = ("handle", "t_ns")

    def __init__(self, handle, t_ns: int):
        self.handle, self.t_ns = handle, int(t_ns)


_EXTRACTED: dict[tuple, str] = {}


def _cleanup_extracted() -> None:
    for d in _EXTRACTED.values():
        shutil.rmtree(d, ignore_errors=True)


atexit.register(_cleanup_extracted)


def _extract(path: Path) -> str:
    """Extract an FMU once per process (pythonfmu keeps the bundled modules imported)."""
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    d = _EXTRACTED.get(key)
    if d is None:
        d = tempfile.mkdtemp(prefix="tetherplant_")
        with zipfile.ZipFile(path) as z:
            z.extractall(d)
        _EXTRACTED[key] = d
    return d


def _status_text(st: int) -> str:
    return _STATUS[st] if 0 <= st < len(_STATUS) else f"illegal status {st}"


class PlantFMU(PlantClock):
    """One TetherPlant FMU instance, initialised and ready to step. See the module doc."""

    #: what :func:`cosim.config.recording_metadata` calls this plant (see fmu_tether.inprocess)
    engine = "fmu"

    def __init__(self, fmu_path, scenario: str = P.DEFAULT_SCENARIO, overrides: dict | None = None,
                 instance_name: str = "plant"):
        from fmpy import read_model_description
        from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                               fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
        from fmpy import calloc, free

        self._fmu = None
        self._alive = False
        self._states: list[PlantState] = []
        self.messages: collections.deque = collections.deque(maxlen=100)  # (status, text) from the FMU
        path = Path(fmu_path)
        if not path.is_file():
            raise PlantError(f"FMU file not found: {path}")
        try:
            md = read_model_description(str(path), validate=False)
        except Exception as exc:
            raise PlantError(f"{path} is not a valid FMU: {exc}") from None
        variables = {v.name: v for v in md.modelVariables}
        if md.coSimulation is None or "n" not in variables or "F_act" not in variables:
            raise PlantError(f"{path} is not a TetherPlant co-simulation FMU")
        n = int(variables["n"].start)
        self.n = n
        self.guid = md.guid
        self.scenario = scenario
        self.params = P.resolve(scenario, overrides, n)  # ParameterError before touching the FMU
        self.output_names = L.output_names(n)
        missing = [name for name in self.output_names if name not in variables]
        if missing:
            raise PlantError(f"{path} lacks the outputs {missing[:5]}... of an n = {n} TetherPlant")
        vr = {name: v.valueReference for name, v in variables.items()}
        self._vr = vr

        def arr(names):
            return (ctypes.c_uint * len(names))(*[vr[nm] for nm in names])

        self._vr_out = arr(self.output_names)
        self._vr_scal = arr(L.SCALAR_NAMES)
        self._vr_beads = arr(self.output_names[L.N_SCALAR_OUT:])
        self._vr_sens = arr(SENSOR_NAMES)
        self._vr_msens = arr(MISSION_SENSOR_NAMES)
        inputs = ["F_act"] + (["v_reel"] if "v_reel" in variables else [])
        self._vr_in = arr(inputs)  # the real inputs step() sets: F_act, and v_reel if declared
        self._n_in = len(inputs)
        self._F = (c_double * self._n_in)()
        self._sent = (math.nan, math.nan)  # (F_act, v_reel) last set in the FMU (NaN: unknown)
        self._vr_release = vr["release"] if "release" in variables else None
        self._release = False
        self._vr_cut = vr["cut_tether"] if "cut_tether" in variables else None
        self._cut = False
        self._sens = (c_double * len(SENSOR_NAMES))()
        self._msens = (c_double * len(MISSION_SENSOR_NAMES))()
        self._out = np.zeros(len(self.output_names))
        self._scal = np.zeros(L.N_SCALAR_OUT)
        self._beads = np.zeros(3 * n)

        unzip = _extract(path)

        def logger(env, instance, status, category, message):
            try:
                self.messages.append((int(status), message.decode("utf-8", "replace")))
            except Exception:
                pass

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            from fmpy.logging import addLoggerProxy
            addLoggerProxy(byref(cb))
        except Exception:  # pragma: no cover - proxy library missing: plain callback
            pass
        self._callbacks = cb  # keep alive
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                        instanceName=instance_name)
        self._fmu = fmu
        try:
            fmu.instantiate(callbacks=cb, loggingOn=True)
        except Exception as exc:
            raise PlantError(self._with_messages(f"cannot instantiate {path}: {exc}")) from None
        self._c = fmu.component
        self._alive = True
        f = fmu._functions
        def addr(fn):
            return ctypes.cast(fn, ctypes.c_void_p).value

        self._fSetReal, self._fGetReal = _PROTO_REAL(addr(f["fmi2SetReal"])), _PROTO_REAL(addr(f["fmi2GetReal"]))
        self._fDoStep = _PROTO_DOSTEP(addr(f["fmi2DoStep"]))
        try:
            fmu.setupExperiment(startTime=0.0)
            fmu.enterInitializationMode()
            self._set_start_values(scenario, variables)
            fmu.exitInitializationMode()
        except Exception as exc:
            self._alive = False
            raise PlantError(self._with_messages(f"initialisation failed: {exc}")) from None
        self._initialised = True
        self._t_ns, self._h, self._h_ns, self._h_s = 0, None, 0, 0.0
        self._check_parameters()
        sc = self.scalars()
        self.orbital_rate = float(sc[L.O["Omega_orb"]])
        self.l_S_eq = float(sc[L.O["l_S_eq"]])

    # ------------------------------------------------------------------ set-up
    def _set_start_values(self, scenario: str, variables: dict) -> None:
        """Scenario, then every parameter that differs from the preset. The FMU ignores a
        value equal to its declared start; if such a value is needed, start from the
        default scenario (whose preset is the declared start) instead."""
        declared = {k: variables[k].start for k in [*P.PARAMETERS, *P.BOOL_PARAMETERS, *P.STRING_PARAMETERS]
                    if k in variables}
        declared = {k: (float(v) if k in P.PARAMETERS else str(v) if k in P.STRING_PARAMETERS
                        else str(v).lower() in ("true", "1")) for k, v in declared.items()}
        preset = P.scenario_values(scenario)
        explicit = {k: v for k, v in self.params.items() if v != preset[k]}
        if any(v == declared.get(k) for k, v in explicit.items()):
            scenario = P.DEFAULT_SCENARIO
            explicit = {k: v for k, v in self.params.items() if v != declared[k]}
        fmu = self._fmu
        fmu.setString([self._vr["scenario"]], [scenario])
        reals = [k for k in explicit if k in P.PARAMETERS]
        if reals:
            fmu.setReal([self._vr[k] for k in reals], [float(explicit[k]) for k in reals])
        if "slack" in explicit:
            fmu.setBoolean([self._vr["slack"]], [bool(explicit["slack"])])
        strings = [k for k in explicit if k in P.STRING_PARAMETERS]
        if strings:
            fmu.setString([self._vr[k] for k in strings], [str(explicit[k]) for k in strings])

    def _check_parameters(self) -> None:
        names = list(P.PARAMETERS)
        got = self._fmu.getReal([self._vr[k] for k in names])
        bad = {k: (g, self.params[k]) for k, g in zip(names, got) if g != self.params[k]}
        if bad:
            raise PlantError(f"the FMU initialised with other parameters than requested: {bad}")

    def _with_messages(self, text: str) -> str:
        msgs = [m for s, m in self.messages if s >= 2]
        return text + ("\n  FMU: " + "\n  FMU: ".join(msgs[-5:]) if msgs else "")

    def _fail(self, fname: str, st: int):
        if st >= 3:
            self._alive = False
        raise PlantError(self._with_messages(f"{fname} returned {_status_text(st)} at t = {self.time:g} s"))

    # ------------------------------------------------------------------ stepping
    def step(self, F_act: float, h: float, v_reel: float = 0.0, release: bool = False, cut: bool = False) -> bool:
        """Hold F_act [N] (and, if the FMU declares them, the pay-out rate ``v_reel`` [m/s], the
        ``release`` and the ``cut_tether`` inputs) over [t, t+h] and advance. False: fmi2Discard (diverged, state
        unchanged).

        Time is kept in integer nanoseconds: h must be a whole number of ns (ValueError
        otherwise); the FMU is called with ``currentCommunicationPoint = t_ns/1e9`` and
        ``communicationStepSize = h_ns/1e9`` (both correctly rounded: ``h_ns/1e9 == h``), so
        the FMU's time after k steps is the header stamp ``k*h_ns`` in seconds, never a
        float sum. ``noSetFMUStatePriorCommunicationPoint``
        is False: the caller may rewind with :meth:`set_state`.
        """
        if not self._alive:
            raise PlantError("the FMU instance is closed or failed")
        if h != self._h:
            self._set_step(h)
        if self._n_in > 1 and self._vr_release is not None and release != self._release:
            self._set_release(bool(release))
        if self._vr_cut is not None and bool(cut) != self._cut:
            self._fmu.setBoolean([self._vr_cut], [bool(cut)])
            self._cut = bool(cut)
        # the real inputs keep their values between steps (FMI): set them only when they change
        # (bit for bit, the sign of a zero included; after set_state always)
        Fs, vs = self._sent
        if not (F_act == Fs and v_reel == vs and (F_act or _copysign(1.0, F_act) == _copysign(1.0, Fs))
                and (v_reel or _copysign(1.0, v_reel) == _copysign(1.0, vs))):
            F = self._F
            F[0] = F_act
            if self._n_in > 1:
                F[1] = v_reel
            st = self._fSetReal(self._c, self._vr_in, self._n_in, F)
            if st > 1:
                self._fail("fmi2SetReal", st)
            self._sent = (F_act, v_reel)
        t_ns = self._t_ns
        st = self._fDoStep(self._c, t_ns / 1e9, self._h_s, 0)
        if st <= 1:
            self._t_ns = t_ns + self._h_ns
            return True
        if st == 2:
            return False
        self._fail("fmi2DoStep", st)

    def _set_release(self, release: bool) -> None:
        if release != self._release:
            self._fmu.setBoolean([self._vr_release], [release])
            self._release = release

    # ------------------------------------------------------------------ outputs
    def _get(self, vrs, buf) -> None:
        st = self._fGetReal(self._c, vrs, len(vrs), buf.ctypes.data_as(POINTER(c_double)))
        if st > 1:
            self._fail("fmi2GetReal", st)

    def sensors(self) -> tuple:
        """(l_S, dl_S, theta_S, dtheta_S, phi_S, dphi_S, T_S): the winch sensors (cheapest)."""
        st = self._fGetReal(self._c, self._vr_sens, 7, self._sens)
        if st > 1:
            self._fail("fmi2GetReal", st)
        return tuple(self._sens)

    def mission_sensors(self) -> tuple:
        """(l_S, dl_S, theta_S, dtheta_S, phi_S, dphi_S, T_S, L_dep [m], dL_dep [m/s], theta_P [rad]):
        the winch and spool sensors and the chord angle in one fmi2GetReal call."""
        st = self._fGetReal(self._c, self._vr_msens, len(MISSION_SENSOR_NAMES), self._msens)
        if st > 1:
            self._fail("fmi2GetReal", st)
        return tuple(self._msens)

    def scalars(self) -> np.ndarray:
        """The :data:`fmu_tether.layout.SCALAR_NAMES` outputs."""
        self._get(self._vr_scal, self._scal)
        return self._scal.copy()

    def outputs(self) -> np.ndarray:
        """All outputs in :attr:`output_names` (layout) order."""
        self._get(self._vr_out, self._out)
        return self._out.copy()

    def beads(self) -> np.ndarray:
        """Shape (3, n): r, u, w [m] of beads 1..n."""
        self._get(self._vr_beads, self._beads)
        return self._beads.reshape(3, self.n).copy()

    # ------------------------------------------------------------------ FMU state
    def get_state(self) -> PlantState:
        """Take an FMU state (fmi2GetFMUstate); restore with :meth:`set_state`."""
        from fmpy.fmi2 import fmi2FMUstate
        handle = fmi2FMUstate()
        try:
            self._fmu.fmi2GetFMUstate(self._c, byref(handle))
        except Exception as exc:
            raise PlantError(self._with_messages(f"fmi2GetFMUstate failed: {exc}")) from None
        s = PlantState(handle, self._t_ns)
        self._states.append(s)
        return s

    def set_state(self, s: PlantState) -> None:
        try:
            self._fmu.fmi2SetFMUstate(self._c, s.handle)
        except Exception as exc:
            raise PlantError(self._with_messages(f"fmi2SetFMUstate failed: {exc}")) from None
        self._t_ns = s.t_ns
        self._sent = (math.nan, math.nan)  # the state carries its own F_act: set the inputs anew

    def serialize_state(self) -> bytes:
        """The current state as bytes (host time bookkeeping + the FMU's raw serialisation)."""
        s = self.get_state()
        try:
            blob = self._fmu.serializeFMUstate(s.handle)
        except Exception as exc:
            raise PlantError(self._with_messages(f"fmi2SerializeFMUstate failed: {exc}")) from None
        finally:
            self._free_state(s)
        return pack_state(self._t_ns, blob)

    def deserialize_state(self, data: bytes) -> None:
        """Restore a state from :meth:`serialize_state` bytes (or a raw FMU serialisation).
        Raises ValueError for bytes that are not a state of this plant (nothing changes)."""
        blob, t_ns = unpack_state(data, self.n)
        try:
            handle = self._fmu.deSerializeFMUstate(blob)
        except Exception as exc:
            raise PlantError(self._with_messages(f"fmi2DeSerializeFMUstate failed: {exc}")) from None
        s = PlantState(handle, t_ns)
        self._states.append(s)
        try:
            self.set_state(s)
        finally:
            self._free_state(s)

    def _free_state(self, s: PlantState) -> None:
        if s in self._states:
            self._states.remove(s)
            if self._alive:
                try:
                    self._fmu.fmi2FreeFMUstate(self._c, byref(s.handle))
                except Exception:
                    pass

    # ------------------------------------------------------------------ life cycle
    @property
    def closed(self) -> bool:
        """True once :meth:`close` has freed the instance."""
        return self._fmu is None

    def close(self) -> None:
        """Terminate and free the instance (the shared library stays loaded)."""
        fmu, self._fmu = self._fmu, None
        if fmu is None:
            return
        if self._alive:
            for s in list(self._states):
                self._free_state(s)
            try:
                if getattr(self, "_initialised", False):
                    fmu.fmi2Terminate(self._c)
                fmu.fmi2FreeInstance(self._c)
            except Exception:
                pass
        self._alive = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass
