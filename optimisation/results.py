"""The outputs of ``tether optimise``: the controller's parameter file (gains.yaml), the
history (history.json), the initial/optimised recordings and their overlay figure.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import yaml

from cosim.config import RunConfig, controller_parameters, segment_constants
from optimisation import optimise as optim



def gains_yaml(cfg: RunConfig, result: optim.OptimResult | None = None, node: str = "tether_controller") -> str:
    """ROS 2 parameter YAML for the controller node with ``cfg``'s law and gains
    (:func:`cosim.config.controller_parameters`, dumped by ``yaml.safe_dump``: every float reads
    back exactly, as a double), after comment lines with the normalised gains and the result."""
    c1, d1 = segment_constants(cfg.plant_values(), cfg.n)
    k1n, k2n = cfg.normalised_gains()
    lines = [f"# tether optimise {cfg.scenario}: gains for the ROS 2 winch controller",
             "# usage: tether-controller --ros-args --params-file gains.yaml",
             f"# normalised gains: k1/c1 = {k1n!r}, k2/d1 = {k2n!r}",
             f"#   (c1 = EA_T/l0 = {c1!r} N/m, d1 = D_T/l0 = {d1!r} N s/m, n = {cfg.n})"]
    if result is not None:
        lines += [f"# criterion {result.criterion}{' (robust worst case)' if result.robust else ''}: "
                  f"start {result.J_start!r}, optimum {result.J_opt!r}, ratio {result.ratio!r}",
                  f"# step {cfg.step!r} s, t_end {cfg.horizon()!r} s; paper optimum (-0.275, 101.08)"]
    params = controller_parameters(cfg)  # ValueError for a gain the controller would refuse
    body = yaml.safe_dump({node: {"ros__parameters": params}}, sort_keys=False)
    return "\n".join(lines) + "\n" + body


def write_outputs(outdir: Path, prob: optim.Problem, result: optim.OptimResult, record: bool = True,
                  log=print) -> dict:
    """gains.yaml, history.json and (``record``) the two recordings and the overlay."""
    outdir.mkdir(parents=True, exist_ok=True)
    cfg0 = prob.base.with_normalised_gains(*prob.start)
    cfg1 = prob.base.with_normalised_gains(result.k1n, result.k2n)
    paths = {"gains": outdir / "gains.yaml", "history": outdir / "history.json"}
    paths["gains"].write_text(gains_yaml(cfg1, result))
    info = {"problem": {"base": prob.base.to_dict(), "criterion": prob.criterion, "start": prob.start,
                        "bounds": prob.bounds, "scale": prob.scale, "fd": prob.fd, "fd_step": prob.fd_step,
                        "cases": [asdict(c) for c in prob.cases], "maxiter": prob.maxiter, "ftol": prob.ftol},
            "result": {k: v for k, v in result.to_json().items() if k != "history"},
            "history": result.history}
    if record:
        runs = {}
        for name, cfg in (("initial", cfg0), ("optimised", cfg1)):
            path = outdir / f"{name}.mcap"
            t0 = time.perf_counter()
            from cosim.loop import simulate  # here: the plant only when recordings are written

            r = simulate(cfg, record=str(path), progress=True)
            runs[name] = {"path": str(path), "J_E": r.J_E, "J_L": r.J_L, "diverged": r.diverged,
                          "wall": time.perf_counter() - t0}
            paths[name] = path
        info["recordings"] = runs
        try:
            paths["overlay"] = outdir / "overlay.png"
            from analysis.plots import plot_overlay  # matplotlib: only when the overlay is drawn

            plot_overlay(str(paths["initial"]), str(paths["optimised"]), str(paths["overlay"]),
                         labels=(f"initial ({prob.start[0]:g}, {prob.start[1]:g})",
                                 f"optimised ({result.k1n:.4g}, {result.k2n:.4g})"))
        except Exception as e:  # noqa: BLE001 - a figure must not lose the optimisation result
            log(f"tether optimise: overlay figure failed: {e}")
            paths.pop("overlay", None)
    paths["history"].write_text(json.dumps(_finite(info), indent=1, default=_json_default, allow_nan=False))
    return {k: str(v) for k, v in paths.items()}


def _finite(o):
    """Non-finite floats -> None (strict JSON), recursively."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    return o


def _json_default(o):
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, np.generic):
        return o.item()
    return str(o)
