"""The run configuration (cosim.config): three frozen parts (plant, controller, run), the
controller's defaults from the controller itself, the plant resolved once, the old keywords and
the recordings' metadata as before. Pure and in-process (the controller node too: no DDS peer);
the file takes about 2 s."""
from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import os
from pathlib import Path

import pytest

from control import deployment as D
from control import laws as C
from control import release as R
from cosim import config as CC
from cosim.config import ControllerConfig, PlantConfig, RunConfig, RunOptions, controller_parameters
from fmu_tether import params as P

ROOT = Path(__file__).resolve().parent.parent
CONTROLLER_NAMES = ("law", "k1", "k2", "k3", "k4", "ks", "tau", "f_min", "f_max", "release_rule", "release_time")


def test_the_controller_part_takes_its_defaults_from_the_controller():
    """ControllerConfig's defaults are control.laws.DEFAULTS, and so are the command line's and a
    default run's controller parameters (all but l_ref, the plant's equilibrium)."""
    from tether_cli.arguments import add_run_arguments

    ctrl = ControllerConfig()
    assert (ctrl.law, ctrl.tau, ctrl.f_min, ctrl.f_max) == tuple(C.DEFAULTS[k] for k in ("law", "tau", "f_min", "f_max"))
    assert dict(ctrl.gains) == {k: C.DEFAULTS[k] for k in CC.GAIN_NAMES}
    p = argparse.ArgumentParser()
    add_run_arguments(p)
    a = p.parse_args(["backswing"])
    assert (a.tau, a.f_min, a.f_max, a.k3, a.k4, a.ks) == (ctrl.tau, ctrl.f_min, ctrl.f_max, *(ctrl.gains[k] for k in ("k3", "k4", "ks")))
    assert (a.step, a.beads_every, a.t_end) == (RunOptions().step, RunOptions().beads_every, RunOptions().t_end)
    params = controller_parameters(RunConfig(scenario="backswing").validate())
    assert {k: params[k] for k in CONTROLLER_NAMES} == {k: C.DEFAULTS[k] for k in CONTROLLER_NAMES}
    assert params["l_ref"] == pytest.approx(20e3 / 21, rel=1e-2) and params["l_ref"] != C.DEFAULTS["l_ref"]


def test_the_controller_node_declares_the_same_defaults():
    """The real ROS node (in this process, in a namespace of its own, no parameter file): its
    declared values are the controller part's defaults, and law deployment's are those of a
    RunConfig whose scenario sets none."""
    rclpy = pytest.importorskip("rclpy")
    from ros_nodes.controller import TetherController

    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=["test", "--ros-args", "-r", f"__ns:=/run_config_test_{os.getpid()}"])
    try:
        node = TetherController(context=ctx)
        try:
            names = CONTROLLER_NAMES + tuple(k for k in D.DEFAULTS if k != "deployer") + ("cut_tether",)
            got = {n: node.get_parameter(n).value for n in names}
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
    ctrl = ControllerConfig()
    assert {k: got[k] for k in CONTROLLER_NAMES} == {"law": ctrl.law, **ctrl.gains, "tau": ctrl.tau, "f_min": ctrl.f_min,
                                                     "f_max": ctrl.f_max, **R.DEFAULTS}
    dep = RunConfig(scenario="backswing", law="deployment").deployment_params()
    assert not P.SCENARIOS["backswing"].get("_deployment") and dep.pop("deployer") == "winch"
    assert {k: (list(v) if isinstance(v, tuple) else v) for k, v in got.items() if k in dep} == dep
    assert got["cut_tether"] is False and RunConfig(scenario="backswing").cut_tether() is False


@pytest.mark.parametrize("scenario", ["stationkeeping", "deployment"])
def test_the_plant_is_resolved_once(monkeypatch, scenario):
    """One fmu_tether.params.resolve and one equilibrium per plant, however often the run's
    derived values are read (stationkeeping: the horizon in orbits and l_ref share the
    equilibrium; deployment: l_ref at L_target); a changed controller or run keeps the plant's."""
    calls = {"resolve": 0, "equilibrium": 0}

    def counting(name, f):
        def wrapped(*a, **k):
            calls[name] += 1
            return f(*a, **k)
        return wrapped

    monkeypatch.setattr(P, "resolve", counting("resolve", P.resolve))
    monkeypatch.setattr(P, "equilibrium", counting("equilibrium", P.equilibrium))
    cfg = CC.config_from_options(scenario)
    for _ in range(2):
        cfg.validate()
        md = cfg.to_metadata()
        controller_parameters(cfg)
        cfg.horizon(), cfg.n_steps(), cfg.plant_values(), cfg.gain_values(), cfg.deployment_params(), cfg.stages()
        cfg.reference_length(), cfg.normalised_gains(), cfg.controller_release(), cfg.fmu_overrides()
    assert calls == {"resolve": 1, "equilibrium": 1}
    again = dataclasses.replace(cfg, tau=0.5, t_end=5.0).with_normalised_gains(-0.275, 101.08).validate()
    assert again.plant is cfg.plant and again.to_metadata()["plant_params"] == md["plant_params"]
    assert calls == {"resolve": 1, "equilibrium": 1}
    dataclasses.replace(cfg, overrides={"M_P": 100.0}).validate().to_metadata()  # another plant: resolved anew
    assert calls == {"resolve": 2, "equilibrium": 2}


def test_the_old_keywords_fill_the_parts():
    """RunConfig(...) with the flat keywords of before (and positionally in their order) builds
    the three parts; the flat names read them; the dict and the metadata are the flat fields."""
    kw = dict(scenario="deployment", overrides={"deployer": "brake"}, n=20, t_end=30.0, step=0.05, law="off",
              gains={"k1": -1.0, "k2": 2.0, "k3": 0.0, "k4": 0.0, "ks": 0.0}, tau=0.5, f_min=-5.0, f_max=5.0,
              l_ref=400.0, beads_every=7, fmu=None, deployment={"L_target": 3.0e3}, release_rule="time",
              release_time=5.0, engine="fmu")
    cfg = RunConfig(**kw)
    assert cfg.plant == PlantConfig(scenario="deployment", overrides={"deployer": "brake"}, n=20, fmu=None, engine="fmu")
    assert cfg.controller == ControllerConfig(law="passive", gains=kw["gains"], tau=0.5, f_min=-5.0, f_max=5.0, l_ref=400.0,
                                              deployment={"L_target": 3.0e3}, release_rule="time", release_time=5.0)
    assert cfg.run == RunOptions(t_end=30.0, step=0.05, beads_every=7)
    assert RunConfig(*(kw[k] for k in CC.FIELDS)) == cfg
    assert {k: getattr(cfg, k) for k in CC.FIELDS} == dict(kw, law="passive")
    d = cfg.to_dict()
    assert list(d) == list(CC.FIELDS) and d == dict(kw, law="passive") and type(d["overrides"]) is dict
    assert json.loads(cfg.to_metadata()["config"]) == dict(d, t_end=30.0, l_ref=400.0)
    assert RunConfig(**d) == cfg == RunConfig(**dataclasses.asdict(cfg)) == copy.deepcopy(cfg)
    assert RunConfig(plant=cfg.plant, controller=cfg.controller, run=cfg.run, law="lateral").law == "lateral"
    with pytest.raises(TypeError, match="unexpected keyword argument 'no_such_field'.*scenario, overrides"):
        RunConfig(scenario="backswing", no_such_field=1)
    with pytest.raises(TypeError, match="multiple values for argument 'scenario'"):
        RunConfig("backswing", scenario="swing3d")


def test_a_run_config_is_frozen_and_replace_keeps_the_other_parts():
    cfg = RunConfig(scenario="backswing", overrides={"D_T": 100.0}, t_end=10.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.law = "passive"
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.plant.n = 50
    for mapping in (cfg.overrides, cfg.gains, cfg.deployment):
        with pytest.raises(TypeError, match="frozen.*dataclasses.replace"):
            mapping["x"] = 1.0
        with pytest.raises(TypeError, match="frozen"):
            mapping.update(x=1.0)
    changed = dataclasses.replace(cfg, law="passive", t_end=20.0)
    assert changed.plant is cfg.plant and changed.law == "passive" and changed.horizon() == 20.0
    assert (cfg.law, cfg.horizon()) == ("longitudinal", 10.0)
    d = cfg.plant_values()  # a copy: changing it changes nothing
    d["M_P"] = 1.0
    assert cfg.plant_values()["M_P"] == 170.0


def test_the_command_line_is_not_in_the_core():
    """add_run_arguments / config_from_args live in tether_cli.arguments; the old import says where."""
    with pytest.raises(ImportError, match="tether_cli.arguments.add_run_arguments"):
        from cosim.config import add_run_arguments  # noqa: F401
    with pytest.raises(ImportError, match="tether_cli.arguments.live_options"):
        from cosim.liveview import live_options  # noqa: F401
    with pytest.raises(AttributeError):
        CC.no_such_name  # noqa: B018


@pytest.mark.parametrize("name", sorted(p.name for p in (ROOT / "recordings").glob("*.mcap")))
def test_the_reference_recordings_configs_read_back(name):
    """The reference recordings (made before the split) re-run as recorded: their config rebuilds,
    validates and writes the same config, gains and normalised gains; their plant parameters
    are kept (the plant has gained parameters since, at their defaults)."""
    from msgs_conv.reader import read_recording

    md = read_recording(ROOT / "recordings" / name, topics=[]).metadata
    cfg = RunConfig.from_metadata(md).validate()
    again = cfg.to_metadata()
    assert {k: again[k] for k in ("config", "scenario", "law", "step", "gains", "gains_normalised", "n")} == \
        {k: md[k] for k in ("config", "scenario", "law", "step", "gains", "gains_normalised", "n")}
    old, new = json.loads(md["plant_params"]), json.loads(again["plant_params"])
    assert {k: new[k] for k in old} == old
