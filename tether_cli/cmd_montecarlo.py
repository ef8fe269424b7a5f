"""``tether montecarlo SCENARIO --runs N [--workers W | --scheduler ADDR] [--seed S] -o DIR``:
Monte Carlo dispersion of the whole mission (closed loop + entry), argparse over
:mod:`optimisation.montecarlo`. Writes ``runs.csv``, ``montecarlo.json``,
``landing_dispersion.png`` (when the runs land) and ``perigee_dispersion.png`` into DIR.
"""
from __future__ import annotations

import argparse
import sys

from tether_cli.arguments import add_run_arguments, config_from_args
from tether_cli.outputs import check_output_dir
from cosim.exitcodes import EXIT_OK, EXIT_USAGE


def _epilog() -> str:
    from optimisation.montecarlo import DISPERSIONS

    rows = "\n".join(f"  {k:<14} {s:g} {u:<4} {d}" for k, (s, u, d) in DISPERSIONS.items())
    return ("dispersions (1-sigma defaults; --sigma NAME=VALUE overrides, 0 switches one off):\n" + rows +
            "\nEvery run: the closed loop up to the release (the controller's rule `time` at the nominal release "
            "instant + the timing error), then the entry to the ground (pymsis atmosphere, J2).\n"
            "example: tether montecarlo dynamic_release --runs 64 --workers 2 --law passive -o out/mc")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    p.epilog = _epilog()
    add_run_arguments(p)
    m = p.add_argument_group("Monte Carlo")
    m.add_argument("--runs", type=int, default=64, help="dispersed runs (default 64)")
    m.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    m.add_argument("--sigma", action="append", default=[], metavar="NAME=VALUE",
                   help="1-sigma of a dispersion (repeatable)")
    m.add_argument("--beta", type=float, default=None,
                   help="nominal ballistic coefficient [kg/m^2] (default: the scenario's, e.g. yes2 48, else 100)")
    m.add_argument("--aimed", metavar="AIM.json", default=None,
                   help="fly about an aimed point: the aim.json of tether optimise SCENARIO --target landing=LAT,LON "
                        "(its last pay-out length and release instant become the nominal)")
    m.add_argument("--atmosphere", default="msis-table", help="entry density model (default msis-table)")
    m.add_argument("--max-days", type=float, default=30.0, help="longest flight to propagate [d] (default 30)")
    x = m.add_mutually_exclusive_group()
    x.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores; 0 = in process)")
    x.add_argument("--scheduler", default=None, metavar="ADDR", help="Dask scheduler address, e.g. tcp://host:8786")
    m.add_argument("-o", "--output", required=True, metavar="DIR", help="output directory")
    m.add_argument("--no-progress", action="store_true", help="no progress bar")


def _sigmas(items: list[str]) -> dict:
    out = {}
    for it in items:
        if "=" not in it:
            raise ValueError(f"--sigma expects NAME=VALUE, got {it!r}")
        k, v = it.split("=", 1)
        try:
            out[k.strip()] = float(v)
        except ValueError:
            raise ValueError(f"--sigma {k}: {v!r} is not a number") from None
    return out


def _aimed(cfg, path):
    """``cfg`` flown at an aim.json's point: its last pay-out stage's end length ``L_end`` and its
    release instant ``t_release`` (rule time); ValueError naming the file."""
    import json
    from pathlib import Path

    from optimisation.aim import AimLanding

    try:
        doc = json.loads(Path(path).read_text())
        L_end, t_rel = float(doc["L_end"]), float(doc["t_release"])
    except OSError as e:
        raise ValueError(f"--aimed {path}: {e.strerror}") from None
    except (ValueError, KeyError, TypeError) as e:
        raise ValueError(f"--aimed {path}: not an aim.json of a landing target ({e})") from None
    return AimLanding(cfg, (0.0, 0.0), None).config(L_end, t_rel)


def run(args: argparse.Namespace) -> int:
    from optimisation import montecarlo as MC
    from optimisation.executor import make_executor

    try:
        cfg = config_from_args(args)
        if args.aimed:
            cfg = _aimed(cfg, args.aimed)
        sig = MC.sigmas_for(cfg, _sigmas(args.sigma))
        if args.runs < 2:
            raise ValueError(f"--runs must be >= 2, not {args.runs}")
        entry = {"atmosphere": args.atmosphere, "max_days": args.max_days}
        if args.beta is not None:
            entry["beta"] = args.beta
        from optimisation.mission import check_entry

        check_entry(entry)  # as tether entry refuses them: before any run
        check_output_dir(args.output, "-o folder")  # before any run (OutputError: a ValueError)
        ex = make_executor(workers=args.workers, scheduler=args.scheduler)
    except (ValueError, RuntimeError) as e:
        print(f"tether montecarlo: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=args.runs, unit="run", desc=f"montecarlo {cfg.scenario}", file=sys.stderr)
    try:
        doc = MC.run_montecarlo(cfg, args.runs, ex, sigmas=sig, seed=args.seed, entry=entry,
                                progress=(lambda d, n: bar.update(d - bar.n)) if bar is not None else None)
    except ValueError as e:
        print(f"tether montecarlo: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    finally:
        if bar is not None:
            bar.close()
        ex.close()
    paths = MC.write_outputs(doc, args.output)
    print(MC.format_summary(doc))
    for p in paths:
        print(f"wrote {p}")
    return EXIT_OK
