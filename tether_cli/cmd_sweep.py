"""``tether sweep SCENARIO --k1n A:B:N --k2n A:B:N``: the criterion over a grid of gains
(argparse over :mod:`optimisation.sweep`).

Every grid point is a closed-loop run (through the same executor as the optimiser: local
processes or a Dask cluster). Writes, per scenario, ``sweep_<scenario>.csv``,
``sweep_<scenario>.json`` and ``sweep_<scenario>.png`` (a heat-map of the criterion).
"""
from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import numpy as np

from tether_cli.arguments import add_run_arguments, config_from_args
from fmu_tether import params as P
from optimisation import optimise as optim
from optimisation.executor import make_executor, preflight
from optimisation.sweep import best_cell, check_grid, parse_axis, plot_heatmap, sweep_with_progress, write_grid
from tether_cli.outputs import OutputError, check_output_dir
from cosim.exitcodes import EXIT_ERROR, EXIT_OK, EXIT_USAGE


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = (f"criteria: J_L = {optim.CRITERIA['J_L']}\n          J_E = {optim.CRITERIA['J_E']}\n"
                "example: tether sweep backswing --k1n -0.5:0.5:5 --k2n 0:400:9 --workers 2 -o out/sweep")
    add_run_arguments(p)
    for a in p._actions:  # the gains are the design variables here: hide the single-value options
        if a.dest in ('k1', 'k2'):
            a.help = argparse.SUPPRESS
    # --k1n/--k2n are grids here: replace the single-value options of add_run_arguments
    p.conflict_handler = "resolve"
    # let a grid that starts with a minus sign (--k1n -0.5:0:3) be a value, as a negative number is
    p._negative_number_matcher = re.compile(r"^-\.?\d[\d.:,eE+-]*(log)?$")
    s = p.add_argument_group("sweep")
    s.add_argument("--k1n", dest="grid_k1n", required=True, metavar="A:B:N", help="grid of k1/c1")
    s.add_argument("--k2n", dest="grid_k2n", required=True, metavar="A:B:N", help="grid of k2/d1")
    s.add_argument("--scenarios", nargs="+", default=[], choices=sorted(P.SCENARIOS), metavar="SCENARIO",
                   help="further scenarios to sweep with the same options (one grid and figure each)")
    s.add_argument("--criterion", choices=sorted(optim.CRITERIA), default="J_L", help="criterion of the heat-map (default J_L)")
    s.add_argument("--mark", nargs=2, type=float, metavar=("K1N", "K2N"), action="append", default=[],
                   help="mark a point on the heat-map (repeatable), e.g. the optimiser's result")
    x = p.add_mutually_exclusive_group()
    x.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores; 0 = here)")
    x.add_argument("--scheduler", default=None, metavar="ADDRESS", help="a Dask scheduler, e.g. tcp://host:8786")
    p.add_argument("-o", "--output", default=None, metavar="DIR", help="output directory (default sweep_<scenario>)")


def run(args) -> int:
    try:
        if args.k1 is not None or args.k2 is not None:
            raise ValueError("the sweep varies the gains: give grids with --k1n A:B:N --k2n A:B:N, not --k1/--k2")
        k1n = parse_axis(args.grid_k1n, "k1n")
        k2n = parse_axis(args.grid_k2n, "k2n")
        names = [args.scenario] + [s for s in args.scenarios if s != args.scenario]
        configs = {}
        for name in names:
            a = argparse.Namespace(**vars(args))
            a.scenario = name
            a.n = args.n
            a.k1 = a.k2 = None
            a.k1n = a.k2n = None
            configs[name] = config_from_args(a)
            if configs[name].law != "longitudinal":
                raise ValueError("the sweep varies the longitudinal law's k1, k2: use --law longitudinal")
        check_grid(configs, k1n, k2n)  # out-of-range gains before the first run, not mid-sweep
    except ValueError as e:
        print(f"tether sweep: {e}", file=sys.stderr)
        return EXIT_USAGE
    outdir = Path(args.output or f"sweep_{args.scenario}")
    try:
        check_output_dir(outdir, "-o folder")
    except OutputError as e:
        print(f"tether sweep: {e}", file=sys.stderr)
        return EXIT_USAGE
    n_runs = len(configs) * k1n.size * k2n.size
    try:
        for cfg in configs.values():
            preflight(cfg)
    except (ValueError, OSError, RuntimeError) as e:  # ParameterError, PlantError, missing FMU
        print(f"tether sweep: {e}", file=sys.stderr)
        return EXIT_ERROR
    try:
        ex = make_executor(workers=args.workers, scheduler=args.scheduler, warm=list(configs.values()))
    except (RuntimeError, ValueError, OSError) as e:
        print(f"tether sweep: {e}", file=sys.stderr)
        return EXIT_ERROR
    print(f"tether sweep: {n_runs} closed-loop runs on {ex.describe()}", flush=True)
    try:
        grids = sweep_with_progress(configs, k1n, k2n, ex)
    except (RuntimeError, OSError) as e:  # a worker died, the cluster went away, an FMU error
        print(f"tether sweep: evaluation failed: {type(e).__name__}: {e}", file=sys.stderr)
        return EXIT_ERROR
    finally:
        ex.close()
    for name, g in grids.items():
        stem = outdir / f"sweep_{name}"
        files = write_grid(g, args.criterion, stem)
        png = stem.with_suffix(".png")
        plot_heatmap(g, args.criterion, png, marks=args.mark)
        b = best_cell(g, args.criterion)
        nd = int(np.asarray(g["diverged"]).sum())
        best = (f"best cell k1/c1 = {b['k1n']:.4g}, k2/d1 = {b['k2n']:.4g}: {args.criterion} = {b[args.criterion]:.8g}"
                if b else "every cell diverged")
        print(f"{name}: {best}; {nd} diverged of {k1n.size * k2n.size}")
        for f in [*files, png]:
            print(f"  {f}")
    return EXIT_OK
