"""``tether entry REC.mcap | --state x,y,z,vx,vy,vz [options]``: fly the released capsule to the
ground and print the entry interface and the landing point (library: :func:`analysis.entry.entry_case`).

From a recording, the release state is the first sample of ``/tether/plant/outputs`` with
``released`` true (outputs ``x_P`` ... ``vz_P`` in N) and the orbit placement comes from the
recording's parameters (``incl_orbit``, ``raan_orbit``, ``u0_orbit``, ``epoch``; options
override them). Bad input is a one-line error and exit code 2.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from tether_cli.outputs import OutputError, check_output_dir
from cosim.exitcodes import EXIT_OK, EXIT_USAGE


def add_arguments(p: argparse.ArgumentParser) -> None:
    from analysis import entry as E

    p.add_argument("recording", nargs="?", metavar="REC.mcap", help="recording of a run with a release")
    p.add_argument("--state", metavar="x,y,z,vx,vy,vz",
                   help="the capsule's state in the plant frame N [m, m/s] instead of a recording")
    p.add_argument("--t-state", type=float, default=0.0, metavar="S",
                   help="plant time of --state [s after the epoch] (default 0)")
    p.add_argument("--incl", type=float, metavar="DEG", help="orbit inclination [deg] (default 51.6)")
    p.add_argument("--raan", type=float, metavar="DEG", help="right ascension of the ascending node [deg] (default 0)")
    p.add_argument("--u0", type=float, metavar="DEG",
                   help="argument of latitude of the station at t = 0 [deg] (default 0)")
    p.add_argument("--epoch", metavar="ISO", help=f"UTC of plant time 0 (default {E.DEFAULT_EPOCH})")
    p.add_argument("--beta", type=float, default=E.DEFAULT_BETA, metavar="KG_M2",
                   help=f"ballistic coefficient m/(C_D A) [kg/m^2] (default {E.DEFAULT_BETA:g})")
    p.add_argument("--atmosphere", choices=E.ATMOSPHERES, default=None,
                   help="density model (default: the recording plant's atmosphere if it had one, else "
                   "msis-table: NRLMSIS 2.1 tabulated along the orbit)")
    p.add_argument("--f107", type=float, default=None, help=f"F10.7 [sfu] (default: the plant's, else {E.DEFAULT_F107:g})")
    p.add_argument("--f107a", type=float, default=None,
                   help=f"81-day F10.7 [sfu] (default: the plant's, else {E.DEFAULT_F107A:g})")
    p.add_argument("--ap", type=float, default=None, help=f"geomagnetic Ap (default: the plant's, else {E.DEFAULT_AP:g})")
    p.add_argument("--density-scale", type=float, default=None, help="factor on the density (default: the plant's, else 1)")
    p.add_argument("--no-j2", action="store_true",
                   help="point-mass gravity only (default: J2, or the plant's gravity if it had an environment)")
    p.add_argument("--max-days", type=float, default=E.DEFAULT_MAX_DAYS,
                   help="longest flight to propagate [d] (default %(default)g); beyond: a lifetime estimate")
    p.add_argument("--plots", metavar="DIR", help="write the ground track and the altitude profile (PNG) into DIR")
    p.add_argument("--json", action="store_true", help="print the report as JSON")


def _err(msg: str) -> int:
    print(f"tether entry: error: {msg}", file=sys.stderr)
    return EXIT_USAGE


def run(args: argparse.Namespace) -> int:
    from analysis import entry as E

    if (args.recording is None) == (args.state is None):  # before the --plots folder is made
        return _err("give either a recording REC.mcap or --state x,y,z,vx,vy,vz")
    if args.plots:
        try:
            check_output_dir(args.plots, "--plots folder")
        except OutputError as e:
            return _err(str(e))
    try:
        res = E.entry_case(args.recording, state=args.state, t_state=args.t_state, incl=args.incl,
                           raan=args.raan, u0=args.u0, epoch=args.epoch, beta=args.beta,
                           atmosphere=args.atmosphere, f107=args.f107, f107a=args.f107a, ap=args.ap,
                           density_scale=args.density_scale, j2=False if args.no_j2 else None,
                           max_days=args.max_days)
    except E.EntryError as e:
        return _err(str(e))
    figures = []
    if args.plots:
        stem = Path(args.recording).stem + "_entry" if args.recording else "entry"
        figures = [str(p) for p in E.plot_entry(res, args.plots, stem)]
    for w in res.report.warnings:
        print(f"tether entry: warning: {w}", file=sys.stderr)
    try:
        if args.json:
            doc = res.report.to_dict()
            doc["figures"] = figures
            print(json.dumps(doc, indent=2, allow_nan=False))
        else:
            print(E.format_report(res.report))
            for f in figures:
                print(f"figure: {f}")
        sys.stdout.flush()
    except BrokenPipeError:
        sys.stderr.close()
    return EXIT_OK


def main(argv=None) -> int:
    """Run as ``tether entry`` (until the lead wires ``tether entry``)."""
    p = argparse.ArgumentParser(prog="tether entry", description=__doc__.splitlines()[0])
    add_arguments(p)
    return run(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
