"""The two engines of a plant: the FMU through fmpy (``--plant fmu``) and its model in this
process (``--plant model``, :class:`fmu_tether.inprocess.ModelPlant`, the offline tools' default)
give the same run bit for bit. Compared: every message of whole recordings, read back by the
``mcap`` library (not this project's reader), over the code paths a run can take -- the paper's
laws, the staged deployment with a brake and a slack tether, a release and a tether cut, the
low-orbit environment -- and the state handling (rewind, serialisation across engines), the
refusal of a bad parameter and the report of a diverging step."""
import json
from dataclasses import replace

import numpy as np
import pytest

from cosim import plants
from cosim.config import DEPLOYMENT_K1N, DEPLOYMENT_K2N, RunConfig
from cosim.loop import simulate
from fmu_tether.params import ParameterError


def read_mcap(path):
    """[(topic, log_time, data)] in file order and the merged tether_sim metadata (mcap's reader)."""
    from mcap.reader import make_reader

    out, md = [], {}
    with open(path, "rb") as f:
        rd = make_reader(f)
        for _, ch, msg in rd.iter_messages(log_time_order=False):
            out.append((ch.topic, msg.log_time, bytes(msg.data)))
        for m in rd.iter_metadata():
            if m.name == "tether_sim":
                md.update(m.metadata)
    return out, md


#: metadata that differs between the two runs of one case: times, timings, and the engine itself
DIFFERS = {"started", "finished", "plant_engine", "config", "outcome"}

CASES = {
    # the paper's back-swing with its optimum (law longitudinal)
    "backswing": lambda: RunConfig(scenario="backswing", law="longitudinal", t_end=20.0),
    # YES2's ejection: the table stage paying out a 50 m tether, segment 0 slack, stabilised steps
    "yes2_ejection": lambda: RunConfig(scenario="yes2", law="deployment", t_end=20.0)
    .with_normalised_gains(DEPLOYMENT_K1N, DEPLOYMENT_K2N),
    # a winch pay-out, released by the controller's time rule, then the tether cut
    "release_cut": lambda: RunConfig(scenario="deployment", law="deployment", t_end=12.0,
                                     deployment={"L_target": 600.0, "cut_tether": True},
                                     release_rule="time", release_time=6.0)
    .with_normalised_gains(DEPLOYMENT_K1N, DEPLOYMENT_K2N),
    # the low-orbit environment: J2 and the exponential atmosphere on tether and bodies
    "environment": lambda: RunConfig(scenario="swing3d", law="lateral", t_end=60.0, step=0.5,
                                     overrides={"gravity": "j2", "atmosphere": "exponential"}),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_two_engines_record_the_same_run(case, tmp_path):
    cfg = CASES[case]().validate()
    runs = {}
    for engine in ("fmu", "model"):
        path = tmp_path / f"{engine}.mcap"
        res = simulate(replace(cfg, engine=engine), record=str(path))
        assert res.status == "ok", res.message
        runs[engine] = (res, *read_mcap(path))
    (r_f, msgs_f, md_f), (r_m, msgs_m, md_m) = runs["fmu"], runs["model"]
    assert md_f["plant_engine"] == "fmu" and md_m["plant_engine"] == "model"
    assert len(msgs_f) > 100
    assert msgs_m == msgs_f  # every message, byte for byte, in the same order
    assert {k: v for k, v in md_m.items() if k not in DIFFERS} == {k: v for k, v in md_f.items() if k not in DIFFERS}
    outcome_m, outcome_f = json.loads(md_m["outcome"]), json.loads(md_f["outcome"])
    for k in ("wall", "cpu", "rec"):
        outcome_m.pop(k, None), outcome_f.pop(k, None)
    assert outcome_m == outcome_f
    assert json.loads(md_m["config"]) == dict(json.loads(md_f["config"]), engine="model")
    assert md_m["fmu_guid"] == md_f["fmu_guid"]  # the model names the FMU of its sources
    assert (r_m.J_E, r_m.J_L, r_m.F_min, r_m.F_max, r_m.steps) == (r_f.J_E, r_f.J_L, r_f.F_min, r_f.F_max, r_f.steps)
    if case == "release_cut":  # the paths this case is for were taken
        topics = {t for t, _, _ in msgs_f}
        assert topics, "no messages"
        with plants.checkout(replace(cfg, engine="model")) as p:
            simulate(replace(cfg, engine="model"), plant=p)
            sc = dict(zip(p.output_names, p.outputs()))
        assert sc["released"] == 1.0 and sc["tether_cut"] == 1.0


def test_states_rewind_and_cross_the_engines():
    """A state serialised by the FMU restores in the model (and back), and both continue alike;
    a rewind by get_state/set_state repeats the steps exactly."""
    cfg = RunConfig(scenario="backswing", law="passive", t_end=1.0).validate()
    fmu = plants.load_plant(replace(cfg, engine="fmu"))
    model = plants.load_plant(replace(cfg, engine="model"))
    try:
        for k in range(150):
            fmu.step(25.0 * np.sin(0.1 * k), 0.01)
        blob = fmu.serialize_state()
        model.deserialize_state(blob)
        assert model.time_ns == fmu.time_ns
        assert np.array_equal(model.outputs(), fmu.outputs())
        s0 = model.get_state()
        for k in range(50):
            assert model.step(-10.0 + k, 0.01) and fmu.step(-10.0 + k, 0.01)
        first = model.outputs()
        assert np.array_equal(first, fmu.outputs())
        model.set_state(s0)  # rewind and repeat
        for k in range(50):
            assert model.step(-10.0 + k, 0.01)
        assert np.array_equal(model.outputs(), first)
        assert model.mission_sensors() == fmu.mission_sensors() and model.sensors() == fmu.sensors()
        fmu.deserialize_state(model.serialize_state())  # and back: the FMU takes the model's state
        assert np.array_equal(fmu.outputs(), model.outputs())
        with pytest.raises(ValueError):
            model.deserialize_state(b"TPH2" + b"\0" * 40)
    finally:
        fmu.close()
        model.close()
    assert model.closed and fmu.closed
    with pytest.raises(Exception, match="closed"):
        model.step(0.0, 0.01)


#: a force far beyond anything the tether carries: the state becomes non-finite, the step is refused
_DIVERGE = """
import json, sys
import numpy as np
from cosim import plants
from cosim.config import RunConfig
cfg = RunConfig(scenario="backswing", law="passive", t_end=1.0, engine=sys.argv[1]).validate()
with plants.checkout(cfg) as p:
    ok = [p.step(1e300, 0.01), p.step(1e300, 0.01)]
    print(json.dumps({"ok": ok, "t_ns": p.time_ns, "finite": bool(np.all(np.isfinite(p.outputs())))}))
"""


@pytest.mark.parametrize("engine", ["fmu", "model"])
def test_a_bad_parameter_is_named_and_a_divergence_reported(engine):
    bad = RunConfig(scenario="backswing", t_end=1.0, overrides={"EA_T": -1.0}, engine=engine)
    with pytest.raises(ParameterError, match="EA_T"):
        plants.load_plant(bad)
    # the FMU's discard path runs in a fresh process: pythonfmu 0.7.0 has segfaulted there once
    # in a process that had loaded many FMU instances (docs/fmu.md, Known issues)
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", _DIVERGE, engine], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["ok"][0] is False and got["t_ns"] <= 10_000_000
    assert got["finite"]  # the refused state was not committed


def test_the_engine_option_and_its_default():
    assert RunConfig(scenario="backswing").plant.engine_used == "model"
    assert RunConfig(scenario="backswing", fmu="x.fmu").plant.engine_used == "fmu"
    with pytest.raises(ValueError, match="--plant"):
        RunConfig(scenario="backswing", fmu="x.fmu", engine="model").validate()
    with pytest.raises(ValueError, match="engine"):
        RunConfig(scenario="backswing", engine="gpu").validate()
    d = RunConfig(scenario="backswing").to_dict()
    assert "engine" not in d  # the default leaves the configs of older recordings as they were
    assert RunConfig(**RunConfig(scenario="backswing", engine="fmu").to_dict()).engine == "fmu"


def test_the_command_line_chooses_the_engine(tmp_path):
    """``tether simulate --plant fmu`` steps the FMU (the recording says so, and equals the API's
    default run through the model, message for message); ``--plant model --fmu FILE`` is refused
    with one line."""
    import subprocess
    import sys

    import tether_sim as ts

    rec = tmp_path / "fmu.mcap"
    p = subprocess.run([sys.executable, "-m", "tether_cli.main", "simulate", "backswing", "--t-end", "3",
                        "--plant", "fmu", "--no-progress", "-o", str(rec)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    bad = subprocess.run([sys.executable, "-m", "tether_cli.main", "simulate", "backswing", "--t-end", "3",
                          "--plant", "model", "--fmu", str(rec)], capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "--plant" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1, bad.stderr
    msgs_f, md_f = read_mcap(rec)
    model = tmp_path / "model.mcap"
    ts.simulate("backswing", t_end=3.0, record=model)
    msgs_m, md_m = read_mcap(model)
    assert (md_f["plant_engine"], md_m["plant_engine"]) == ("fmu", "model")
    assert msgs_m == msgs_f and len(msgs_f) > 100
