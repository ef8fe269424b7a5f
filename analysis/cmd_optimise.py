"""``tether optimise SCENARIO``: SQP (SLSQP) optimisation of the longitudinal winch gains.

Writes into the output directory:

* ``gains.yaml`` -- ROS 2 parameter file for the controller node ``tether_controller``
  (``tether-controller --ros-args --params-file DIR/gains.yaml``); the normalised gains are
  comments;
* ``history.json`` -- the problem, every iteration (gains, criterion, gradient) and the result;
* ``initial.mcap``, ``optimised.mcap`` -- recordings of the start and the optimised run
  (``tether simulate``'s format; nominal scenario);
* ``overlay.png`` -- the two runs on one figure (depth around the cut-off, W_T decay).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict
from pathlib import Path

from analysis import optimise as O
from analysis.options import RunConfig, add_run_arguments, config_from_args, segment_constants

EPILOG = f"""criteria (time integrals over [0, t_end], computed inside the FMU):
  J_L = {O.CRITERIA['J_L']}   (default)
  J_E = {O.CRITERIA['J_E']}
  W_T = 0.5*(EA_T/L_T)*dl_P^2 with dl_P the total tether stretch. J_E taken literally is dominated
  by the kinetic energy of the swing itself and is nearly flat in the gains (see DESIGN.md), so J_L
  is the default.
SLSQP works on x = (k1/c1 / S1, k2/d1 / S2) (--scale, default 0.5 100) and on J/J(start); gradients
by finite differences (--fd-step in x, default {O.DEFAULT_FD_STEP:g}), the perturbed runs in parallel.
A diverged candidate is penalised ({O.DIVERGED_F:g} x the start's criterion and more the earlier it
diverged), never fatal. --robust: minimise the worst case of J_i/J_i(start) over 8 perturbed
scenarios (theta_0 +-0.1 rad, strain_0 x0.5/x1.5, M_P +-20 %, step x2).
example: tether optimise backswing --workers 2 -o out/opt
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = EPILOG
    add_run_arguments(p)
    for a in p._actions:  # the gains are the design variables here: hide the single-value options
        if a.dest in ('k1', 'k2', 'k1n', 'k2n'):
            a.help = argparse.SUPPRESS
    o = p.add_argument_group("optimisation")
    o.add_argument("--criterion", choices=sorted(O.CRITERIA), default="J_L", help="criterion to minimise (default J_L)")
    o.add_argument("--start", nargs=2, type=float, metavar=("K1N", "K2N"), default=list(O.DEFAULT_START),
                   help="start gains k1/c1 k2/d1 (default 0 10, the paper's)")
    o.add_argument("--bounds", nargs=4, type=float, metavar=("K1N_LO", "K1N_HI", "K2N_LO", "K2N_HI"),
                   default=[*O.DEFAULT_BOUNDS[0], *O.DEFAULT_BOUNDS[1]],
                   help="box for k1/c1 and k2/d1 (default -0.5 10 0 1000, the paper's)")
    o.add_argument("--scale", nargs=2, type=float, metavar=("S1", "S2"), default=list(O.DEFAULT_SCALE),
                   help="design-variable scale: x = (k1/c1/S1, k2/d1/S2) (default 0.5 100)")
    o.add_argument("--fd", choices=("forward", "central"), default="forward",
                   help="finite-difference gradient (default forward: 2 runs per gradient; central: 4)")
    o.add_argument("--fd-step", type=float, default=O.DEFAULT_FD_STEP,
                   help=f"finite-difference step in the scaled variables (default {O.DEFAULT_FD_STEP:g})")
    o.add_argument("--maxiter", type=int, default=40, help="SLSQP iteration limit (default 40)")
    o.add_argument("--ftol", type=float, default=1e-7, help="SLSQP tolerance on the scaled criterion (default 1e-7)")
    o.add_argument("--robust", action="store_true",
                   help="minimise the worst case over perturbed scenarios (many more runs)")
    x = p.add_mutually_exclusive_group()
    x.add_argument("--workers", type=int, default=None,
                   help="local worker processes (default: all cores; 0 = in this process)")
    x.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the evaluations on a Dask cluster, e.g. tcp://10.0.0.5:8786")
    p.add_argument("-o", "--output", default=None, metavar="DIR",
                   help="output directory (default optimise_<scenario>)")
    p.add_argument("--no-record", action="store_true", help="skip initial/optimised recordings and the overlay")
    p.add_argument("-q", "--quiet", action="store_true", help="no per-iteration lines")


def _yaml_float(v: float) -> str:
    """A float YAML (and the ROS 2 parameter parser) reads back exactly, always as a double."""
    s = repr(float(v))
    if "inf" in s or "nan" in s:
        raise ValueError(f"cannot write a non-finite gain {v} to the parameter file")
    if "e" in s and "." not in s.split("e")[0]:
        m, e = s.split("e")
        s = f"{m}.0e{e}"
    elif "e" not in s and "." not in s:
        s += ".0"
    if "e" in s:  # YAML 1.1 floats need a signed exponent
        m, e = s.split("e")
        if not e.startswith(("+", "-")):
            s = f"{m}e+{e}"
    return s


def gains_yaml(cfg: RunConfig, result: O.OptimResult | None = None, node: str = "tether_controller") -> str:
    """ROS 2 parameter YAML for the controller node with ``cfg``'s law and gains."""
    c1, d1 = segment_constants(cfg.plant_values(), cfg.n)
    k1n, k2n = cfg.normalised_gains()
    lines = [f"# tether optimise {cfg.scenario}: gains for the ROS 2 winch controller",
             f"# usage: tether-controller --ros-args --params-file gains.yaml",
             f"# normalised gains: k1/c1 = {k1n!r}, k2/d1 = {k2n!r}",
             f"#   (c1 = EA_T/l0 = {c1!r} N/m, d1 = D_T/l0 = {d1!r} N s/m, n = {cfg.n})"]
    if result is not None:
        lines += [f"# criterion {result.criterion}{' (robust worst case)' if result.robust else ''}: "
                  f"start {result.J_start!r}, optimum {result.J_opt!r}, ratio {result.ratio!r}",
                  f"# step {cfg.step!r} s, t_end {cfg.horizon()!r} s; paper optimum (-0.275, 101.08)"]
    g = cfg.gains
    params = [("law", cfg.law), ("k1", _yaml_float(g["k1"])), ("k2", _yaml_float(g["k2"])),
              ("k3", _yaml_float(g.get("k3", 0.0))), ("k4", _yaml_float(g.get("k4", 0.0))),
              ("ks", _yaml_float(g.get("ks", 0.0))), ("l_ref", _yaml_float(cfg.reference_length())),
              ("tau", _yaml_float(cfg.tau)), ("f_min", _yaml_float(cfg.f_min)), ("f_max", _yaml_float(cfg.f_max))]
    lines += [f"{node}:", "  ros__parameters:"] + [f"    {k}: {v}" for k, v in params]
    return "\n".join(lines) + "\n"


def problem_from_args(args) -> O.Problem:
    for flag in ("k1", "k2", "k1n", "k2n"):
        if getattr(args, flag, None) is not None:
            raise ValueError(f"--{flag} is not used by optimise: give the start gains with --start K1N K2N")
    base = config_from_args(args)
    b = args.bounds
    prob = O.Problem(base=base, criterion=args.criterion, start=tuple(args.start), bounds=((b[0], b[1]), (b[2], b[3])),
                     scale=tuple(args.scale), fd_step=args.fd_step, fd=args.fd, maxiter=args.maxiter, ftol=args.ftol)
    if args.robust:
        prob.cases = O.robust_cases(base)
    if args.maxiter < 1:
        raise ValueError("--maxiter must be >= 1")
    return prob.check()


def write_outputs(outdir: Path, prob: O.Problem, result: O.OptimResult, record: bool = True,
                  log=print) -> dict:
    """gains.yaml, history.json and (``record``) the two recordings and the overlay."""
    outdir.mkdir(parents=True, exist_ok=True)
    cfg0 = prob.base.with_normalised_gains(*prob.start)
    cfg1 = prob.base.with_normalised_gains(result.k1n, result.k2n)
    paths = {"gains": outdir / "gains.yaml", "history": outdir / "history.json"}
    paths["gains"].write_text(gains_yaml(cfg1, result))
    info = {"problem": {"base": asdict(prob.base), "criterion": prob.criterion, "start": prob.start,
                        "bounds": prob.bounds, "scale": prob.scale, "fd": prob.fd, "fd_step": prob.fd_step,
                        "cases": [asdict(c) for c in prob.cases], "maxiter": prob.maxiter, "ftol": prob.ftol},
            "result": {k: v for k, v in result.to_json().items() if k != "history"},
            "history": result.history}
    if record:
        from analysis.closedloop import simulate

        runs = {}
        for name, cfg in (("initial", cfg0), ("optimised", cfg1)):
            path = outdir / f"{name}.mcap"
            t0 = time.perf_counter()
            r = simulate(cfg, record=str(path), progress=True)
            runs[name] = {"path": str(path), "J_E": r.J_E, "J_L": r.J_L, "diverged": r.diverged,
                          "wall": time.perf_counter() - t0}
            paths[name] = path
        info["recordings"] = runs
        try:
            from analysis.plots import plot_overlay

            paths["overlay"] = outdir / "overlay.png"
            plot_overlay(str(paths["initial"]), str(paths["optimised"]), str(paths["overlay"]),
                         labels=(f"initial ({prob.start[0]:g}, {prob.start[1]:g})",
                                 f"optimised ({result.k1n:.4g}, {result.k2n:.4g})"))
        except Exception as e:  # noqa: BLE001 - a figure must not lose the optimisation result
            log(f"tether optimise: overlay figure failed: {e}")
            paths.pop("overlay", None)
    paths["history"].write_text(json.dumps(_finite(info), indent=1, default=_json_default, allow_nan=False))
    return {k: str(v) for k, v in paths.items()}


def _finite(o):
    """Non-finite floats -> None (strict JSON), recursively."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    return o


def _json_default(o):
    if isinstance(o, float) and not math.isfinite(o):
        return None
    try:
        import numpy as np

        if isinstance(o, np.generic):
            return o.item()
    except ImportError:  # pragma: no cover
        pass
    return str(o)


def run(args) -> int:
    from analysis.executor import make_executor, preflight

    try:
        prob = problem_from_args(args)
    except ValueError as e:
        print(f"tether optimise: {e}", file=sys.stderr)
        return 2
    outdir = Path(args.output or f"optimise_{args.scenario}")
    if outdir.exists() and not outdir.is_dir():
        print(f"tether optimise: {outdir} exists and is not a directory", file=sys.stderr)
        return 2
    try:
        preflight(prob.base)
    except (ValueError, OSError, RuntimeError) as e:  # ParameterError, PlantError, missing FMU
        print(f"tether optimise: {e}", file=sys.stderr)
        return 1
    try:
        ex = make_executor(workers=args.workers, scheduler=args.scheduler,
                           warm=[c.config(prob.base, *prob.start) for c in prob.cases[:1]])
    except (RuntimeError, ValueError, OSError) as e:
        print(f"tether optimise: {e}", file=sys.stderr)
        return 1
    print(f"tether optimise {args.scenario}: criterion {prob.criterion}, start {prob.start}, "
          f"{len(prob.cases)} scenario(s), t_end {prob.base.horizon():g} s, step {prob.base.step:g} s, "
          f"on {ex.describe()}", flush=True)
    try:
        result = O.optimise(prob, ex, progress=not args.quiet)
    except ValueError as e:
        print(f"tether optimise: {e}", file=sys.stderr)
        return 2
    except (RuntimeError, OSError) as e:  # a worker died, the cluster went away, an FMU error
        print(f"tether optimise: evaluation failed: {type(e).__name__}: {e}", file=sys.stderr)
        return 1
    finally:
        ex.close()
    print(result.summary())
    paths = write_outputs(outdir, prob, result, record=not args.no_record)
    hist = json.loads(Path(paths["history"]).read_text())
    if "recordings" in hist:
        r0, r1 = hist["recordings"]["initial"], hist["recordings"]["optimised"]
        c = prob.criterion
        if r0[c] is not None and r1[c] is not None:
            print(f"recorded runs: {c} initial {r0[c]:.10g}, optimised {r1[c]:.10g}, "
                  f"ratio optimised/initial = {r1[c] / r0[c]:.6f}")
    for k, v in paths.items():
        print(f"  {k:9s} {v}")
    return 0
