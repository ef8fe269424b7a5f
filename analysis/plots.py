"""Figures in the style of the paper (Dignath & Schiehlen 2000, Figs. 3-5), from recorded runs.

Every function takes a *run* -- an :class:`analysis.report.RunData` (or anything with
``outputs`` = dict of arrays with ``t`` [s] and the scalar FMU outputs, ``beads`` = dict with
``t``, ``r``, ``u``, ``w`` of shape (samples, n) or None, ``omega_orb`` [rad/s], ``label``) or
a path to an MCAP recording -- draws with matplotlib's object API (no global pyplot state,
safe in worker processes), writes a PNG when ``path`` is given, and returns the
:class:`matplotlib.figure.Figure` so callers and tests can inspect axes and line data.

* :func:`plot_stationkeeping` -- depth r_P and in-plane transverse motion u over orbits (Fig. 3)
* :func:`plot_swing` -- the 3-D swing: depth, in-plane u and out-of-plane w of the payload and
  beads 7 and 14, payload angles beta_P, gamma_P (Fig. 4)
* :func:`plot_energy` -- tether elastic energy W_T over time with its vibration envelope
* :func:`plot_overlay` -- two runs (initial vs optimised gains): depth r_P around the cut-off
  with its low-frequency part, and W_T (Fig. 5)
* :func:`plot_deployment` -- a deployment mission: deployed length L(t), the swing angle
  (station-capsule chord from the local vertical), the winch-segment tension, and the capsule's
  path relative to the station in the orbital plane
* :func:`run_figures` / :func:`plot_run` -- the figures that fit a run's scenario (as Figures / into a directory)
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from analysis import metrics as M
from msgs_conv.files import check_target, staged_output
from analysis.report import is_deployment, load_run

SWING_BEADS = (7, 14)  # the paper's Fig. 4 particles
DPI = 110


def _as_run(run):
    if isinstance(run, (str, Path)):
        return load_run(run)
    return run


def _figure(nrows: int, ncols: int = 1, size=(8.0, 6.0), title: str | None = None):
    fig = Figure(figsize=size, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, sharex=True, squeeze=False)
    if title:
        fig.suptitle(title, fontsize=11)
    return fig, [a for row in axes for a in row]


def _save(fig: Figure, path, overwrite: bool = True) -> Figure:
    """Write ``fig`` to ``path`` (if given) as a PNG: staged beside it and moved into place
    complete (:func:`msgs_conv.files.staged_output`), never through a symbolic link nor over a
    folder or device; an existing regular file is replaced only with ``overwrite``."""
    if path is not None:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        with staged_output(p, overwrite, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=DPI, format="png")
    return fig


def _orbits(run, t):
    return np.asarray(t, float) * run.omega_orb / (2.0 * math.pi)


def _time_axis(run):
    """(function t -> x, x label): orbits N for runs of half an orbit or more (as the paper),
    seconds for shorter ones (the 800 s back-swing is 0.14 orbits)."""
    t = np.asarray(run.outputs["t"], float)
    if (t[-1] - t[0]) * run.omega_orb / (2.0 * math.pi) >= 0.5:
        return (lambda tt: _orbits(run, tt)), "orbits $N$"
    return (lambda tt: np.asarray(tt, float)), "time $t$ [s]"


def _floor_ylim(ax, data_km, floor: float = 1e-3) -> None:
    """Keep a (numerically) zero curve flat instead of blowing rounding noise up to full scale."""
    if np.ptp(np.concatenate([np.ravel(d) for d in data_km])) < floor:
        ax.set_ylim(-floor, floor)


def _bead_series(run, q: str, bead: int):
    """(t, values) of bead ``bead`` (1-based) quantity q in r/u/w, or None if not recorded."""
    b = run.beads
    if b is None or q not in b or len(b["t"]) == 0:
        return None
    arr = np.asarray(b[q], float)
    if arr.ndim != 2 or not 1 <= bead <= arr.shape[1]:
        return None
    return np.asarray(b["t"], float), arr[:, bead - 1]


def _title(run, what: str) -> str:
    return f"{what} -- {run.label}" if getattr(run, "label", "") else what


def plot_stationkeeping(run, path=None, bead: int | None = None) -> Figure:
    """Station-keeping response (paper Fig. 3): payload depth r_P [km] and in-plane transverse
    motion u [m] of the payload and of one bead (default: the middle one) over orbits N."""
    run = _as_run(run)
    o = run.outputs
    fig, (a1, a2) = _figure(2, title=_title(run, "Station-keeping: longitudinal and transverse motion"))
    N = _orbits(run, o["t"])
    a1.plot(N, np.asarray(o["r_P"]) / 1e3, lw=0.6, color="C0", label="payload")
    a1.set_ylabel("depth $r_P$ [km]")
    a1.legend(loc="upper right", fontsize=8)
    a2.plot(N, o["u_P"], lw=0.8, color="C0", label="payload $u_P$")
    nb = run.beads["r"].shape[1] if run.beads is not None and "r" in run.beads else 0
    if nb:
        bead = bead or max(1, nb // 2)
        s = _bead_series(run, "u", bead)
        if s is not None:
            a2.plot(_orbits(run, s[0]), s[1], lw=0.8, color="C1", label=f"bead {bead} $u_{{{bead}}}$")
    a2.set_ylabel("transverse $u$ [m]")
    a2.set_xlabel("orbits $N$")
    a2.legend(loc="upper right", fontsize=8)
    for a in (a1, a2):
        a.grid(alpha=0.3)
    return _save(fig, path)


def plot_swing(run, path=None, beads=SWING_BEADS) -> Figure:
    """The 3-D swing (paper Fig. 4): depth r_P [km], in-plane u and out-of-plane w [km] of the
    payload and beads 7 and 14, payload pitch beta_P and roll gamma_P [rad] over orbits (over
    seconds for runs shorter than half an orbit)."""
    run = _as_run(run)
    o = run.outputs
    fig, (a1, a2, a3, a4) = _figure(4, size=(8.0, 8.5), title=_title(run, "Three-dimensional swing"))
    X, xlabel = _time_axis(run)
    N = X(o["t"])
    a1.plot(N, np.asarray(o["r_P"]) / 1e3, lw=0.8, color="C0", label="payload")
    a1.set_ylabel("depth $r_P$ [km]")
    for ax, q, name in ((a2, "u", "in-plane $u$ [km]"), (a3, "w", "out-of-plane $w$ [km]")):
        curves = [np.asarray(o[f"{q}_P"]) / 1e3]
        ax.plot(N, curves[0], lw=0.9, color="C0", label="payload")
        for c, b in zip(("C1", "C2", "C3"), beads):
            s = _bead_series(run, q, b)
            if s is not None:
                curves.append(s[1] / 1e3)
                ax.plot(X(s[0]), curves[-1], lw=0.8, color=c, label=f"bead {b}")
        _floor_ylim(ax, curves)
        ax.set_ylabel(name)
        ax.legend(loc="upper right", fontsize=8, ncol=3)
    a4.plot(N, o["beta_P"], lw=0.7, color="C4", label=r"$\beta_P$ (pitch)")
    a4.plot(N, o["gamma_P"], lw=0.7, color="C5", label=r"$\gamma_P$ (roll)")
    a4.axhline(math.pi / 2, color="k", lw=0.5, ls=":")
    a4.axhline(-math.pi / 2, color="k", lw=0.5, ls=":")
    a4.set_ylabel("payload angles [rad]")
    a4.set_xlabel(xlabel)
    a4.legend(loc="upper right", fontsize=8, ncol=2)
    for a in (a1, a2, a3, a4):
        a.grid(alpha=0.3)
    return _save(fig, path)


def plot_energy(run, path=None) -> Figure:
    """Tether elastic energy W_T [J] over time [s], with the envelope of its vibration part
    and the fitted decay rate (see :func:`analysis.metrics.W_T_decay`)."""
    run = _as_run(run)
    o = run.outputs
    t, W = np.asarray(o["t"], float), np.asarray(o["W_T"], float)
    fig, (a1,) = _figure(1, size=(8.0, 3.8), title=_title(run, "Energy in the stretched tether"))
    a1.plot(t, W, lw=0.6, color="C0", label="$W_T$")
    try:
        d = M.W_T_decay(t, W)
        lbl = "vibration envelope"
        if math.isfinite(d.rate):
            lbl += f" (decay {d.rate:.3g} 1/s)"
        a1.plot(d.t_env, d.env, "o-", ms=2.5, lw=0.8, color="C3", label=lbl)
    except ValueError:
        pass
    a1.set_xlabel("time $t$ [s]")
    a1.set_ylabel("$W_T$ [J]")
    a1.legend(loc="upper right", fontsize=8)
    a1.grid(alpha=0.3)
    return _save(fig, path)


def _low_pass(t, x, period):
    """The low-frequency part of x: a quadratic Savitzky-Golay fit over one vibration period
    (no lag or bend at the ends of the record, unlike a moving average)."""
    x = np.asarray(x, float)
    h = float(np.median(np.diff(t)))
    m = max(5, int(round(period / h)) | 1)  # odd window
    if m >= x.size:
        return x.copy()
    from scipy.signal import savgol_filter  # here: scipy.signal costs ~1 s of import in every process

    return savgol_filter(x, m, 2, mode="interp")


def plot_overlay(rec_a, rec_b, path=None, labels=("initial", "optimised"), window: float = 200.0) -> Figure:
    """Two runs on one figure (paper Fig. 5): left, depth r_P [km] over the last ``window``
    seconds before the end (the 800 s cut-off of ``backswing``) with its low-frequency part
    (moving average over one longitudinal period, thick); right, W_T [J] over time.

    ``rec_a``/``rec_b``: recordings (paths) or loaded runs; thin lines = the first run
    (initial gains), normal lines = the second (optimised), as in the paper."""
    runs = [_as_run(rec_a), _as_run(rec_b)]
    labels = tuple(labels)
    if len(labels) != 2:
        raise ValueError("labels must name the two runs")
    fig = Figure(figsize=(10.0, 4.2), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    a1, a2 = fig.subplots(1, 2)
    fig.suptitle("Initial vs optimised winch gains", fontsize=11)
    styles = [dict(lw=0.6, color="C0"), dict(lw=1.2, color="C3")]
    for run, lab, st in zip(runs, labels, styles):
        o = run.outputs
        t = np.asarray(o["t"], float)
        m = t >= t[-1] - window
        a1.plot(t[m], np.asarray(o["r_P"])[m] / 1e3, label=f"$r_P$ {lab}", **st)
        try:
            period = M.W_T_decay(t, o["W_T"]).period
            lp = _low_pass(t, o["r_P"], period)
            a1.plot(t[m], lp[m] / 1e3, lw=2.6, alpha=0.45, color=st["color"], label=f"low-frequency {lab}")
        except ValueError:
            pass
        a2.plot(t, o["W_T"], label=f"$W_T$ {lab}", **st)
    a1.set_xlabel("time $t$ [s]")
    a1.set_ylabel("depth $r_P$ [km]")
    a1.set_title("depth around the cut-off", fontsize=9)
    a2.set_xlabel("time $t$ [s]")
    a2.set_ylabel("$W_T$ [J]")
    a2.set_title("energy in the stretched tether", fontsize=9)
    for a in (a1, a2):
        a.grid(alpha=0.3)
        a.legend(loc="best", fontsize=8)
    return _save(fig, path)


def plot_deployment(run, path=None) -> Figure:
    """A deployment mission: deployed length L_dep [km], swing angle theta_P [rad] (chord from
    the local vertical, positive ahead), tension T_S [N] over time [s] (the stop and the release
    marked), and the capsule's path (u_P, r_P) [km] relative to the station in the orbital plane."""
    run = _as_run(run)
    o = run.outputs
    t = np.asarray(o["t"], float)
    fig = Figure(figsize=(11.0, 7.0), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    fig.suptitle(_title(run, "Deployment: pay-out, swing ahead, stop, back-swing"), fontsize=11)
    gs = fig.add_gridspec(3, 2)
    a1 = fig.add_subplot(gs[0, 0])
    a2 = fig.add_subplot(gs[1, 0], sharex=a1)
    a3 = fig.add_subplot(gs[2, 0], sharex=a1)
    a4 = fig.add_subplot(gs[:, 1])
    a1.plot(t, np.asarray(o["L_dep"]) / 1e3, lw=1.0, color="C0")
    a1.set_ylabel("deployed length $L$ [km]")
    a2.plot(t, o["theta_P"], lw=1.0, color="C1")
    a2.axhline(0.0, color="k", lw=0.5)
    a2.set_ylabel(r"swing angle $\theta_P$ [rad]")
    a3.plot(t, o["T_S"], lw=0.6, color="C2")
    a3.set_ylabel("tension $T_S$ [N]")
    a3.set_xlabel("time [s]")
    d = M.deployment_metrics(t, o["L_dep"], o["dL_dep"], o["theta_P"], o["T_S"], o.get("released"))
    for a in (a1, a2, a3):
        a.grid(alpha=0.3)
        for key, ls in (("t_stop", "--"), ("t_release", ":")):
            if math.isfinite(d[key]):
                a.axvline(d[key], color="0.4", lw=0.8, ls=ls)
    a4.plot(np.asarray(o["u_P"]) / 1e3, np.asarray(o["r_P"]) / 1e3, lw=1.0, color="C0", label="capsule")
    a4.plot([0.0], [0.0], "ks", label="station")
    a4.invert_yaxis()
    a4.set_aspect("equal", adjustable="datalim")
    a4.set_xlabel("along-track $u_P$ [km] (ahead +)")
    a4.set_ylabel("depth $r_P$ [km] (down +)")
    a4.grid(alpha=0.3)
    a4.legend(loc="best", fontsize=8)
    return _save(fig, path)


def run_figures(run) -> list[tuple[str, Figure]]:
    """The figures that fit ``run``'s scenario as ``[(suffix, Figure)]`` (what :func:`plot_run`
    writes): stationkeeping -> ``stationkeeping`` + ``energy``; anything else -> ``swing``
    (depth, u, w, angles) + ``energy``; a run with a pay-out also ``deployment``."""
    run = _as_run(run)
    figs = [("stationkeeping", plot_stationkeeping(run)) if run.scenario == "stationkeeping"
            else ("swing", plot_swing(run)), ("energy", plot_energy(run))]
    if is_deployment(run):
        figs.append(("deployment", plot_deployment(run)))
    return figs


def planned_figures(run, outdir, stem: str | None = None) -> list[tuple[Path, object]]:
    """(path, plot function) of the figures :func:`plot_run` writes for ``run``."""
    outdir = Path(outdir)
    stem = stem or (run.stem if getattr(run, "stem", "") else run.scenario)
    out = [(outdir / f"{stem}_stationkeeping.png", plot_stationkeeping) if run.scenario == "stationkeeping"
           else (outdir / f"{stem}_swing.png", plot_swing),
           (outdir / f"{stem}_energy.png", plot_energy)]
    if is_deployment(run):
        out.append((outdir / f"{stem}_deployment.png", plot_deployment))
    return out


def plot_run(run, outdir, stem: str | None = None, overwrite: bool = True) -> list[Path]:
    """The figures that fit ``run``'s scenario, as PNGs in ``outdir``; returns their paths.

    stationkeeping -> response + energy; swing3d -> 3-D swing + energy; anything else ->
    swing (depth, u, w, angles) + energy; a run with a pay-out also the deployment figure.
    Every path is checked before the first figure is drawn (no link, no folder or device, no
    existing file unless ``overwrite``: :class:`msgs_conv.files.UnsafeOutputError`)."""
    run = _as_run(run)
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    planned = planned_figures(run, outdir, stem)
    for p, _ in planned:
        check_target(p, overwrite)
    paths = []
    for p, plot in planned:
        _save(plot(run, None), p, overwrite)
        paths.append(p)
    return paths
