"""``tether simulate SCENARIO [run options] [-o rec.mcap]``: the closed loop in one process.

A thin layer over :func:`cosim.loop.simulate`: the real FMU run by fmpy and the
winch controller (:mod:`control.laws`) in lock-step, exactly as ``tether run`` does over
DDS, with the same MCAP recording. Prints a one-screen summary; exit codes: 0 done,
2 bad input (options, parameters, output path), 3 the run diverged (the recording, if any,
holds the run up to the last good step).
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from cosim.config import add_run_arguments, config_from_args
from cosim.exitcodes import EXIT_DIVERGED, EXIT_ERROR, EXIT_OK, EXIT_USAGE
from cosim.loop import simulate
from cosim.plants import clear_cache
from fmu_tether.host import PlantError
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


def _fmt_summary(cfg, res) -> str:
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
    out = args.output
    if out:
        try:
            check_output_file(out, args.overwrite, "recording")
        except OutputError as e:
            return err(str(e))
    try:
        res = simulate(cfg, record=out, progress=not args.no_progress, record_every=args.record_every,
                       overwrite=args.overwrite)
    except RecordingWriteError as e:  # disk full, another run on the same path
        print(f"tether simulate: error: {e}", file=sys.stderr)
        return EXIT_ERROR
    except (ValueError, ParameterError, PlantError, FileNotFoundError) as e:
        return err(str(e).splitlines()[0] if str(e) else type(e).__name__)
    finally:
        clear_cache()  # free the FMU instance now, not during interpreter shutdown
    print(_fmt_summary(cfg, res))
    if res.diverged:
        print(f"tether simulate: the run diverged at t = {res.diverged_at:g} s", file=sys.stderr)
        return EXIT_DIVERGED
    return EXIT_OK
