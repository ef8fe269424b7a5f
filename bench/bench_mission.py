"""Benchmark: the whole ``deployment`` mission offline, and the fixed-length loop's cost of the
deployment hooks.

1. mission: :func:`cosim.loop.run_loop` of ``deployment`` at h = 0.01 s, n = 20, exactly what
   ``tether simulate deployment`` flies (law ``deployment``, default profile and gains), no
   recording; target <= 30 s wall. The wall time is split by deployed length (the cost per
   doStep at short L is dominated by the FMU's sub-step count).
2. fixed length: ``backswing`` 800 s with the paper's gains, the in-process controller of this
   branch (law longitudinal, with the deployment hooks) vs the controller code of the branch
   point (``git show BASE:ros_nodes/control.py``, its old transport closure), same process, same
   FMU, interleaved; the ratio should be ~1.

    python bench/bench_mission.py [--repeat 1] [--fixed-repeat 3] [--base main]
"""
from __future__ import annotations

import argparse
import importlib.util
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def _old_control(base: str):
    """ros_nodes/control.py as of git revision ``base``, imported as a separate module."""
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{base}:ros_nodes/control.py"], check=True,
                         capture_output=True, text=True).stdout
    path = Path(tempfile.mkdtemp(prefix="bench_mission_")) / "control_base.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("control_base", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["control_base"] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=1, help="mission repetitions (default 1)")
    ap.add_argument("--fixed-repeat", type=int, default=3, help="fixed-length repetitions (default 3)")
    ap.add_argument("--base", default="main", help="git revision of the baseline controller (default main)")
    ap.add_argument("--skip-mission", action="store_true")
    args = ap.parse_args(argv)

    from cosim import loop as cosim_loop
    from cosim import plants
    from cosim.config import RunConfig, controller_parameters
    from tether_cli.arguments import add_run_arguments, config_from_args
    from cosim.transport import InProcess, Transport
    from control.laws import Command

    # ---- 1. the mission, as `tether simulate deployment` configures it
    p = argparse.ArgumentParser()
    add_run_arguments(p)
    cfg = config_from_args(p.parse_args(["deployment"]))
    if not args.skip_mission:
        plant = plants.plant_for(cfg)
        cosim_loop.simulate(replace(cfg, t_end=1.0), plant=plant)  # JIT warm-up
        walls, marks = [], []
        for _ in range(args.repeat):
            plant = plants.plant_for(cfg, plant)
            ticks = []
            res = cosim_loop.run_loop(cfg, plant, InProcess(controller_parameters(cfg)),
                             progress=lambda k: ticks.append((k, time.perf_counter())), progress_every=1000,
                             sample_every=1000, sampled=("L_dep", "theta_P", "T_S"))
            assert not res.diverged, res.message
            walls.append(res.wall)
            marks = ticks
            s = res.samples
        print(f"deployment mission: {res.n_steps} steps of {cfg.step:g} s (t_end {cfg.horizon():g} s), n = {cfg.n}, "
              f"law {cfg.law}; wall min {min(walls):.2f} s, median {statistics.median(walls):.2f} s "
              f"({args.repeat} runs) -> target <= 30 s {'met' if min(walls) <= 30.0 else 'NOT met'}")
        print(f"  max swing ahead {s['theta_P'].max():.4f} rad, peak T_S {s['T_S'].max():.4g} N (1000-step samples)")
        # wall split by deployed length (samples every 1000 steps)
        L = s["L_dep"]
        edges = [0.0, 1000.0, 2000.0, 5000.0, 10000.0, 19999.0, 1e9]
        dt = {i: 0.0 for i in range(len(edges) - 1)}
        steps = {i: 0 for i in range(len(edges) - 1)}
        for (k0, w0), (k1, w1) in zip(marks, marks[1:]):
            Lk = L[min(k0 // 1000, len(L) - 1)]
            i = next(j for j in range(len(edges) - 1) if edges[j] <= Lk < edges[j + 1])
            dt[i] += w1 - w0
            steps[i] += k1 - k0
        print(f"  {'L_dep [m]':>18s} {'steps':>8s} {'wall [s]':>9s} {'us/step':>8s}")
        for i in dt:
            if steps[i]:
                hi = "stopped" if edges[i + 1] > 1e8 else f"{edges[i + 1]:.0f}"
                print(f"  {edges[i]:>8.0f}..{hi:>8s} {steps[i]:8d} {dt[i]:9.2f} {1e6 * dt[i] / steps[i]:8.1f}")

    # ---- 2. fixed length: the deployment hooks vs the branch point's controller
    old = _old_control(args.base)
    bcfg = RunConfig(scenario="backswing", n=20, t_end=800.0).with_normalised_gains(-0.275, 101.08).validate()
    params = controller_parameters(bcfg)

    class BaseTransport(Transport):
        """The branch point's InProcess closure around its WinchController."""

        def __init__(self):
            self.controller = old.WinchController(**params)

        def bind(self, plant):
            sensors, update, new, cls = plant.sensors, self.controller.update, tuple.__new__, Command

            def answer(stamp, msgs):
                s = sensors()
                return new(cls, (update(stamp * 1e-9, s[0], s[1], s[2], s[3], s[4], s[5]), 0.0, False))

            return answer

    plant = plants.plant_for(bcfg)
    cosim_loop.run_loop(replace(bcfg, t_end=1.0), plant, InProcess(params))
    rows = {"base controller (branch point)": [], "this branch (deployment hooks)": []}
    J = {}
    cases = [("base controller (branch point)", BaseTransport),
             ("this branch (deployment hooks)", lambda: InProcess(params))]
    for rep in range(args.fixed_repeat):
        for name, tr in (cases if rep % 2 == 0 else cases[::-1]):  # alternate the order
            plant = plants.plant_for(bcfg, plant)
            r = cosim_loop.run_loop(bcfg, plant, tr())
            assert not r.diverged
            rows[name].append(r.wall)
            J[name] = r.J_E
    base = min(rows["base controller (branch point)"])
    print(f"backswing 800 s, paper gains, {args.fixed_repeat} interleaved repeats (base = {args.base}):")
    for name, v in rows.items():
        print(f"  {name:34s} min {min(v):7.3f} s  median {statistics.median(v):7.3f} s  "
              f"ratio {min(v) / base:6.3f}  J_E {J[name]!r}")
    assert J["base controller (branch point)"] == J["this branch (deployment hooks)"], "fixed-length results differ"
    print("  J_E identical: the hooks leave the fixed-length result unchanged")
    plants.clear_cache()
    return 0


if __name__ == "__main__":
    sys.exit(main())
