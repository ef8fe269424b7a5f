"""Compile the plant's numba kernels ahead of their first use.

The kernels are compiled once per variant (vacuum; with the environment) and cached
(:mod:`fmu_tether.numba_cache`): the FMU's bundled copy in the user cache, the package's own copy
(:class:`fmu_tether.model.TetherModel` used in-process) next to its sources. A cold cache costs about
a minute of CPU per variant in the first process that steps a plant; two processes that start cold
at the same time both pay it. ``python -m fmu_tether.warm`` pays it once, up front (``tether
build-fmu --compile`` does the FMU part; the test script runs both parts side by side before the
suite). Usage::

    python -m fmu_tether.warm            # both: the FMU (n = 20) and the in-process model
    python -m fmu_tether.warm --fmu      # only the FMU's bundled kernels
    python -m fmu_tether.warm --model    # only the package's own kernels
"""
from __future__ import annotations

import argparse
import sys
import time

#: a case per compiled variant: vacuum (no environment) and J2 + drag (the environment's code)
CASES = (("stationkeeping", None),
         ("stationkeeping", {"gravity": "j2", "atmosphere": "exponential", "CdA_S": 1.0}))


def warm_fmu(n: int = 20, path=None) -> float:
    """Load TetherPlant.fmu (``path``, else the cached build for n beads) through fmpy and step
    each case once (the kernels' cache entries are written on the way; every copy of the same
    build shares them). Returns the seconds taken."""
    from .host import PlantFMU, ensure_fmu

    t0 = time.perf_counter()
    path = path if path is not None else ensure_fmu(n)
    for scenario, overrides in CASES:
        with PlantFMU(path, scenario, overrides) as plant:
            if not plant.step(0.0, 1.0):
                raise RuntimeError(f"warm-up step of {scenario} {overrides or ''} failed")
            plant.outputs()
            plant.sensors()
    return time.perf_counter() - t0


def warm_model(n: int = 20) -> float:
    """Step :class:`~fmu_tether.model.TetherModel` of each case once and call the bare kernel
    entry with its defaults. Returns the seconds taken."""
    import numpy as np

    from . import dynamics as dyn
    from . import layout as L
    from . import params as P
    from .model import TetherModel

    t0 = time.perf_counter()
    for scenario, overrides in CASES:
        m = TetherModel(P.resolve(scenario, overrides, n), n)
        if not m.advance(1.0, 0.0):
            raise RuntimeError(f"warm-up step of {scenario} {overrides or ''} failed")
        m.refresh_outputs()
    y = m.y.copy()
    dyn.rk4_advance(y, m.p, np.zeros(L.N_INPUT), n, 0.01, 1, dyn.make_buffers(n))
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fmu_tether.warm", description=__doc__.split("\n\n")[0])
    ap.add_argument("--fmu", action="store_true", help="compile the FMU's bundled kernels")
    ap.add_argument("--model", action="store_true", help="compile the package's own kernels")
    ap.add_argument("--n", type=int, default=20, help="beads of the FMU to load (default 20)")
    a = ap.parse_args(argv)
    both = not (a.fmu or a.model)
    if a.fmu or both:
        print(f"fmu_tether.warm: FMU kernels ready in {warm_fmu(a.n):.1f} s", flush=True)
    if a.model or both:
        print(f"fmu_tether.warm: in-process kernels ready in {warm_model(a.n):.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
