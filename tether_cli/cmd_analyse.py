"""``tether analyse REC.mcap [more.mcap] [--plots DIR] [--json]``: criteria, frequencies,
extremes and the paper's figures from MCAP recordings (argparse over :mod:`analysis.report`
and :mod:`analysis.plots`). Bad input is a one-line error and exit code 2; a truncated
recording is analysed as far as it goes, with a warning.
"""
from __future__ import annotations

import argparse
import json

import sys
from pathlib import Path

from msgs_conv.files import UnsafeOutputError, check_target
from tether_cli.outputs import OutputError, check_output_dir

from analysis.report import AnalysisError, format_summary, jsonable, load_run, summarise
from cosim.exitcodes import EXIT_OK, EXIT_USAGE


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("recordings", nargs="+", metavar="REC.mcap", help="MCAP recordings of tether run/simulate")
    p.add_argument("--plots", metavar="DIR", help="write PNG figures into DIR (with two recordings also an "
                                                  "initial-vs-optimised overlay)")
    p.add_argument("--labels", nargs="+", help="labels of the recordings in figures (default: file stems)")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON instead of the table")
    p.add_argument("--overwrite", action="store_true", help="replace figures already in the --plots folder")


def run(args: argparse.Namespace) -> int:
    labels = args.labels or []
    if labels and len(labels) != len(args.recordings):
        print(f"tether analyse: error: --labels needs {len(args.recordings)} labels", file=sys.stderr)
        return EXIT_USAGE
    if args.plots:
        try:
            check_output_dir(args.plots, "--plots folder")
        except OutputError as e:
            print(f"tether analyse: error: {e}", file=sys.stderr)
            return EXIT_USAGE
    runs = []
    for i, path in enumerate(args.recordings):
        try:
            r = load_run(path, labels[i] if labels else None)
        except AnalysisError as e:
            print(f"tether analyse: error: {e}", file=sys.stderr)
            return EXIT_USAGE
        for w in r.warnings:
            print(f"tether analyse: warning: {w}", file=sys.stderr)
        runs.append(r)
    summaries = [summarise(r) for r in runs]
    for r, sm in zip(runs, summaries):
        for w in sm["warnings"][len(r.warnings):]:  # what the metrics found (e.g. a release during pay-out)
            print(f"tether analyse: warning: {w}", file=sys.stderr)
    figures = []
    if args.plots:
        from analysis import plots  # matplotlib: only for the figures

        out = Path(args.plots)
        planned = [p for r in runs for p, _ in plots.planned_figures(r, out)]
        overlay = out / f"overlay_{runs[0].stem}_vs_{runs[1].stem}.png" if len(runs) == 2 else None
        planned += [overlay] if overlay is not None else []
        try:  # every figure's place before the first is drawn: no link, no file replaced silently
            if len(set(planned)) != len(planned):
                raise UnsafeOutputError("the recordings have the same file name, so their figures would "
                                        "have the same names: copy one under another name")
            for p in planned:
                check_target(p, args.overwrite)
            for r in runs:
                figures += [str(p) for p in plots.plot_run(r, out, overwrite=args.overwrite)]
            if overlay is not None:
                fig = plots.plot_overlay(runs[0], runs[1], None, labels=(runs[0].label, runs[1].label))
                plots._save(fig, overlay, args.overwrite)
                figures.append(str(overlay))
        except (UnsafeOutputError, OSError) as e:
            msg = str(e) if isinstance(e, UnsafeOutputError) else f"cannot write a figure: {e.strerror or e}"
            print(f"tether analyse: error: {msg}", file=sys.stderr)
            return EXIT_USAGE
    try:
        if args.json:
            doc = {"recordings": summaries, "figures": figures}
            print(json.dumps(jsonable(doc), indent=2, sort_keys=False, allow_nan=False))
        else:
            print(format_summary(summaries))
            for f in figures:
                print(f"figure: {f}")
        sys.stdout.flush()
    except BrokenPipeError:  # e.g. piped into head
        sys.stderr.close()
    return EXIT_OK
