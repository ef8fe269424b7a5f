"""``tether run SCENARIO``: the live system -- controller and bridge as separate ROS 2
processes over DDS, lock-stepped, recording every topic to an MCAP file.

A thin layer over :func:`cosim.live.run_live`. The recording defaults to
``<scenario>_live.mcap`` in the current directory (never overwritten unless ``--overwrite``).
Exit code: the bridge's (0 done, 1 error, 3 plant diverged, 130 Ctrl-C).
"""
from __future__ import annotations

import argparse
import sys

from cosim.live import run_live
from tether_cli.arguments import add_live_arguments, add_run_arguments, config_from_args, live_options
from tether_cli.outputs import check_output_file
from cosim.exitcodes import EXIT_ERROR


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_run_arguments(p, plant_option=False)  # the bridge steps the FMU
    p.add_argument("-o", "--output", help="MCAP recording to write (default <scenario>_live.mcap)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing recording")
    p.add_argument("--no-record", action="store_true", help="do not write a recording (benchmarks)")
    p.add_argument("--timeout", type=float, default=5.0,
                   help="seconds the bridge waits for each command before it gives up (default 5)")
    p.add_argument("--discovery-timeout", type=float, default=30.0,
                   help="seconds to wait for the controller to appear (default 30)")
    p.add_argument("--domain", type=int, default=None, metavar="N",
                   help="ROS_DOMAIN_ID of the two nodes (default: $ROS_DOMAIN_ID, else a free one, printed)")
    p.add_argument("--namespace", default=None, metavar="NS",
                   help="ROS namespace of the two nodes and their topics (e.g. sat1: /sat1/tether/..., "
                        "/sat1/tether_controller/release); several rigs run side by side on one domain")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--controller-log-level", default="warn", choices=["debug", "info", "warn", "error"],
                   help="log level of the controller process (default warn)")
    add_live_arguments(p)
    p.epilog = ("The nodes run on a free ROS_DOMAIN_ID with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST "
                "unless those are set. Exit codes: 0 done, 1 error, 3 plant diverged, 130 interrupted.")


def run(args: argparse.Namespace) -> int:
    try:
        cfg = config_from_args(args)
        live = live_options(args)
        output = None if args.no_record else (args.output or f"{cfg.scenario}_live.mcap")
        if output is not None:
            check_output_file(output, args.overwrite, "recording")
        res = run_live(cfg, output, timeout=args.timeout, discovery_timeout=args.discovery_timeout,
                       progress=not args.no_progress, overwrite=args.overwrite,
                       controller_log_level=args.controller_log_level, domain=args.domain,
                       namespace=args.namespace, bridge_args=live.argv())
    except ValueError as e:
        print(f"tether run: error: {e}", file=sys.stderr)
        return EXIT_ERROR
    print(res.summary_line(cfg.step), file=sys.stderr)
    return res.rc
