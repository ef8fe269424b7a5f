"""The run configuration's own cost, before and after the split into plant / controller / run:
``cosim/config.py`` at :data:`BASELINE_REV` (resolve and equilibrium recomputed on every call) and
the current one (resolved once per plant part), interleaved in one process, the minimum of the
repeats; with the calls of ``fmu_tether.params.resolve`` and ``.equilibrium`` each case makes.

    python bench/bench_config.py [--repeats 15]

Cases, per scenario: ``command`` -- a ``tether simulate SCENARIO`` run's configuration work
without the FMU: the options parsed into a validated config (``config_from_args``), then what the
run reads of it (``controller_parameters``, ``n_steps``, ``horizon``, ``to_metadata`` for the
recording); ``work item`` -- one optimiser / Monte Carlo evaluation: ``with_normalised_gains`` on
the base, the work item dict and back (``RunConfig(**d).validate()``), ``controller_parameters``,
``to_metadata``. Both sides compute the same values (checked: equal metadata and parameters).
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
import types
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

#: the branch point of the split (main before it)
BASELINE_REV = "6563710e4a80c39e0802766557d62b833adbb01a"


def baseline_module(rev: str):
    """``cosim/config.py`` of ``rev`` as a module of its own (it imports the current low packages)."""
    from bench.baseline import git_source

    mod = types.ModuleType("cosim_config_baseline")
    mod.__file__ = f"cosim/config.py@{rev[:7]}"
    sys.modules[mod.__name__] = mod  # dataclasses look their module up
    exec(compile(git_source(rev, "cosim/config.py"), mod.__file__, "exec"), mod.__dict__)
    return mod


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--rev", default=BASELINE_REV, help="baseline revision (default: BASELINE_REV)")
    a = ap.parse_args(argv)

    from cosim import config as NEW
    from fmu_tether import params as P
    from tether_cli.arguments import add_run_arguments, config_from_args

    from bench.baseline import BaselineUnavailable

    rev = a.rev
    try:
        OLD = baseline_module(rev)
    except BaselineUnavailable as e:
        print(f"bench_config.py: {e}", file=sys.stderr)
        return 2

    calls = {"resolve": 0, "equilibrium": 0}
    resolve, equilibrium = P.resolve, P.equilibrium

    def counted_resolve(*args, **kw):
        calls["resolve"] += 1
        return resolve(*args, **kw)

    def counted_equilibrium(*args, **kw):
        calls["equilibrium"] += 1
        return equilibrium(*args, **kw)

    P.resolve, P.equilibrium = counted_resolve, counted_equilibrium

    parser_old, parser_new = argparse.ArgumentParser(), argparse.ArgumentParser()
    OLD.add_run_arguments(parser_old)
    add_run_arguments(parser_new)

    def command(side, scenario):
        mod, parse, build = side
        cfg = build(parse.parse_args([scenario]))
        out = (mod.controller_parameters(cfg), cfg.n_steps(), cfg.horizon(), cfg.to_metadata())
        return out

    def work_item(side, scenario, base):
        mod, _, _ = side
        c = base.with_normalised_gains(-0.275, 101.08)
        d = c.to_dict() if hasattr(c, "to_dict") else dataclasses.asdict(c)  # the work item
        cfg = mod.RunConfig(**d).validate()
        return mod.controller_parameters(cfg), cfg.to_metadata()

    sides = {"before": (OLD, parser_old, OLD.config_from_args), "now": (NEW, parser_new, config_from_args)}
    print(f"baseline cosim/config.py@{rev[:7]}; {os.cpu_count()} cpus, load average {os.getloadavg()[0]:.2f}; "
          f"min of {a.repeats} interleaved repeats")
    print(f"{'case':<28} {'before [ms]':>11} {'now [ms]':>9} {'now/before':>10}   resolve/equilibrium calls before -> now")
    for scenario in ("backswing", "stationkeeping", "deployment", "yes2"):
        bases = {k: s[2](s[1].parse_args([scenario])) for k, s in sides.items()}
        cases = {"command": lambda k, sc=scenario: command(sides[k], sc),
                 "work item": lambda k, sc=scenario: work_item(sides[k], sc, bases[k])}
        for name, fn in cases.items():
            best = {k: float("inf") for k in sides}
            counts, results = {}, {}
            for i in range(a.repeats):
                for k in (("before", "now") if i % 2 == 0 else ("now", "before")):
                    calls.update(resolve=0, equilibrium=0)
                    t0 = time.perf_counter()
                    results[k] = fn(k)
                    best[k] = min(best[k], time.perf_counter() - t0)
                    counts[k] = (calls["resolve"], calls["equilibrium"])
            assert results["before"] == results["now"], f"{scenario} {name}: the two configs differ"
            print(f"{scenario + ' ' + name:<28} {best['before'] * 1e3:>11.2f} {best['now'] * 1e3:>9.2f} "
                  f"{best['now'] / best['before']:>10.3f}   {counts['before'][0]}/{counts['before'][1]} -> "
                  f"{counts['now'][0]}/{counts['now'][1]}")
    print(f"load average at the end {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
