"""Where one closed-loop step of ``tether simulate yes2`` goes, on the plateau (default t = 3000 s:
the hold after stage 1, one RK4 step of the 3.5 km tether per 0.01 s sample), for each plant
engine: the sensors' read, the controller's answer (filters and deployment law), the release and
cut decisions, the plant's step, and the stepping kernel call alone (model engine). Times are
wall-clock means over ``--steps`` samples after the run has reached ``--t0``; each engine's
run to ``--t0`` is done in the loop first (the mission's CPU up to there is printed too).

    PYTHONPATH=. python bench/yes2_step_parts.py [--t0 3000] [--steps 30000]
"""
from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

from cosim.config import DEPLOYMENT_K1N, DEPLOYMENT_K2N, RunConfig, controller_parameters
from cosim.loop import run_loop
from cosim.plants import checkout
from cosim.transport import InProcess


def parts(engine: str, t0: float, steps: int) -> None:
    cfg = RunConfig(scenario="yes2", law="deployment", engine=engine)
    cfg = replace(cfg.with_normalised_gains(DEPLOYMENT_K1N, DEPLOYMENT_K2N), t_end=t0).validate()
    tr = InProcess(controller_parameters(cfg))
    with checkout(cfg) as plant:
        r = run_loop(cfg, plant, tr)
        c = tr.controller
        h = cfg.step
        h_ns = round(h * 1e9)
        k0 = plant.time_ns // h_ns
        pc = time.perf_counter
        update, decide, cut_rule = tr._update, c.release.decide, c.decide_cut
        t_sens = t_ctrl = t_rel = t_step = 0.0
        for k in range(k0, k0 + steps):
            t = k * h_ns * 1e-9
            a = pc()
            s = plant.mission_sensors()
            b = pc()
            F = update(t, s[0], s[1], s[2], s[3], s[4], s[5], s[7], s[8])
            d = pc()
            rel = decide(t, s[9], s[8], c.armed)
            cut = cut_rule(t)
            e = pc()
            plant.step(F, h, c.v_reel, rel, cut)
            f = pc()
            t_sens, t_ctrl, t_rel, t_step = t_sens + b - a, t_ctrl + d - b, t_rel + e - d, t_step + f - e
        line = (f"{engine:5s}  CPU to t = {t0:g} s: {r.cpu:6.2f} s | per step at t = {t0:g} s: sensors "
                f"{1e6 * t_sens / steps:5.2f} us, controller {1e6 * t_ctrl / steps:5.2f} us, release and cut "
                f"{1e6 * t_rel / steps:5.2f} us, plant step {1e6 * t_step / steps:5.2f} us")
        if engine == "model":
            import fmu_tether.dynamics as dyn

            m = plant._m
            y, yt, ch = m.y.copy(), m.y.copy(), m._ch
            a = pc()
            for _ in range(steps):
                ch[0] = 1.0
                dyn.advance_step(y, yt, m.p, m.u, m.n, h, m.buf, m.out, m.l_S_eq, m.time, ch, m.env)
            line += f" (of which the kernel call {1e6 * (pc() - a) / steps:5.2f} us)"
        print(line, flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--t0", type=float, default=3000.0, help="simulated time of the measurement [s]")
    ap.add_argument("--steps", type=int, default=30000, help="samples timed")
    a = ap.parse_args()
    print(f"load {os.getloadavg()[0]:.2f}")
    for engine in ("model", "fmu"):
        parts(engine, a.t0, a.steps)
    print(f"load {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
