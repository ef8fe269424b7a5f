"""SQP optimisation of the longitudinal winch gains (the paper's section 4).

Design variables: the normalised gains ``k1n = k1/c1`` and ``k2n = k2/d1`` (``c1 = EA_T/l0``,
``d1 = D_T/l0``, ``l0 = L_T/(n+1)``), default start (0, 10) and box [-0.5, 10] x [0, 1000] as in
the paper. SLSQP (scipy) works on scaled variables ``x = (k1n/0.5, k2n/100)`` (both O(1) where
the optimum lies) and on the scaled objective ``f = J/J(start)``.

Criteria (time integrals over [0, t_end], computed inside the FMU):

* ``J_L = int (0.5*M_P*(dd/dt)^2 + W_T) dt`` with ``d = |x_P - x_S|`` — the longitudinal
  criterion (default; docs/optimisation.md explains why: it keeps only the longitudinal vibration);
* ``J_E = int (0.5*M_P*|v_P - Omega x R_P|^2 + W_T) dt`` — the paper's energy criterion taken
  literally (dominated by the swing's own kinetic energy, hence nearly flat in the gains).

``W_T = 0.5*(EA_T/L_T)*dl_P^2`` [J] with ``dl_P`` the total tether stretch [m].

Gradients: finite differences on the fixed-step closed loop, the perturbed runs of one gradient
evaluated together through the executor (in parallel). The default forward step is 1e-2 in the
scaled variables (dk1n = 5e-3, dk2n = 1). Why that large: since the plant locates its slack/taut
switches inside the integration steps (docs/model.md, "Slack transitions"), the criterion as a function of the gains is
rough at about 4e-7 of J (measured on backswing, 50 s: a switch appearing in or leaving a step
changes the truncation error), up from 1e-9 with fixed sub-steps through the kink. At (k1n, k2n)
= (-0.3, 60), where the k2 slope is small, forward and central differences then agree to 1.9 % of
the gradient's norm with a 1e-2 step, against 6.8 % with the old 1e-3 step; at (0, 10) both agree
to 0.1 %. ``fd="central"`` removes the truncation error.

A diverged candidate (the plant's step failed, e.g. an unstable sampled loop) never stops the
optimisation: its scaled criterion is ``DIVERGED_F * (2 - t_div/t_end)`` — a large finite value
(100x the start's) that grows the earlier the run diverged, so SLSQP's line search backs off.

Robust mode: the worst case over a set of perturbed scenarios (initial angle, extra strain,
payload mass, communication step), each criterion scaled by its own value at the start:
``min_k max_i J_i(k)/J_i(k_start)``, solved in epigraph form (``min s`` subject to
``s >= J_i/J_i0`` for every scenario) so that SLSQP sees smooth functions.
"""
from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Callable, Sequence

import numpy as np

from cosim.config import DEFAULT_K1N, DEFAULT_K2N, RunConfig
from optimisation.executor import Executor, config_to_item, evaluate_config

CRITERIA = {
    "J_L": "int (0.5*M_P*(dd/dt)^2 + W_T) dt, d = |x_P - x_S| (longitudinal criterion) [J s]",
    "J_E": "int (0.5*M_P*|v_P - Omega x R_P|^2 + W_T) dt (the paper's energy criterion) [J s]",
}
DEFAULT_START = (DEFAULT_K1N, DEFAULT_K2N)
DEFAULT_BOUNDS = ((-0.5, 10.0), (0.0, 1000.0))
DEFAULT_SCALE = (0.5, 100.0)
DEFAULT_FD_STEP = 1.0e-2
DIVERGED_F = 100.0
PAPER_OPTIMUM = (-0.275, 101.08)
MARGIN = 0.10
#: stop when the best criterion improved by less than ftol over this many iterations
STALL_ITERATIONS = 3


class _Stalled(Exception):
    pass


@dataclass
class Case:
    """One scenario of the objective: plant overrides and communication step over the base run."""

    name: str
    overrides: dict = field(default_factory=dict)
    step: float | None = None  # None = the base run's step

    def config(self, base: RunConfig, k1n: float, k2n: float) -> RunConfig:
        changes = {"overrides": {**base.overrides, **self.overrides}} if self.overrides else {}
        if self.step is not None:
            changes["step"] = self.step
        return replace(base, **changes).with_normalised_gains(k1n, k2n)


def robust_cases(base: RunConfig) -> list[Case]:
    """The default perturbed scenarios of ``--robust`` (8, so that 2 or 4 workers stay busy):
    nominal; initial angle theta_0 +-0.1 rad; extra strain strain_0 x0.5 and x1.5 (+-1e-4 when
    it is 0); payload mass M_P +-20 %; communication step x2."""
    v = base.plant_values()
    th, st, mp = v["theta_0"], v["strain_0"], v["M_P"]
    s_lo, s_hi = (0.5 * st, 1.5 * st) if st != 0 else (-1e-4, 1e-4)
    return [
        Case("nominal"),
        Case(f"theta_0={th - 0.1:g}", {"theta_0": th - 0.1}),
        Case(f"theta_0={th + 0.1:g}", {"theta_0": th + 0.1}),
        Case(f"strain_0={s_lo:g}", {"strain_0": s_lo}),
        Case(f"strain_0={s_hi:g}", {"strain_0": s_hi}),
        Case(f"M_P={0.8 * mp:g}", {"M_P": 0.8 * mp}),
        Case(f"M_P={1.2 * mp:g}", {"M_P": 1.2 * mp}),
        Case(f"step={2 * base.step:g}", step=2 * base.step),
    ]


@dataclass
class Problem:
    """What to optimise. ``base`` gives everything but the gains (scenario, horizon, step, ...)."""

    base: RunConfig
    criterion: str = "J_L"
    start: tuple[float, float] = DEFAULT_START
    bounds: tuple[tuple[float, float], tuple[float, float]] = DEFAULT_BOUNDS
    scale: tuple[float, float] = DEFAULT_SCALE
    fd_step: float = DEFAULT_FD_STEP
    fd: str = "forward"
    cases: list[Case] = field(default_factory=lambda: [Case("nominal")])
    maxiter: int = 40
    ftol: float = 1e-7

    def check(self) -> "Problem":
        if self.criterion not in CRITERIA:
            raise ValueError(f"criterion must be one of {', '.join(CRITERIA)}, not {self.criterion!r}")
        if self.base.law != "longitudinal":
            raise ValueError("the optimiser tunes the longitudinal law's k1, k2: use --law longitudinal")
        (a1, b1), (a2, b2) = self.bounds
        if not all(math.isfinite(v) for v in (a1, b1, a2, b2)) or not (a1 < b1 and a2 < b2):
            raise ValueError(f"bounds must be finite with lower < upper, not {self.bounds}")
        k1, k2 = self.start
        if not (a1 <= k1 <= b1 and a2 <= k2 <= b2):
            raise ValueError(f"start ({k1:g}, {k2:g}) lies outside the bounds {self.bounds}")
        if not all(s > 0 and math.isfinite(s) for s in self.scale):
            raise ValueError(f"scale must be > 0, not {self.scale}")
        if not (0 < self.fd_step < 0.5):
            raise ValueError(f"fd_step must be in (0, 0.5), not {self.fd_step}")
        if self.fd not in ("forward", "central"):
            raise ValueError("fd must be 'forward' or 'central'")
        if not self.cases:
            raise ValueError("need at least one case")
        self.base.validate()
        return self

    # scaled <-> normalised gains
    def to_x(self, k) -> np.ndarray:
        return np.asarray(k, float) / np.asarray(self.scale)

    def to_k(self, x) -> tuple[float, float]:
        k = np.asarray(x, float) * np.asarray(self.scale)
        return float(k[0]), float(k[1])

    def x_bounds(self) -> list[tuple[float, float]]:
        return [(lo / s, hi / s) for (lo, hi), s in zip(self.bounds, self.scale)]


class Objective:
    """Criterion values of gain points over all cases, through an executor, with a cache.

    ``evaluate`` is the function the workers run on a work item (default
    :func:`optimisation.executor.evaluate_config`, the real closed loop).
    """

    def __init__(self, problem: Problem, executor: Executor, evaluate: Callable = evaluate_config,
                 log: Callable[[str], None] | None = None):
        self.p = problem.check()
        self.ex = executor
        self.evaluate = evaluate
        self.cache: dict[tuple, dict] = {}
        self.evaluations = 0
        self.batches = 0
        self.eval_wall = 0.0
        self.run_wall = 0.0  # sum of the runs' own wall times, as the workers measured them
        self.log = log
        self.J0 = None  # criterion per case at the start

    def _key(self, k1n, k2n, i):
        return (float(k1n), float(k2n), i)

    def results(self, points: Sequence[tuple[float, float]]) -> list[list[dict]]:
        """Raw result dicts, ``[point][case]``; uncached runs go to the executor in one batch."""
        todo, items = [], []
        for k in points:
            for i, c in enumerate(self.p.cases):
                key = self._key(k[0], k[1], i)
                if key not in self.cache and key not in todo:
                    todo.append(key)
                    items.append(config_to_item(c.config(self.p.base, k[0], k[1])))
        if items:
            t0 = time.perf_counter()
            out = self.ex.map(self.evaluate, items)
            self.eval_wall += time.perf_counter() - t0
            self.evaluations += len(items)
            self.batches += 1
            for key, r in zip(todo, out):
                self.cache[key] = r
                self.run_wall += float(r.get("wall", 0.0) or 0.0)
        return [[self.cache[self._key(k[0], k[1], i)] for i in range(len(self.p.cases))] for k in points]

    def horizon(self, i: int) -> float:
        c = self.p.cases[i]
        return c.config(self.p.base, 0.0, 0.0).horizon()

    def scaled(self, r: dict, i: int) -> float:
        """J/J0 of one case, or the divergence penalty."""
        J = r.get(self.p.criterion, math.nan)
        if r.get("diverged") or not math.isfinite(J):
            t_div = r.get("diverged_at")
            frac = min(max(float(t_div) / self.horizon(i), 0.0), 1.0) if t_div is not None else 0.0
            return DIVERGED_F * (2.0 - frac)
        return float(J) / self.J0[i]

    def start(self) -> list[dict]:
        """Evaluate the start point and fix the scale J0 (ValueError if it diverges)."""
        res = self.results([self.p.start])[0]
        bad = [(c.name, r.get("message", "")) for c, r in zip(self.p.cases, res)
               if r.get("diverged") or not math.isfinite(r.get(self.p.criterion, math.nan))]
        if bad:
            raise ValueError("the start gains (%g, %g) diverge in %s; choose another --start"
                             % (*self.p.start, "; ".join(f"{n} ({m})" if m else n for n, m in bad)))
        self.J0 = [float(r[self.p.criterion]) for r in res]
        if not all(J > 0 for J in self.J0):
            raise ValueError(f"criterion {self.p.criterion} at the start is not positive: {self.J0}")
        return res

    def f_cases(self, points) -> np.ndarray:
        """Scaled criteria ``[point, case]`` at normalised gain points."""
        res = self.results(points)
        return np.array([[self.scaled(r, i) for i, r in enumerate(row)] for row in res])

    # ---- finite-difference gradient in the scaled variables
    def fd_points(self, x: np.ndarray, step: float | None = None, fd: str | None = None):
        """Perturbed points (scaled x) of a gradient at x and the signed steps used."""
        step = self.p.fd_step if step is None else step
        fd = fd or self.p.fd
        lo_hi = self.p.x_bounds()
        pts, steps = [], []
        for j in range(len(x)):
            e = np.zeros(len(x))
            if fd == "central":
                h = step
                e[j] = h
                pts += [x + e, x - e]
                steps.append(h)
            else:
                h = step if x[j] + step <= lo_hi[j][1] else -step  # stay inside the box
                e[j] = h
                pts.append(x + e)
                steps.append(h)
        return pts, steps

    def grad_cases(self, x: np.ndarray, step: float | None = None, fd: str | None = None):
        """(f[case], df/dx[case, j]) at scaled x, all perturbed runs in one parallel batch."""
        fd = fd or self.p.fd
        pts, steps = self.fd_points(x, step, fd)
        ks = [self.p.to_k(x)] + [self.p.to_k(q) for q in pts]
        F = self.f_cases(ks)
        f0 = F[0]
        G = np.zeros((len(self.p.cases), len(x)))
        for j, h in enumerate(steps):
            if fd == "central":
                G[:, j] = (F[1 + 2 * j] - F[2 + 2 * j]) / (2 * h)
            else:
                G[:, j] = (F[1 + j] - f0) / h
        return f0, G


def make_problem(base: RunConfig, *, criterion: str = "J_L", start=DEFAULT_START, bounds=DEFAULT_BOUNDS,
                 scale=DEFAULT_SCALE, fd_step: float = DEFAULT_FD_STEP, fd: str = "forward", maxiter: int = 40,
                 ftol: float = 1e-7, robust: bool = False) -> Problem:
    """The checked :class:`Problem` of ``tether optimise`` (and :func:`tether_sim.optimise`):
    ``start`` (k1/c1, k2/d1), ``bounds`` ((lo, hi), (lo, hi)) or (lo1, hi1, lo2, hi2) of k1/c1 and
    k2/d1, ``scale`` (S1, S2), ``robust``: the 8 :func:`robust_cases`. ValueError on bad input."""
    b = [float(v) for v in np.asarray(bounds, float).reshape(-1)]
    if len(b) != 4:
        raise ValueError(f"bounds must be four numbers K1N_LO K1N_HI K2N_LO K2N_HI, not {bounds!r}")
    prob = Problem(base=base, criterion=criterion, start=tuple(float(v) for v in start),
                   bounds=((b[0], b[1]), (b[2], b[3])), scale=tuple(float(v) for v in scale), fd_step=fd_step,
                   fd=fd, maxiter=maxiter, ftol=ftol)
    if robust:
        prob.cases = robust_cases(base)
    if maxiter < 1:
        raise ValueError("--maxiter must be >= 1")
    return prob.check()


@dataclass
class OptimResult:
    criterion: str
    robust: bool
    cases: list[str]
    start: tuple[float, float]
    k1n: float
    k2n: float
    k1: float  # N/m
    k2: float  # N s/m
    J_start: float  # criterion at the start (nominal case; worst scaled value in robust mode)
    J_opt: float
    ratio: float  # J_opt / J_start (robust: worst-case scaled criterion)
    success: bool
    message: str
    iterations: int
    evaluations: int
    wall: float
    at_bound: list[str]
    margin: dict
    history: list[dict]
    case_ratios: list[float]
    executor: str = ""
    run_wall: float = 0.0  # s, sum of the runs' wall times inside the workers
    batches: int = 0  # executor.map calls

    def summary(self) -> str:
        c = self.criterion
        if self.robust:
            head = [f"criterion {c}, robust: worst case of {c}_i/{c}_i(start) over {len(self.cases)} scenarios "
                    f"({', '.join(self.cases)})",
                    f"start     k1/c1 = {self.start[0]:.6g}, k2/d1 = {self.start[1]:.6g}: worst ratio 1 (by definition)",
                    f"optimum   k1/c1 = {self.k1n:.6g}, k2/d1 = {self.k2n:.6g} (k1 = {self.k1:.6g} N/m, "
                    f"k2 = {self.k2:.6g} N s/m): worst ratio {self.ratio:.6f}",
                    "ratios per scenario: " + ", ".join(f"{n} {v:.6f}" for n, v in zip(self.cases, self.case_ratios))]
        else:
            head = [f"criterion {c}",
                    f"start     k1/c1 = {self.start[0]:.6g}, k2/d1 = {self.start[1]:.6g}: {c} = {self.J_start:.8g}",
                    f"optimum   k1/c1 = {self.k1n:.6g}, k2/d1 = {self.k2n:.6g} (k1 = {self.k1:.6g} N/m, "
                    f"k2 = {self.k2:.6g} N s/m): {c} = {self.J_opt:.8g}"]
        lines = head + [
            f"ratio optimised/initial = {self.ratio:.6f}   (paper's optimum: k1/c1 = {PAPER_OPTIMUM[0]}, "
            f"k2/d1 = {PAPER_OPTIMUM[1]})",
            f"SLSQP: {'converged' if self.success else 'NOT converged'} ({self.message}), {self.iterations} iterations, "
            f"{self.evaluations} closed-loop runs, {self.wall:.1f} s wall on {self.executor}",
        ]
        if self.at_bound:
            lines.append("at bound: " + ", ".join(self.at_bound))
        m = ", ".join(f"{k}: {v['rel_increase']:+.3e}{'' if v['inside_bounds'] else ' (outside the bounds)'}"
                      for k, v in self.margin.items())
        lines.append(f"margin (relative change of the criterion at +-{MARGIN:.0%} of each gain): {m}")
        return "\n".join(lines)

    def to_json(self) -> dict:
        return asdict(self)


def _margin_points(k1n, k2n, problem: Problem):
    pts = {}
    for name, idx in (("k1/c1", 0), ("k2/d1", 1)):
        for sgn in (-1, 1):
            k = [k1n, k2n]
            d = MARGIN * abs(k[idx]) if k[idx] != 0 else MARGIN * problem.scale[idx]
            k[idx] = k[idx] + sgn * d
            pts[f"{name} {'-' if sgn < 0 else '+'}{MARGIN:.0%}"] = (k[0], k[1])
    return pts


class _Res:
    def __init__(self, x, success, message, nit):
        self.x, self.success, self.message, self.nit = x, success, message, nit


def _run(call, history, p: Problem):
    try:
        r = call()
        return _Res(np.asarray(r.x), bool(r.success), str(r.message), int(r.nit))
    except _Stalled:
        best = min(history, key=lambda h: h["f"])
        return _Res(p.to_x((best["k1n"], best["k2n"])), True,
                    f"stopped: best criterion changed by < ftol = {p.ftol:g} (relative) over the last "
                    f"{STALL_ITERATIONS} iterations", len(history) - 1)


def optimise(problem: Problem, executor: Executor, evaluate: Callable = evaluate_config,
             progress: bool = True, log: Callable[[str], None] | None = None) -> OptimResult:
    """Run SLSQP from ``problem.start``; every evaluation goes through ``executor``."""
    log = log or (lambda s: print(s, flush=True))
    say = log if progress else (lambda s: None)
    t0 = time.perf_counter()
    obj = Objective(problem, executor, evaluate)
    p = obj.p
    robust = len(p.cases) > 1
    obj.start()
    history: list[dict] = []
    nvar = 2
    xb = p.x_bounds()

    def clip(x):
        return np.array([min(max(v, lo), hi) for v, (lo, hi) in zip(x[:nvar], xb)])

    def record(x, F, G, kind):
        k = p.to_k(x)
        if history and (history[-1]["k1n"], history[-1]["k2n"]) == k:
            return  # SLSQP reports its last iterate twice
        worst = float(np.max(F))
        g = G[int(np.argmax(F))] if robust else G[0]
        h = {"iteration": len(history), "k1n": k[0], "k2n": k[1], "f": worst,
             "criterion": worst * (obj.J0[0] if not robust else 1.0),
             "f_cases": [float(v) for v in F], "grad": [float(v) for v in g],
             "grad_norm": float(np.linalg.norm(g)), "evaluations": obj.evaluations,
             "wall": time.perf_counter() - t0, "kind": kind}
        history.append(h)
        crit = f"{p.criterion} = {h['criterion']:.8g}" if not robust else f"worst J/J0 = {worst:.6f}"
        say(f"iter {h['iteration']:3d}  k1/c1 = {k[0]:+.6f}  k2/d1 = {k[1]:10.4f}  {crit}  "
            f"f = {worst:.6f}  |grad| = {h['grad_norm']:.3e}  runs = {obj.evaluations}")
        # stall: finite-difference noise keeps SLSQP's KKT test from passing (min-max kinks);
        # stop when the best value has not improved by ftol for STALL_ITERATIONS iterations
        if len(history) > STALL_ITERATIONS:
            before = min(q["f"] for q in history[:-STALL_ITERATIONS])
            recent = min(q["f"] for q in history[-STALL_ITERATIONS:])
            if before - recent < p.ftol * abs(before):
                raise _Stalled()

    from scipy.optimize import minimize  # here, not at import: 0.8 s that --help and refusals skip

    if not robust:
        def fun(x):
            return float(obj.f_cases([p.to_k(clip(x))])[0, 0])

        def jac(x):
            return obj.grad_cases(clip(x))[1][0]

        def callback(xk, *a):
            xk = clip(xk)
            F, G = obj.grad_cases(xk)  # cached: SLSQP evaluated the gradient there
            record(xk, F, G, "iterate")

        x0 = p.to_x(p.start)
        F0, G0 = obj.grad_cases(x0)
        record(x0, F0, G0, "start")
        res = _run(lambda: minimize(fun, x0, jac=jac, method="SLSQP", bounds=xb, callback=callback,
                                    options={"maxiter": p.maxiter, "ftol": p.ftol}), history, p)
        x_opt = clip(res.x)
    else:
        # epigraph: z = (x1, x2, s); min s  s.t.  s - f_i(x) >= 0
        def fun(z):
            return float(z[nvar])

        def fun_jac(z):
            g = np.zeros(nvar + 1)
            g[nvar] = 1.0
            return g

        def cons(z):
            return z[nvar] - obj.f_cases([p.to_k(clip(z))])[0]

        def cons_jac(z):
            _, G = obj.grad_cases(clip(z))
            J = np.zeros((len(p.cases), nvar + 1))
            J[:, :nvar] = -G
            J[:, nvar] = 1.0
            return J

        def callback(zk, *a):
            xk = clip(zk)
            F, G = obj.grad_cases(xk)
            record(xk, F, G, "iterate")

        x0 = p.to_x(p.start)
        F0, G0 = obj.grad_cases(x0)
        record(x0, F0, G0, "start")
        z0 = np.concatenate([x0, [float(np.max(F0))]])
        res = _run(lambda: minimize(fun, z0, jac=fun_jac, method="SLSQP",
                                    bounds=xb + [(0.0, None)], callback=callback,
                                    constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
                                    options={"maxiter": p.maxiter, "ftol": p.ftol}), history, p)
        x_opt = clip(res.x)

    # best point seen (SLSQP's last iterate normally; guard against a final bad line search)
    k_opt = p.to_k(x_opt)
    F_opt = obj.f_cases([k_opt])[0]
    if history:
        best = min(history, key=lambda h: h["f"])
        if best["f"] < float(np.max(F_opt)) * (1 - 1e-12):
            k_opt = (best["k1n"], best["k2n"])
            F_opt = obj.f_cases([k_opt])[0]

    # margin: criterion at +-10 % of each gain (one batch)
    mpts = _margin_points(*k_opt, p)
    Fm = obj.f_cases(list(mpts.values()))
    f_opt = float(np.max(F_opt))
    margin = {}
    for (name, k), row in zip(mpts.items(), Fm):
        fw = float(np.max(row))
        inside = all(lo <= v <= hi for v, (lo, hi) in zip(k, p.bounds))
        margin[name] = {"k1n": k[0], "k2n": k[1], "f": fw, "rel_increase": fw / f_opt - 1.0,
                        "criterion": fw * obj.J0[0] if not robust else fw, "inside_bounds": inside}

    at_bound = []
    for name, v, (lo, hi), s in zip(("k1/c1", "k2/d1"), k_opt, p.bounds, p.scale):
        tol = 1e-6 * s
        if v <= lo + tol:
            at_bound.append(f"{name} = lower bound {lo:g}")
        elif v >= hi - tol:
            at_bound.append(f"{name} = upper bound {hi:g}")
    cfg_opt = p.base.with_normalised_gains(*k_opt)
    iters = int(getattr(res, "nit", len(history) - 1))
    return OptimResult(
        criterion=p.criterion, robust=robust, cases=[c.name for c in p.cases], start=tuple(p.start),
        k1n=k_opt[0], k2n=k_opt[1], k1=cfg_opt.gains["k1"], k2=cfg_opt.gains["k2"],
        J_start=obj.J0[0] if not robust else 1.0,
        J_opt=float(F_opt[0] * obj.J0[0]) if not robust else f_opt,
        ratio=f_opt, success=bool(res.success), message=str(res.message), iterations=iters,
        evaluations=obj.evaluations, wall=time.perf_counter() - t0, at_bound=at_bound,
        margin=margin, history=history, case_ratios=[float(v) for v in F_opt],
        executor=executor.describe(), run_wall=obj.run_wall, batches=obj.batches)
