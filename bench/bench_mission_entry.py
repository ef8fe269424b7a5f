"""Benchmark: a whole mission plus its entry, offline, at 0.01 s with n = 20 (target <= 40 s wall).

Default: ``dynamic_release`` -- the 20 km back-swing from 0.6 rad under the paper's winch gains
(k1/c1 = -0.275, k2/d1 = 101.08), released by the controller's rule ``vertical`` (~877 s of
closed loop, :func:`optimisation.mission.fly`), then the capsule's flight to the ground (NRLMSIS
table atmosphere, J2; the 186 km perigee decays for about two weeks of flight before it lands).
``--scenario deployment``: the plant alone (the deployment law is not in this branch) paying out
at the preset's constant 8 m/s from 500 m to 20 km with the FMU's own rule ``vertical``, then the
entry. Prints the loop and entry wall times (best of ``--repeat``; plant load and JIT excluded,
reported separately).

    python bench/bench_mission_entry.py [--repeat 3] [--scenario dynamic_release|deployment]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from cosim.config import RunConfig  # noqa: E402
from cosim.plants import load_plant  # noqa: E402
from optimisation.mission import fly  # noqa: E402


def deployment_alone(entry: dict) -> dict:
    from analysis import entry as E
    from fmu_tether import params as P
    from fmu_tether.host import PlantFMU, ensure_fmu
    from fmu_tether.layout import O

    p = PlantFMU(str(ensure_fmu(20)), "deployment", {})
    v_reel = P.SCENARIOS["deployment"]["_v_reel"]
    v = P.resolve("deployment", {}, 20)
    try:
        t0 = time.perf_counter()
        for _ in range(int(P.SCENARIOS["deployment"]["_t_end"] / 0.01)):
            if not p.step(0.0, 0.01, v_reel):
                raise RuntimeError("diverged")
            if p.scalars()[O["released"]] > 0.5:
                break
        wall_loop = time.perf_counter() - t0
        sc = p.scalars()
        st = [float(sc[O[k]]) for k in ("x_P", "y_P", "z_P", "vx_P", "vy_P", "vz_P")]
        t1 = time.perf_counter()
        res = E.entry_from_state(st[:3], st[3:], t_release=float(sc[O["t_release"]]), t_state=p.time,
                                 incl=v["incl_orbit"], raan=v["raan_orbit"], u0=v["u0_orbit"], epoch=v["epoch"], **entry)
        wall_entry = time.perf_counter() - t1
        return {"t_release": float(sc[O["t_release"]]), "perigee_alt": float(sc[O["perigee_alt_P"]]),
                "landed": res.report.landed, "wall_loop": wall_loop, "wall_entry": wall_entry,
                "landing": None if res.report.landing is None else
                {"lat": res.report.landing.lat, "lon": res.report.landing.lon, "t": res.report.landing.t}}
    finally:
        p.close()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--scenario", choices=("dynamic_release", "deployment"), default="dynamic_release")
    args = ap.parse_args()
    entry = {"beta": 100.0, "atmosphere": "msis-table", "density_scale": 1.0, "max_days": 30.0, "j2": True}
    best = None
    if args.scenario == "deployment":
        for _ in range(args.repeat):
            r = deployment_alone(entry)
            tot = r["wall_loop"] + r["wall_entry"]
            print(f"deployment (plant alone): released at {r['t_release']:.6g} s, perigee {r['perigee_alt'] / 1e3:.2f} km, "
                  f"loop {r['wall_loop']:.2f} s + entry {r['wall_entry']:.2f} s = {tot:.2f} s", flush=True)
            best = tot if best is None else min(best, tot)
    else:
        cfg = RunConfig(scenario="dynamic_release", law="longitudinal").with_normalised_gains(-0.275, 101.08).validate()
        t0 = time.perf_counter()
        plant = load_plant(cfg)
        fly(cfg, plant, entry=False)  # JIT and imports out of the timings
        from analysis import entry as _E  # noqa: F401
        print(f"load + warm-up: {time.perf_counter() - t0:.2f} s")
        try:
            for _ in range(args.repeat):
                t1 = time.perf_counter()
                r = fly(cfg, plant, entry=entry)
                tot = time.perf_counter() - t1
                la = r["landing"]
                print(f"dynamic_release: released at {r['t_release']:.6g} s, perigee {r['perigee_alt'] / 1e3:.2f} km, "
                      f"loop {r['wall_loop']:.2f} s + entry {r['wall_entry']:.2f} s = {tot:.2f} s; "
                      + (f"landed after {la['t'] / 86400:.2f} d at lat {la['lat']:.3f}, lon {la['lon']:.3f} deg"
                         if la else f"no landing ({r['lifetime_method']}: {r['lifetime_days']})"), flush=True)
                best = tot if best is None else min(best, tot)
        finally:
            plant.close()
    print(f"best mission + entry: {best:.2f} s wall (target <= 40 s)")
    print(json.dumps({"scenario": args.scenario, "best": best}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
