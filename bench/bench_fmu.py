"""Benchmark of TetherPlant.fmu: FMI overhead against the bare numba kernel, in one run.

    python bench/bench_fmu.py            # both cases
    python bench/bench_fmu.py --case 2   # only the 80 000-step backswing loop

(1) stationkeeping, n = 50, three orbits at a 1 s communication/output interval, under fmpy:
    (a) ``fmpy.simulate_fmu`` (records every output), (b) the low-level API recording every
    output, (c) the low-level API recording the scalar outputs; against the bare kernel
    (``rk4_advance`` in a loop with the same internal steps, no FMI). Targets: >= 5000x real
    time, FMI overhead ratio <= 1.3.
(2) backswing, n = 20, 800 s at 0.01 s: 80 000 ``PlantFMU.step`` + ``sensors()`` calls
    (setReal + doStep + getReal each). Target <= 1.5 s wall. Per-step split: kernel
    (``TetherModel.advance`` + sensor outputs, no FMI), slave Python (the pythonfmu slave object
    driven directly, no FMI), FMI calls (the rest).

(ratio) same-run slowdown of the kernel with slack-event location against the kernel before
    it (``bench/baseline.py``: the pinned revision's ``kernel_legacy``), on the non-slack cases: the stationkeeping loop of (1)
    (n = 50, 1 s steps, one orbit) and the backswing loop of (2) (n = 20, 0.01 s steps, 80 000
    steps), bare ``rk4_advance`` loops, interleaved repeats. Target: ratio <= 1.10.

JIT compile is excluded from the timings (a warm-up run first) and reported separately: the
first load of a freshly built FMU in a fresh process (empty numba cache) against a load from
the cache. Figures go to docs/fmu.md.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from fmu_tether import dynamics as dyn
from fmu_tether import layout as L
from fmu_tether import params as P
from fmu_tether.host import PlantFMU, ensure_fmu
from fmu_tether.model import TetherModel


#: "cpu": process CPU time (robust on a shared machine: time spent descheduled does not
#: count), "wall": perf_counter. Set by --clock.
CLOCK = "cpu"


def best_of(fn, repeat=3):
    """Smallest time of ``repeat`` runs of fn() [s] (see CLOCK; the machine is shared)."""
    clock = time.process_time if CLOCK == "cpu" else time.perf_counter
    times = []
    for _ in range(repeat):
        t = clock()
        fn()
        times.append(clock() - t)
    return min(times)


# ------------------------------------------------------------------------------- case 1
def case1(repeat: int) -> None:
    n, sc = 50, "stationkeeping"
    values = P.resolve(sc, None, n)
    T = P.orbital_period(values, n)
    t_end = float(int(3 * T))  # whole seconds: 1 s steps
    steps = int(t_end)
    path = ensure_fmu(n)
    print(f"case 1: {sc}, n = {n}, {t_end:.0f} s (3 orbits) at 1 s, FMU {path}")

    m = TetherModel(values, n)
    nsub = m.substeps(1.0)
    y0 = m.y.copy()

    def kernel():
        y = y0.copy()
        buf = dyn.make_buffers(n)
        for _ in range(steps):
            dyn.rk4_advance(y, m.p, np.zeros(L.N_INPUT), n, 1.0, nsub, buf)
    kernel()
    t_kernel = best_of(kernel, repeat)

    def kernel_outputs():  # the same model work as the FMU does: advance + every output, no FMI
        y = y0.copy()
        buf = dyn.make_buffers(n)
        out = np.zeros(L.n_outputs(n) + 64)
        for _ in range(steps):
            dyn.rk4_advance(y, m.p, np.zeros(L.N_INPUT), n, 1.0, nsub, buf)
            dyn.compute_outputs_work(y, m.p, 0.0, n, m.l_S_eq, out, dyn.OUT_ALL, m.buf[5])
    kernel_outputs()
    t_kout = best_of(kernel_outputs, repeat)

    from fmpy import simulate_fmu

    def fmpy_sim():
        simulate_fmu(str(path), start_values={"scenario": sc}, stop_time=t_end, output_interval=1.0)
    fmpy_sim()
    t_sim = best_of(fmpy_sim, max(1, repeat - 1))

    def lowlevel(scalars_only):
        def run():
            with PlantFMU(path, sc) as plant:
                rec = np.empty((steps, L.N_SCALAR_OUT if scalars_only else L.n_outputs(n)))
                get = plant.scalars if scalars_only else plant.outputs
                for k in range(steps):
                    plant.step(0.0, 1.0)
                    rec[k] = get()
        return run
    t_init = best_of(lambda: PlantFMU(path, sc).close(), repeat)  # instantiate + init, subtracted
    t_all = best_of(lowlevel(False), repeat) - t_init
    t_sca = best_of(lowlevel(True), repeat) - t_init
    print(f"  internal RK4 steps per 1 s step: {nsub} (max_step {m.max_step:.4f} s)")
    print(f"  bare kernel (rk4_advance loop)       {t_kernel:7.3f} s  {t_end / t_kernel:9.0f}x real time")
    print(f"  kernel + all outputs, no FMI         {t_kout:7.3f} s  {t_end / t_kout:9.0f}x real time")
    for label, t in (("fmpy.simulate_fmu (all outputs)", t_sim),
                     ("low-level API, all outputs", t_all),
                     ("low-level API, scalar outputs", t_sca)):
        print(f"  {label:35s}  {t:7.3f} s  {t_end / t:9.0f}x real time  ratio to bare kernel "
              f"{t / t_kernel:5.2f}, to kernel + outputs (FMI overhead) {t / t_kout:5.2f}")
    print(f"  (instantiate + initialise, excluded above: {t_init * 1e3:.0f} ms)")


# ------------------------------------------------------------------------------- case 2
def case2(repeat: int) -> None:
    n, sc, h, steps = 20, "backswing", 0.01, 80_000
    path = ensure_fmu(n)
    print(f"case 2: {sc}, n = {n}, {steps} steps of {h} s (PlantFMU.step + sensors), FMU {path}")
    values = P.resolve(sc, None, n)

    def kernel_only():  # the model's work per step: advance + the sensor outputs
        m = TetherModel(values, n)
        out = np.zeros(L.n_outputs(n))
        for _ in range(steps):
            m.advance(h, 0.0)
            dyn.compute_outputs_work(m.y, m.p, m.F_act, n, m.l_S_eq, out, dyn.OUT_SENSORS, m.buf[5])

    def bare_kernel():
        m = TetherModel(values, n)
        y, nsub = m.y.copy(), m.substeps(h)
        for _ in range(steps):
            dyn.rk4_advance(y, m.p, np.zeros(L.N_INPUT), n, h, nsub, m.buf)

    from fmu_tether.slave import TetherPlantBase

    def slave_direct():  # the slave's Python, no FMI: what the C++ wrapper calls
        s = TetherPlantBase(instance_name="bench")
        s.enter_initialization_mode()
        s.exit_initialization_mode()
        vr_F = [s._vr_F]
        vr_s = [L.O[k] for k in ("l_S", "dl_S", "theta_S", "dtheta_S", "phi_S", "dphi_S", "T_S")]
        for k in range(steps):
            s.set_real(vr_F, [0.0])
            s.do_step(k * h, h)
            s.get_real(vr_s)

    def fmu_loop():
        with PlantFMU(path, sc) as plant:
            step, sensors = plant.step, plant.sensors
            for _ in range(steps):
                step(0.0, h)
                sensors()

    for f in (bare_kernel, kernel_only, slave_direct, fmu_loop):
        f()  # warm-up (JIT, caches)
    t_bare = best_of(bare_kernel, repeat)
    t_kernel = best_of(kernel_only, repeat)
    t_slave = best_of(slave_direct, repeat)
    t_fmu = best_of(fmu_loop, repeat)
    us = 1e6 / steps
    print(f"  PlantFMU loop, 80 000 steps   {t_fmu:6.3f} s   ({t_fmu * us:5.2f} us/step)   target <= 1.5 s")
    print(f"  per step: kernel {t_kernel * us:5.2f} us (of which bare RK4 {t_bare * us:5.2f} us), "
          f"slave Python {(t_slave - t_kernel) * us:5.2f} us, FMI calls + host {(t_fmu - t_slave) * us:5.2f} us")
    print(f"  800 s simulated in {t_fmu:.3f} s: {800.0 / t_fmu:.0f}x real time")


# ------------------------------------------------------------------------------- ratio
def kernel_ratio(repeat: int) -> None:
    """Same-run ratio: rk4_advance (event location) / rk4_advance_legacy, non-slack cases."""
    from baseline import legacy_kernel_or_exit

    leg = legacy_kernel_or_exit()

    cases = (("stationkeeping", 50, 1.0, None), ("backswing", 20, 0.01, 80_000))
    for sc, n, h, steps in cases:
        values = P.resolve(sc, None, n)
        if steps is None:
            steps = int(P.orbital_period(values, n) / h)
        m = TetherModel(values, n)
        nsub = m.substeps(h)
        y0 = m.y.copy()
        results = {}

        def loop(adv):
            def run():
                y = y0.copy()
                buf = dyn.make_buffers(n)
                u = np.zeros(L.N_INPUT)
                for k in range(steps):
                    adv(y, m.p, u, n, h, nsub, buf, k * h)
                results[adv.__name__] = y
            return run
        new, old = loop(dyn.rk4_advance), loop(leg.rk4_advance_legacy)
        new(), old()  # warm-up
        t_new, t_old = [], []
        for _ in range(repeat):  # interleaved: both see the same machine load
            t_old.append(best_of(old, 1))
            t_new.append(best_of(new, 1))
        a, b = results["rk4_advance"], results["rk4_advance_legacy"]
        dev = float(np.max(np.abs(a - b)))
        print(f"ratio: {sc}, n = {n}, {steps} steps of {h} s ({nsub} RK4 sub-steps each): legacy "
              f"{min(t_old):.3f} s, event location {min(t_new):.3f} s, ratio {min(t_new) / min(t_old):.3f} "
              f"(target <= 1.10); max |y_new - y_legacy| at the end {dev:.3g}")


# ------------------------------------------------------------------------------- compile
def compile_times() -> None:
    """First load (empty numba cache, fresh process) vs a load from the cache."""
    code = ("import time, sys; t = time.perf_counter(); from fmu_tether.host import PlantFMU, ensure_fmu; "
            "p = PlantFMU(ensure_fmu(20)); p.step(0.0, 0.01); p.sensors(); p.outputs(); "
            "print(time.perf_counter() - t)")
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, TETHER_SIM_CACHE=cache)
        cold = float(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                                    check=True).stdout.split()[-1])
        warm = float(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                                    check=True).stdout.split()[-1])
    print(f"compile: build + load + first step in a fresh process: empty cache {cold:.2f} s, "
          f"cached (FMU and numba) {warm:.2f} s")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--case", choices=("1", "2", "ratio", "compile", "all"), default="all")
    ap.add_argument("--repeat", type=int, default=3, help="best of this many runs (default 3)")
    ap.add_argument("--clock", choices=("cpu", "wall"), default="cpu",
                    help="time measure: process CPU time (default; robust when the machine is shared) or wall")
    args = ap.parse_args(argv)
    global CLOCK
    CLOCK = args.clock
    print(f"machine: {os.cpu_count()} cpus, load average {os.getloadavg()[0]:.2f}; "
          f"times: best of {args.repeat}, {'process CPU time' if CLOCK == 'cpu' else 'wall clock'}")
    if args.case in ("1", "all"):
        case1(args.repeat)
    if args.case in ("2", "all"):
        case2(args.repeat)
    if args.case in ("ratio", "all"):
        kernel_ratio(args.repeat)
    if args.case in ("compile", "all"):
        compile_times()
    return 0


if __name__ == "__main__":
    sys.exit(main())
