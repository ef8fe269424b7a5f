"""The ``tether`` command: a thin dispatcher over library functions.

Each sub-command lives in its own module ``analysis.cmd_<name>`` exposing
``add_arguments(parser)`` and ``run(args) -> int``; modules are imported only when used, so
``tether --help`` stays fast and a command's heavy imports never slow the others.
"""
from __future__ import annotations

import argparse
import importlib
import sys

#: sub-command -> (module, one-line help)
COMMANDS = {
    "build-fmu": ("analysis.cmd_build", "build TetherPlant.fmu (FMI 2.0 co-simulation)"),
    "run": ("analysis.cmd_run", "live closed loop: bridge + controller as ROS 2 processes, MCAP recording"),
    "simulate": ("analysis.cmd_simulate", "the same closed loop in one process (no DDS), same recording"),
    "analyse": ("analysis.cmd_analyse", "criteria, frequencies and figures from MCAP recordings"),
    "optimise": ("analysis.cmd_optimise", "SQP optimisation of the winch gains"),
    "sweep": ("analysis.cmd_sweep", "criterion over a grid of gains, with a heat-map"),
    "animate": ("analysis.cmd_animate", "animation (mp4/gif) or a still of a recorded run"),
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="tether",
        description="tether-sim: tethered satellite system plant (FMU), ROS 2 winch control, "
        "MCAP recordings, analysis and gain optimisation.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_) in COMMANDS.items():
        p = sub.add_parser(name, help=help_, description=help_)
        if only is None or name == only:
            importlib.import_module(module).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    cmd = next((a for a in argv if not a.startswith("-")), None)
    only = cmd if cmd in COMMANDS else "__none__"
    parser = build_parser(only)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    module = importlib.import_module(COMMANDS[args.command][0])
    try:
        return int(module.run(args) or 0)
    except KeyboardInterrupt:
        print("tether: interrupted", file=sys.stderr)
        return 130


def console_main() -> None:
    """Entry point of the ``tether`` script: :func:`main`, then
    :func:`fmu_tether.host.exit_process` (a process that ran the FMU must skip the C-level exit
    handlers, see there)."""
    from fmu_tether.host import exit_process

    exit_process(main())


if __name__ == "__main__":
    console_main()
