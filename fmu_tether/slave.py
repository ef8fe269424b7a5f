"""The FMI 2.0 co-simulation slave (pythonfmu): a thin layer over :class:`TetherModel`.

Variables and value references (VR), in registration order so that a VR is an array index:

* outputs ``layout.output_names(n)`` -> VR 0 .. n_out-1 (they index the output array);
* input ``F_act`` [N];
* real parameters ``params.PARAMETERS`` (``D_T`` and ``max_step`` tunable, the rest fixed);
* ``scenario`` (String), ``slack`` (Boolean) parameters, ``n`` (Integer constant).

Start values. The scenario preset is applied first, then every parameter the importer set
to a value *different from its declared start value* overrides it. A value equal to the
declared start (the ``backswing`` value) therefore counts as "not set", so importers that
write every start value before initialisation (as some do) still get the scenario they
asked for. After initialisation ``getReal`` on a parameter returns the value in effect.

Initialization Mode. Every parameter may be set until ``exit_initialization_mode``, also
after outputs were read (libcosim does that): a read before the end of initialisation builds
the model from the parameters set so far, a later set drops it (``_parameters_changed``), and
it is rebuilt on the next read or at exit. Afterwards only ``TUNABLE`` parameters may change.

Errors. A bad parameter raises in ``exit_initialization_mode`` (pythonfmu ignores a False
return there) after writing the reason (the parameter and its valid range) to stderr and
to the FMU log: the importer sees ``fmi2Fatal`` and, with logging on, the message, with the
category ``logStatusFatal`` (every message has a non-NULL category; see :class:`_HostLog` for
pythonfmu's own NULL-category message on the exception path, which is suppressed).
pythonfmu 0.7.0 drops its references to the Python instance on any exception and drops
them again when the instance is freed; :func:`_survive_exception` adds the missing
references so that the host can free the instance and carry on.

A diverging ``do_step`` returns False (``fmi2Discard``) with a logged + stderr message;
the state is committed only on success, so outputs are never NaN.
"""
from __future__ import annotations

import ctypes
import itertools
import math
import sys

import numpy as np
from pythonfmu import Boolean, DefaultExperiment, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

from . import dynamics as dyn
from . import layout as L
from . import params as P
from .model import TetherModel
from .pythonfmu_exit import pin_runtime_state

#: parameters that may change during the simulation (all others are fixed after init)
TUNABLE = ("D_T", "max_step")
#: the outputs a step leaves up to date (:data:`dynamics.OUT_MISSION`, written in the stepping
#: kernel call): the winch sensors, r_P, u_P, w_P, L_dep, dL_dep, theta_P
MISSION_FRESH = frozenset(range(dyn.N_SENSOR_OUT)) | frozenset(
    L.O[k] for k in ("r_P", "u_P", "w_P", "L_dep", "dL_dep", "theta_P"))
DEFAULT_EXPERIMENT = dict(start_time=0.0, stop_time=800.0, step_size=0.1)


def _survive_exception(slave) -> None:
    """Compensate pythonfmu's extra DECREF of class, instance and log queue on an exception
    (``handle_py_exception`` -> ``cleanPyObject``, repeated by the instance's destructor)."""
    for obj in (type(slave), slave, slave.log_queue):
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))


class _HostLog:
    """The importer's ``fmi2CallbackLogger``, reached through pythonfmu 0.7.0's C++ logger.

    pythonfmu 0.7.0 passes a message's ``category`` as given by :meth:`Fmi2Slave.log` (never
    None there: ``logStatus<Status>`` or ``logAll``), but on the exception path its C++ layer
    logs ``"Fatal py exception encountered: ..."`` with an empty category, which its
    ``Fmi2Logger::debugLog`` turns into a NULL pointer (OMSimulator aborts on it: ``basic_string:
    construction from null``). Before the slave raises, :meth:`TetherPlantBase._fatal` sends its
    own message (category ``logStatusFatal``) straight to the importer's callback and switches
    the C++ logger's ``debugLogging_`` flag off for the rest of that call, so the NULL-category
    message is never emitted; the flag is restored on the instance's next message.

    The C++ object (``Fmi2Logger : PyLogger``, address passed to the slave as ``logger``) is read
    with its x86-64 libstdc++ layout: vptr, ``bool debugLogging_`` (+8), ``std::string
    instanceName_`` (+16), ``std::vector<std::string> categories_`` (+48), ``const
    fmi2CallbackFunctions* f_`` (+72). :meth:`attach` checks that layout (the instance name
    must be found at +16) and returns None otherwise (another platform or pythonfmu version):
    the slave then logs through pythonfmu only.
    """

    _CB = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                           ctypes.c_char_p)

    def __init__(self, addr: int, fn: int, env, name: bytes):
        self._flag = ctypes.c_bool.from_address(addr + 8)
        self._cats = addr + 48
        self._fn = self._CB(fn)
        self._env = env
        self._name = name
        self._muted = False

    @classmethod
    def attach(cls, addr, instance_name: str):
        try:
            from pythonfmu import __version__ as pf_version
        except ImportError:  # pragma: no cover
            return None
        if (not addr or pf_version != "0.7.0" or not sys.platform.startswith("linux")
                or ctypes.sizeof(ctypes.c_void_p) != 8):
            return None
        try:
            addr = int(addr)
            name = str(instance_name).encode("utf-8")
            data = ctypes.c_void_p.from_address(addr + 16).value
            size = ctypes.c_size_t.from_address(addr + 24).value
            if size != len(name) or not data or ctypes.string_at(data, size) != name:
                return None
            cbs = ctypes.c_void_p.from_address(addr + 72).value  # fmi2CallbackFunctions*
            if not cbs:
                return None
            fn = ctypes.c_void_p.from_address(cbs).value  # .logger
            env = ctypes.c_void_p.from_address(cbs + 32).value  # .componentEnvironment
            if not fn:
                return None
            return cls(addr, fn, env, name)
        except Exception:  # pragma: no cover - layout not as expected
            return None

    def _categories(self) -> list[bytes]:
        begin = ctypes.c_void_p.from_address(self._cats).value or 0
        end = ctypes.c_void_p.from_address(self._cats + 8).value or 0
        out = []
        for a in range(begin, end, 32):  # sizeof(std::string)
            out.append(ctypes.string_at(ctypes.c_void_p.from_address(a).value,
                                        ctypes.c_size_t.from_address(a + 8).value))
        return out

    def restore(self) -> None:
        if self._muted:
            self._flag.value = True
            self._muted = False

    def emit_and_mute(self, messages) -> None:
        """Send (status, category, text) messages as pythonfmu would (debug logging on, the
        host's category filter), then silence the C++ logger until :meth:`restore`."""
        self.restore()
        if self._flag.value:
            cats = self._categories()
            for status, category, text in messages:
                cat = category.encode("utf-8")
                if not cats or cat in cats:
                    # the message is a printf format for the importer
                    self._fn(self._env, self._name, int(status), cat,
                             text.replace("%", "%%").encode("utf-8", "replace"))
            self._flag.value = False
            self._muted = True


class TetherPlantBase(Fmi2Slave):
    """Tethered satellite system (Dignath & Schiehlen 2000): station, bead-model tether,
    payload; winch force input. ``N_BEADS`` is fixed per build (see :mod:`fmu_tether.build`)."""

    N_BEADS = 20
    author = "tether-sim"
    description = ("Tethered satellite system (Dignath & Schiehlen 2000): space station, "
                   "n-bead tether, reentry capsule; winch force input F_act")
    version = "0.1.0"
    default_experiment = DefaultExperiment(**DEFAULT_EXPERIMENT)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        pin_runtime_state(kwargs.get("resources"))  # the exit-time use-after-free, see there
        # pythonfmu's C++ layer calls _get_log_queue() after every FMI call (to forward the
        # queued messages): a builtin returning the list (which is only ever changed in place)
        # instead of a Python method, one Python frame less per FMI call
        self._get_log_queue = itertools.repeat(self.log_queue).__next__
        self.modelName = "TetherPlant"
        n = int(self.N_BEADS)
        self.n = n
        self._n_out = L.n_outputs(n)
        self._vr_F = self._n_out
        self._real_names = list(L.output_names(n)) + ["F_act"] + list(P.PARAMETERS) + ["v_reel"]
        self._vr_param = {name: self._vr_F + 1 + i for i, name in enumerate(P.PARAMETERS)}
        self._vr_v = self._vr_F + 1 + len(P.PARAMETERS)  # input v_reel [m/s]
        self._vr_E = L.O["E_mech"]
        self._reals = np.zeros(len(self._real_names))
        for name, (default, *_rest) in P.PARAMETERS.items():
            self._reals[self._vr_param[name]] = default
        self._scenario = P.DEFAULT_SCENARIO
        self._slack = P.BOOL_PARAMETERS["slack"][0]
        self._explicit: dict = {}  # parameters set to a value different from the declared start
        self._model: TetherModel | None = None  # built lazily; dropped by a parameter set before init ends
        self._initialising = False
        self._fixed = False  # True from exitInitializationMode on: fixed parameters are final
        self._host_log = _HostLog.attach(kwargs.get("logger"), self.instance_name)
        # lazy outputs: what is out of date since the last step (computed in get_real)
        self._stale_S = False  # winch sensors (outputs 0 .. N_SENSOR_OUT-1)
        self._stale_M = False  # the other MISSION_FRESH outputs
        self._stale = False  # all other outputs but E_mech
        self._stale_E = False  # E_mech
        # what the last value-reference list needs: 0 winch sensors, 1 MISSION_FRESH, 2 more
        self._last_vrs, self._last_need = None, 0
        self._big_vrs, self._big_idx = None, None  # index array of the last long list
        self._big_vrs2, self._big_idx2 = None, None  # and of the one before
        self._F = 0.0  # input F_act [N]
        self._v = 0.0  # input v_reel [m/s]
        self._release = False  # input release (latched in the model)
        self._cut = False  # input cut_tether (latched in the model, effective after the release)
        self._strings = {name: d for name, (d, _, _) in P.STRING_PARAMETERS.items()}
        self._register(n)
        self._vr_scenario = self._vr_string
        self._vr_strings = {self._vr_string + 1 + i: name for i, name in enumerate(P.STRING_PARAMETERS)}
        self._vr_slack = self._vr_bool
        self._vr_release = self._vr_bool + 1
        self._vr_cut = self._vr_bool + 2
        self._vr_n = self._vr_int

    # ------------------------------------------------------------------ variables
    def _register(self, n: int) -> None:
        def reg(var):
            var.getter = lambda: None  # values come from get_real/... below, never getattr
            self.register_variable(var, nested=False)

        units = {name: (unit, desc) for name, unit, desc in L.SCALAR_OUTPUTS}
        for q, unit, desc in L.BEAD_QUANTITIES:
            for i in range(1, n + 1):
                units[f"{q}[{i}]"] = (unit, desc.format(i=i))
        self.units = {}
        for name in L.output_names(n):
            unit, desc = units[name]
            reg(Real(name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous,
                     description=desc))
            self.units[name] = unit
        reg(Real("F_act", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                 description="winch force, positive pulls bead 1 towards the station (acts in parallel with segment 0)"))
        self.units["F_act"] = "N"
        for name, (_default, unit, desc, _rng) in P.PARAMETERS.items():
            var = Fmi2Variability.tunable if name in TUNABLE else Fmi2Variability.fixed
            reg(Real(name, causality=Fmi2Causality.parameter, variability=var, description=desc))
            self.units[name] = unit
        reg(Real("v_reel", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                 description="commanded pay-out rate of the winch (> 0 pays out, < 0 reels in; deployer = winch)"))
        self.units["v_reel"] = "m/s"
        self._vr_string = len(self.vars)
        reg(String("scenario", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                   description="scenario preset applied before the explicitly set parameters: "
                   + ", ".join(P.SCENARIOS)))
        for name, (_d, desc, choices) in P.STRING_PARAMETERS.items():
            reg(String(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                       description=desc + (" (" + " | ".join(choices) + ")" if choices else "")))
        self._vr_bool = len(self.vars)
        reg(Boolean("slack", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                    description=P.BOOL_PARAMETERS["slack"][1]))
        reg(Boolean("release", causality=Fmi2Causality.input, variability=Fmi2Variability.discrete,
                    description="latched: true at a communication point releases the capsule there"))
        reg(Boolean("cut_tether", causality=Fmi2Causality.input, variability=Fmi2Variability.discrete,
                    description="latched, effective after the release: the tether is cut at the deployer "
                    "(the station no longer feels it, the beads fly free; output tether_cut)"))
        self._vr_int = len(self.vars)
        reg(Integer("n", causality=Fmi2Causality.local, variability=Fmi2Variability.constant,
                    description="number of tether beads (fixed per build: tether build-fmu --n N)"))

    # ------------------------------------------------------------------ reporting
    def _report(self, msg: str, status: Fmi2Status) -> None:
        """Write msg to stderr and to the FMU log (category ``logStatus<Status>``, never NULL)."""
        text = f"TetherPlant[{self.instance_name}]: {msg}"
        try:
            print(text, file=sys.stderr, flush=True)
        except Exception:
            pass
        if self._host_log is not None:
            self._host_log.restore()
        self.log(msg.replace("%", "%%"), status)  # the importer treats it as a printf format

    def _fatal(self, where: str, exc: BaseException) -> None:
        """Report an exception that is about to reach pythonfmu (-> fmi2Fatal): the message
        with category ``logStatusFatal``, and (see :class:`_HostLog`) without pythonfmu's own
        NULL-category message."""
        self._report(f"{where}: {exc}", Fmi2Status.fatal)
        hl = self._host_log
        if hl is not None:
            queued = [(m.status, m.category or "logAll", m.msg.replace("%%", "%")) for m in self.log_queue]
            del self.log_queue[:]
            hl.emit_and_mute(queued)
        _survive_exception(self)

    # ------------------------------------------------------------------ life cycle
    def enter_initialization_mode(self):
        self._initialising = True

    def exit_initialization_mode(self):
        try:
            self._build_model()
        except Exception as exc:
            self._fatal("exitInitializationMode", exc)
            raise
        self._initialising = False
        self._fixed = True

    def _parameters_changed(self) -> None:
        """A parameter was set before the end of initialisation: the model (built early because
        an output was read in Initialization Mode) is out of date; it is rebuilt on the next
        output read or in exitInitializationMode."""
        self._model = None
        self._stale_S = self._stale_M = self._stale = self._stale_E = False

    def _effective_values(self) -> dict:
        values = P.scenario_values(self._scenario)  # ParameterError for an unknown scenario
        values.update(self._explicit)
        return values

    def _build_model(self) -> None:
        if self._model is not None:
            return
        raw = self._effective_values()
        model = TetherModel(raw, self.n)  # validates (ParameterError)
        self._model = model
        for name in P.PARAMETERS:
            # the value as given (L_max = 0 stays 0, "= L_T"): the declared start value must not
            # become a resolved one that would override another scenario's preset
            self._reals[self._vr_param[name]] = raw.get(name, model.values[name])
        self._slack = model.values["slack"]
        model.F_act = float(self._reals[self._vr_F])
        self._refresh(dyn.OUT_ALL)

    def _refresh(self, level: int) -> None:
        m = self._model
        dyn.compute_outputs_work(m.y, m.p, m.F_act, self.n, m.l_S_eq, self._reals, level, m.buf[5])
        self._stale_S = False
        if level == dyn.OUT_MISSION:
            self._stale_M = False
        elif level != dyn.OUT_SENSORS:
            self._stale = self._stale_M = False
            if level == dyn.OUT_ALL:
                self._stale_E = False

    def _mark_stale(self) -> None:
        self._stale_S = self._stale_M = self._stale = self._stale_E = True

    def do_step(self, current_time, step_size):
        m = self._model
        try:
            if m is None:
                raise RuntimeError("doStep before initialisation")
            if not (step_size > 0.0 and math.isfinite(step_size)):
                self._report(f"doStep at t = {current_time:g} s: invalid communication step {step_size!r}",
                             Fmi2Status.discard)
                return False
            # the mission sensors (MISSION_FRESH) are computed in the stepping kernel call (one
            # numba call per step instead of two); everything else lazily in get_real
            if m.advance(step_size, self._F, self._reals, self._v, self._release, self._cut):
                m.time = current_time + step_size
                self._stale = self._stale_E = True
                return True
        except Exception as exc:
            self._fatal("doStep", exc)
            raise
        self._report(
            f"doStep diverged over [{current_time:g}, {current_time + step_size:g}] s "
            f"(F_act = {m.F_act:g} N, internal step {m.max_step:g} s x {m.substeps(step_size)}): "
            "the state became non-finite and was not committed; reduce max_step or the input",
            Fmi2Status.discard)
        return False

    def terminate(self):
        pass

    # ------------------------------------------------------------------ getters
    def get_real(self, vrs):
        if self._model is None and not self._fixed and vrs and (len(vrs) > 1 or vrs[0] != self._vr_F):
            try:  # outputs or parameters asked before the end of initialisation: the values
                # that follow from the parameters set so far
                self._build_model()
            except Exception as exc:
                self._fatal("getReal", exc)
                raise
        if self._stale:  # outputs beyond the mission sensors out of date: needed?
            if vrs == self._last_vrs:
                need = self._last_need
            else:
                fresh = MISSION_FRESH
                need = 2 if any(vr not in fresh for vr in vrs) else (1 if max(vrs) >= dyn.N_SENSOR_OUT else 0)
                self._last_vrs, self._last_need = vrs, need
            if need == 2:  # one kernel call, with E_mech only if asked for
                self._refresh(dyn.OUT_ALL if self._stale_E and self._vr_E in vrs else dyn.OUT_NO_ENERGY)
            elif need == 1:
                if self._stale_M or self._stale_S:
                    self._refresh(dyn.OUT_MISSION)
            elif self._stale_S:
                self._refresh(dyn.OUT_SENSORS)
        elif self._stale_E and self._vr_E in vrs:
            m = self._model
            self._reals[self._vr_E] = dyn.mechanical_energy_work(m.y, m.p, self.n, m.buf[5])
            self._stale_E = False
        r = self._reals
        try:
            if len(vrs) < 4:
                return [r[vr] for vr in vrs]
            # a longer list (the mission sensors every step, every output): a cached index
            # array, two lists kept (the one read every step and, say, a recording's)
            if vrs == self._big_vrs:
                return r[self._big_idx].tolist()
            if vrs == self._big_vrs2:
                return r[self._big_idx2].tolist()
            idx = np.asarray(vrs, dtype=np.intp)
            if idx.max() >= r.shape[0]:
                raise IndexError
            self._big_vrs2, self._big_idx2 = self._big_vrs, self._big_idx
            self._big_vrs, self._big_idx = vrs, idx
            return r[idx].tolist()
        except Exception as exc:
            self._fatal("getReal", exc if not isinstance(exc, IndexError)
                        else TypeError(f"value references {vrs} include a non-Real variable"))
            raise

    def get_integer(self, vrs):
        if any(vr != self._vr_n for vr in vrs):
            exc = TypeError(f"value references {vrs} include a non-Integer variable")
            self._fatal("getInteger", exc)
            raise exc
        return [self.n] * len(vrs)

    def get_boolean(self, vrs):
        if any(vr not in (self._vr_slack, self._vr_release, self._vr_cut) for vr in vrs):
            exc = TypeError(f"value references {vrs} include a non-Boolean variable")
            self._fatal("getBoolean", exc)
            raise exc
        return [bool(self._slack) if vr == self._vr_slack else
                bool(self._release) if vr == self._vr_release else bool(self._cut) for vr in vrs]

    def get_string(self, vrs):
        if any(vr != self._vr_scenario and vr not in self._vr_strings for vr in vrs):
            exc = TypeError(f"value references {vrs} include a non-String variable")
            self._fatal("getString", exc)
            raise exc
        m = self._model
        return [self._scenario if vr == self._vr_scenario else
                (m.values[self._vr_strings[vr]] if m is not None else self._strings[self._vr_strings[vr]])
                for vr in vrs]

    # ------------------------------------------------------------------ setters
    def set_real(self, vrs, values):
        vr_F = self._vr_F
        for vr, v in zip(vrs, values):
            if vr == vr_F:
                self._reals[vr_F] = self._F = v
                if not self._fixed and self._model is not None:
                    self._model.F_act = self._F  # outputs read in Initialization Mode see it
                    self._mark_stale()
                continue
            if vr == self._vr_v:
                self._reals[vr] = self._v = v
                continue
            try:
                self._set_param(self._real_names[vr], vr, float(v))
            except Exception as exc:
                self._fatal("setReal", exc)
                raise

    def _set_param(self, name: str, vr: int, v: float) -> None:
        if name not in P.PARAMETERS:
            raise TypeError(f"{name} (value reference {vr}) is an output and cannot be set")
        if not self._fixed:  # before exitInitializationMode: every parameter may be set
            default, unit, _, _ = P.PARAMETERS[name]
            self._reals[vr] = v
            if v != default:
                self._explicit[name] = v
            else:
                self._explicit.pop(name, None)
            self._parameters_changed()
            return
        if name not in TUNABLE:
            raise P.ParameterError(name, v, "fixed after initialisation (variability fixed); "
                                   "tunable during the simulation: " + ", ".join(TUNABLE))
        m = self._model
        values = dict(m.values, **{name: v})
        P.validate(values, self.n)  # ParameterError naming the range
        m.values[name] = v
        if name == "D_T":
            m.p[L.P_D] = v
        ms = m.values["max_step"]
        m.max_step = ms if ms > 0.0 else dyn.auto_max_step(m.p, self.n)
        self._reals[vr] = v
        self._mark_stale()

    def set_string(self, vrs, values):
        for vr, v in zip(vrs, values):
            try:
                if vr in self._vr_strings:
                    name = self._vr_strings[vr]
                    if self._model is not None:
                        raise P.ParameterError(name, v, "fixed after initialisation")
                    self._strings[name] = str(v)
                    if str(v) != P.STRING_PARAMETERS[name][0]:
                        self._explicit[name] = str(v)
                    else:
                        self._explicit.pop(name, None)
                    continue
                if vr != self._vr_scenario:
                    raise TypeError(f"value reference {vr} is not a String variable")
                if self._fixed:
                    raise P.ParameterError("scenario", v, "fixed after initialisation")
                self._scenario = str(v)
                self._parameters_changed()
            except Exception as exc:
                self._fatal("setString", exc)
                raise

    def set_boolean(self, vrs, values):
        for vr, v in zip(vrs, values):
            try:
                if vr == self._vr_release:
                    self._release = bool(v)
                    continue
                if vr == self._vr_cut:
                    self._cut = bool(v)
                    continue
                if vr != self._vr_slack:
                    raise TypeError(f"value reference {vr} is not a Boolean variable")
                if self._fixed:
                    raise P.ParameterError("slack", v, "fixed after initialisation")
                self._slack = bool(v)
                if self._slack != P.BOOL_PARAMETERS["slack"][0]:
                    self._explicit["slack"] = self._slack
                else:
                    self._explicit.pop("slack", None)
                self._parameters_changed()
            except Exception as exc:
                self._fatal("setBoolean", exc)
                raise

    def set_integer(self, vrs, values):
        exc = P.ParameterError("n", list(values), f"n is a constant of this build (n = {self.n}); "
                               "rebuild with tether build-fmu --n N")
        self._fatal("setInteger", exc)
        raise exc

    # ------------------------------------------------------------------ FMU state
    # The state is the model's raw snapshot (bytes: header + float64 state), never pickle.
    def _get_fmu_state(self):
        if self._model is None:
            exc = RuntimeError("getFMUstate before initialisation")
            self._fatal("getFMUstate", exc)
            raise exc
        return self._model.snapshot()

    def _set_fmu_state(self, state):
        try:
            if self._model is None:
                raise RuntimeError("setFMUstate before initialisation")
            self._model.restore(bytes(state))
            self._reals[self._vr_F] = self._F = self._model.F_act
            self._mark_stale()
        except Exception as exc:
            self._fatal("setFMUstate", exc)
            raise

    @staticmethod
    def _fmu_state_to_bytes(state) -> bytes:
        return bytes(state)

    @staticmethod
    def _fmu_state_from_bytes(state: bytes):
        # validated in _set_fmu_state (an exception here would have no instance to report to)
        return bytes(state)
