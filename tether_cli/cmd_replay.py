"""``tether replay REC.mcap [--live HOST:PORT] [--pace X]``: stream a recording to Foxglove's live
view as a run would (library: :func:`cosim.liveview.replay`, the channels of
:mod:`msgs_conv.live`). One message per recorded ``/tether/beads`` sample, at X times real time
(default 1), at most ``--live-rate`` per second of wall time; the services ``pause`` and
``resume`` work, ``release`` is not offered (a recording has no controller). Exit codes: 0 done,
2 bad input (options, a file that is not a recording, an address that cannot be bound),
130 interrupted."""
from __future__ import annotations

import argparse
import sys


def add_arguments(p: argparse.ArgumentParser) -> None:
    from tether_cli.arguments import add_live_arguments

    p.add_argument("recording", metavar="REC.mcap", help="a recording with /tether/beads and /tether/plant/outputs")
    p.add_argument("--t-start", type=float, default=None, metavar="S", help="start at this recorded time [s]")
    add_live_arguments(p, replay=True)


def run(args: argparse.Namespace) -> int:
    from cosim.exitcodes import EXIT_OK, EXIT_USAGE
    from cosim.liveview import LiveOptions, replay, start_server
    from msgs_conv.reader import RecordingError

    def err(msg: str) -> int:
        print(f"tether replay: error: {msg}", file=sys.stderr)
        return EXIT_USAGE

    try:
        opts = LiveOptions(live=args.live, pace=args.pace, rate=args.live_rate,
                           start_paused=args.start_paused).check()
        from msgs_conv.reader import read_recording

        read_recording(args.recording, topics=[])  # a clear error before the server starts
        server = start_server(opts, can_release=False, prog="tether replay")
    except (ValueError, RecordingError) as e:
        return err(str(e).splitlines()[0])
    try:
        sent = replay(args.recording, server, pace=opts.pace, rate=opts.rate, t_start=args.t_start)
    except RecordingError as e:
        return err(str(e).splitlines()[0])
    finally:
        server.close()
    print(f"tether replay: {sent} samples of {args.recording} streamed on {server.url}", file=sys.stderr)
    return EXIT_OK
