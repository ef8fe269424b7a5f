"""The Python API (tether_sim) against the ``tether`` command: the same run gives the same
recording bit for bit (read back by the independent ``mcap`` reader), the same analysis, entry,
Monte Carlo rows and optimum; bad input raises the project's errors with the command's stderr
line and exit code. Real runs, real MCAP files; the command runs in a fresh interpreter, its
refusals mostly in this process (tests/cli_helpers.py)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from cli_helpers import tether_process as tether, tether_here

import tether_sim as ts
from msgs_conv import topics as T

PAPER = {"k1n": -0.275, "k2n": 101.08}
CLI_PAPER = ["--k1n", "-0.275", "--k2n", "101.08"]




def read_mcap(path):
    """{topic: [(log_time, data)]} and the merged tether_sim metadata, by mcap's own reader."""
    from mcap.reader import make_reader

    out, md = {}, {}
    with open(path, "rb") as f:
        rd = make_reader(f)
        for _, ch, msg in rd.iter_messages(log_time_order=False):
            out.setdefault(ch.topic, []).append((msg.log_time, bytes(msg.data)))
        for m in rd.iter_metadata():
            if m.name == "tether_sim":
                md.update(m.metadata)
    return out, md


#: metadata that differs between two runs of the same case (timings, versions of the moment)
VOLATILE = {"wall", "cpu", "rec", "started", "finished", "wall_time", "recorded_at", "date", "host", "pid"}


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """The same back-swing run (paper gains, 30 s) through ``tether simulate`` and ``ts.simulate``,
    each into ``<dir>/rec.mcap``."""
    d = tmp_path_factory.mktemp("pair")
    (d / "cli").mkdir()
    (d / "api").mkdir()
    r = tether("simulate", "backswing", "--t-end", "30", *CLI_PAPER, "--set", "M_P=171.5", "--beads-every", "50",
               "-o", str(d / "cli" / "rec.mcap"), "--no-progress")
    assert r.returncode == 0, r.stderr
    run = ts.simulate("backswing", t_end=30, gains=PAPER, set={"M_P": 171.5}, beads_every=50,
                      record=d / "api" / "rec.mcap")
    return d, r, run


def test_simulate_equals_the_command_bit_for_bit(pair):
    d, _, run = pair
    cli, md_cli = read_mcap(d / "cli" / "rec.mcap")
    api, md_api = read_mcap(d / "api" / "rec.mcap")
    assert cli.keys() == api.keys() and T.PLANT_OUTPUTS in cli and T.BEADS in cli
    for topic in cli:
        assert len(cli[topic]) > 0
        assert api[topic] == cli[topic], topic  # every log time and every payload byte
    assert md_api["config"] == md_cli["config"] and md_api["plant_params"] == md_cli["plant_params"]
    assert json.loads(md_api["plant_params"])["M_P"] == 171.5
    differ = {k for k in md_cli if md_api.get(k) != md_cli[k]}
    assert differ <= VOLATILE | {"message", "outcome"}, differ


def test_run_data_are_the_recording(pair):
    """Run.outputs / beads / criteria are the recorded values, unchanged, with units."""
    from msgs_conv.reader import read_recording

    d, r, run = pair
    rec = read_recording(d / "cli" / "rec.mcap")
    out = rec.series(T.PLANT_OUTPUTS)
    df = run.outputs
    assert df.index.name == "t" and np.array_equal(df.index.to_numpy(), out["t"])
    for name in ("r_P", "u_P", "T_S", "J_E", "J_L", "W_T", "l_S"):
        assert np.array_equal(df[name].to_numpy(), out[name]), name
    assert df.attrs["units"]["r_P"] == "m" and df.attrs["units"]["J_L"] == "J.s"
    assert run.criteria["J_L"] == float(out["J_L"][-1]) and run.criteria["J_E"] == float(out["J_E"][-1])
    assert f"J_L [J s]     {run.criteria['J_L']:.10g}" in r.stdout  # what the command printed
    assert str(run).splitlines()[:3] == r.stdout.splitlines()[:3]  # scenario, controller, run lines
    b = rec.series(T.BEADS)
    beads = run.beads
    assert beads.dims == ("t", "bead", "axis") and beads.shape == (len(b["t"]), 20, 3)
    assert np.array_equal(beads.sel(axis="u").values, b["u"]) and np.array_equal(beads.sel(axis="r").values, b["r"])
    assert list(beads.bead.values[:2]) == [1, 2]
    g = run.gains
    assert g["k1n"] == pytest.approx(-0.275, rel=1e-12) and g["k2n"] == pytest.approx(101.08, rel=1e-12)


def test_analyse_and_plots_equal_the_command(pair, tmp_path):
    from analysis.report import jsonable

    d, _, run = pair
    r = tether("analyse", str(d / "cli" / "rec.mcap"), "--json", "--plots", str(tmp_path / "cli_figs"))
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    rep = ts.analyse(d / "api" / "rec.mcap")
    assert jsonable(rep.summary) == doc["recordings"][0]
    assert "J_L [J s] (FMU)" in str(rep) and rep.criteria["J_L"] == run.criteria["J_L"]
    paths = run.plot(tmp_path / "api_figs")
    assert [p.name for p in paths] == [Path(f).name for f in doc["figures"]] == ["rec_swing.png", "rec_energy.png"]
    for p, f in zip(paths, doc["figures"]):
        assert p.read_bytes() == Path(f).read_bytes(), p.name  # the same PNG, byte for byte
    figs = run.plot()
    assert sorted(figs) == ["energy", "swing"] and figs["swing"].axes


def test_dataframe_columns_follow_a_set_override(tmp_path):
    """set= reaches the plant (and the recording) as --set does; record=False runs without a file."""
    stiff = ts.simulate("backswing", t_end=5, set={"EA_T": 6.3e4}, record=False)
    soft = ts.simulate("backswing", t_end=5, record=False)
    assert stiff.recording is None and stiff.criteria["J_E"] != soft.criteria["J_E"]
    with pytest.raises(ts.UsageError, match="not recorded"):
        _ = stiff.outputs


def test_errors_are_the_commands_lines_and_exit_codes(tmp_path):
    existing = tmp_path / "exists.mcap"
    existing.write_bytes(b"x")
    cases = [
        (["simulate", "backswing", "--set", "slack=maybe"], lambda: ts.simulate("backswing", set={"slack": "maybe"})),
        (["simulate", "backswing", "--t-end", "inf"], lambda: ts.simulate("backswing", t_end=math.inf)),
        (["simulate", "backswing", "--set", "L_T=-5"], lambda: ts.simulate("backswing", set=["L_T=-5"])),
        (["simulate", "backswing", "-o", str(existing)], lambda: ts.simulate("backswing", record=existing)),
        (["analyse", str(tmp_path / "missing.mcap")], lambda: ts.analyse(tmp_path / "missing.mcap")),
        (["analyse", str(existing)], lambda: ts.analyse(existing)),
        (["montecarlo", "dynamic_release", "--runs", "1", "-o", str(tmp_path / "mc")],
         lambda: ts.montecarlo("dynamic_release", runs=1, output=tmp_path / "mc")),
        (["optimise", "backswing", "--law", "passive", "-o", str(tmp_path / "o")],
         lambda: ts.optimise("backswing", law="passive", output=tmp_path / "o")),
        (["entry", "--state", "1,2,3"], lambda: ts.entry(state="1,2,3")),
        (["animate", str(existing), "-o", str(tmp_path / "a.gif"), "--dpi", "5"],
         lambda: ts.animate(existing, tmp_path / "a.gif", dpi=5)),
    ]
    for i, (argv, call) in enumerate(cases):
        extra = ["--no-progress"] if argv[0] == "simulate" else []
        # the first in a fresh interpreter, the others in this process (the same main())
        r = (tether if i == 0 else tether_here)(*argv, *extra)
        line = r.stderr.strip().splitlines()[-1]
        with pytest.raises(ts.TetherError) as ei:
            call()
        e = ei.value
        assert (e.line, e.exit_code) == (line, r.returncode), argv
        assert line.endswith(str(e)) and r.returncode != 0
        assert isinstance(e, ValueError) == (r.returncode == 2 or argv[0] == "run")


def test_divergence_is_returned_and_check_raises_like_exit_3(tmp_path):
    args = dict(t_end=50, step=0.5, set={"max_step": 0.5}, gains=PAPER)
    r = tether("simulate", "backswing", "--t-end", "50", "--step", "0.5", "--set", "max_step=0.5", *CLI_PAPER,
               "--no-progress")
    assert r.returncode == 3, r.stderr
    run = ts.simulate("backswing", record=False, **args)
    assert run.diverged and run.status == "diverged" and run.criteria["J_L"] == math.inf
    assert math.isfinite(run.criteria["J_L_partial"])
    with pytest.raises(ts.DivergedError) as ei:
        run.check()
    assert ei.value.exit_code == 3 and ei.value.line == r.stderr.strip().splitlines()[-1]


def test_live_is_passed_through_or_refused_clearly(tmp_path):
    """live= is tether simulate --live where the live view is installed (the run is the same bit for
    bit, bad options get the command's line), else a NotAvailableError (a NotImplementedError)."""
    try:
        import cosim.liveview  # noqa: F401
    except ImportError:
        with pytest.raises(ts.NotAvailableError, match="live view") as ei:
            ts.simulate("backswing", t_end=1, live=True, record=False)
        assert isinstance(ei.value, NotImplementedError) and ei.value.exit_code == 2
        return
    r = tether_here("simulate", "backswing", "--t-end", "1", "--pace", "-1", "--no-progress")
    with pytest.raises(ts.UsageError) as ei:
        ts.simulate("backswing", t_end=1, live={"pace": -1.0})
    assert (ei.value.line, ei.value.exit_code) == (r.stderr.strip().splitlines()[-1], r.returncode)
    seen = ts.simulate("backswing", t_end=2, live="127.0.0.1:0", record=tmp_path / "live.mcap")
    plain = ts.simulate("backswing", t_end=2, record=tmp_path / "plain.mcap")
    a, _ = read_mcap(tmp_path / "live.mcap")
    b, _ = read_mcap(tmp_path / "plain.mcap")
    assert a.keys() == b.keys() and all(a[k] == b[k] for k in a)
    assert seen.criteria == {k: v for k, v in plain.criteria.items()}


def test_config_and_options_are_the_commands():
    cfg = ts.config("deployment")
    assert cfg.law == "deployment"  # the scenario's default law, as the command
    cfg = ts.config("backswing", gains=(-0.275, 101.08), tau=0.5, release_rule="time", release_time=5.0)
    assert cfg.tau == 0.5 and cfg.controller_release() == ("time", 5.0)
    assert cfg.normalised_gains()[1] == pytest.approx(101.08, rel=1e-12)
    assert ts.config(cfg, t_end=12).horizon() == 12
    with pytest.raises(TypeError, match="unknown run options"):
        ts.config("backswing", k_9=1)
    with pytest.raises(ts.UsageError, match="invalid choice"):
        ts.simulate("nosuchcase")
    with pytest.raises(ts.UsageError, match="unknown gains"):
        ts.simulate("backswing", gains={"k9": 1})


@pytest.fixture(scope="module")
def released(tmp_path_factory):
    d = tmp_path_factory.mktemp("rel")
    r = tether("simulate", "static_release", "--t-end", "12", "-o", str(d / "cli.mcap"), "--no-progress")
    assert r.returncode == 0, r.stderr
    return d / "cli.mcap", ts.simulate("static_release", t_end=12)


def test_entry_equals_the_command(released, tmp_path):
    rec, run = released
    opts = ["--atmosphere", "exponential", "--max-days", "0.05"]
    r = tether("entry", str(rec), *opts, "--json", "--plots", str(tmp_path / "figs"))
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    a = ts.entry(rec, atmosphere="exponential", max_days=0.05).to_dict()
    b = run.entry(atmosphere="exponential", max_days=0.05)  # from the API's own recording
    for x in (a, b.to_dict()):
        for k in ("wall_time",):
            x.pop(k)
        assert x == {k: v for k, v in doc.items() if k not in ("wall_time", "figures")}
    assert b.orbit["perigee_alt"] == doc["orbit"]["perigee_alt"]
    assert run.mission["released"] and run.mission["t_release"] == pytest.approx(10.0)
    assert b.trajectory.index.name == "t" and b.trajectory["h"].iloc[0] > 3e5
    assert sorted(b.plot()) == ["altitude", "ground_track"]


def test_montecarlo_rows_equal_the_command(tmp_path):
    args = ["montecarlo", "static_release", "--runs", "2", "--t-end", "12", "--workers", "0", "--seed", "3",
            "--atmosphere", "exponential", "--max-days", "0.05", "-o", str(tmp_path / "cli"), "--no-progress"]
    r = tether(*args)
    assert r.returncode == 0, r.stderr
    mc = ts.montecarlo("static_release", runs=2, t_end=12, workers=0, seed=3, atmosphere="exponential",
                       max_days=0.05)
    import pandas as pd

    csv = pd.read_csv(tmp_path / "cli" / "runs.csv").set_index("run")
    df = mc.runs
    assert list(df.index) == [0, 1] and list(df.columns) == list(csv.columns)
    timing = [c for c in df.columns if c.startswith("wall")]
    num = [c for c in df.columns if c not in timing and df[c].dtype.kind == "f"]
    assert "perigee_alt" in num and "d_M_P" in num
    for c in num:
        assert np.array_equal(df[c].to_numpy(), csv[c].to_numpy()), c
    assert mc.summary["perigee_mean"] == json.loads((tmp_path / "cli" / "montecarlo.json").read_text())[
        "summary"]["perigee_mean"]
    assert "perigee_dispersion" in mc.plot()


def test_optimise_equals_the_command(tmp_path):
    r = tether("optimise", "backswing", "--t-end", "10", "--maxiter", "1", "--workers", "0", "--no-record",
               "-q", "-o", str(tmp_path / "cli"))
    assert r.returncode == 0, r.stderr
    hist = json.loads((tmp_path / "cli" / "history.json").read_text())
    opt = ts.optimise("backswing", t_end=10, maxiter=1, workers=0, output=tmp_path / "api", record=False)
    assert (opt.gains["k1n"], opt.gains["k2n"]) == (hist["result"]["k1n"], hist["result"]["k2n"])
    assert opt.result.J_opt == hist["result"]["J_opt"] and opt.result.evaluations == hist["result"]["evaluations"]
    assert (tmp_path / "api" / "gains.yaml").read_text() == (tmp_path / "cli" / "gains.yaml").read_text()
    assert len(opt.history) == len(hist["history"]) and "k2n" in opt.history.columns
    assert opt.config.normalised_gains()[1] == pytest.approx(opt.gains["k2n"], rel=1e-12)


def test_public_surface_is_documented():
    import inspect

    for name in ("simulate", "run_live", "analyse", "entry", "optimise", "montecarlo", "animate", "config"):
        f = getattr(ts, name)
        doc = inspect.getdoc(f)
        assert doc and len(doc) > 200, name
        sig = inspect.signature(f)
        assert sig.return_annotation is not inspect.Signature.empty, name
    assert "record" in inspect.getdoc(ts.simulate) and "gains" in inspect.getdoc(ts.simulate)
    for cls in (ts.Run, ts.Report, ts.Entry, ts.MonteCarlo, ts.Optimisation, ts.TetherError):
        assert inspect.getdoc(cls), cls


@pytest.mark.usefixtures("free_domain")
def test_run_live_is_tether_run_and_equals_simulate(tmp_path):
    """run_live starts the real bridge and controller processes over DDS; its recording's lock-step
    topics equal the offline run's byte for byte, and its Run offers the same data."""
    live = ts.run_live("backswing", t_end=3, gains=PAPER, record=tmp_path / "live.mcap")
    off = ts.simulate("backswing", t_end=3, gains=PAPER, record=tmp_path / "off.mcap")
    assert live.status == "ok" and live.result.rc == 0 and live.source == "run"
    a, md = read_mcap(tmp_path / "live.mcap")
    b, _ = read_mcap(tmp_path / "off.mcap")
    assert md["source"] != "tether simulate"
    for topic in (T.JOINT_STATES, T.EFFORT_COMMAND, T.PLANT_OUTPUTS):
        assert len(a[topic]) >= 300 and a[topic] == b[topic], topic  # 300 steps (+ the state at t_N)
    assert live.criteria["J_L"] == off.criteria["J_L"]
    assert live.outputs.equals(off.outputs)
    with pytest.raises(ts.UsageError) as ei:
        ts.run_live("backswing", t_end=3, timeout=0, record=False)
    assert ei.value.exit_code == 1
    assert ei.value.line == "tether run: error: --timeout and --discovery-timeout must be > 0 s"
