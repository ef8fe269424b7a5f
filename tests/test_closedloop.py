"""The offline closed loop: real FMU (fmpy) + the winch controller, rewinds, divergence,
recordings read back by an independent reader, parity with the live ROS 2 run."""
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from cosim import loop as cosim_loop
from cosim import plants
from cosim.config import RunConfig

PAPER_OPT = (-0.275, 101.08)


def backswing(t_end=30.0, k1n=0.0, k2n=10.0, **kw) -> RunConfig:
    return RunConfig(scenario="backswing", n=20, t_end=t_end, **kw).with_normalised_gains(k1n, k2n).validate()


@pytest.fixture(scope="module", autouse=True)
def _free_cached_plants():
    yield
    plants.clear_cache()  # plants simulate() loaded for itself


@pytest.fixture(scope="module")
def plant():
    p = plants.load_plant(backswing())
    try:
        yield p
    finally:
        p.close()


def test_rewind_reproduces_a_fresh_plant_and_gains_matter(plant):
    cfg = backswing()
    r1 = cosim_loop.simulate(cfg, plant=plant)
    r2 = cosim_loop.simulate(cfg, plant=plant)  # rewound by set_state
    assert not r1.diverged and r1.steps == 3000 and r1.t_end == pytest.approx(30.0)
    assert r1.J_E == r2.J_E and r1.J_L == r2.J_L
    r3 = cosim_loop.simulate(backswing(k1n=PAPER_OPT[0], k2n=PAPER_OPT[1]), plant=plant)
    assert r3.J_L != r1.J_L and max(abs(r3.F_min), r3.F_max) > max(abs(r1.F_min), r1.F_max)
    fresh = plants.load_plant(cfg)
    try:
        r4 = cosim_loop.simulate(cfg, plant=fresh)
    finally:
        fresh.close()
    assert r4.J_E == r1.J_E and r4.J_L == r1.J_L
    # sampled outputs end at t_N with the FMU's criteria
    r5 = cosim_loop.simulate(cfg, plant=plant, sample_every=100)
    assert r5.samples["t"][-1] == pytest.approx(30.0) and r5.samples["J_E"][-1] == r1.J_E
    assert len(r5.samples["t"]) == 31 and np.all(np.diff(r5.samples["J_E"]) > 0)


def test_plant_with_other_parameters_is_refused(plant):
    with pytest.raises(ValueError, match="other plant parameters"):
        cosim_loop.simulate(RunConfig(scenario="backswing", n=20, t_end=1.0, overrides={"D_T": 100.0}), plant=plant)
    from fmu_tether.host import PlantFMU

    with PlantFMU(plants.fmu_path(backswing()), "backswing", {"M_P": 200.0}) as other:  # not loaded by closedloop
        with pytest.raises(ValueError, match="other plant parameters"):
            cosim_loop.simulate(backswing(t_end=1.0), plant=other)
    with pytest.raises(ValueError, match="record_every"):
        cosim_loop.simulate(backswing(t_end=1.0), plant=plant, record_every=0)


def test_divergence_is_reported_not_raised(tmp_path):
    # internal step 0.5 s: far beyond RK4's stability limit (~0.08 s) for this tether. Run in a
    # fresh process: a segfault inside fmi2DoStep was seen once in a pytest worker that had
    # loaded ~150 plants before this test (not reproduced alone; see docs/fmu.md, known issues)
    rec = tmp_path / "div.mcap"
    code = (
        "import json, sys\n"
        "from cosim import loop\n"
        "from cosim.config import RunConfig\n"
        "cfg = RunConfig(scenario='backswing', n=20, t_end=100.0, step=0.5, overrides={'max_step': 0.5})\n"
        "cfg = cfg.with_normalised_gains(0.0, 10.0)\n"
        "res = loop.simulate(cfg, record=sys.argv[1])\n"
        "print(json.dumps(dict(diverged=res.diverged, J_E=repr(res.J_E), J_L=repr(res.J_L),\n"
        "                      diverged_at=res.diverged_at, steps=res.steps, message=res.message)))\n")
    p = subprocess.run([sys.executable, "-c", code, str(rec)], capture_output=True, text=True, timeout=600,
                       cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    assert p.returncode == 0, p.stderr[-2000:]
    res = json.loads(p.stdout.strip().splitlines()[-1])
    J_E, J_L = float(res["J_E"]), float(res["J_L"])
    assert res["diverged"] and J_E == math.inf and J_L == math.inf
    assert res["diverged_at"] is not None and 0.0 < res["diverged_at"] < 100.0
    assert res["steps"] == round(res["diverged_at"] / 0.5) and "diverged" in res["message"]
    assert not math.isnan(J_E) and not math.isnan(J_L)
    steps = res["steps"]
    from msgs_conv.reader import read_recording

    r = read_recording(rec)
    assert r.complete and r.metadata["status"] == "diverged"
    assert int(r.metadata["steps_done"]) == steps
    assert len(r.series("/tether/plant/outputs")["t"]) == steps + 1  # the refused step's sample too


def test_recording_format_and_criteria(plant, tmp_path):
    """Read back with rosbags and mcap (independent of our reader): topics, counts, metadata;
    trapezoidal J_E from the recorded samples vs the FMU's integral within 0.1 %."""
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    cfg = backswing(t_end=40.0, beads_every=50)
    path = tmp_path / "sim.mcap"
    res = cosim_loop.simulate(cfg, record=path, plant=plant)
    assert not res.diverged and res.recording == str(path)
    N = 4000
    with AnyReader([path]) as rd:
        counts = {c.topic: c.msgcount for c in rd.connections}
        conns = [c for c in rd.connections if c.topic == "/tether/plant/outputs"]
        E, W, J, t = [], [], [], []
        for conn, ts, raw in rd.messages(connections=conns):
            msg = rd.deserialize(raw, conn.msgtype)
            names = msg.layout.dim[0].label.split(",")
            d = dict(zip(names, msg.data))
            E.append(d["E_kin_rel"]), W.append(d["W_T"]), J.append(d["J_E"]), t.append(ts * 1e-9)
    # the states t_0 .. t_N (the final state at t_N has no command after it)
    assert counts == {"/clock": N + 1, "/tether/winch/joint_states": N + 1, "/tether/winch/effort_command": N,
                      "/tether/payload/pose": N + 1, "/tether/plant/outputs": N + 1, "/tether/beads": N // 50 + 1,
                      "/tf": N // 50 + 1, "/tether/markers": N // 50 + 1, "/tf_static": 1}
    t = np.array(t)
    assert t[0] == 0.0 and t[-1] == 40.0 and np.allclose(np.diff(t), 0.01)
    trap = float(np.sum(0.5 * (np.add(E[1:], E[:-1]) + np.add(W[1:], W[:-1])) * np.diff(t)))
    fmu = J[-1] - J[0]
    assert abs(trap - fmu) / fmu < 1e-3
    assert res.J_E == J[-1]  # the recording ends at t_N: its last J_E is the result
    with open(path, "rb") as f:
        r = make_reader(f)
        md = {}
        for m in r.iter_metadata():
            if m.name == "tether_sim":
                md.update(m.metadata)
        assert r.get_header().profile == "ros2"
    assert md["source"] == "tether simulate" and md["status"] == "ok" and md["steps_done"] == str(N)
    for key in ("config", "scenario", "gains", "gains_normalised", "plant_params", "fmu_guid", "orbital_rate",
                "l_S_eq", "n_steps", "beads_every", "step", "law"):
        assert key in md, key
    again = RunConfig.from_metadata(md)
    assert again.gains == cfg.gains and again.scenario == "backswing" and again.t_end == 40.0
    assert json.loads(md["outcome"])["J_E"] == res.J_E


def test_parity_with_the_live_ros_run(tmp_path, free_domain):
    """tether run (bridge + controller over DDS) and tether simulate: identical recordings."""
    from msgs_conv.reader import read_recording

    live, sim = tmp_path / "live.mcap", tmp_path / "sim.mcap"
    args = ["backswing", "--t-end", "20", "--k1n", "-0.275", "--k2n", "101.08", "--no-progress"]
    # a domain no other DDS participant on this machine uses (concurrent test sessions)
    env = dict(os.environ, ROS_DOMAIN_ID=free_domain, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    p = subprocess.run([sys.executable, "-m", "tether_cli.main", "run", *args, "-o", str(live)], env=env,
                       capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, p.stderr
    q = subprocess.run([sys.executable, "-m", "tether_cli.main", "simulate", *args, "-o", str(sim)], env=env,
                       capture_output=True, text=True, timeout=240)
    assert q.returncode == 0, q.stderr
    a, b = read_recording(live), read_recording(sim)
    assert a.metadata["source"] == "tether run" and b.metadata["source"] == "tether simulate"
    oa, ob = a.series("/tether/plant/outputs"), b.series("/tether/plant/outputs")
    assert len(oa["t"]) == len(ob["t"]) == 2001 and oa["t"][-1] == ob["t"][-1] == 20.0  # ends at t_N
    # one loop: the criteria agree exactly, and tether analyse reports at t_N exactly what the
    # run itself returned (the outcome record holds the loop's SimResult)
    from analysis.report import load_run, summarise

    for rec, series in ((a, oa), (b, ob)):
        outcome = json.loads(rec.metadata["outcome"])
        s = summarise(load_run(rec.path))
        assert s["J_E"] == outcome["J_E"] == series["J_E"][-1] and s["J_L"] == outcome["J_L"]
        assert s["t_end"] == 20.0
    assert oa["J_E"][-1] == ob["J_E"][-1] and oa["J_L"][-1] == ob["J_L"][-1]
    Fa, Fb = a.series("/tether/winch/effort_command")["F_act"], b.series("/tether/winch/effort_command")["F_act"]
    assert np.max(np.abs(Fa)) > 1.0 and np.array_equal(Fa, Fb)  # the same forces, bit for bit
    for k in ("config", "plant_params", "fmu_guid", "l_S_eq", "orbital_rate", "gains"):
        assert a.metadata[k] == b.metadata[k], k
    # the live run stepped the FMU over DDS, the offline one the FMU's model in process
    assert (a.metadata["plant_engine"], b.metadata["plant_engine"]) == ("fmu", "model")
    for t in ("/tf", "/tf_static", "/tether/markers"):  # the 3-D view: the same bytes
        assert a.messages(t) == b.messages(t) and a.messages(t), t


def test_cli_simulate_summary_and_bad_input(tmp_path):
    out = tmp_path / "s.mcap"
    cmd = [sys.executable, "-m", "tether_cli.main", "simulate", "backswing", "--t-end", "5", "--no-progress"]
    p = subprocess.run(cmd + ["-o", str(out)], capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, p.stderr
    assert "J_E [J s]" in p.stdout and "completed 500 steps" in p.stdout and out.stat().st_size > 0
    p = subprocess.run(cmd + ["-o", str(out)], capture_output=True, text=True, timeout=240)
    assert p.returncode == 2 and "exists" in p.stderr and "Traceback" not in p.stderr
    p = subprocess.run(cmd + ["--set", "M_P=-3"], capture_output=True, text=True, timeout=240)
    assert p.returncode == 2 and "M_P" in p.stderr and "Traceback" not in p.stderr
    p = subprocess.run(cmd + ["--record-every", "0"], capture_output=True, text=True, timeout=240)
    assert p.returncode == 2 and "--record-every" in p.stderr
