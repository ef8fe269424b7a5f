"""``tether simulate SCENARIO [run options] [-o rec.mcap]``: the closed loop in one process.

A thin layer over :func:`cosim.loop.simulate`: the real FMU run by fmpy and the
winch controller (:mod:`control.laws`) in lock-step, exactly as ``tether run`` does over
DDS, with the same MCAP recording. Prints a one-screen summary; exit codes: 0 done,
2 bad input (options, parameters, output path), 3 the run diverged (the recording, if any,
holds the run up to the last good step).
"""
from __future__ import annotations

import argparse
import sys

from cosim.exitcodes import EXIT_DIVERGED, EXIT_ERROR, EXIT_OK, EXIT_USAGE
from cosim.liveview import LiveView, start_server
from tether_cli.arguments import add_live_arguments, add_run_arguments, config_from_args, live_options
from fmu_tether.params import ParameterError
from msgs_conv.writer import RecordingWriteError
from tether_cli.outputs import OutputError, check_output_file


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_run_arguments(p)
    p.add_argument("-o", "--output", metavar="REC.mcap", help="write an MCAP recording (rosbag2 form) of the run")
    p.add_argument("--overwrite", action="store_true", help="replace an existing recording")
    p.add_argument("--record-every", type=int, default=1, metavar="K",
                   help="record the state topics every K steps (default 1 = every step, as tether run); "
                        "larger K makes small recordings")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_live_arguments(p)


def run(args: argparse.Namespace) -> int:
    def err(msg: str) -> int:
        print(f"tether simulate: error: {msg}", file=sys.stderr)
        return EXIT_USAGE

    try:
        cfg = config_from_args(args)
    except (ValueError, ParameterError) as e:
        return err(str(e))
    if args.record_every < 1:
        return err("--record-every must be >= 1")
    try:
        live = live_options(args)
    except ValueError as e:
        return err(str(e))
    out = args.output
    if out:
        try:
            check_output_file(out, args.overwrite, "recording")
        except OutputError as e:
            return err(str(e))
    # the plant and the loop (numba) only once the options are good: a refusal stays cheap
    from cosim.loop import format_summary, simulate
    from cosim.plants import clear_cache
    from fmu_tether.host import PlantError

    server = None
    try:
        observer = None
        if live.active:
            server = start_server(live, prog="tether simulate")
            observer = LiveView(server, live.pace, live.rate)
        res = simulate(cfg, record=out, progress=not args.no_progress, record_every=args.record_every,
                       overwrite=args.overwrite, observer=observer)
    except RecordingWriteError as e:  # disk full, another run on the same path
        print(f"tether simulate: error: {e}", file=sys.stderr)
        return EXIT_ERROR
    except (ValueError, ParameterError, PlantError, FileNotFoundError) as e:
        return err(str(e).splitlines()[0] if str(e) else type(e).__name__)
    finally:
        if server is not None:
            server.close()
        clear_cache()  # free the FMU instance now, not during interpreter shutdown
    print(format_summary(cfg, res))
    if res.diverged:
        print(f"tether simulate: the run diverged at t = {res.diverged_at:g} s", file=sys.stderr)
        return EXIT_DIVERGED
    return EXIT_OK
