"""Monte Carlo dispersion of a mission: ``tether montecarlo SCENARIO --runs N``.

Every run is a whole mission (:func:`optimisation.mission.fly`: the closed loop with the
controller deciding the release, then the entry to the ground) with dispersed inputs, on the
executor (:mod:`optimisation.executor`: local processes or Dask; items and results plain data).

Dispersions (independent normal draws, 1-sigma defaults below, overridable with ``sigmas``; 0
switches one off; all draws come from ``numpy.random.default_rng(seed)`` in the parent, so the
sample set does not depend on the number of workers):

=================  =========  ============================================================
name               1-sigma    meaning
=================  =========  ============================================================
``release_time``   0.5 s      timing error of the release about the nominal release instant
                              (the nominal run's, by the scenario's rule): every dispersed run
                              releases by the controller's rule ``time`` at t_nom + dt
``density_scale``  0.15       relative atmosphere density error: factor 1 + N(0, s), at least 0.2
``M_P``            2 kg       capsule mass (the plant's M_P; beta scales with it)
``theta_0``        0.01 rad   initial in-plane swing (scenarios with theta_0 > 0: the outcome of
                              the deployment's pay-out)
``v_eject``        0.1 m/s    capsule ejection speed (``deployment``; the pay-out after it is the
                              controller's deployment law)
``v_pay``          0.02       relative pay-out rate error of law ``deployment`` (stages profile):
                              ``v_pay * (1 + N(0, s))``, at least 0.05 v_pay (not clipped at
                              v_eject: a pay-out faster than the capsule recedes slackens the
                              tether, which the plant models)
``brake_F0``       5 N        nominal brake friction of law ``deployment`` with deployer ``brake``
                              (clipped at 0)
=================  =========  ============================================================

Outputs (:func:`write_outputs`): ``runs.csv`` and ``montecarlo.json`` (every run, the nominal,
the summary: perigee mean/std, landing down-/cross-range mean and covariance relative to the
nominal landing point, the 1- and 3-sigma ellipse axes), ``landing_dispersion.png`` (down-range
/ cross-range scatter with the 1- and 3-sigma ellipses of the sample covariance: the contours at
Mahalanobis distance 1 and 3) and ``perigee_dispersion.png``.
"""
from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from cosim.config import RunConfig
from fmu_tether import params as P
from optimisation.mission import (down_cross_range, landing_heading, mission_item, run_mission_item)

#: name -> (1-sigma default, unit, description)
DISPERSIONS: dict[str, tuple[float, str, str]] = {
    "release_time": (0.5, "s", "release timing error about the nominal release instant"),
    "density_scale": (0.15, "1", "relative atmosphere density error (factor 1 + N(0, s), >= 0.2)"),
    "M_P": (2.0, "kg", "capsule mass (beta scales with it)"),
    "theta_0": (0.01, "rad", "initial in-plane swing (scenarios with theta_0 > 0)"),
    "v_eject": (0.1, "m/s", "capsule ejection speed (deployment)"),
    "v_pay": (0.02, "1", "relative pay-out rate error of law deployment (factor 1 + N(0, s))"),
    "brake_F0": (5.0, "N", "brake friction of law deployment, deployer brake (>= 0)"),
}
DENSITY_MIN = 0.2


def applicable(cfg: RunConfig) -> list[str]:
    """The dispersions that apply to ``cfg``'s scenario."""
    v = cfg.plant_values()
    out = ["release_time", "density_scale", "M_P"]
    if v.get("theta_0", 0.0) > 0.0:
        out.append("theta_0")
    if v.get("v_eject", 0.0) > 0.0:
        out.append("v_eject")
    if cfg.law == "deployment":
        out.append("v_pay")
        if cfg.deployment_params()["deployer"] == "brake":
            out.append("brake_F0")
    return out


def sigmas_for(cfg: RunConfig, sigmas: dict | None = None) -> dict[str, float]:
    """The 1-sigma of every applicable dispersion: defaults, overridden by ``sigmas``."""
    names = applicable(cfg)
    out = {k: DISPERSIONS[k][0] for k in names}
    # the scenario's own 1-sigma defaults (e.g. yes2: a 6 kg capsule, +-0.3 kg)
    out.update({k: float(s) for k, s in P.SCENARIOS[cfg.scenario].get("_sigmas", {}).items() if k in names})
    for k, s in (sigmas or {}).items():
        if k not in DISPERSIONS:
            raise ValueError(f"unknown dispersion {k!r}; known: {', '.join(DISPERSIONS)}")
        if k not in names:
            raise ValueError(f"dispersion {k!r} does not apply to scenario {cfg.scenario}")
        s = float(s)
        if not (math.isfinite(s) and s >= 0.0):
            raise ValueError(f"sigma of {k} must be a finite number >= 0, not {s!r}")
        out[k] = s
    return out


def draw(cfg: RunConfig, runs: int, sigmas: dict[str, float], seed: int | None) -> list[dict]:
    """``runs`` sets of deviations {name: delta} (N(0, sigma) each, in :data:`DISPERSIONS` order)."""
    rng = np.random.default_rng(seed)
    names = [k for k in DISPERSIONS if k in sigmas]
    z = rng.standard_normal((runs, len(names)))
    return [{k: float(z[i, j] * sigmas[k]) for j, k in enumerate(names)} for i in range(runs)]


def dispersed(cfg: RunConfig, t_nom: float, dev: dict, entry: dict) -> tuple[RunConfig, dict]:
    """The run configuration and entry settings of one set of deviations."""
    v = cfg.plant_values()
    ov = dict(cfg.overrides)
    for k in ("M_P", "theta_0", "v_eject"):
        if k in dev:
            ov[k] = v[k] + dev[k]
    dep = dict(cfg.deployment)
    if cfg.law == "deployment" and ("v_pay" in dev or "brake_F0" in dev):
        d = cfg.deployment_params()
        if "v_pay" in dev:
            dep["v_pay"] = float(max(d["v_pay"] * (1.0 + dev["v_pay"]), 0.05 * d["v_pay"]))
        if "brake_F0" in dev:
            dep["brake_F0"] = float(max(0.0, d["brake_F0"] + dev["brake_F0"]))
    t_rel = max(0.0, t_nom + dev.get("release_time", 0.0))
    t_rel = round(t_rel / cfg.step) * cfg.step  # a communication point
    t_end = max(cfg.horizon(), t_rel + 10 * cfg.step)
    c = replace(cfg, overrides=ov, deployment=dep, release_rule="time", release_time=t_rel, t_end=t_end)
    e = dict(entry)
    e["density_scale"] = max(DENSITY_MIN, entry.get("density_scale", 1.0) * (1.0 + dev.get("density_scale", 0.0)))
    return c.validate(), e


def run_montecarlo(cfg: RunConfig, runs: int, executor, *, sigmas: dict | None = None, seed: int | None = 0,
                   entry: dict | None = None, progress=None, chunk: int | None = None) -> dict:
    """Run the nominal mission and ``runs`` dispersed ones on ``executor``; the result document
    (plain data). ``progress(done, total)`` after every chunk of runs (default chunk: 4 per
    worker)."""
    if not (isinstance(runs, int) and runs >= 2):
        raise ValueError(f"--runs must be an integer >= 2, not {runs!r}")
    cfg.validate()
    sig = sigmas_for(cfg, sigmas)
    entry = dict(entry or {})
    t0 = time.perf_counter()
    nominal = executor.map(run_mission_item, [mission_item(cfg, entry, tag="nominal")])[0]
    if not nominal["released"]:
        raise ValueError(f"the nominal {cfg.scenario} mission never released the capsule "
                         f"({nominal['message']}): nothing to disperse")
    t_nom = nominal["t_release"]
    devs = draw(cfg, runs, sig, seed)
    items = []
    for i, dev in enumerate(devs):
        c, e = dispersed(cfg, t_nom, dev, entry)
        items.append(mission_item(c, e, tag=i))
    workers = int(getattr(executor, "workers", 1) or 1)
    chunk = chunk or max(1, 4 * workers)
    results: list[dict] = []
    t1 = time.perf_counter()
    for s in range(0, len(items), chunk):
        results += executor.map(run_mission_item, items[s:s + chunk])
        if progress is not None:
            progress(len(results), len(items))
    wall_runs = time.perf_counter() - t1
    rows = []
    for dev, res in zip(devs, results):
        rows.append({"run": res["tag"], **{f"d_{k}": dev[k] for k in dev}, **_flat(res)})
    nom = _flat(nominal)
    summary = summarise(nom, rows)
    doc = {"scenario": cfg.scenario, "runs": runs, "seed": seed, "sigmas": sig,
           "sigma_units": {k: DISPERSIONS[k][1] for k in sig}, "entry": entry, "config": mission_item(cfg)["config"],
           "nominal": nom, "t_release_nominal": t_nom, "rows": rows,
           "summary": summary, "wall": time.perf_counter() - t0, "wall_runs": wall_runs,
           "executor": executor.describe() if hasattr(executor, "describe") else str(executor),
           "workers": workers}
    return doc


def _flat(res: dict) -> dict:
    out = {k: res[k] for k in ("status", "released", "t_release", "perigee_alt", "apogee_alt", "ecc", "J_E",
                               "entered", "landed", "lifetime_days", "wall_loop", "wall_entry")}
    en, la = res.get("entry") or {}, res.get("landing") or {}
    out.update({"entry_t": en.get("t"), "entry_lat": en.get("lat"), "entry_lon": en.get("lon"),
                "entry_speed": en.get("speed_rel"), "entry_fpa": en.get("fpa_rel"),
                "landing_t": la.get("t"), "landing_lat": la.get("lat"), "landing_lon": la.get("lon")})
    if res.get("entry") and res.get("landing"):
        out["_heading"] = landing_heading(res)
    return out


def summarise(nominal: dict, rows: list[dict]) -> dict:
    """Perigee statistics; landing down-/cross-range relative to the nominal landing point with
    the sample mean, covariance and the 1-/3-sigma ellipse semi-axes [m] and orientation."""
    ok = [r for r in rows if r["status"] == "ok"]
    per = np.array([r["perigee_alt"] for r in ok], float)
    s = {"runs_ok": len(ok), "runs_failed": len(rows) - len(ok),
         "perigee_mean": float(per.mean()) if per.size else None,
         "perigee_std": float(per.std(ddof=1)) if per.size > 1 else None,
         "perigee_min": float(per.min()) if per.size else None, "perigee_max": float(per.max()) if per.size else None,
         "perigee_nominal": nominal["perigee_alt"], "landed": sum(1 for r in ok if r["landed"])}
    if nominal.get("landed") and "_heading" in nominal:
        lat0, lon0, hd = nominal["landing_lat"], nominal["landing_lon"], nominal["_heading"]
        pts = []
        for r in ok:
            if r["landed"]:
                r["down_range"], r["cross_range"] = down_cross_range(r["landing_lat"], r["landing_lon"], lat0, lon0, hd)
                pts.append((r["down_range"], r["cross_range"]))
        s["nominal_landing"] = {"lat": lat0, "lon": lon0, "heading_deg": math.degrees(hd)}
        if len(pts) >= 3:
            a = np.array(pts)
            mean = a.mean(axis=0)
            cov = np.cov(a.T)
            w, vec = np.linalg.eigh(cov)
            s["landing"] = {"mean_down": float(mean[0]), "mean_cross": float(mean[1]),
                            "cov": cov.tolist(), "std_down": float(math.sqrt(cov[0, 0])),
                            "std_cross": float(math.sqrt(cov[1, 1])),
                            "ellipse_axes_1sigma": [float(math.sqrt(max(x, 0.0))) for x in w[::-1]],
                            "ellipse_angle_deg": float(math.degrees(math.atan2(vec[1, -1], vec[0, -1])))}
    for r in rows:
        r.pop("_heading", None)
    nominal.pop("_heading", None)
    return s


def _ellipse(mean, cov, k, n=200):
    w, vec = np.linalg.eigh(cov)
    a = np.linspace(0, 2 * np.pi, n)
    circ = np.stack([np.cos(a), np.sin(a)])
    return (vec @ (np.sqrt(np.maximum(w, 0.0))[:, None] * circ)) * k + np.asarray(mean)[:, None]


def write_outputs(doc: dict, outdir) -> list[Path]:
    """runs.csv, montecarlo.json and the dispersion plots into ``outdir``; the paths written."""
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    rows = doc["rows"]
    paths = []
    keys = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    p = out / "runs.csv"
    with p.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k) for k in keys})
    paths.append(p)
    p = out / "montecarlo.json"
    p.write_text(json.dumps(_jsonable(doc), indent=1, allow_nan=False))
    paths.append(p)
    for name, fig in figures(doc):
        p = out / f"{name}.png"
        fig.savefig(p, dpi=90)
        paths.append(p)
    return paths


def figures(doc: dict) -> list:
    """The dispersion figures of a Monte Carlo document as ``[(name, Figure)]``:
    ``perigee_dispersion`` (histogram of the perigee after the release) and, when runs landed,
    ``landing_dispersion`` (down-/cross-range scatter with the 1- and 3-sigma ellipses). Drawn
    with matplotlib's object API (no pyplot state: safe in notebooks and worker processes)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    def new(size):
        fig = Figure(figsize=size)
        FigureCanvasAgg(fig)
        return fig, fig.add_subplot(1, 1, 1)

    out = []
    ok = [r for r in doc["rows"] if r["status"] == "ok"]
    fig, ax = new((6, 4))
    ax.hist([r["perigee_alt"] / 1e3 for r in ok], bins=max(5, int(math.sqrt(len(ok)))), color="tab:blue")
    ax.axvline(doc["nominal"]["perigee_alt"] / 1e3, color="k", ls="--", label="nominal")
    ax.set_xlabel("perigee altitude after the release [km]")
    ax.set_ylabel("runs")
    ax.set_title(f"{doc['scenario']}: perigee dispersion ({len(ok)} runs)")
    ax.legend()
    fig.tight_layout()
    out.append(("perigee_dispersion", fig))
    land = doc["summary"].get("landing")
    if land is not None:
        pts = np.array([(r["down_range"], r["cross_range"]) for r in ok if r.get("landed")]) / 1e3
        mean = np.array([land["mean_down"], land["mean_cross"]]) / 1e3
        cov = np.array(land["cov"]) / 1e6
        fig, ax = new((6, 5))
        ax.plot(pts[:, 0], pts[:, 1], ".", color="tab:blue", label="landings")
        ax.plot([0], [0], "k+", ms=12, label="nominal")
        for k, ls in ((1, "-"), (3, "--")):
            e = _ellipse(mean, cov, k)
            ax.plot(e[0], e[1], ls, color="tab:red", label=f"{k}-sigma ellipse")
        ax.set_xlabel("down-range [km]")
        ax.set_ylabel("cross-range [km] (right of the flight direction)")
        ax.set_title(f"{doc['scenario']}: landing dispersion ({len(pts)} landings)")
        ax.axis("equal")
        ax.legend(fontsize=8)
        fig.tight_layout()
        out.append(("landing_dispersion", fig))
    return out


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def format_summary(doc: dict) -> str:
    s = doc["summary"]
    lines = [f"tether montecarlo {doc['scenario']}: {doc['runs']} runs ({s['runs_failed']} failed) on "
             f"{doc['executor']} in {doc['wall_runs']:.1f} s (+ nominal; {doc['wall']:.1f} s in all)",
             "dispersions (1-sigma): " + ", ".join(f"{k} {v:g} {doc['sigma_units'][k]}" for k, v in doc["sigmas"].items()),
             f"nominal: released at t = {doc['t_release_nominal']:.6g} s, perigee {s['perigee_nominal'] / 1e3:.2f} km"]
    if s["perigee_mean"] is not None:
        lines.append(f"perigee: mean {s['perigee_mean'] / 1e3:.3f} km, std {(s['perigee_std'] or 0) / 1e3:.3f} km, "
                     f"range {s['perigee_min'] / 1e3:.3f} .. {s['perigee_max'] / 1e3:.3f} km")
    lines.append(f"landed: {s['landed']} of {s['runs_ok']}")
    if "nominal_landing" in s:
        nl = s["nominal_landing"]
        lines.append(f"nominal landing: lat {nl['lat']:.4f} deg, lon {nl['lon']:.4f} deg, heading {nl['heading_deg']:.1f} deg")
    if "landing" in s:
        ld = s["landing"]
        ax = ld["ellipse_axes_1sigma"]
        lines.append(f"landing: mean down-range {ld['mean_down'] / 1e3:.2f} km, cross-range {ld['mean_cross'] / 1e3:.2f} km; "
                     f"std {ld['std_down'] / 1e3:.2f} / {ld['std_cross'] / 1e3:.2f} km; 1-sigma ellipse "
                     f"{ax[0] / 1e3:.2f} x {ax[1] / 1e3:.2f} km at {ld['ellipse_angle_deg']:.1f} deg")
    return "\n".join(lines)
