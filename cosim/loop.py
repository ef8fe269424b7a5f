"""The one lock-step loop of a closed-loop run: ``tether simulate`` (controller in process),
the bridge (controller over DDS, :mod:`ros_nodes.bridge`) and the optimiser all run
:func:`run_loop`.

For k = 0 .. N-1, with the integer stamp ``t_k = k * h_ns`` ns (``h_ns = round(h*1e9)``, h a
whole number of ns) -- the plant's own time (:attr:`fmu_tether.host.PlantFMU.time_ns`):

1. read the plant's outputs at t_k;
2. encode the state topics stamped t_k (joint states, ``/clock``, payload pose, plant outputs,
   and the beads every ``cfg.beads_every`` steps) when a recording or the transport needs
   them; the transport publishes them (DDS), the recorder writes them;
3. the transport gets the controller's answer, a :class:`control.laws.Command`
   (``F_act``, ``v_reel``, ``release``) for the sample t_k;
4. record the command message;
5. hold the command over [t_k, t_k + h]: ``plant.step(F_act, h, v_reel, release)`` (and the
   tether cut, ``cut_tether``, once the controller commands it).

After step N-1 the state at t_N is recorded (state topics stamped t_N, no command), so a
recording ends at the same time as the run and ``tether analyse`` reports the criteria at t_N.

Outcome (:class:`SimResult`): ``status`` ok | diverged | error. Divergence never raises and
never yields NaN criteria: a step the plant refuses (the FMU's ``fmi2Discard``, the model's
non-finite state), a sample the controller refuses (non-finite sensors), a non-finite force,
an FMU error (status error) or a transport error (status error) ends the run with
``diverged=True``, ``diverged_at`` = the time of the last good state [s], and ``J_E = J_L =
+inf``; the values reached are kept in ``J_E_partial``/``J_L_partial``. An interruption (KeyboardInterrupt, or whatever exception
``check`` raises) finishes the recording with status "interrupted" and propagates.

Re-use: :func:`simulate` borrows the plant from :data:`cosim.plants.POOL` for the run (kept loaded,
rewound to t = 0 by ``set_state``), or rewinds the plant it is given.
"""
from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
from tqdm import tqdm

from cosim.config import RunConfig, controller_parameters, step_ns
from cosim.plants import checkout
from cosim.recorder import Recorder
from cosim.transport import InProcess, Transport, TransportError
from fmu_tether.host import PlantError
from fmu_tether.layout import N_SCALAR_OUT, O
from msgs_conv.convert import StepEncoder
from msgs_conv.writer import RecordingWriteError

SOURCE = "tether simulate"
#: how each plant engine refuses a step whose state became non-finite
_REFUSED = {"fmu": "fmi2Discard", "model": "the state became non-finite"}

#: scalar outputs sampled into :attr:`SimResult.samples` when ``sample_every`` is given
DEFAULT_SAMPLED = ("r_P", "u_P", "w_P", "beta_P", "gamma_P", "T_S", "E_kin_rel", "W_T", "J_E", "J_L", "d_SP")


@dataclass
class SimResult:
    """Outcome of one closed-loop run.

    ``J_E``, ``J_L`` [J s]: the FMU's criteria at the end, ``+inf`` when the run diverged
    (never NaN); ``J_E_partial``/``J_L_partial``: the values at the last good state.
    ``status``: ok | diverged | error. ``steps``: communication steps completed; ``wall``,
    ``cpu``: seconds of wall and process CPU time of the loop; ``rec``: seconds spent writing
    the recording. ``samples``: optional scalar outputs every ``sample_every`` steps.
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
    status: str = "ok"
    n_steps: int = 0
    cpu: float = 0.0
    rec: float = 0.0

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in ("J_E", "J_L", "diverged", "diverged_at", "message", "steps", "wall",
                                              "t_end", "J_E_partial", "J_L_partial", "F_min", "F_max", "recording",
                                              "status")}


def run_loop(cfg: RunConfig, plant, transport: Transport, recorder: Recorder | None = None, *,
             progress: Callable[[int], None] | None = None, progress_every: int = 1,
             check: Callable[[], None] | None = None, sample_every: int = 0,
             sampled: tuple = DEFAULT_SAMPLED, record_every: int = 1, observer=None, start_k: int = 0) -> SimResult:
    """THE lock-step loop (module docstring) of ``cfg`` on ``plant`` (at t = 0).

    ``recorder``: where the messages go (None: no recording); ``record_every``: write the
    state topics and the command only every that many steps (1 = every step; the final state
    is always written). ``progress(k_done)``: called every ``progress_every`` steps and at
    the end. ``check()``: called after every step; whatever it raises ends the run like an
    interruption (the recording is finished with status "interrupted"). ``sample_every``:
    keep the ``sampled`` scalar outputs every that many steps (0 = none). ``observer``: e.g.
    :class:`cosim.liveview.LiveView` (live view, pace, pause, hand release): its
    ``bind(plant, transport, check)`` gives ``f(k, stamp)``, called at the top of every sample
    (True: the transport's state changed, the answer is bound anew), and ``end(stamp)`` follows
    the loop; it only reads the plant, so the results are the same with and without it.
    ``start_k``: continue a run from step ``start_k`` (the plant at ``t = start_k * h``, the
    transport's controller in the state it had there; e.g. a landing aim's candidates from a
    common point of the mission); 0 = from t = 0.
    """
    h = float(cfg.step)
    h_ns = step_ns(h)
    N = cfg.n_steps()
    if plant.time_ns != start_k * h_ns:
        raise ValueError(f"the plant is at t = {plant.time:g} s, the loop starts at t = {start_k * h_ns * 1e-9:g} s")
    observe = observer.bind(plant, transport, check) if observer is not None else None
    answer = transport.bind(plant)
    command_message = transport.message
    step = plant.step
    enc = StepEncoder(plant.n) if (recorder is not None or transport.needs_messages) else None
    beads_every = int(cfg.beads_every)
    n_scal = N_SCALAR_OUT
    buf = np.zeros(len(plant.output_names))
    publish_all = transport.needs_messages
    names = list(plant.output_names)
    idx = [names.index(s) for s in sampled] if sample_every else []
    keep_t, keep = [], []

    def state_msgs(k: int, stamp: int):
        beads = k % beads_every == 0
        if beads:
            a = plant.outputs()
        else:  # only the scalars are encoded: skip reading the 3n bead outputs
            a = buf
            a[:n_scal] = plant.scalars()
        return enc.step(stamp, a, beads=beads)

    F_min = F_max = 0.0
    status, message, k_done = "ok", "", start_k
    every = max(1, int(progress_every)) if progress is not None else N + 1
    recording = recorder is not None
    isfinite = math.isfinite
    t0, c0 = _time.perf_counter(), _time.process_time()
    try:
        for k in range(start_k, N):
            stamp = k * h_ns
            if observe is not None and observe(k, stamp):
                answer = transport.bind(plant)  # a hand release: the controller's release path
            rec_on = recording and k % record_every == 0
            msgs = state_msgs(k, stamp) if (rec_on or publish_all) else None
            if rec_on:
                recorder.state(stamp, msgs)
            if sample_every and k % sample_every == 0:
                out = plant.outputs()
                keep_t.append(stamp / 1e9)
                keep.append([out[i] for i in idx])
            try:
                cmd = answer(stamp, msgs)
            except ValueError as e:  # the controller refused the sample (non-finite sensors)
                status, message = "diverged", f"controller refused the sample at t = {stamp * 1e-9:g} s: {e}"
                break
            if rec_on:
                recorder.command(stamp, command_message(stamp, cmd))
            F, v_reel, release, cut = cmd
            if not isfinite(F):
                status, message = "diverged", f"the controller answered a non-finite force at t = {stamp * 1e-9:.6g} s"
                break
            if F < F_min:
                F_min = F
            elif F > F_max:
                F_max = F
            if not (step(F, h, v_reel, release, True) if cut else step(F, h, v_reel, release)):
                status = "diverged"
                message = (f"the plant diverged in the step from t = {stamp * 1e-9:.6g} s "
                           f"({_REFUSED.get(getattr(plant, 'engine', 'fmu'), 'refused')}; F_act = {F:.6g} N)")
                break
            k_done = k + 1
            if k_done % every == 0:
                progress(k_done)
            if check is not None:
                check()
    except PlantError as e:  # fmi2Error/Fatal: ends this run, reported
        status, message = "error", f"FMU error at step {k_done}: {e}"
    except TransportError as e:
        status, message = "error", str(e)
    except BaseException as e:  # KeyboardInterrupt, check(): the recording is still finished properly
        if recorder is not None and not isinstance(e, RecordingWriteError):
            recorder.interrupted(k_done, f"{e} at step {k_done} of {N}" if str(e) else "")
        raise
    wall = _time.perf_counter() - t0
    cpu = _time.process_time() - c0
    if observer is not None:
        observer.end(k_done * h_ns)
    if progress is not None:
        progress(k_done)
    try:
        sc = plant.scalars()
        J_E_end, J_L_end = float(sc[O["J_E"]]), float(sc[O["J_L"]])
    except PlantError:
        J_E_end = J_L_end = math.nan
    if status == "ok" and not (math.isfinite(J_E_end) and math.isfinite(J_L_end)):
        status, message = "diverged", "the FMU's criteria are not finite"
    diverged = status != "ok"
    t_end = k_done * h_ns / 1e9
    if not diverged:
        if recorder is not None:  # the final state at t_N, no command after it
            recorder.state(N * h_ns, state_msgs(N, N * h_ns))
        if sample_every and N % sample_every == 0:
            out = plant.outputs()
            keep_t.append(N * h_ns / 1e9)
            keep.append([out[i] for i in idx])
        message = f"completed {N} steps of {h:g} s to t = {t_end:g} s"
    samples = {}
    if sample_every:
        arr = np.array(keep, dtype=float).reshape(-1, len(idx))
        samples = {"t": np.array(keep_t)}
        samples.update({name: arr[:, j] for j, name in enumerate(sampled)})
    res = SimResult(
        J_E=math.inf if diverged else J_E_end, J_L=math.inf if diverged else J_L_end,
        diverged=diverged, diverged_at=(t_end if diverged else None), message=message, steps=k_done,
        wall=wall, t_end=t_end, J_E_partial=J_E_end, J_L_partial=J_L_end, F_min=F_min, F_max=F_max,
        samples=samples, status=status, n_steps=N, cpu=cpu,
        rec=recorder.seconds if recorder is not None else 0.0)
    if recorder is not None:
        res.recording = str(recorder.writer.path)
        recorder.outcome(res)
    return res


def simulate(cfg: RunConfig, record=None, progress: bool = False, plant=None, *,
             sample_every: int = 0, sampled: tuple = DEFAULT_SAMPLED, record_every: int = 1,
             overwrite: bool = True, observer=None) -> SimResult:
    """Run ``cfg`` with the controller in this process (:class:`cosim.transport.InProcess`).

    ``record``: path of an MCAP recording to write (same topics and metadata keys as the
    bridge, ``source`` = "tether simulate"), or None. ``progress``: a tqdm bar on stderr.
    ``plant``: a loaded :class:`fmu_tether.host.PlantFMU` to re-use (rewound to t = 0).
    ``sample_every``/``sampled``/``record_every``/``observer``: see :func:`run_loop`.
    Bad configuration raises ValueError/ParameterError before anything runs; a diverging run
    returns ``diverged=True``.
    """
    cfg.validate()
    if not (isinstance(record_every, int) and record_every >= 1):
        raise ValueError(f"record_every must be an integer >= 1, not {record_every!r}")
    transport = InProcess(controller_parameters(cfg))
    with checkout(cfg, plant) as plant:
        return _simulate(cfg, plant, transport, record, progress, sample_every, sampled, record_every, overwrite,
                         observer)


def _simulate(cfg, plant, transport, record, progress, sample_every, sampled, record_every, overwrite,
              observer=None):
    N = cfg.n_steps()
    rec = Recorder(record, cfg, plant, SOURCE, record_every, overwrite) if record is not None else None
    bar = None
    if progress:
        bar = tqdm(total=N, unit="step", desc=f"simulate {cfg.scenario}", mininterval=0.5, smoothing=0.1)
    try:
        res = run_loop(cfg, plant, transport, rec, sample_every=sample_every, sampled=sampled,
                       record_every=record_every, observer=observer,
                       progress=(lambda k: bar.update(k - bar.n)) if bar is not None else None,
                       progress_every=max(1, min(N // 200, 2000)))
    finally:
        if bar is not None:
            bar.close()
        if rec is not None:
            rec.close()
    if record is not None:
        res.recording = str(record)
    return res


def format_summary(cfg: RunConfig, res: SimResult) -> str:
    """The summary ``tether simulate`` prints (one screen: the case, the controller, the outcome,
    the criteria, the recording)."""
    k1n, k2n = cfg.normalised_gains()
    g = cfg.gains
    lines = [
        f"scenario      {cfg.scenario}  (n = {cfg.n} beads, step {cfg.step:g} s, t_end {cfg.horizon():g} s)",
        f"controller    law {cfg.law}, k1 = {g['k1']:.6g} N/m, k2 = {g['k2']:.6g} N s/m "
        f"(k1/c1 = {k1n:.6g}, k2/d1 = {k2n:.6g}), tau = {cfg.tau:g} s" if math.isfinite(k2n) else
        f"(k1/c1 = {k1n:.6g}; D_T = 0, so no k2/d1), tau = {cfg.tau:g} s",
        f"run           {res.message}",
        f"wall          {res.wall:.3f} s ({1e6 * res.wall / max(res.steps, 1):.1f} us/step, "
        f"{res.t_end / res.wall if res.wall > 0 else math.inf:.0f}x real time)",
        f"J_E [J s]     {res.J_E:.10g}" + ("" if not res.diverged else f"  (at divergence: {res.J_E_partial:.6g})"),
        f"J_L [J s]     {res.J_L:.10g}" + ("" if not res.diverged else f"  (at divergence: {res.J_L_partial:.6g})"),
        f"F_act [N]     {res.F_min:.6g} .. {res.F_max:.6g}",
    ]
    if res.recording:
        size = Path(res.recording).stat().st_size if Path(res.recording).exists() else 0
        lines.append(f"recording     {res.recording} ({size / 1e6:.2f} MB)")
    return "\n".join(lines)
