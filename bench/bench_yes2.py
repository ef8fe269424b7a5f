"""The yes2 closed loop per communication step: today's path against the path of git revision
``--old`` (default :data:`OLD_REV`, main before this work), same process, interleaved repeats.

The old path is the old FMU (built from the old revision's ``fmu_tether`` into the build cache:
its bundled ``model.py`` has the old automatic step choice), the old host stepping (the real
inputs set at every step: :class:`OldHost`) and the old controller (``control`` of the old
revision loaded as a separate package): everything a step of ``tether simulate yes2`` runs. The
new path is today's plant (``--plant``: the default engine, the FMU's model in process, or the
FMU through today's ``PlantFMU``) with today's ``InProcess`` controller.

1. Identity: each phase below is flown by both paths; the scalar outputs every step and the
   commands must be equal bit for bit (exit status 1 otherwise).
2. Cost: process CPU time per step of each phase, minimum of ``--repeats`` interleaved
   repeats; ratio new / old. (The whole mission: ``bench/time_yes2.py``.)

    PYTHONPATH=. python bench/bench_yes2.py [--repeats 3] [--seconds 20]

The phases are short pieces of the mission, each from its own initial state (the yes2 plant
with another ``L_T``): the ejection start (stage 1's table from 50 m, short-tether substeps),
stage 1 at 2 km, the hold at 3.5 km, stage 2's pay-out at 12 m/s, and the back-swing law
after the stop. Load the machine may have: CPU time, not wall time, and ratios in one process.
"""
from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from cosim.config import DEPLOYMENT_K1N, DEPLOYMENT_K2N, RunConfig, controller_parameters  # noqa: E402
from cosim.loop import run_loop  # noqa: E402
from cosim.plants import load_plant  # noqa: E402
from cosim.transport import InProcess  # noqa: E402
from fmu_tether.host import PlantFMU  # noqa: E402

#: main before the yes2 speed work
OLD_REV = "6563710"

#: (name, the phase's share of the mission (a label), L_T [m], stages JSON or None = the scenario's)
PHASES = [
    ("ejection 50 m", 1100.0 / 9600, 50.0, None),
    ("stage 1 at 2 km", 4300.0 / 9600, 2000.0, '[{"payout": 3500, "v_pay": 0.4, "a_stop": 0.002}]'),
    ("hold at 3.5 km", 240.0 / 9600, 3500.0, '[{"hold": 1e6}]'),
    ("stage 2 at 12 m/s", 3300.0 / 9600, 3500.0, '[{"payout": 31700, "v_pay": 12, "a_stop": 0.02, "a_pay": 1.0}]'),
    ("back-swing law", 660.0 / 9600, 30000.0, '[{"hold": 0.0}]'),
]


def old_fmu(rev: str) -> Path:
    """The FMU of revision ``rev`` (built into the build cache by that revision's own code)."""
    tmp = Path(tempfile.gettempdir()) / f"tether_yes2_old_{rev}"
    if not (tmp / "fmu_tether").is_dir():
        tmp.mkdir(parents=True, exist_ok=True)
        arch = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "fmu_tether", "orbit"], check=True,
                              capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(tmp)], input=arch, check=True)
    out = subprocess.run([sys.executable, "-c", "from fmu_tether.build import ensure_fmu; print(ensure_fmu(20))"],
                         cwd=tmp, env=dict(os.environ, PYTHONPATH=str(tmp)), check=True, capture_output=True,
                         text=True).stdout
    return Path(out.strip().splitlines()[-1])


def old_control(rev: str):
    """``control.laws`` of revision ``rev`` as the package ``control_old_<rev>``."""
    name = f"control_old_{rev}"
    if name in sys.modules:
        return importlib.import_module(f"{name}.laws")
    tmp = Path(tempfile.gettempdir()) / f"tether_yes2_oldctl_{rev}"
    pkg = tmp / name
    pkg.mkdir(parents=True, exist_ok=True)
    for f in ("__init__", "deployment", "laws", "release"):
        src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:control/{f}.py"], check=True,
                             capture_output=True, text=True).stdout
        (pkg / f"{f}.py").write_text(re.sub(r"^from control import ", f"from {name} import ", src, flags=re.M))
    sys.path.insert(0, str(tmp))
    return importlib.import_module(f"{name}.laws")


class OldHost(PlantFMU):
    """``PlantFMU.step`` as of the old revision: the real inputs are set at every step."""

    def step(self, F_act, h, v_reel=0.0, release=False, cut=False):
        if h != self._h:
            self._set_step(h)
        F = self._F
        F[0] = F_act
        if self._n_in > 1:
            F[1] = v_reel
            if self._vr_release is not None:
                self._set_release(bool(release))
        if self._vr_cut is not None and bool(cut) != self._cut:
            self._fmu.setBoolean([self._vr_cut], [bool(cut)])
            self._cut = bool(cut)
        st = self._fSetReal(self._c, self._vr_in, self._n_in, F)
        if st > 1:
            self._fail("fmi2SetReal", st)
        t_ns = self._t_ns
        st = self._fDoStep(self._c, t_ns / 1e9, self._h_s, 0)
        if st <= 1:
            self._t_ns = t_ns + self._h_ns
            return True
        if st == 2:
            return False
        self._fail("fmi2DoStep", st)


def config(L_T: float, stages: str | None, seconds: float) -> RunConfig:
    ov = {} if L_T == 50.0 else {"L_T": L_T, "v_eject": 0.0}
    dep = {} if stages is None else {"deploy_stages": stages, "cut_tether": False}
    cfg = RunConfig(scenario="yes2", law="deployment", t_end=seconds, overrides=ov, deployment=dep)
    return cfg.with_normalised_gains(DEPLOYMENT_K1N, DEPLOYMENT_K2N).validate()


def fly(cfg: RunConfig, plant, controller_cls, keep: bool) -> tuple[float, np.ndarray, list]:
    """One run of ``cfg`` on ``plant`` (at t = 0) with ``controller_cls``; (CPU s, outputs, commands)."""
    tr = InProcess(controller_parameters(cfg))
    if controller_cls is not None:  # the old controller in the same transport
        tr.controller = controller_cls(**controller_parameters(cfg))
        tr._update = tr.controller.update
    rows, cmds = [], []
    step = plant.step
    if keep:
        def recording_step(F, h, v=0.0, rel=False, cut=False):
            cmds.append((F, v, rel, cut))
            ok = step(F, h, v, rel, cut)
            rows.append(plant.scalars())
            return ok
        plant.step = recording_step
    c0 = time.process_time()
    try:
        res = run_loop(cfg, plant, tr)
    finally:
        if keep:
            del plant.step
    cpu = time.process_time() - c0
    if res.status != "ok":
        raise RuntimeError(f"{cfg.deployment}: {res.message}")
    return cpu, np.array(rows), cmds


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--old", default=OLD_REV)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds of each phase")
    ap.add_argument("--plant", choices=("model", "fmu"), default="model", help="today's plant engine (default model)")
    args = ap.parse_args(argv)
    old_path = old_fmu(args.old)
    OldController = old_control(args.old).WinchController
    plants, extra = {}, {}
    cases = [(name, config(L_T, stages, args.seconds)) for name, _w, L_T, stages in PHASES]
    # identity only: the paper's back-swing (its law, the force changing every step) and the
    # deployment scenario (the single-stage law, then the back-swing law)
    bs = RunConfig(scenario="backswing", t_end=args.seconds).with_normalised_gains(-0.275, 101.08)
    dp = RunConfig(scenario="deployment", law="deployment", t_end=10 * args.seconds, step=0.1)
    cases += [("backswing (paper)", bs.validate()), ("deployment scenario", dp.with_normalised_gains(
        DEPLOYMENT_K1N, DEPLOYMENT_K2N).validate())]
    for name, cfg in cases:
        new = load_plant(cfg, engine=args.plant)
        old = OldHost(str(old_path), cfg.scenario, cfg.fmu_overrides())
        (plants if name in dict((p[0], 1) for p in PHASES) else extra)[name] = (
            cfg, {"old": (old, old.get_state(), OldController), "new": (new, new.get_state(), None)})
    print(f"yes2 closed loop, old = {args.old} (FMU {old_path.parent.name}), new = this tree; "
          f"load {os.getloadavg()[0]:.2f}")
    ok = True
    print("identity (scalar outputs and commands every step):")
    for name, (cfg, paths) in {**plants, **extra}.items():
        out = {}
        for label, (plant, s0, ctl) in paths.items():
            plant.set_state(s0)
            out[label] = fly(cfg, plant, ctl, keep=True)
        same = np.array_equal(out["old"][1], out["new"][1], equal_nan=True) and out["old"][2] == out["new"][2]
        ok &= same
        print(f"  {name:20s} {cfg.n_steps():6d} steps  {'identical' if same else 'DIFFER'}")
    best = {}
    for _ in range(args.repeats):
        for name, (cfg, paths) in plants.items():
            for label, (plant, s0, ctl) in paths.items():
                plant.set_state(s0)
                cpu, *_ = fly(cfg, plant, ctl, keep=False)
                best[(name, label)] = min(best.get((name, label), math.inf), cpu / cfg.n_steps())
    print(f"CPU per step, minimum of {args.repeats} interleaved repeats:")
    for name, *_ in PHASES:
        o, n = best[(name, "old")], best[(name, "new")]
        print(f"  {name:20s} old {1e6 * o:7.1f} us  new {1e6 * n:7.1f} us  ratio {n / o:.3f}")
    print("RESULT " + json.dumps({"identity": ok, "us_per_step": {k: {lab: 1e6 * v for (nm, lab), v in best.items()
                                                                    if nm == k} for k, *_ in PHASES}}))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
