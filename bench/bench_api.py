"""What the Python API adds to a run: ``tether_sim.simulate`` against the library call of
``tether simulate`` (:func:`tether_cli.arguments.config_from_args` on the command's parsed options, the
output check, :func:`cosim.loop.simulate`), the same run in the same process, interleaved.

    python bench/bench_api.py [--t-end 200] [--repeats 7]

Two cases: with a recording (``-o REC.mcap`` / ``record=path``) and without (``record=False``;
the command runs without ``-o``). Prints, per case, the median and the minimum wall time of each
side and the ratios API/command (median of the per-pair ratios, and min/min); the target is
<= 1.01. Also printed: the bare :func:`cosim.loop.simulate` alone (no option parsing, no output
check), the fixed cost of a call measured on one-step runs (many repeats: robust under load)
as a share of the full run, and the time of reading ``Run.outputs`` afterwards (not part of the run). The pairs
alternate their order, so a load change hits both sides alike; on a loaded machine use more
repeats.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="backswing")
    ap.add_argument("--t-end", type=float, default=200.0)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--fixed-repeats", type=int, default=200, help="one-step runs for the fixed cost of a call")
    ap.add_argument("--fixed-only", action="store_true",
                    help="only the fixed cost of a call (against --full-time, the run's time without it)")
    ap.add_argument("--full-time", type=float, default=1.48,
                    help="with --fixed-only: the full run's time [s] to compare with (default 1.48 s: the 800 s "
                         "back-swing, python bench/bench_offline.py on a quiet machine)")
    a = ap.parse_args(argv)

    import tether_sim as ts
    from cosim import loop
    from tether_cli.arguments import config_from_args
    from msgs_conv.outputs import check_output_file
    from tether_cli.main import build_parser

    tmp = Path(tempfile.mkdtemp(prefix="bench_api_"))
    base = ["simulate", a.scenario, "--t-end", repr(a.t_end), "--k1n", "-0.275", "--k2n", "101.08"]
    parser = build_parser("simulate")

    def command(record: bool):
        argv = base + (["-o", str(tmp / "cli.mcap"), "--overwrite"] if record else [])
        t0 = time.perf_counter()
        args = parser.parse_args(argv)
        cfg = config_from_args(args)
        if args.output:
            check_output_file(args.output, args.overwrite, "recording")
        res = loop.simulate(cfg, record=args.output, progress=False, record_every=args.record_every,
                            overwrite=args.overwrite)
        return time.perf_counter() - t0, res

    def api(record: bool):
        t0 = time.perf_counter()
        run = ts.simulate(a.scenario, t_end=a.t_end, gains={"k1n": -0.275, "k2n": 101.08},
                          record=(tmp / "api.mcap") if record else False, overwrite=True)
        return time.perf_counter() - t0, run

    cfg = ts.config(a.scenario, t_end=a.t_end, gains={"k1n": -0.275, "k2n": 101.08})

    def bare(record: bool):
        t0 = time.perf_counter()
        res = loop.simulate(cfg, record=str(tmp / "bare.mcap") if record else None)
        return time.perf_counter() - t0, res

    for f in (() if a.fixed_only else (command, api, bare)):  # warm: the FMU built and loaded, numba compiled, caches hot
        f(True)
        f(False)
    print(f"{a.scenario}, t_end {a.t_end:g} s at 0.01 s ({round(a.t_end / 0.01)} steps), {a.repeats} interleaved "
          f"repeats (the machine may be loaded: the ratios are what counts)")
    tc_all = {}
    for record in (() if a.fixed_only else (True, False)):
        tc, ta, tb, ratios = [], [], [], []
        tc_all[record] = tc
        for i in range(a.repeats):
            order = (command, api, bare) if i % 2 == 0 else (bare, api, command)
            got = {}
            for f in order:
                got[f.__name__] = f(record)
            c, r_api, b = got["command"][0], got["api"][0], got["bare"][0]
            assert got["api"][1].criteria["J_L"] == got["command"][1].J_L == got["bare"][1].J_L  # the same run
            tc.append(c)
            ta.append(r_api)
            tb.append(b)
            ratios.append(r_api / c)
        name = "with a recording" if record else "no recording   "
        print(f"{name}: command median {statistics.median(tc):.4f} s (min {min(tc):.4f}), "
              f"API median {statistics.median(ta):.4f} s (min {min(ta):.4f}), "
              f"bare loop.simulate median {statistics.median(tb):.4f} s (min {min(tb):.4f})")
        print(f"    API/command: median of pair ratios {statistics.median(ratios):.4f}, "
              f"min/min {min(ta) / min(tc):.4f}; API/bare min/min {min(ta) / min(tb):.4f}")
    # the fixed cost of a call (option handling, config, output check, Run object): one-step runs,
    # many repeats, medians; as a share of the full run's median time this is the API's overhead
    one = dict(scenario=a.scenario, t_end=0.01)

    def one_command():
        args = parser.parse_args(["simulate", a.scenario, "--t-end", "0.01"])
        loop.simulate(config_from_args(args), record=None, progress=False, record_every=1, overwrite=False)

    def one_api():
        ts.simulate(one["scenario"], t_end=one["t_end"], record=False)

    samples = {"command": [], "api": []}
    for i in range(a.fixed_repeats):  # interleaved, alternating order: a load change hits both alike
        for side, f in ((("command", one_command), ("api", one_api)) if i % 2 == 0
                        else (("api", one_api), ("command", one_command))):
            t0 = time.perf_counter()
            f()
            samples[side].append(time.perf_counter() - t0)
    fixed = {k: statistics.median(v) for k, v in samples.items()}
    extra = fixed["api"] - fixed["command"]
    full = statistics.median(tc_all[False]) if tc_all else a.full_time
    print(f"fixed cost of a call (one-step runs, median of {a.fixed_repeats}): "
          f"command {fixed['command'] * 1e3:.3f} ms, API {fixed['api'] * 1e3:.3f} ms: the API adds {extra * 1e3:.3f} ms = {extra / full * 100:.3f} % of the "
          f"{a.t_end:g} s run ({full:.3f} s)")
    if a.fixed_only:
        return 0
    t0 = time.perf_counter()
    _, run = api(True)
    t1 = time.perf_counter()
    df = run.outputs
    t2 = time.perf_counter()
    print(f"afterwards (not part of the run): Run.outputs {df.shape[0]} x {df.shape[1]} read in {t2 - t1:.3f} s "
          f"(the run {t1 - t0:.3f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
