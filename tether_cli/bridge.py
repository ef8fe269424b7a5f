"""The command line of the bridge node (:mod:`ros_nodes.bridge`): ``tether-bridge``, ``ros2 run
tether_sim bridge`` and ``python -m tether_cli.bridge`` (what ``tether run`` starts).

Configuration: the run options of ``tether run`` (scenario, ``--t-end``, ``--step``, gains,
``--set``...: :func:`tether_cli.arguments.add_run_arguments`, the same options and defaults as the
``tether`` commands), or ``--config run.json`` holding a :class:`cosim.config.RunConfig` as JSON
(what ``tether run`` passes). Progress: ``--progress`` prints ``PROGRESS <k> <N>`` lines on stdout
(at most every 0.2 s). ROS arguments go after ``--ros-args``. The run itself is
:func:`ros_nodes.bridge.run_bridge`; exit codes: 0 done, 1 error, 3 diverged, 130 SIGINT, 143 SIGTERM.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cosim.config import load_config
from cosim.exitcodes import EXIT_ERROR, EXIT_SIGINT
from fmu_tether import params as P
from msgs_conv import cdr
from ros_nodes.bridge import BridgeOptions, run_bridge  # loads rclpy (Ctrl-C meanwhile: exit 130)
from ros_nodes.pairing import run_key_from_env
from tether_cli.arguments import add_live_arguments, add_run_arguments, config_from_args, live_options

from rclpy.utilities import remove_ros_args


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="tether-bridge",
        description="Bridge node: steps the TetherPlant FMU in lock-step with tether-controller over "
                    "ROS 2 and records every topic to an MCAP file. Give a scenario and run options, "
                    "or --config run.json (a RunConfig as JSON, what `tether run` passes). "
                    "ROS arguments go after --ros-args.",
        epilog="exit codes: 0 done, 1 error (timeout, FMU or parameter error), 3 plant diverged, "
               "130 SIGINT, 143 SIGTERM",
    )
    p.add_argument("scenario", nargs="?", choices=sorted(P.SCENARIOS), help="the paper's case (unless --config)")
    p.add_argument("--config", help="RunConfig JSON file (instead of a scenario and run options)")
    add_run_arguments(p, scenario_positional=False, plant_option=False)  # the bridge steps the FMU
    p.add_argument("-o", "--output", help="MCAP recording to write (default <scenario>_live.mcap)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing recording")
    p.add_argument("--no-record", action="store_true", help="write no recording (benchmarks)")
    p.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for each command (default 5)")
    p.add_argument("--discovery-timeout", type=float, default=30.0,
                   help="seconds to wait for the controller before step 0 (default 30)")
    p.add_argument("--progress", action="store_true", help="print 'PROGRESS k N' lines on stdout")
    p.add_argument("--run-token", metavar="TOKEN", default=None,
                   help="pair with the controller whose run_token parameter is TOKEN (8 letters/digits): "
                        "joint states carry it in header.frame_id, answers without it are ignored")
    p.add_argument("--remove-when-matched", metavar="DIR", default=None,
                   help="remove DIR (tether run's temporary files) once the controller matched, and at exit")
    add_live_arguments(p)
    return p


def config_and_options(argv: list[str]):
    """Parse the non-ROS arguments into (RunConfig, BridgeOptions); ValueError if invalid."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.config:
        if args.scenario:
            raise ValueError("give a scenario or --config, not both")
        cfg = load_config(args.config)
    else:
        if not args.scenario:
            parser.error("a scenario (or --config) is required")
        cfg = config_from_args(args)
    if not (args.timeout > 0 and args.discovery_timeout > 0):
        raise ValueError("--timeout and --discovery-timeout must be > 0 s")
    if args.run_token:
        cdr.check_run_token(args.run_token)
    key = run_key_from_env()
    if key is not None and not args.run_token:
        raise ValueError("TETHER_RUN_KEY is set: give the run's --run-token too (or unset it)")
    out = None if args.no_record else (args.output or f"{cfg.scenario}_live.mcap")
    if out is not None and Path(out).exists() and not args.overwrite:
        raise ValueError(f"{out} exists; choose another -o/--output or pass --overwrite")
    if out is not None and not Path(out).resolve().parent.is_dir():
        raise ValueError(f"the directory of {out} does not exist")
    live = live_options(args)
    return cfg, BridgeOptions(output=out, timeout=args.timeout, discovery_timeout=args.discovery_timeout,
                              progress=args.progress, overwrite=args.overwrite, run_token=args.run_token, run_key=key,
                              remove_when_matched=args.remove_when_matched,
                              live=live if live.active else None)




def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    ros_argv = list(argv)
    try:
        try:
            cfg, opts = config_and_options(remove_ros_args(args=argv)[1:])
        except ValueError as e:
            print(f"tether-bridge: error: {e}", file=sys.stderr)
            return EXIT_ERROR
        return run_bridge(cfg, opts, ros_args=ros_argv)
    except KeyboardInterrupt:  # Ctrl-C while starting (before the signal handlers are in place)
        print("tether-bridge: interrupted while starting", file=sys.stderr)
        return EXIT_SIGINT


def console_main() -> None:
    """Entry point of ``tether-bridge`` / ``ros2 run tether_sim bridge``: :func:`main`'s exit code."""
    sys.exit(main())


if __name__ == "__main__":
    console_main()


if __name__ == "__main__":
    console_main()
