"""``tether animate REC.mcap -o out.mp4|out.gif`` (or ``--still T -o still.png``): an animation
of a recorded run, the tether in the orbital plane and out of it (library: :mod:`analysis.animate`).
Bad input is a one-line error and exit code 2."""
from __future__ import annotations

import argparse
import sys
import time
from cosim.exitcodes import EXIT_OK, EXIT_USAGE


def _size(text: str) -> tuple[float, float]:
    try:
        w, h = (float(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size {text!r} is not WxH in inches (e.g. 10x5)") from None
    if not (0 < w <= MAX_INCHES and 0 < h <= MAX_INCHES):
        raise argparse.ArgumentTypeError(f"size {text!r}: both sides must be in (0, {MAX_INCHES:g}] inches")
    return w, h


MAX_INCHES = 100.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("recording", metavar="REC.mcap", help="a recording with /tether/beads")
    p.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="out.mp4 or out.gif (a .png with --still)")
    p.add_argument("--fps", type=float, default=20.0, help="frames per second of the video (default 20)")
    p.add_argument("--every", type=int, default=1, metavar="K",
                   help="one frame per K bead samples (default 1: every recorded bead sample)")
    p.add_argument("--dpi", type=int, default=100, help="pixels per inch (default 100)")
    p.add_argument("--size", type=_size, default=(10.0, 5.0), metavar="WxH",
                   help="figure size in inches (default 10x5)")
    p.add_argument("--t-start", type=float, default=None, metavar="S", help="first frame time [s]")
    p.add_argument("--t-end", type=float, default=None, metavar="S", help="last frame time [s]")
    p.add_argument("--still", type=float, default=None, metavar="T",
                   help="write only the frame nearest to T [s], as a PNG")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from analysis import animate as A

    from tether_cli.outputs import OutputError, check_output_file

    why = A.picture_problem(args.dpi, args.fps, args.size)
    if why is None:  # the output's place and format before the recording is read
        try:
            check_output_file(args.output, args.overwrite, "-o")
            A.check_output_format(args.output, still=args.still is not None)
        except (OutputError, A.AnimationError) as e:
            why = str(e)
    if why is not None:
        print(f"tether animate: error: {why}", file=sys.stderr)
        return EXIT_USAGE
    t0 = time.perf_counter()
    try:
        data = A.load(args.recording, args.t_start, args.t_end, args.every)
        for w in data.warnings:
            print(f"tether animate: warning: {w}", file=sys.stderr)
        if args.still is not None:
            info = A.save_still(data, args.still, args.output, dpi=args.dpi, size=args.size,
                                overwrite=args.overwrite)
            print(f"still t = {info['t']:.1f} s -> {info['output']} ({info['width']}x{info['height']} px, "
                  f"{info['bytes'] / 1024:.0f} kB)")
            return EXIT_OK
        info = A.animate(data, args.output, fps=args.fps, dpi=args.dpi, size=args.size,
                         progress=not args.no_progress, overwrite=args.overwrite)
    except A.AnimationError as e:
        print(f"tether animate: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    print(f"{info['frames']} frames ({info['width']}x{info['height']} px, {info['duration_s']:.1f} s "
          f"at {args.fps:g} fps) -> {info['output']} ({info['bytes'] / 1024:.0f} kB) in "
          f"{time.perf_counter() - t0:.1f} s")
    return EXIT_OK
