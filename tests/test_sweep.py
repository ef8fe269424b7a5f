"""``tether sweep``: grid evaluation on the real closed loop, CSV/JSON grid, heat-map figure."""
import csv
import json
import subprocess
import sys

import numpy as np
import pytest
from cli_helpers import tether_here
from matplotlib.colors import LogNorm

from optimisation.sweep import best_cell, plot_heatmap
from optimisation.executor import config_to_item, evaluate_config
from cosim.config import RunConfig


def tether(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "tether_cli.main", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_sweep_grid_files_and_heatmap(tmp_path):
    p = tether("sweep", "backswing", "--t-end", "20", "--k1n", "-0.5:0:3", "--k2n", "0,25,100",
               "--workers", "2", "--mark", "-0.5", "25", "-o", str(tmp_path))
    assert p.returncode == 0, p.stderr
    assert "9 closed-loop runs" in p.stdout and "best cell" in p.stdout
    rows = list(csv.DictReader(open(tmp_path / "sweep_backswing.csv")))
    assert len(rows) == 9 and all(r["diverged"] == "0" for r in rows)
    assert [float(r["k1n"]) for r in rows[::3]] == [-0.5, -0.25, 0.0]
    assert [float(r["k2n"]) for r in rows[:3]] == [0.0, 25.0, 100.0]
    g = json.loads((tmp_path / "sweep_backswing.json").read_text())
    J = np.array(g["J_L"], float)
    assert J.shape == (3, 3) and np.all(J > 0) and g["criterion"] == "J_L"
    assert np.array(g["J_E"], float).shape == (3, 3)
    assert float(rows[5]["J_L"]) == J[1, 2]
    # a cell is exactly the run of those gains (same closed loop as the optimiser)
    cfg = RunConfig(scenario="backswing", t_end=20.0).with_normalised_gains(-0.25, 100.0)
    assert evaluate_config(config_to_item(cfg))["J_L"] == J[1, 2]
    # the criterion depends on the gains, and the best cell is the minimum
    assert J.max() / J.min() > 1.0001
    i, j = np.unravel_index(np.argmin(J), J.shape)
    assert g["best"]["index"] == [int(i), int(j)]
    assert (tmp_path / "sweep_backswing.png").read_bytes()[:4] == b"\x89PNG"


def test_heatmap_figure_shows_the_grid_log_scale_and_diverged_cells():
    k1, k2 = [-0.5, 0.0, 0.5], [0.0, 10.0, 100.0, 1000.0]
    J = np.array([[3.0, 2.0, 1.5, np.nan], [3.1, 2.2, 1.0, np.nan], [3.3, 2.5, 2.0, 5.0]]) * 1e4
    div = np.isnan(J)
    grid = {"scenario": "backswing", "k1n": k1, "k2n": k2, "J_L": J, "J_E": J, "diverged": div,
            "diverged_at": np.where(div, 12.0, np.nan)}
    fig = plot_heatmap(grid, "J_L", marks=[(0.1, 50.0)])
    ax = fig.axes[0]
    mesh = ax.collections[0]
    assert isinstance(mesh.norm, LogNorm)
    assert mesh.norm.vmin == pytest.approx(1e4) and mesh.norm.vmax == pytest.approx(5e4)
    data = np.ma.getdata(mesh.get_array()).reshape(J.shape)
    mask = np.ma.getmaskarray(mesh.get_array()).reshape(J.shape)
    assert np.array_equal(mask, div) and np.allclose(data[~div], J[~div])
    crosses = [c for c in ax.collections[1:] if len(c.get_offsets()) == int(div.sum())]
    # one equal cell per grid value: positions are (k2 index, k1 index), ticks carry the values
    assert crosses and sorted(map(tuple, crosses[0].get_offsets())) == [(3.0, 0.0), (3.0, 1.0)]
    star = [l for l in ax.lines if l.get_label() == "best cell"][0]
    assert (star.get_xdata()[0], star.get_ydata()[0]) == (2.0, 1.0)
    mark = [l for l in ax.lines if l.get_label().startswith("mark")][0]
    assert mark.get_xdata()[0] == pytest.approx(1 + 40 / 90) and mark.get_ydata()[0] == pytest.approx(1.2)
    paper = [l for l in ax.lines if l.get_label().startswith("paper")][0]
    assert paper.get_xdata()[0] == pytest.approx(2 + 1.08 / 900) and paper.get_ydata()[0] == pytest.approx(0.45)
    assert [t.get_text() for t in ax.get_xticklabels()] == ["0", "10", "100", "1000"]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["-0.5", "0", "0.5"]
    assert "1.000" in [t.get_text() for t in ax.texts]  # cells annotated with J/J_best
    assert ax.get_xlabel() == "$k_2/d_1$" and ax.get_ylabel() == "$k_1/c_1$"
    assert len(fig.axes) == 2  # the colour bar
    assert best_cell(grid, "J_L")["index"] == [1, 2]


def test_diverged_runs_are_marked_not_fatal(tmp_path):
    # an explicit RK4 step far above the stability limit (~0.08 s): every run diverges
    p = tether("sweep", "backswing", "--t-end", "5", "--step", "0.5", "--set", "max_step=0.5",
               "--k1n", "0:0:1", "--k2n", "0,10", "--workers", "0", "-o", str(tmp_path))
    assert p.returncode == 0, p.stderr
    assert "every cell diverged" in p.stdout and "Traceback" not in p.stderr
    rows = list(csv.DictReader(open(tmp_path / "sweep_backswing.csv")))
    assert [r["diverged"] for r in rows] == ["1", "1"] and all(r["J_L"] == "" for r in rows)
    assert all(0.0 <= float(r["diverged_at"]) < 5.0 for r in rows)
    g = json.loads((tmp_path / "sweep_backswing.json").read_text())
    assert g["J_L"] == [[None, None]] and g["best"] is None


@pytest.mark.parametrize("args, word", [(["--k1n", "0:1", "--k2n", "0:10:3"], "--k1n"),
                                        (["--k1n", "0:1:2", "--k2n", "0:10:3", "--k1", "3"], "--k1n A:B:N"),
                                        (["--k1n", "0:1:2", "--k2n", "0:10:3", "--set", "M_P=-1"], "M_P")])
def test_bad_sweep_options(tmp_path, args, word):
    p = tether_here("sweep", "backswing", *args, "--workers", "0", "-o", str(tmp_path))
    assert p.returncode == 2 and word in p.stderr and "Traceback" not in p.stderr, p.stderr


def test_invalid_fmu_is_a_clear_error(tmp_path):
    bad = tmp_path / "bad.fmu"
    bad.write_text("not a zip")
    p = tether("sweep", "backswing", "--k1n", "0:1:2", "--k2n", "0:10:2", "--fmu", str(bad), "--workers", "2",
               "-o", str(tmp_path))
    assert p.returncode == 1 and "not a valid FMU" in p.stderr and "Traceback" not in p.stderr, p.stderr
