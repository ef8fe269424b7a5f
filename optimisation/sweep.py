"""The gain sweep behind ``tether sweep``: the criterion over a grid of gains.

Every grid point is a closed-loop run (through the same executor as the optimiser: local
processes or a Dask cluster). Writes, per scenario, ``sweep_<scenario>.csv`` (one row per
point), ``sweep_<scenario>.json`` (the grid as arrays) and ``sweep_<scenario>.png`` (a heat-map
of the criterion on a logarithmic colour scale, diverged cells marked with x, the best cell and
the paper's optimum marked).
"""
from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

from tqdm import tqdm

from cosim.config import RunConfig
from optimisation import optimise as optim
from optimisation.executor import config_to_item, evaluate_config


def parse_axis(text: str, name: str) -> np.ndarray:
    """``A:B:N`` (N points from A to B, linear), ``A:B:Nlog`` (geometric, A > 0) or ``a,b,c``."""
    try:
        if "," in text:
            vals = np.array([float(v) for v in text.split(",") if v.strip()])
        else:
            a, b, n = text.split(":")
            log = n.endswith("log")
            n = int(n[:-3] if log else n)
            if n < 1:
                raise ValueError
            if log:
                if float(a) <= 0 or float(b) <= 0:
                    raise ValueError
                vals = np.geomspace(float(a), float(b), n)
            else:
                vals = np.linspace(float(a), float(b), n)
    except ValueError:
        raise ValueError(f"--{name} expects A:B:N, A:B:Nlog (A, B > 0) or a comma list, not {text!r}") from None
    if vals.size == 0 or not np.all(np.isfinite(vals)):
        raise ValueError(f"--{name}: no finite values in {text!r}")
    if vals.size > 200:
        raise ValueError(f"--{name}: {vals.size} points is too many (at most 200)")
    return vals


def check_grid(configs: dict[str, RunConfig], k1n: np.ndarray, k2n: np.ndarray) -> None:
    """ValueError (one line, naming the gain, its grid value and the valid range) unless every
    cell's gains are controller parameters the controller accepts; checked before the sweep
    (the ranges are intervals, so the grid's corners decide)."""
    from cosim.config import controller_parameters

    for name, cfg in configs.items():
        for a in (float(np.min(k1n)), float(np.max(k1n))):
            for b in (float(np.min(k2n)), float(np.max(k2n))):
                try:
                    controller_parameters(cfg.with_normalised_gains(a, b))
                except ValueError as e:
                    raise ValueError(f"the grid cell k1/c1 = {a:g}, k2/d1 = {b:g} ({name}) is not a valid "
                                     f"controller setting: {e}") from None


def sweep(configs: dict[str, RunConfig], k1n: np.ndarray, k2n: np.ndarray, executor, evaluate=None) -> dict:
    """Evaluate every (scenario, k1n, k2n) in one batch; returns ``{scenario: grid dict}``."""
    evaluate = evaluate or evaluate_config
    keys, items = [], []
    for name, cfg in configs.items():
        for i, a in enumerate(k1n):
            for j, b in enumerate(k2n):
                keys.append((name, i, j))
                items.append(config_to_item(cfg.with_normalised_gains(float(a), float(b))))
    out = executor.map(evaluate, items)
    grids = {}
    for name in configs:
        grids[name] = {"scenario": name, "k1n": [float(v) for v in k1n], "k2n": [float(v) for v in k2n],
                       "J_L": np.full((k1n.size, k2n.size), np.nan), "J_E": np.full((k1n.size, k2n.size), np.nan),
                       "diverged": np.zeros((k1n.size, k2n.size), bool),
                       "diverged_at": np.full((k1n.size, k2n.size), np.nan)}
    for (name, i, j), r in zip(keys, out):
        g = grids[name]
        g["diverged"][i, j] = bool(r["diverged"])
        for c in ("J_L", "J_E"):
            v = r.get(c, math.nan)
            g[c][i, j] = v if (not r["diverged"] and v is not None and math.isfinite(v)) else np.nan
        if r.get("diverged_at") is not None:
            g["diverged_at"][i, j] = r["diverged_at"]
    return grids


def best_cell(grid: dict, criterion: str):
    J = grid[criterion]
    if np.all(np.isnan(J)):
        return None
    i, j = np.unravel_index(np.nanargmin(J), J.shape)
    return {"k1n": grid["k1n"][i], "k2n": grid["k2n"][j], criterion: float(J[i, j]), "index": [int(i), int(j)]}


def write_grid(grid: dict, criterion: str, stem: Path) -> list[Path]:
    """CSV (one row per point) and JSON (arrays; NaN -> null)."""
    rows = []
    for i, a in enumerate(grid["k1n"]):
        for j, b in enumerate(grid["k2n"]):
            da = float(grid["diverged_at"][i, j])
            rows.append([float(a), float(b), float(grid["J_L"][i, j]), float(grid["J_E"][i, j]),
                         int(grid["diverged"][i, j]), "" if math.isnan(da) else da])
    csv_path = stem.with_suffix(".csv")
    with open(csv_path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["k1n", "k2n", "J_L", "J_E", "diverged", "diverged_at"])
        for r in rows:
            w.writerow([repr(v) if isinstance(v, float) and math.isfinite(v) else ("" if isinstance(v, float) else v)
                        for v in r])

    def arr(a):
        return [[None if (isinstance(v, float) and math.isnan(v)) else v for v in row] for row in np.asarray(a).tolist()]

    js = {"scenario": grid["scenario"], "criterion": criterion, "k1n": grid["k1n"], "k2n": grid["k2n"],
          "J_L": arr(grid["J_L"]), "J_E": arr(grid["J_E"]), "diverged": np.asarray(grid["diverged"]).tolist(),
          "diverged_at": arr(grid["diverged_at"]), "best": best_cell(grid, criterion)}
    json_path = stem.with_suffix(".json")
    json_path.write_text(json.dumps(js, indent=1))
    return [csv_path, json_path]


def _index_of(values: np.ndarray, v: float) -> float | None:
    """Position of value v on an axis drawn with one equal cell per grid value (linear
    interpolation between neighbouring grid values); None outside the grid."""
    if values.size == 1:
        return 0.0 if v == values[0] else None
    order = np.argsort(values)
    vs = values[order]
    if v < vs[0] or v > vs[-1]:
        return None
    return float(np.interp(v, vs, order.astype(float)))


def plot_heatmap(grid: dict, criterion: str, path=None, marks=()):
    """Heat-map of the criterion over (k1/c1, k2/d1) on a log colour scale; returns the Figure.

    One equal cell per grid point (the axes are labelled with the grid values, so uneven grids
    such as 0, 10, 25, ... 1000 stay readable); each cell is annotated with J/J_best; diverged
    cells are grey with a red x; the best cell (star), the paper's optimum (circle) and any
    ``marks`` (diamonds) are placed by interpolation between the grid values."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # here: matplotlib only to draw
    from matplotlib.colors import LogNorm
    from matplotlib.figure import Figure

    k1, k2 = np.asarray(grid["k1n"], float), np.asarray(grid["k2n"], float)
    J = np.asarray(grid[criterion], float)
    fig = Figure(figsize=(1.6 + 0.62 * max(k2.size, 5), 1.5 + 0.45 * max(k1.size, 5)), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.set_facecolor("0.85")
    finite = J[np.isfinite(J)]
    if finite.size:
        lo, hi = float(finite.min()), float(finite.max())
        if hi <= lo:
            hi = lo * (1 + 1e-9)
        mesh = ax.pcolormesh(np.arange(k2.size + 1) - 0.5, np.arange(k1.size + 1) - 0.5, np.ma.masked_invalid(J),
                             norm=LogNorm(vmin=lo, vmax=hi), cmap="viridis", shading="flat")
        fig.colorbar(mesh, ax=ax, label=f"{criterion} [J s] (log scale)")
        if J.size <= 400:
            for i in range(k1.size):
                for j in range(k2.size):
                    if np.isfinite(J[i, j]):
                        ax.text(j, i, f"{J[i, j] / lo:.3f}", ha="center", va="center", fontsize=6,
                                color="white" if J[i, j] < math.sqrt(lo * hi) else "black")
    div = np.asarray(grid["diverged"], bool)
    if div.any():
        ii, jj = np.nonzero(div)
        ax.scatter(jj.astype(float), ii.astype(float), marker="x", color="red", s=40, label="diverged")
    b = best_cell(grid, criterion)
    if b:
        ax.plot(float(b["index"][1]), float(b["index"][0]), marker="*", color="white", mec="black", ms=14, ls="",
                label="best cell")
    pts = [((optim.PAPER_OPTIMUM[0], optim.PAPER_OPTIMUM[1]), dict(marker="o", mfc="none", mec="orange", ms=11, mew=2),
            "paper optimum (-0.275, 101.08)")]
    pts += [((m[0], m[1]), dict(marker="D", color="magenta", ms=7), f"mark ({m[0]:.4g}, {m[1]:.4g})") for m in marks]
    for (a, bb), style, label in pts:
        y, x = _index_of(k1, a), _index_of(k2, bb)
        if x is not None and y is not None:
            ax.plot(x, y, ls="", label=label, **style)
    ax.set_xticks(np.arange(k2.size), [f"{v:g}" for v in k2], fontsize=7)
    ax.set_yticks(np.arange(k1.size), [f"{v:g}" for v in k1], fontsize=7)
    ax.set_xlim(-0.5, k2.size - 0.5)
    ax.set_ylim(-0.5, k1.size - 0.5)
    ax.set_xlabel("$k_2/d_1$")
    ax.set_ylabel("$k_1/c_1$")
    ax.set_title(f"{criterion} over the gains: {grid['scenario']} (cells: {criterion}/best)", fontsize=10)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=4, fontsize=7, frameon=False)
    if path is not None:
        fig.savefig(str(path))
    return fig


def sweep_with_progress(configs, k1n, k2n, ex):
    """Grid by rows of k1n so a progress bar moves (each row is one parallel batch)."""
    grids = None
    with tqdm(total=len(k1n), desc="sweep", unit="row", file=sys.stderr) as bar:
        for i, a in enumerate(k1n):
            part = sweep(configs, np.array([a]), k2n, ex)
            if grids is None:
                grids = {n: {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in g.items()} for n, g in part.items()}
                for g in grids.values():
                    for key in ("J_L", "J_E", "diverged", "diverged_at"):
                        g[key] = np.repeat(g[key], len(k1n), axis=0)
                    g["k1n"] = [float(v) for v in k1n]
            for n, g in part.items():
                for key in ("J_L", "J_E", "diverged", "diverged_at"):
                    grids[n][key][i] = g[key][0]
            bar.update(1)
    return grids
