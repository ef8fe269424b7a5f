"""The calls of :mod:`tether_sim`: one per ``tether`` command, each the same library function the
command runs (``cosim.loop.simulate``, ``cosim.live.run_live``, ``analysis.report``,
``analysis.entry.entry_case``, ``optimisation.optimise``, ``optimisation.montecarlo``,
``analysis.animate``), with the command's checks in the command's order and its messages.

Run options are the command-line options as keywords (``--t-end`` -> ``t_end``, ``--set
D_T=0`` -> ``set={"D_T": 0}``, ``--k2n 101.08`` -> ``gains={"k2n": 101.08}``); a run is built
by the commands' own builder, :func:`cosim.config.config_from_options` (what the commands'
``tether_cli.arguments.config_from_args`` calls with the parsed options), so defaults and
validation are the command's.
"""
from __future__ import annotations

import math
import os
import shutil
import warnings as _warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

from tether_sim.errors import NotAvailableError, RunError, TetherError, UsageError
from tether_sim.results import (Aim, Entry, MonteCarlo, Optimisation, Recorded, Report, Run,
                                temporary_recording)

if TYPE_CHECKING:  # pragma: no cover - for the type hints only
    from cosim.config import RunConfig



class TetherWarning(UserWarning):
    """What a command prints as ``tether COMMAND: warning: ...`` (a truncated recording, defaults used)."""


#: gain keywords of ``gains=`` (the command's --k1, --k2, --k1n, --k2n, --k3, --k4, --ks)
GAIN_KEYS = ("k1", "k2", "k1n", "k2n", "k3", "k4", "ks")
#: further run options (keywords of simulate, run_live, optimise, montecarlo): the command's
#: --tau, --f-min, --f-max, --release-rule, --release-time, --n, --beads-every, --fmu,
#: --L-target, --v-pay, --a-stop, --deploy-params, and ``engine`` (--plant: "model" or "fmu")
RUN_OPTIONS = ("tau", "f_min", "f_max", "release_rule", "release_time", "n", "beads_every", "fmu",
               "L_target", "v_pay", "a_stop", "deploy_params", "engine")


def scenarios() -> list[str]:
    """The scenario names (the paper's cases and the missions)."""
    from fmu_tether.params import SCENARIOS

    return sorted(SCENARIOS)


def _set_items(set_: Mapping[str, Any] | Sequence[str] | str | None) -> list[str]:
    """``set=`` as the command's ``--set NAME=VALUE`` items (parsed by the command's parser)."""
    if set_ is None:
        return []
    if isinstance(set_, str):
        return [set_]
    if isinstance(set_, Mapping):
        def text(v):
            if isinstance(v, bool):
                return "true" if v else "false"
            return repr(float(v)) if isinstance(v, float) else str(v)

        return [f"{k}={text(v)}" for k, v in set_.items()]
    return [str(s) for s in set_]


def _gains(gains) -> dict:
    if gains is None:
        return {}
    if isinstance(gains, Mapping):
        unknown = sorted(frozenset(gains) - frozenset(GAIN_KEYS))
        if unknown:
            raise UsageError(f"unknown gains {unknown}; known: {', '.join(GAIN_KEYS)}")
        return {k: float(v) for k, v in gains.items()}
    g = list(gains)
    if len(g) != 2:
        raise UsageError(f"gains must be a dict of {', '.join(GAIN_KEYS)} or the pair (k1/c1, k2/d1), not {gains!r}")
    return {"k1n": float(g[0]), "k2n": float(g[1])}


def config(scenario: str | RunConfig, *, set: Mapping[str, Any] | Sequence[str] | None = None,
           law: str | None = None, gains: Mapping[str, float] | tuple[float, float] | None = None,
           t_end: float | None = None, step: float | None = None, **options) -> RunConfig:
    """The validated :class:`cosim.config.RunConfig` of a run, built by the commands'
    :func:`cosim.config.config_from_options` from the same options as :func:`simulate` (a
    ``RunConfig`` is validated and returned, with ``t_end``/``step`` replaced if given).
    :class:`UsageError` with the command's message on bad input."""
    return _config(scenario, set=set, law=law, gains=gains, t_end=t_end, step=step, **options)


def _config(scenario, *, set=None, law=None, gains=None, t_end=None, step=None, _command: str = "simulate",
            _code: int = 2, **options) -> RunConfig:
    from cosim.config import RunConfig, config_from_options

    if isinstance(scenario, RunConfig):
        extra = [k for k, v in (("set", set), ("law", law), ("gains", gains)) if v is not None] + sorted(options)
        if extra:
            raise UsageError(f"a RunConfig carries its own {', '.join(extra)}: change the RunConfig instead",
                             command=_command, exit_code=_code)
        from dataclasses import replace

        cfg = replace(scenario, **{k: v for k, v in (("t_end", t_end), ("step", step)) if v is not None})
        try:
            return cfg.validate()
        except ValueError as e:
            raise UsageError(str(e), command=_command, exit_code=_code) from e
    if scenario not in scenarios():
        raise UsageError(f"argument scenario: invalid choice: {scenario!r} (choose from {', '.join(scenarios())})",
                         command=_command, exit_code=_code)
    unknown = sorted(frozenset(options) - frozenset(RUN_OPTIONS))
    if unknown:
        raise TypeError(f"unknown run options {unknown}; known: {', '.join(RUN_OPTIONS)} (gains: gains=...)")
    kw = {}
    try:
        kw["set"] = _set_items(set)
        kw.update(_gains(gains))
    except UsageError as e:
        raise UsageError(str(e), command=_command, exit_code=_code) from None
    for k, v in (("law", law), ("t_end", t_end), ("step", step), *options.items()):
        if v is not None:
            kw[k] = v
    try:
        return config_from_options(scenario, **kw)
    except ValueError as e:  # ParameterError is a ValueError
        raise UsageError(str(e), command=_command, exit_code=_code) from e


def _record_place(record, scenario: str, overwrite: bool, command: str, code: int):
    """(path or None, temporary folder or None) of ``record``; the command's output check."""
    from msgs_conv.outputs import OutputError, check_output_file

    if record is False:
        return None, None
    if record is None or record is True:
        tmp, path = temporary_recording(scenario)
        return path, tmp
    path = os.fspath(record)
    try:
        check_output_file(path, overwrite, "recording")
    except OutputError as e:
        raise UsageError(str(e), command=command, exit_code=code) from e
    return path, None


def _live_view(live):
    """``live=`` as the command's ``--live`` options: True (``--live``: ws://127.0.0.1:8765),
    ``"HOST:PORT"``, a dict of ``live``, ``pace``, ``rate``, ``start_paused`` or a
    ``cosim.liveview.LiveOptions``; the checked options (ValueError with the command's message).
    :class:`NotAvailableError` where this installation has no live view."""
    try:
        from cosim import liveview as LV
    except ImportError:
        raise NotAvailableError("live=: this installation has no live view (tether simulate --live)",
                                command="simulate") from None
    if isinstance(live, LV.LiveOptions):
        opts = live
    elif live is True:
        opts = LV.LiveOptions(live="127.0.0.1:8765")
    elif isinstance(live, str):
        opts = LV.LiveOptions(live=live)
    elif isinstance(live, Mapping):
        d = dict(live)
        d.setdefault("live", "127.0.0.1:8765" if "pace" not in d else None)
        opts = LV.LiveOptions(**d)
    else:
        raise ValueError(f"live= must be True, 'HOST:PORT', a dict of live/pace/rate/start_paused or "
                         f"LiveOptions, not {live!r}")
    return opts.check()


def simulate(scenario: str | RunConfig, *, set: Mapping[str, Any] | Sequence[str] | None = None, law: str | None = None,
             gains: Mapping[str, float] | tuple[float, float] | None = None, t_end: float | None = None,
             step: float | None = None, record: str | os.PathLike | bool | None = None, live: Any = None,
             record_every: int = 1, overwrite: bool = False, progress: bool = False, **options) -> Run:
    """Run the closed loop in this process: ``tether simulate SCENARIO`` (:func:`cosim.loop.simulate`).

    scenario
        a scenario name (:func:`scenarios`: ``backswing``, ``stationkeeping``, ``swing3d``,
        ``static_release``, ``dynamic_release``, ``deployment``, ...) or a
        :class:`cosim.config.RunConfig` (e.g. ``Optimisation.config``).
    set
        plant parameters over the scenario preset, ``{"D_T": 0, "M_P": 200}`` or
        ``["D_T=0", ...]`` (``--set``); every FMU parameter, SI units.
    law
        ``longitudinal`` (default; ``deployment`` for scenario deployment), ``lateral``,
        ``nonlinear``, ``passive``, ``deployment``.
    gains
        ``{"k1n": -0.275, "k2n": 101.08}`` (normalised as the paper: k1/c1, k2/d1), absolute
        ``{"k1": N/m, "k2": N s/m}``, ``k3`` [N/rad], ``k4`` [N s/rad], ``ks`` [N/rad^2]; or the
        pair ``(k1/c1, k2/d1)``. Default (0, 10), the paper's initial gains.
    t_end, step
        end time and communication step [s] (default: the scenario's horizon, 0.01 s).
    record
        None: a temporary recording (removed with the Run; :meth:`Run.save` keeps it);
        a path: the MCAP recording to write (refused if it exists unless ``overwrite``);
        False: no recording (fastest: criteria only).
    live
        the live view of the run (``tether simulate --live``: Foxglove over WebSocket): True
        (ws://127.0.0.1:8765), ``"HOST:PORT"`` (port 0: a free one), or a dict of ``live``,
        ``pace`` (X times real time), ``rate`` [Hz], ``start_paused``; where this installation
        has no live view, :class:`NotAvailableError`.
    record_every
        record the state topics every that many steps (``--record-every``).
    **options
        the other run options: ``tau``, ``f_min``, ``f_max``, ``release_rule``,
        ``release_time``, ``n``, ``beads_every``, ``fmu``, ``L_target``, ``v_pay``, ``a_stop``,
        ``deploy_params``.

    Returns a :class:`Run` (``.criteria``, ``.outputs``, ``.beads``, ``.mission``, ``.plot()``);
    a diverged run is returned with ``run.diverged`` True (``run.check()`` raises). Bad input
    raises :class:`UsageError`, a recording that cannot be written :class:`RunError`, with the
    command's messages and exit codes (``e.line``, ``e.exit_code``).

    >>> run = simulate("backswing", gains={"k1n": -0.275, "k2n": 101.08}, t_end=100)
    >>> run.criteria["J_L"], run.outputs["r_P"].iloc[-1]
    """
    from cosim import loop
    from fmu_tether.host import PlantError
    from fmu_tether.params import ParameterError
    from msgs_conv.writer import RecordingWriteError

    cmd = "simulate"
    cfg = _config(scenario, set=set, law=law, gains=gains, t_end=t_end, step=step, **options)
    if not (isinstance(record_every, int) and record_every >= 1):
        raise UsageError("--record-every must be >= 1", command=cmd)
    opts = None
    if live is not None and live is not False:
        try:
            opts = _live_view(live)
        except ValueError as e:
            raise UsageError(str(e), command=cmd) from e
    path, tmp = _record_place(record, cfg.scenario, overwrite, cmd, 2)
    server = None
    try:
        kw = {}
        if opts is not None and opts.active:  # as tether simulate --live: the server, the loop's observer
            from cosim.liveview import LiveView, start_server

            server = start_server(opts, prog="tether simulate")
            kw["observer"] = LiveView(server, opts.pace, opts.rate)
        res = loop.simulate(cfg, record=path, progress=progress, record_every=record_every,
                            overwrite=overwrite or tmp is not None, **kw)
    except RecordingWriteError as e:  # disk full, another run on the same path
        _drop(tmp)
        raise RunError(str(e), command=cmd) from e
    except (ValueError, ParameterError, PlantError, FileNotFoundError) as e:
        _drop(tmp)
        raise UsageError(str(e).splitlines()[0] if str(e) else type(e).__name__, command=cmd) from e
    except BaseException:
        _drop(tmp)
        raise
    finally:
        if server is not None:
            server.close()
    return Run(cfg, res, path, source=cmd, temporary=tmp)


def _drop(tmp):
    if tmp is not None:
        shutil.rmtree(tmp, ignore_errors=True)


def run_live(scenario: str | RunConfig, *, set: Mapping[str, Any] | Sequence[str] | None = None,
             law: str | None = None, gains: Mapping[str, float] | tuple[float, float] | None = None,
             t_end: float | None = None,
             step: float | None = None, record: str | os.PathLike | bool | None = None, overwrite: bool = False,
             timeout: float = 5.0, discovery_timeout: float = 30.0, domain: int | None = None,
             controller_log_level: str = "warn", progress: bool = False, **options) -> Run:
    """The live system: ``tether run SCENARIO`` (:func:`cosim.live.run_live`) -- the bridge and
    the controller as two ROS 2 processes over DDS (a free ``ROS_DOMAIN_ID`` unless ``domain``
    or ``$ROS_DOMAIN_ID``), lock-stepped, recording every topic.

    Run options as :func:`simulate`; ``record`` None: a temporary recording, a path, or False
    (no recording: then only the outcome). ``timeout`` [s]: the bridge's wait for each command;
    ``discovery_timeout`` [s]: the wait for the controller. Returns a :class:`Run` (the same
    data as simulate's; a live run equals the offline loop bit for bit); a run that diverged is
    returned (``run.diverged``); bad input raises :class:`UsageError` (exit code 1, as the
    command), a failed or interrupted run :class:`RunError` whose ``line`` is the command's last
    line and ``exit_code`` the bridge's."""
    from cosim.live import run_live as _run_live

    cmd, code = "run", 1
    cfg = _config(scenario, set=set, law=law, gains=gains, t_end=t_end, step=step, _command=cmd, _code=code,
                  **options)
    path, tmp = _record_place(record, cfg.scenario, overwrite, cmd, code)
    try:
        res = _run_live(cfg, path, timeout=timeout, discovery_timeout=discovery_timeout, progress=progress,
                        overwrite=overwrite or tmp is not None, controller_log_level=controller_log_level,
                        domain=domain)
    except ValueError as e:
        _drop(tmp)
        raise UsageError(str(e), command=cmd, exit_code=code) from e
    except BaseException:
        _drop(tmp)
        raise
    if res.rc not in (0, 3):
        _drop(tmp)
        raise RunError(res.message, command=cmd, exit_code=res.rc, line=res.summary_line(cfg.step))
    return Run(cfg, res, path, source=cmd, temporary=tmp)


def analyse(path: str | os.PathLike | Run, label: str | None = None) -> Report:
    """``tether analyse REC.mcap`` as data (:func:`analysis.report.load_run` +
    :func:`analysis.report.summarise`): a :class:`Report` with ``.summary`` (everything
    ``--json`` prints), ``.criteria``, ``.frequencies``, ``.mission``, ``.outputs``, ``.beads``,
    ``.plot()``; ``str(report)`` is the table. The command's warnings (a truncated recording)
    are issued as :class:`TetherWarning`; an unreadable recording raises :class:`UsageError`."""
    from analysis.report import AnalysisError, load_run

    if isinstance(path, Recorded):
        path = path._need()
    try:
        data = load_run(path, label)
    except AnalysisError as e:
        raise UsageError(str(e), command="analyse") from e
    for w in data.warnings:
        _warnings.warn(w, TetherWarning, stacklevel=2)
    return Report(path, data)


def entry(run_or_path: Run | str | os.PathLike | None = None, *, state: Sequence[float] | str | None = None,
          t_state: float = 0.0, incl: float | None = None, raan: float | None = None, u0: float | None = None,
          epoch: str | None = None, beta: float | None = None, atmosphere: str | None = None,
          f107: float | None = None, f107a: float | None = None, ap: float | None = None,
          density_scale: float | None = None, j2: bool | None = None, max_days: float | None = None) -> Entry:
    """The capsule's entry and landing after its release: ``tether entry REC.mcap`` (or
    ``--state``), :func:`analysis.entry.entry_case`.

    ``run_or_path``: a :class:`Run`/:class:`Report` or a recording with a release; or
    ``state`` = (x, y, z, vx, vy, vz) in the plant frame N [m, m/s] at plant time ``t_state`` [s].
    ``incl``, ``raan``, ``u0`` [deg] and ``epoch`` (ISO 8601 UTC) override the orbit placement;
    ``beta`` ballistic coefficient m/(C_D A) [kg/m^2] (default 100); ``atmosphere``
    ``msis-table`` | ``msis`` | ``exponential`` | ``none``; ``f107``, ``f107a``, ``ap``;
    ``density_scale``; ``j2``; those left None follow the recording plant's environment if it had
    one, else msis-table, 150, 150, 15, 1, J2 on; ``max_days`` longest flight [d] (default 30). Returns an
    :class:`Entry` (``.landing``, ``.interface``, ``.trajectory``, ``.plot()``); bad input raises
    :class:`UsageError` with the command's message."""
    from analysis import entry as E

    rec = run_or_path._need() if isinstance(run_or_path, Recorded) else run_or_path
    opts = {k: v for k, v in (("beta", beta), ("f107", f107), ("f107a", f107a), ("ap", ap),
                              ("max_days", max_days)) if v is not None}
    try:
        res = E.entry_case(rec, state=state, t_state=t_state, incl=incl, raan=raan, u0=u0, epoch=epoch,
                           atmosphere=atmosphere, density_scale=density_scale, j2=j2, **opts)
    except E.EntryError as e:
        raise UsageError(str(e), command="entry") from e
    for w in res.report.warnings:
        _warnings.warn(w, TetherWarning, stacklevel=2)
    return Entry(res, stem=(Path(rec).stem + "_entry") if rec is not None else "entry")


def _executor(workers, scheduler, warm, command, code, prefix_error=True):
    from optimisation.executor import make_executor

    try:
        return make_executor(workers=workers, scheduler=scheduler, **({"warm": warm} if warm else {}))
    except (RuntimeError, ValueError, OSError) as e:
        raise _error(e, command, code, prefix_error) from e


def _error(e, command, code, prefix_error=True, cls=None):
    """The command's error for exception ``e`` (``tether optimise`` prints no ``error:``)."""
    msg = str(e)
    cls = cls or (UsageError if code == 2 else RunError)
    line = f"tether {command}: error: {msg}" if prefix_error else f"tether {command}: {msg}"
    return cls(msg, command=command, exit_code=code, line=line.splitlines()[0] if line else line)


def optimise(scenario: str | RunConfig, *, set: Mapping[str, Any] | Sequence[str] | None = None,
             law: str | None = None, t_end: float | None = None, step: float | None = None,
             criterion: str = "J_L", start: tuple[float, float] | None = None,
             bounds: Sequence[float] | None = None, scale: tuple[float, float] | None = None, fd: str = "forward",
             fd_step: float | None = None, maxiter: int = 40, ftol: float = 1e-7, robust: bool = False,
             workers: int | None = None, scheduler: Any = None, output: str | os.PathLike | None = None,
             record: bool = True, progress: bool = False, target: str | float | None = None,
             aim_start: tuple[float, float] | None = None, **options) -> Optimisation | Aim:
    """SQP (SLSQP) optimisation of the longitudinal winch gains: ``tether optimise SCENARIO``
    (:func:`optimisation.optimise.make_problem` + :func:`optimisation.optimise.optimise`).

    ``criterion`` ``J_L`` (default) or ``J_E``; ``start`` (k1/c1, k2/d1) (default (0, 10));
    ``bounds`` (k1n_lo, k1n_hi, k2n_lo, k2n_hi) (default -0.5 10 0 1000); ``scale`` (S1, S2);
    ``fd`` ``forward`` | ``central``, ``fd_step``; ``maxiter``, ``ftol``; ``robust``: the worst
    case over 8 perturbed scenarios. ``workers``: local processes (None: all cores, 0: in this
    process) or ``scheduler``: a Dask scheduler address or ``distributed.Client``. ``output``: a
    folder for the command's files (gains.yaml, history.json and, with ``record``, the
    initial/optimised recordings and overlay.png); None writes nothing. ``progress``: print the
    per-iteration lines. Run options (``set``, ``t_end``, ``step``, ...) as :func:`simulate`.

    ``target="perigee=170"`` (or 170, km): aim the release instead (``--target``), ``aim_start``
    its start; returns an :class:`Aim`.

    Returns an :class:`Optimisation` (``.gains``, ``.ratio``, ``.history``, ``.config``).
    Errors raise :class:`UsageError`/:class:`RunError` with the command's lines and exit codes."""
    from optimisation import optimise as O
    from optimisation.executor import preflight
    from optimisation.results import write_outputs
    from msgs_conv.outputs import check_output_dir

    cmd = "optimise"
    if target is not None:
        return _aim(scenario, set=set, law=law, t_end=t_end, step=step, target=target, aim_start=aim_start,
                    maxiter=maxiter, workers=workers, scheduler=scheduler, output=output, progress=progress,
                    **options)
    try:
        base = _config(scenario, set=set, law=law, t_end=t_end, step=step, _command=cmd, **options)
        prob = O.make_problem(base, criterion=criterion, start=O.DEFAULT_START if start is None else start,
                              bounds=O.DEFAULT_BOUNDS if bounds is None else bounds,
                              scale=O.DEFAULT_SCALE if scale is None else scale,
                              fd_step=O.DEFAULT_FD_STEP if fd_step is None else fd_step, fd=fd, maxiter=maxiter,
                              ftol=ftol, robust=robust)
        if output is not None:
            check_output_dir(Path(output), "-o folder")
    except TetherError as e:
        raise _error(e, cmd, 2, False) from e.__cause__
    except ValueError as e:  # OutputError is a ValueError
        raise _error(e, cmd, 2, False) from e
    try:
        preflight(prob.base)
    except (ValueError, OSError, RuntimeError) as e:  # ParameterError, PlantError, missing FMU
        raise _error(e, cmd, 1, False) from e
    ex = _executor(workers, scheduler, [c.config(prob.base, *prob.start) for c in prob.cases[:1]], cmd, 1, False)
    try:
        result = O.optimise(prob, ex, progress=progress)
    except ValueError as e:
        raise _error(e, cmd, 2, False) from e
    except (RuntimeError, OSError) as e:  # a worker died, the cluster went away, an FMU error
        raise _error(f"evaluation failed: {type(e).__name__}: {e}", cmd, 1, False) from e
    finally:
        ex.close()
    files = write_outputs(Path(output), prob, result, record=record) if output is not None else {}
    return Optimisation(prob, result, files)


def _aim(scenario, *, target, aim_start, maxiter, workers, scheduler, output, progress, **run) -> Aim:
    import json

    from msgs_conv.outputs import check_output_dir
    from optimisation import aim as A

    cmd = "optimise"
    if not isinstance(target, str):
        target = f"perigee={target!r}"
    try:
        tgt = A.parse_target(target)
        base = _config(scenario, _command=cmd, **run)
        outdir = check_output_dir(Path(output), "-o folder") if output is not None else None
    except TetherError as e:
        raise _error(e, cmd, 2, False) from e.__cause__
    except (ValueError, RuntimeError, OSError) as e:
        raise _error(e, cmd, 2, False) from e
    ex = _executor(workers, scheduler, None, cmd, 2, False)

    def show(h):
        if progress:
            xs = ", ".join(f"{k} {h[k]:.6g}" for k in prob.NAMES)
            print(f"  {xs}: perigee {h['perigee_alt'] / 1e3:.3f} km, J_L {h['J_L']:.6g} J s, "
                  f"released at {h['t_release']:.6g} s", flush=True)

    try:
        prob = A.make_aim(base, tgt, ex, x0=aim_start, maxiter=maxiter, progress=show)
        res = prob.solve()
    except ValueError as e:
        raise _error(e, cmd, 2, False) from e
    finally:
        ex.close()
    files = []
    if outdir is not None:
        (outdir / "aim.json").write_text(json.dumps(res, indent=1))
        files.append(outdir / "aim.json")
    return Aim(res, files)


def montecarlo(scenario: str | RunConfig, runs: int = 64, *, set: Mapping[str, Any] | Sequence[str] | None = None,
               law: str | None = None,
               gains: Mapping[str, float] | tuple[float, float] | None = None,
               t_end: float | None = None, step: float | None = None, seed: int = 0,
               sigmas: Mapping[str, float] | None = None, beta: float = 100.0, atmosphere: str = "msis-table",
               max_days: float = 30.0, workers: int | None = None, scheduler: Any = None,
               output: str | os.PathLike | None = None, progress: bool = False, **options) -> MonteCarlo:
    """Monte Carlo dispersion of the whole mission (closed loop to the release + entry):
    ``tether montecarlo SCENARIO --runs N`` (:func:`optimisation.montecarlo.run_montecarlo`).

    ``runs`` dispersed missions (>= 2) after the nominal one; ``seed``; ``sigmas``: 1-sigma
    overrides ``{name: value}`` (``release_time`` [s], ``density_scale``, ``M_P`` [kg],
    ``theta_0`` [rad], ``v_eject`` [m/s], ``v_pay``, ``brake_F0`` [N]; 0 switches one off);
    ``beta`` [kg/m^2], ``atmosphere``, ``max_days`` of the entry; ``workers`` (None: all cores,
    0: in this process) or ``scheduler`` (Dask address or ``distributed.Client``); ``output``: a
    folder for runs.csv, montecarlo.json and the figures (None: nothing written); ``progress``: a
    bar. Run options as :func:`simulate`.

    Returns a :class:`MonteCarlo` (``.runs`` DataFrame, ``.summary``, ``.plot()``)."""
    from msgs_conv.outputs import check_output_dir
    from optimisation import montecarlo as MC

    cmd = "montecarlo"
    try:
        cfg = _config(scenario, set=set, law=law, gains=gains, t_end=t_end, step=step, _command=cmd, **options)
        sig = MC.sigmas_for(cfg, dict(sigmas or {}))
        if not (isinstance(runs, int) and runs >= 2):
            raise ValueError(f"--runs must be >= 2, not {runs}")
        entry_opts = {"beta": beta, "atmosphere": atmosphere, "max_days": max_days}
        if output is not None:
            check_output_dir(output, "-o folder")  # before any run (OutputError: a ValueError)
    except TetherError:
        raise
    except ValueError as e:
        raise _error(e, cmd, 2) from e
    ex = _executor(workers, scheduler, None, cmd, 2)
    bar = None
    if progress:
        import sys

        from tqdm import tqdm

        bar = tqdm(total=runs, unit="run", desc=f"montecarlo {cfg.scenario}", file=sys.stderr)
    try:
        doc = MC.run_montecarlo(cfg, runs, ex, sigmas=sig, seed=seed, entry=entry_opts,
                                progress=(lambda d, n: bar.update(d - bar.n)) if bar is not None else None)
    except ValueError as e:
        raise _error(e, cmd, 2) from e
    finally:
        if bar is not None:
            bar.close()
        ex.close()
    files = MC.write_outputs(doc, output) if output is not None else []
    return MonteCarlo(doc, files)


def animate(run_or_path: Run | str | os.PathLike, output: str | os.PathLike, *, fps: float = 20.0,
            every: int = 1, dpi: int = 100, size: tuple[float, float] = (10.0, 5.0),
            t_start: float | None = None, t_end: float | None = None, still: float | None = None,
            progress: bool = False) -> dict:
    """An animation (``output`` .mp4 or .gif) of a recorded run, or with ``still`` = T [s] the
    frame nearest T as a PNG: ``tether animate REC.mcap -o OUT`` (:mod:`analysis.animate`).
    ``fps``; ``every``: one frame per that many bead samples; ``dpi``; ``size`` (W, H) [in];
    ``t_start``/``t_end`` [s]. Returns the command's summary dict (``output``, ``frames`` or
    ``t``, ``width``, ``height``, ``bytes``); bad input raises :class:`UsageError`."""
    from analysis import animate as A

    cmd = "animate"
    rec = run_or_path._need() if isinstance(run_or_path, Recorded) else run_or_path
    w, h = (float(v) for v in size)
    if not (w > 0 and h > 0 and math.isfinite(w) and math.isfinite(h)):
        raise UsageError(f"size {size!r}: both sides must be > 0", command=cmd)
    why = A.picture_problem(dpi, fps, (w, h))
    if why is not None:
        raise UsageError(why, command=cmd)
    try:
        data = A.load(rec, t_start, t_end, every)
        if still is not None:
            return A.save_still(data, still, output, dpi=dpi, size=(w, h))
        return A.animate(data, output, fps=fps, dpi=dpi, size=(w, h), progress=progress)
    except A.AnimationError as e:
        raise UsageError(str(e), command=cmd) from e


__all__ = ["simulate", "run_live", "analyse", "entry", "optimise", "montecarlo", "animate", "config",
           "scenarios", "TetherWarning", "GAIN_KEYS", "RUN_OPTIONS"]
