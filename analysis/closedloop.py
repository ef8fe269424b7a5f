"""The closed loop in one process: the real FMU (fmpy) and the winch controller, no DDS.

:func:`simulate` mirrors the bridge's lock-step loop (:mod:`ros_nodes.bridge`) step for step:
for k = 0 .. N-1, with ``stamp = cdr.stamp_ns(k, h)``:

1. read the plant's outputs at t_k (the winch sensors ``l_S, dl_S, theta_S, dtheta_S, phi_S,
   dphi_S, T_S``);
2. (recording) write the state topics stamped t_k: joint states, ``/clock``, payload pose,
   plant outputs, and the beads every ``cfg.beads_every`` steps;
3. the controller computes ``F_k = WinchController.update(stamp * 1e-9, sensors...)`` -- the
   time exactly as the ROS controller node derives it from the header stamp;
4. (recording) write the effort command stamped t_k;
5. hold F_k over [t_k, t_k + h]: ``plant.step(F_k, h)``.

Same floats in the same order, so the criteria of ``tether simulate`` and ``tether run`` agree
to rounding. The criteria are the FMU's own integrals ``J_E``, ``J_L`` [J s] at t_N.

Divergence never raises and never yields NaN criteria: a step the FMU refuses
(``fmi2Discard``: the state would become non-finite), a non-finite sensor value, or an FMU
error ends the run with ``diverged=True``, ``diverged_at`` = the time of the last good state
[s], and ``J_E = J_L = +inf`` (so a minimiser treats it as the worst possible case); the
integrals reached before the failure are kept in ``J_E_partial``/``J_L_partial``.

Re-use: the gain optimiser calls :func:`simulate` hundreds of times with the same plant. A
plant loaded here is kept (one per FMU file and parameter set) with its t = 0 FMU state; the
next run with the same plant parameters rewinds it by ``set_state`` instead of
re-instantiating. A caller may also pass its own ``plant`` (a :class:`fmu_tether.host.PlantFMU`
at t = 0 or previously used here).
"""
from __future__ import annotations

import atexit
import json
import math
import time as _time
import weakref
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from analysis.options import RunConfig
from analysis.options import recording_metadata as _recording_metadata
from fmu_tether.layout import N_SCALAR_OUT, O
from ros_nodes.control import WinchController

SOURCE = "tether simulate"

#: scalar outputs sampled into :attr:`SimResult.samples` when ``sample_every`` is given
DEFAULT_SAMPLED = ("r_P", "u_P", "w_P", "beta_P", "gamma_P", "T_S", "E_kin_rel", "W_T", "J_E", "J_L", "d_SP")


@dataclass
class SimResult:
    """Outcome of one closed-loop run.

    ``J_E``, ``J_L`` [J s]: the FMU's criteria at the end, ``+inf`` when the run diverged
    (never NaN); ``J_E_partial``/``J_L_partial``: the values at the last good state.
    ``steps``: communication steps completed; ``wall``: seconds of wall time of the loop.
    ``samples``: optional scalar outputs every ``sample_every`` steps (``t`` included).
    """

    J_E: float
    J_L: float
    diverged: bool
    diverged_at: float | None  # s, time of the last good state (None if not diverged)
    message: str
    steps: int
    wall: float
    t_end: float  # s, time reached
    J_E_partial: float = math.nan
    J_L_partial: float = math.nan
    F_min: float = 0.0  # N, extremes of the commanded winch force
    F_max: float = 0.0
    recording: str | None = None
    samples: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        d = {k: getattr(self, k) for k in ("J_E", "J_L", "diverged", "diverged_at", "message", "steps", "wall",
                                           "t_end", "J_E_partial", "J_L_partial", "F_min", "F_max", "recording")}
        return d


# ------------------------------------------------------------------ plants
#: plant -> (parameter key, t = 0 state): rewind instead of re-instantiating
_T0: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()
#: (fmu path, n, parameter key) -> plant, kept for later calls without an explicit plant
_CACHE: dict = {}
_CACHE_MAX = 2


def _param_key(cfg: RunConfig) -> str:
    return json.dumps({"scenario": cfg.scenario, "values": cfg.plant_values(), "n": cfg.n}, sort_keys=True)


def fmu_path(cfg: RunConfig) -> Path:
    """The FMU for ``cfg``: ``cfg.fmu`` or the cached build for ``cfg.n`` beads."""
    if cfg.fmu:
        p = Path(cfg.fmu)
        if not p.is_file():
            raise FileNotFoundError(f"FMU not found: {p}")
        return p
    from fmu_tether.host import ensure_fmu

    return Path(ensure_fmu(n=cfg.n))


def load_plant(cfg: RunConfig, instance_name: str = "plant"):
    """A :class:`fmu_tether.host.PlantFMU` for ``cfg``'s scenario and overrides, at t = 0
    (raises ``ParameterError`` / ``PlantError`` with the FMU's reason)."""
    from fmu_tether.host import PlantFMU

    path = fmu_path(cfg)
    plant = PlantFMU(str(path), cfg.scenario, dict(cfg.overrides), instance_name=instance_name)
    if plant.n != cfg.n:
        plant_n = plant.n
        plant.close()
        raise ValueError(f"{path} was built for n = {plant_n} beads, the run asks for n = {cfg.n}")
    _T0[plant] = (_param_key(cfg), plant.get_state())
    return plant



def clear_cache() -> None:
    """Release the plants kept for re-use (also run at interpreter exit, so no FMU instance is
    left to be freed during interpreter finalisation)."""
    while _CACHE:
        _CACHE.pop(next(iter(_CACHE))).close()


atexit.register(clear_cache)


def _plant_for(cfg: RunConfig, plant):
    """A plant at t = 0 for cfg: the given one rewound, a cached one rewound, or a new one."""
    key = _param_key(cfg)
    if plant is None:
        ck = (str(fmu_path(cfg)), cfg.n, key)
        plant = _CACHE.get(ck)
        if plant is None:
            plant = load_plant(cfg)
            while len(_CACHE) >= _CACHE_MAX:
                _CACHE.pop(next(iter(_CACHE))).close()
            _CACHE[ck] = plant
            return plant
    saved = _T0.get(plant)
    if saved is None:
        if abs(plant.time) > 0.0:
            raise ValueError("the plant given to simulate() is not at t = 0 and has no saved initial state")
        if getattr(plant, "params", None) is not None and dict(plant.params) != cfg.plant_values():
            raise ValueError("the plant given to simulate() was instantiated with other plant parameters "
                             "than the run's; load a new one")
        _T0[plant] = (key, plant.get_state())
        return plant
    if saved[0] != key:
        raise ValueError("the plant given to simulate() was instantiated with other plant parameters; "
                         "load a new one (plant parameters are fixed after FMU initialisation)")
    plant.set_state(saved[1])
    return plant


# ------------------------------------------------------------- recording
def recording_metadata(cfg: RunConfig, plant, source: str = SOURCE) -> dict[str, str]:
    """The metadata record of a recording (:func:`analysis.options.recording_metadata`)."""
    return _recording_metadata(cfg, plant, source)


class _Recorder:
    """Writes the bridge's messages of one step, in the bridge's order: clock, joint states,
    pose, plant outputs, beads (every ``beads_every`` steps), then the effort command."""

    def __init__(self, path, cfg: RunConfig, plant, record_every: int = 1):
        from msgs_conv.convert import StepEncoder
        from msgs_conv.recording import RecordingWriter

        self.enc = StepEncoder(plant.n)
        md = recording_metadata(cfg, plant)
        if record_every != 1:
            md["record_every"] = str(record_every)
        self.writer = RecordingWriter(str(path), md)
        self.write = self.writer.write
        self.beads_every = int(cfg.beads_every)
        self._ns = N_SCALAR_OUT
        self._buf = np.zeros(len(plant.output_names))
        from msgs_conv.topics import EFFORT_COMMAND

        self.topic_command = EFFORT_COMMAND

    def state(self, k: int, stamp: int, plant) -> None:
        write = self.write
        beads = k % self.beads_every == 0
        if beads:
            a = plant.outputs()
        else:  # only the scalars are encoded: skip reading the 3n bead outputs
            a = self._buf
            a[:self._ns] = plant.scalars()
        for topic, data in self.enc.step(stamp, a, beads=beads):
            write(topic, data, stamp)

    def command(self, stamp: int, F: float) -> None:
        self.write(self.topic_command, self.enc.command(stamp, F), stamp)

    def outcome(self, res: "SimResult") -> None:
        """The bridge's closing entries (status, message, steps_done) and the criteria at t_N."""
        status = "ok" if not res.diverged else ("error" if res.message.startswith("FMU error") else "diverged")
        self.writer.update_metadata({
            "status": status, "message": res.message, "steps_done": str(res.steps),
            "outcome": json.dumps({k: v for k, v in res.as_dict().items() if k != "recording"},
                                  default=str),
        })

    def interrupted(self, steps: int) -> None:
        self.writer.update_metadata({"status": "interrupted", "message": f"interrupted at step {steps}",
                                     "steps_done": str(steps)})

    def close(self) -> None:
        self.writer.close()


# --------------------------------------------------------------- the loop
def simulate(cfg: RunConfig, record=None, progress: bool = False, plant=None, *,
             sample_every: int = 0, sampled: tuple = DEFAULT_SAMPLED, record_every: int = 1) -> SimResult:
    """Run the closed loop of ``cfg`` (see the module docstring); return a :class:`SimResult`.

    ``record``: path of an MCAP recording to write (same topics and metadata keys as the
    bridge, ``source`` = "tether simulate"), or None. ``progress``: a tqdm bar on stderr.
    ``plant``: a loaded :class:`fmu_tether.host.PlantFMU` to re-use (rewound to t = 0).
    ``sample_every``: keep the ``sampled`` scalar outputs every that many steps (0 = none).
    ``record_every``: write the state topics and the command only every that many steps
    (default 1 = every step, exactly what the bridge writes; larger values make small
    reference recordings; beads are written at recorded steps that are multiples of
    ``cfg.beads_every``).
    Bad configuration raises ValueError/ParameterError before anything runs; a diverging run
    returns ``diverged=True``.
    """
    from msgs_conv import cdr

    cfg.validate()
    if not (isinstance(record_every, int) and record_every >= 1):
        raise ValueError(f"record_every must be an integer >= 1, not {record_every!r}")
    plant = _plant_for(cfg, plant)
    h = float(cfg.step)
    N = cfg.n_steps()
    h_ns = cdr.stamp_ns(1, h)
    if cdr.stamp_ns(N, h) != N * h_ns:  # the loop below computes stamps as k*h_ns
        raise RuntimeError("msgs_conv.cdr.stamp_ns is not k*stamp_ns(1, h); closedloop must follow it")
    ctrl = WinchController.from_config(cfg)
    update = ctrl.update
    sensors = plant.sensors
    step = plant.step
    names = list(plant.output_names)
    idx = [names.index(s) for s in sampled] if sample_every else []
    keep_t, keep = [], []
    slow = record is not None or sample_every > 0

    rec = _Recorder(record, cfg, plant, record_every) if record is not None else None
    rec_on = True
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=N, unit="step", desc=f"simulate {cfg.scenario}", mininterval=0.5, smoothing=0.1)
    chunk = max(1, min(N // 200, 2000)) if bar is not None else N + 1
    F_min = F_max = 0.0
    diverged, message, k_done = False, "", 0
    t0 = _time.perf_counter()
    try:
        for k in range(N):
            stamp = k * h_ns
            s = sensors()
            if slow:
                if rec is not None:
                    rec_on = k % record_every == 0
                    if rec_on:
                        rec.state(k, stamp, plant)
                if sample_every and k % sample_every == 0:
                    out = plant.outputs()
                    keep_t.append(stamp * 1e-9)
                    keep.append([out[i] for i in idx])
            try:
                # the sample time exactly as the ROS controller node derives it from the stamp
                F = update(stamp * 1e-9, s[0], s[1], s[2], s[3], s[4], s[5])
            except ValueError as e:  # non-finite sensor sample
                diverged, message = True, f"controller refused the sample at t = {stamp * 1e-9:g} s: {e}"
                break
            if rec is not None and rec_on:
                rec.command(stamp, F)
            if F < F_min:
                F_min = F
            elif F > F_max:
                F_max = F
            if not step(F, h):
                diverged = True
                message = f"the plant diverged in the step from t = {stamp * 1e-9:g} s (fmi2Discard)"
                break
            k_done = k + 1
            if k_done % chunk == 0:
                bar.update(chunk)
    except Exception as e:  # noqa: BLE001 - an FMU error (fmi2Error/Fatal) ends this run, reported
        from fmu_tether.host import PlantError

        if not isinstance(e, PlantError):
            if rec is not None:
                rec.close()
            raise
        diverged, message = True, f"FMU error at step {k_done}: {e}"
    except BaseException:  # KeyboardInterrupt: the recording is still finished properly
        if rec is not None:
            rec.interrupted(k_done)
            rec.close()
        raise
    finally:
        if bar is not None:
            bar.update(k_done - bar.n)
            bar.close()
    wall = _time.perf_counter() - t0
    try:
        sc = plant.scalars()
        J_E_end, J_L_end = float(sc[O["J_E"]]), float(sc[O["J_L"]])
    except Exception:  # noqa: BLE001
        J_E_end = J_L_end = math.nan
    if not (math.isfinite(J_E_end) and math.isfinite(J_L_end)):
        diverged = True
        message = message or "the FMU's criteria are not finite"
    t_end = k_done * h
    if sample_every and not diverged and N % sample_every == 0:
        out = plant.outputs()
        keep_t.append(N * h_ns * 1e-9)
        keep.append([out[i] for i in idx])
    samples = {}
    if sample_every:
        arr = np.array(keep, dtype=float).reshape(-1, len(idx))
        samples = {"t": np.array(keep_t)}
        samples.update({name: arr[:, j] for j, name in enumerate(sampled)})
    if not diverged:
        message = f"completed {N} steps of {h:g} s to t = {t_end:g} s"
    res = SimResult(
        J_E=math.inf if diverged else J_E_end, J_L=math.inf if diverged else J_L_end,
        diverged=diverged, diverged_at=(t_end if diverged else None), message=message, steps=k_done,
        wall=wall, t_end=t_end, J_E_partial=J_E_end, J_L_partial=J_L_end, F_min=F_min, F_max=F_max,
        recording=str(record) if record is not None else None, samples=samples)
    if rec is not None:
        try:
            rec.outcome(res)
        finally:
            rec.close()
    return res
