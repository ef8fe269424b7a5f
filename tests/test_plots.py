"""The figures: axes, labels and line data checked through the returned Figure objects."""
import math
from pathlib import Path

import numpy as np
import pytest

from analysis import plots
from analysis.report import load_run

REC = Path(__file__).resolve().parent.parent / "recordings"
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def runs():
    return {name: load_run(REC / f"{name}.mcap") for name in
            ("stationkeeping", "swing3d", "backswing_initial", "backswing_optimised")}


def _lines(ax):
    return {ln.get_label(): ln for ln in ax.get_lines()}


def test_swing_figure(runs, tmp_path):
    run = runs["swing3d"]
    out = tmp_path / "swing.png"
    fig = plots.plot_swing(run, out)
    assert out.read_bytes()[:8] == PNG
    axes = fig.axes
    assert len(axes) == 4
    assert [a.get_ylabel() for a in axes] == ["depth $r_P$ [km]", "in-plane $u$ [km]", "out-of-plane $w$ [km]",
                                             "payload angles [rad]"]
    assert axes[-1].get_xlabel() == "orbits $N$"
    o = run.outputs
    N = o["t"] * run.omega_orb / (2 * math.pi)
    depth = axes[0].get_lines()[0]
    assert np.array_equal(depth.get_xdata(), N) and np.allclose(depth.get_ydata(), o["r_P"] / 1e3)
    assert N[-1] == pytest.approx(2.0, abs=0.01)
    for ax, q in ((axes[1], "u"), (axes[2], "w")):
        ls = _lines(ax)
        assert set(ls) == {"payload", "bead 7", "bead 14"}
        assert np.allclose(ls["payload"].get_ydata(), o[f"{q}_P"] / 1e3)
        assert np.allclose(ls["bead 14"].get_ydata(), run.beads[q][:, 13] / 1e3)
        # bead 14 swings less than the payload, bead 7 less than bead 14 (a straight-ish tether)
        amp = {k: np.ptp(v.get_ydata()) for k, v in ls.items()}
        assert amp["bead 7"] < amp["bead 14"] < amp["payload"]
    ang = _lines(axes[3])
    assert np.allclose(ang[r"$\beta_P$ (pitch)"].get_ydata(), o["beta_P"])
    assert np.max(np.abs(ang[r"$\beta_P$ (pitch)"].get_ydata())) > math.pi / 2  # the tumbling shows


def test_stationkeeping_and_energy_figures(runs, tmp_path):
    run = runs["stationkeeping"]
    fig = plots.plot_stationkeeping(run, tmp_path / "sk.png")
    assert len(fig.axes) == 2 and (tmp_path / "sk.png").read_bytes()[:8] == PNG
    a1, a2 = fig.axes
    r = a1.get_lines()[0].get_ydata()
    assert r.min() == pytest.approx(run.outputs["r_P"].min() / 1e3) and r.max() == pytest.approx(run.outputs["r_P"].max() / 1e3)
    ls = _lines(a2)
    assert "payload $u_P$" in ls and "bead 25 $u_{25}$" in ls
    assert np.allclose(ls["bead 25 $u_{25}$"].get_ydata(), run.beads["u"][:, 24])
    assert np.max(np.abs(ls["bead 25 $u_{25}$"].get_ydata())) < 200.0  # transverse, not the depth
    fig = plots.plot_energy(run, tmp_path / "e.png")
    (ax,) = fig.axes
    ls = _lines(ax)
    assert np.array_equal(ls["$W_T$"].get_ydata(), run.outputs["W_T"])
    env = [v for k, v in ls.items() if k.startswith("vibration envelope")]
    assert len(env) == 1 and env[0].get_ydata().max() <= np.ptp(run.outputs["W_T"])


def test_overlay_figure(runs, tmp_path):
    a, b = runs["backswing_initial"], runs["backswing_optimised"]
    out = tmp_path / "overlay.png"
    fig = plots.plot_overlay(a, b, out, labels=("initial", "optimised"))
    assert out.read_bytes()[:8] == PNG
    left, right = fig.axes
    assert left.get_ylabel() == "depth $r_P$ [km]" and right.get_ylabel() == "$W_T$ [J]"
    L, R = _lines(left), _lines(right)
    assert set(R) == {"$W_T$ initial", "$W_T$ optimised"}
    assert np.array_equal(R["$W_T$ initial"].get_ydata(), a.outputs["W_T"])
    assert np.array_equal(R["$W_T$ optimised"].get_ydata(), b.outputs["W_T"])
    x = L["$r_P$ initial"].get_xdata()
    assert x.min() >= 800.0 - 200.0 - 1e-9 and x.max() == pytest.approx(800.0)
    lf = L["low-frequency optimised"].get_ydata()
    raw = L["$r_P$ optimised"].get_ydata()
    assert np.max(np.abs(lf - raw)) < 0.05  # km: the low-frequency part follows the swing
    assert np.ptp(lf - raw) > 0  # and removes the vibration
    # paths work as well as loaded runs
    fig2 = plots.plot_overlay(REC / "backswing_initial.mcap", REC / "backswing_optimised.mcap")
    assert len(fig2.axes) == 2
    with pytest.raises(ValueError):
        plots.plot_overlay(a, b, labels=("one",))


def test_plot_run_picks_figures_by_scenario(runs, tmp_path):
    ps = plots.plot_run(runs["stationkeeping"], tmp_path)
    assert [p.name for p in ps] == ["stationkeeping_stationkeeping.png", "stationkeeping_energy.png"]
    ps = plots.plot_run(runs["backswing_initial"], tmp_path)
    assert [p.name for p in ps] == ["backswing_initial_swing.png", "backswing_initial_energy.png"]
    assert all(p.stat().st_size > 10_000 for p in ps)
    # the 800 s back-swing (0.14 orbits) is drawn over seconds; its zero out-of-plane motion stays flat
    fig = plots.plot_swing(runs["backswing_initial"])
    assert fig.axes[-1].get_xlabel() == "time $t$ [s]"
    assert fig.axes[0].get_lines()[0].get_xdata()[-1] == pytest.approx(800.0)
    assert fig.axes[2].get_ylim() == (-1e-3, 1e-3)
