"""``tether optimise SCENARIO``: SQP (SLSQP) optimisation of the longitudinal winch gains
(argparse over :mod:`optimisation.optimise` and :mod:`optimisation.results`).

Writes into the output directory: ``gains.yaml`` (ROS 2 parameter file for
``tether_controller``), ``history.json``, ``initial.mcap``/``optimised.mcap`` (recordings of the
start and the optimised run) and ``overlay.png``.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tether_cli.arguments import add_run_arguments, config_from_args
from optimisation import optimise as optim
from optimisation.executor import make_executor, preflight
from optimisation.results import write_outputs
from tether_cli.outputs import OutputError, check_output_dir
from cosim.exitcodes import EXIT_ERROR, EXIT_MISSED, EXIT_OK, EXIT_USAGE

EPILOG = f"""criteria (time integrals over [0, t_end], computed inside the FMU):
  J_L = {optim.CRITERIA['J_L']}   (default)
  J_E = {optim.CRITERIA['J_E']}
  W_T = 0.5*(EA_T/L_T)*dl_P^2 with dl_P the total tether stretch. J_E taken literally is dominated
  by the kinetic energy of the swing itself and is nearly flat in the gains (docs/optimisation.md), so J_L
  is the default.
SLSQP works on x = (k1/c1 / S1, k2/d1 / S2) (--scale, default 0.5 100) and on J/J(start); gradients
by finite differences (--fd-step in x, default {optim.DEFAULT_FD_STEP:g}), the perturbed runs in parallel.
A diverged candidate is penalised ({optim.DIVERGED_F:g} x the start's criterion and more the earlier it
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
    o.add_argument("--criterion", choices=sorted(optim.CRITERIA), default="J_L", help="criterion to minimise (default J_L)")
    o.add_argument("--start", nargs=2, type=float, metavar=("K1N", "K2N"), default=list(optim.DEFAULT_START),
                   help="start gains k1/c1 k2/d1 (default 0 10, the paper's)")
    o.add_argument("--bounds", nargs=4, type=float, metavar=("K1N_LO", "K1N_HI", "K2N_LO", "K2N_HI"),
                   default=[*optim.DEFAULT_BOUNDS[0], *optim.DEFAULT_BOUNDS[1]],
                   help="box for k1/c1 and k2/d1 (default -0.5 10 0 1000, the paper's)")
    o.add_argument("--scale", nargs=2, type=float, metavar=("S1", "S2"), default=list(optim.DEFAULT_SCALE),
                   help="design-variable scale: x = (k1/c1/S1, k2/d1/S2) (default 0.5 100)")
    o.add_argument("--fd", choices=("forward", "central"), default="forward",
                   help="finite-difference gradient (default forward: 2 runs per gradient; central: 4)")
    o.add_argument("--fd-step", type=float, default=optim.DEFAULT_FD_STEP,
                   help=f"finite-difference step in the scaled variables (default {optim.DEFAULT_FD_STEP:g})")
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
    a = p.add_argument_group("aiming the release (optimisation.aim)")
    a.add_argument("--target", metavar="perigee=ALT_KM|landing=LAT,LON", default=None,
                   help="instead of the gains alone: tune the release swing theta_0 and k2/d1 (law deployment: "
                        "the pay-out rate v_pay and stop deceleration a_stop) so that the "
                        "perigee after the release hits ALT_KM, J_L kept low (SLSQP, J_L objective, "
                        "perigee equality constraint); e.g. tether optimise dynamic_release --target perigee=170; "
                        "landing=LAT,LON [deg]: tune the last pay-out stage's end length and the release instant "
                        "so that the capsule lands there (entry propagation), e.g. tether optimise yes2 "
                        "--target landing=48.0,66.0")
    a.add_argument("--aim-start", nargs=2, type=float, metavar=("X1", "X2"), default=None,
                   help="start of the aiming: THETA_0 K2N (default: the scenario's theta_0 and k2/d1 = 101.08); "
                        "law deployment: V_PAY A_STOP (default: the law's)")
    p.add_argument("-q", "--quiet", action="store_true", help="no per-iteration lines")


def problem_from_args(args) -> optim.Problem:
    for flag in ("k1", "k2", "k1n", "k2n"):
        if getattr(args, flag, None) is not None:
            raise ValueError(f"--{flag} is not used by optimise: give the start gains with --start K1N K2N")
    return optim.make_problem(config_from_args(args), criterion=args.criterion, start=args.start,
                              bounds=args.bounds, scale=args.scale, fd_step=args.fd_step, fd=args.fd,
                              maxiter=args.maxiter, ftol=args.ftol, robust=args.robust)


def run_aim_landing(args) -> int:
    from optimisation import aim as A

    try:
        target = A.parse_landing(args.target)
        base = config_from_args(args)
        outdir = check_output_dir(Path(args.output or f"optimise_{args.scenario}"), "-o folder")
        ex = make_executor(workers=args.workers, scheduler=args.scheduler)
    except (ValueError, RuntimeError, OSError) as e:
        print(f"tether optimise: {e}", file=sys.stderr)
        return EXIT_USAGE

    def show(h):
        if not args.quiet:
            la = h["landing"] or {}
            print(f"  L_end {h['L_end']:.6g} m, t_release {h['t_release']:.6g} s: landed "
                  f"{la.get('lat', float('nan')):.4f}, {la.get('lon', float('nan')):.4f}, miss {h['miss'] / 1e3:.2f} km, "
                  f"perigee {h['perigee_alt'] / 1e3:.2f} km", flush=True)

    return _solve_aim(lambda: A.AimLanding(base, target, ex, maxiter=args.maxiter, progress=show),
                      f"tether optimise {args.scenario} --target landing={target[0]:g},{target[1]:g}",
                      A.format_landing, ex, outdir)


def _solve_aim(make, title: str, report, ex, outdir: Path) -> int:
    """The aim runners' common tail: make the problem (its ValueError is a usage error), solve it
    on ``ex`` (closed in any case), print ``report(res)`` and write ``aim.json``."""
    try:
        prob = make()
        print(f"{title} on {ex.describe()}", flush=True)
        res = prob.solve()
    except ValueError as e:
        print(f"tether optimise: {e}", file=sys.stderr)
        return EXIT_USAGE
    finally:
        ex.close()
    print(report(res))
    (outdir / "aim.json").write_text(json.dumps(res, indent=1))
    print(f"  aim.json  {outdir / 'aim.json'}")
    return EXIT_OK if res["hit"] else EXIT_MISSED


def run_aim(args) -> int:
    from optimisation import aim as A

    if str(args.target).strip().startswith("landing"):
        return run_aim_landing(args)
    try:
        target = A.parse_target(args.target)
        base = config_from_args(args)
        outdir = check_output_dir(Path(args.output or f"optimise_{args.scenario}"), "-o folder")
        ex = make_executor(workers=args.workers, scheduler=args.scheduler)
    except (ValueError, RuntimeError, OSError) as e:  # OutputError is a ValueError
        print(f"tether optimise: {e}", file=sys.stderr)
        return EXIT_USAGE

    def show(h):
        if not args.quiet:
            xs = ", ".join(f"{k} {h[k]:.6g}" for k in prob.NAMES)
            print(f"  {xs}: perigee {h['perigee_alt'] / 1e3:.3f} km, J_L {h['J_L']:.6g} J s, "
                  f"released at {h['t_release']:.6g} s", flush=True)

    prob = None

    def make():
        nonlocal prob
        prob = A.make_aim(base, target, ex, x0=args.aim_start, maxiter=args.maxiter, progress=show)
        return prob

    return _solve_aim(make, f"tether optimise {args.scenario} --target perigee={target / 1e3:g} km",
                      A.format_result, ex, outdir)


def run(args) -> int:
    if getattr(args, "target", None):
        return run_aim(args)
    try:
        prob = problem_from_args(args)
    except ValueError as e:
        print(f"tether optimise: {e}", file=sys.stderr)
        return EXIT_USAGE
    outdir = Path(args.output or f"optimise_{args.scenario}")
    try:
        check_output_dir(outdir, "-o folder")
    except OutputError as e:
        print(f"tether optimise: {e}", file=sys.stderr)
        return EXIT_USAGE
    try:
        preflight(prob.base)
    except (ValueError, OSError, RuntimeError) as e:  # ParameterError, PlantError, missing FMU
        print(f"tether optimise: {e}", file=sys.stderr)
        return EXIT_ERROR
    try:
        ex = make_executor(workers=args.workers, scheduler=args.scheduler,
                           warm=[c.config(prob.base, *prob.start) for c in prob.cases[:1]])
    except (RuntimeError, ValueError, OSError) as e:
        print(f"tether optimise: {e}", file=sys.stderr)
        return EXIT_ERROR
    print(f"tether optimise {args.scenario}: criterion {prob.criterion}, start {prob.start}, "
          f"{len(prob.cases)} scenario(s), t_end {prob.base.horizon():g} s, step {prob.base.step:g} s, "
          f"on {ex.describe()}", flush=True)
    try:
        result = optim.optimise(prob, ex, progress=not args.quiet)
    except ValueError as e:
        print(f"tether optimise: {e}", file=sys.stderr)
        return EXIT_USAGE
    except (RuntimeError, OSError) as e:  # a worker died, the cluster went away, an FMU error
        print(f"tether optimise: evaluation failed: {type(e).__name__}: {e}", file=sys.stderr)
        return EXIT_ERROR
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
    return EXIT_OK
