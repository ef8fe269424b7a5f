"""``tether build-fmu``: build TetherPlant.fmu (FMI 2.0 co-simulation)."""
from __future__ import annotations

import argparse
import sys

from fmu_tether.build import build_fmu, fmu_guid
from fmu_tether.params import ParameterError
from cosim.exitcodes import EXIT_ERROR, EXIT_OK, EXIT_USAGE


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--n", type=int, default=20,
                   help="number of tether beads, fixed per build (default 20; the station-keeping "
                        "validation case uses 50)")
    p.add_argument("-o", "--output", default=".", metavar="DIR",
                   help="directory to write TetherPlant.fmu into (default: current directory)")
    p.add_argument("--validate", action="store_true", help="also run fmpy's model-description validation")
    p.add_argument("--compile", action="store_true",
                   help="also compile the FMU's numba kernels into the user cache, so that the first "
                        "simulation in every process starts at once (about a minute of CPU, once per build)")
    p.epilog = ("Run it with fmpy, e.g.: fmpy simulate TetherPlant.fmu --start-values scenario "
                "stationkeeping --stop-time 16633 --output-interval 1")


def run(args: argparse.Namespace) -> int:
    try:
        path = build_fmu(args.n, args.output)
    except ParameterError as exc:
        print(f"tether build-fmu: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        print(f"tether build-fmu: cannot write to {args.output}: {exc}", file=sys.stderr)
        return EXIT_ERROR
    print(f"wrote {path} (n = {args.n}, GUID {fmu_guid(args.n)})")
    if args.compile:
        from fmu_tether.warm import warm_fmu

        print(f"compiled its kernels into the user cache in {warm_fmu(args.n, path):.1f} s")
    if args.validate:
        from fmpy.validation import validate_fmu  # only with --validate: loads the XML schema machinery

        problems = validate_fmu(str(path))
        for problem in problems:
            print(f"  problem: {problem}", file=sys.stderr)
        if problems:
            return EXIT_ERROR
        print("fmpy validate: no problems found")
    return EXIT_OK
