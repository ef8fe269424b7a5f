"""The ``tether`` command: a thin dispatcher over library functions.

Each sub-command lives in its own module ``tether_cli.cmd_<name>`` exposing
``add_arguments(parser)`` and ``run(args) -> int``; modules are imported only when used, so
``tether --help`` stays fast and a command's heavy imports never slow the others.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from cosim.exitcodes import EXIT_OK, EXIT_SIGINT, EXIT_USAGE

#: sub-command -> (module, one-line help)
COMMANDS = {
    "build-fmu": ("tether_cli.cmd_build", "build TetherPlant.fmu (FMI 2.0 co-simulation)"),
    "run": ("tether_cli.cmd_run", "live closed loop: bridge + controller as ROS 2 processes, MCAP recording"),
    "simulate": ("tether_cli.cmd_simulate", "the same closed loop in one process (no DDS), same recording"),
    "analyse": ("tether_cli.cmd_analyse", "criteria, frequencies and figures from MCAP recordings"),
    "optimise": ("tether_cli.cmd_optimise", "SQP optimisation of the winch gains"),
    "sweep": ("tether_cli.cmd_sweep", "criterion over a grid of gains, with a heat-map"),
    "animate": ("tether_cli.cmd_animate", "animation (mp4/gif) or a still of a recorded run"),
    "entry": ("tether_cli.cmd_entry", "the capsule's entry and landing point after its release"),
    "montecarlo": ("tether_cli.cmd_montecarlo", "Monte Carlo dispersion of the mission (release + entry)"),
}


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``tether CMD: error: ... (tether CMD --help)``, EXIT_USAGE
    (the usage block stays in ``--help``)."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} --help)\n")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    parser = _Parser(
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
        return EXIT_USAGE
    module = importlib.import_module(COMMANDS[args.command][0])
    try:
        return int(module.run(args) or EXIT_OK)
    except KeyboardInterrupt:
        print("tether: interrupted", file=sys.stderr)
        return EXIT_SIGINT


def console_main() -> None:
    """Entry point of the ``tether`` script: :func:`main`'s exit code."""
    sys.exit(main())


if __name__ == "__main__":
    console_main()
