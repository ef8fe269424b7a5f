"""``tether entry REC.mcap | --state x,y,z,vx,vy,vz [options]``: fly the released capsule to the
ground and print the entry interface and the landing point (library: :mod:`analysis.entry`).

From a recording, the release state is the first sample of ``/tether/plant/outputs`` with
``released`` true (outputs ``x_P`` ... ``vz_P`` in N) and the orbit placement comes from the
recording's parameters (``incl_orbit``, ``raan_orbit``, ``u0_orbit``, ``epoch``; options
override them). Bad input is a one-line error and exit code 2.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from tether_cli.outputs import OutputError, check_output_dir
from cosim.exitcodes import EXIT_OK, EXIT_USAGE

OUTPUTS_TOPIC = "/tether/plant/outputs"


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


def _read_recording(path: str):
    """(outputs dict, params dict) of a recording, via the project's reader."""
    from msgs_conv.reader import RecordingError, read_recording
    from analysis.entry import EntryError

    p = Path(path)
    if not p.is_file():
        raise EntryError(f"{p}: no such file")
    try:
        rec = read_recording(p)
        outputs = rec.series(OUTPUTS_TOPIC)
    except (RecordingError, KeyError, OSError, ValueError, EOFError) as e:
        raise EntryError(f"{p}: {str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
    md = dict(rec.metadata or {})
    params = {}
    try:
        params.update(json.loads(md.get("plant_params", "{}")))
    except (TypeError, ValueError):
        pass
    for k in ("incl_orbit", "raan_orbit", "u0_orbit", "epoch"):
        if k in md:
            params.setdefault(k, md[k])
    return outputs, params


def _parse_state(text: str):
    from analysis.entry import EntryError

    try:
        vals = [float(v) for v in text.replace(" ", "").split(",")]
    except ValueError:
        raise EntryError(f"--state {text!r}: six comma-separated numbers x,y,z,vx,vy,vz [m, m/s]") from None
    if len(vals) != 6 or not all(math.isfinite(v) for v in vals):
        raise EntryError(f"--state {text!r}: six finite comma-separated numbers x,y,z,vx,vy,vz [m, m/s]")
    return vals[:3], vals[3:]


def run(args: argparse.Namespace) -> int:
    from analysis import entry as E

    if (args.recording is None) == (args.state is None):
        return _err("give either a recording REC.mcap or --state x,y,z,vx,vy,vz")
    if args.plots:
        try:
            check_output_dir(args.plots, "--plots folder")
        except OutputError as e:
            return _err(str(e))
    warns: list[str] = []
    try:
        place = {"incl": E.DEFAULT_INCL, "raan": E.DEFAULT_RAAN, "u0": E.DEFAULT_U0, "epoch": E.DEFAULT_EPOCH}
        if args.recording:
            outputs, params = _read_recording(args.recording)
            case = E.release_from_outputs(outputs, params)
            r, v, t_rel, t_state = case.r_N, case.v_N, case.t_release, case.t_state
            place.update(incl=case.incl, raan=case.raan, u0=case.u0, epoch=case.epoch)
            if case.defaults_used:
                warns.append(f"the recording lacks {', '.join(case.defaults_used)}: using the defaults")
        else:
            r, v = _parse_state(args.state)
            t_rel = t_state = args.t_state
        for name in ("incl", "raan", "u0"):
            if getattr(args, name) is not None:
                place[name] = math.radians(getattr(args, name))
        if args.epoch is not None:
            place["epoch"] = args.epoch
        env = {"atmosphere": "msis-table", "f107": E.DEFAULT_F107, "f107a": E.DEFAULT_F107A, "ap": E.DEFAULT_AP,
               "density_scale": 1.0, "j2": True}
        if args.recording:  # the tethered phase's environment (explicit options win)
            env.update(E.plant_environment(params))
        for key in ("atmosphere", "f107", "f107a", "ap", "density_scale"):
            if getattr(args, key) is not None:
                env[key] = getattr(args, key)
        if args.no_j2:
            env["j2"] = False
        res = E.entry_from_state(r, v, t_release=t_rel, t_state=t_state, incl=place["incl"], raan=place["raan"],
                                 u0=place["u0"], epoch=place["epoch"], beta=args.beta, atmosphere=env["atmosphere"],
                                 f107=env["f107"], f107a=env["f107a"], ap=env["ap"],
                                 density_scale=env["density_scale"], j2=env["j2"], max_days=args.max_days,
                                 warnings=warns)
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
