"""tether-sim from Python: one import, one call per job, results as data.

Each call is the library function the ``tether`` command of the same name runs, so a notebook
and the command give the same numbers bit for bit::

    import tether_sim as ts

    run = ts.simulate("backswing", gains={"k1n": -0.275, "k2n": 101.08})   # tether simulate
    run.criteria["J_L"]                  # J s, from the FMU
    run.outputs[["r_P", "u_P"]]          # pandas DataFrame indexed by t [s]; units in .attrs["units"]
    run.beads.sel(axis="u")              # xarray (t, bead, axis)
    run.plot()                           # the figures of tether analyse --plots
    opt = ts.optimise("backswing", t_end=200, maxiter=3, workers=0)         # tether optimise
    rel = ts.simulate("dynamic_release"); rel.mission["after"]["perigee_alt_P"]
    ts.entry(rel).landing                # tether entry: lat/lon of the landing
    ts.montecarlo("dynamic_release", runs=8, workers=0).runs                # tether montecarlo

Calls: :func:`simulate`, :func:`run_live` (``tether run``: two ROS 2 processes over DDS),
:func:`analyse`, :func:`entry`, :func:`optimise`, :func:`montecarlo`, :func:`animate`, and
:func:`config` / :func:`scenarios`. Results: :class:`Run`, :class:`Report`, :class:`Entry`,
:class:`Optimisation`, :class:`Aim`, :class:`MonteCarlo`. Errors: :class:`TetherError`
(``str(e)`` the command's one-line message, ``e.line`` its stderr line, ``e.exit_code``),
:class:`UsageError`, :class:`RunError`, :class:`DivergedError`, :class:`NotAvailableError`.
See ``docs/api.md``.
"""
from tether_sim.api import (GAIN_KEYS, RUN_OPTIONS, TetherWarning, analyse, animate, config, entry, montecarlo,
                            optimise, run_live, scenarios, simulate)
from tether_sim.errors import DivergedError, NotAvailableError, RunError, TetherError, UsageError
from tether_sim.results import Aim, Entry, MonteCarlo, Optimisation, Report, Run

__all__ = [
    "simulate", "run_live", "analyse", "entry", "optimise", "montecarlo", "animate", "config", "scenarios",
    "Run", "Report", "Entry", "Optimisation", "Aim", "MonteCarlo",
    "TetherError", "UsageError", "RunError", "DivergedError", "NotAvailableError", "TetherWarning",
    "GAIN_KEYS", "RUN_OPTIONS",
]
