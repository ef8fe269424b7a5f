"""TetherPlant.fmu in other FMI hosts than fmpy: DNV's libcosim (``libcosimpy``, the Open
Simulation Platform's C++ co-simulation library), compared step by step with fmpy.

libcosim's ``setup()`` enters Initialization Mode, reads the outputs, and only then writes the
start values: before the FMU accepted them there (docs/fmu.md) a start value for any fixed parameter (``scenario``,
``theta_0``) ended the process (fmi2Fatal "fixed after initialisation", then
``terminate called after throwing an instance of 'cosim::error'``). Each host runs in its own
subprocess (the FMU embeds Python; libcosim loads its own copy of the FMU's binary).
"""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from fmu_tether import layout as L
from fmu_tether import params as P
from fmu_tether.host import ensure_fmu


CASE = {"scenario": "swing3d", "reals": {"theta_0": 0.35, "strain_0": 1.0e-4, "D_T": 1500.0}}
H, STEPS = 0.1, 300  # 30 s of 0.1 s communication steps
NAMES = list(L.output_names(20))  # every output (scalars and beads)

LIBCOSIM = textwrap.dedent(r"""
    import json, os, sys
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimSlave import CosimLocalSlave
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimLogging import log_output_level, CosimLogLevel

    path, case, h, steps, names = sys.argv[1], json.loads(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4]), json.loads(sys.argv[5])
    log_output_level(CosimLogLevel.WARNING)
    ex = CosimExecution.from_step_size(int(round(h * 1e9)))  # nanoseconds
    idx = ex.add_local_slave(CosimLocalSlave(fmu_path=path, instance_name="plant"))
    vr = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    ok = [ex.string_initial_value(idx, vr["scenario"], case["scenario"])]
    ok += [ex.real_initial_value(idx, vr[k], v) for k, v in case["reals"].items()]
    assert all(ok), ok
    refs = [vr[n] for n in names]
    rec = []
    for k in range(steps):
        assert ex.step(), f"libcosim step {k} failed"
        rec.append(obs.last_real_values(idx, refs))
    params = obs.last_real_values(idx, [vr[k] for k in sorted(case["reals"])] + [vr["L_T"], vr["phi_0"]])
    scen = obs.last_string_values(idx, [vr["scenario"]])
    print(json.dumps(dict(rec=rec, params=params, scenario=[s.decode() if isinstance(s, bytes) else s for s in scen])), flush=True)
""")

FMPY = textwrap.dedent(r"""
    import json, os, sys
    import numpy as np
    from fmpy import read_model_description, extract, simulate_fmu
    from fmpy.fmi2 import FMU2Slave

    path, case, h, steps, names = sys.argv[1], json.loads(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4]), json.loads(sys.argv[5])
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    refs = [vr[n] for n in names]
    unzip = extract(path)

    def low_level(points):
        # low-level API: start values before Initialization Mode, fmi2DoStep(t_k, t_k+1 - t_k)
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier="TetherPlant", instanceName="ref")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.setString([vr["scenario"]], [case["scenario"]])
        for k, v in case["reals"].items():
            fmu.setReal([vr[k]], [v])
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        rec = [fmu.getReal(refs)]
        for k in range(steps):
            fmu.doStep(points(k), points(k + 1) - points(k)) if points else fmu.doStep(k * h, h)
            rec.append(fmu.getReal(refs))
        fmu.terminate()
        fmu.freeInstance()
        return rec

    low = low_level(None)  # t_k = k h, every step exactly h
    # libcosim's communication points: integer nanoseconds, converted to double seconds
    # (cosim::to_double_time_point = ns / 1e9), step = difference of those (to_double_duration)
    h_ns = int(round(h * 1e9))
    cosim_points = low_level(lambda k: (k * h_ns) / 1e9)
    # fmpy.simulate_fmu's communication points: t_k = k h, step = t_k+1 - t_k
    fmpy_points = low_level(lambda k: k * h)
    # simulate_fmu: fmpy's high-level driver (start values, output interval = communication step)
    res = simulate_fmu(path, start_values=dict(case["reals"], scenario=case["scenario"]),
                       stop_time=steps * h, output_interval=h, output=names)
    sim = np.column_stack([res[n] for n in names]).tolist()
    print(json.dumps(dict(low=low, cosim_points=cosim_points, fmpy_points=fmpy_points, sim=sim, time=res["time"].tolist())), flush=True)
""")

LIBCOSIM_BAD = textwrap.dedent(r"""
    import sys
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimSlave import CosimLocalSlave
    from libcosimpy.CosimLogging import log_output_level, CosimLogLevel
    log_output_level(CosimLogLevel.WARNING)  # libcosim prints each FMU message with its category
    ex = CosimExecution.from_step_size(int(1e8))
    idx = ex.add_local_slave(CosimLocalSlave(fmu_path=sys.argv[1], instance_name="plant"))
    vr = {v.name.decode(): v.reference for v in ex.slave_variables(idx)}
    ex.real_initial_value(idx, vr["strain_0"], 0.9)
    ex.step()
    print("stepped", flush=True)
""")


def _run(tmp_path, name, text, *args, check=True):
    script = tmp_path / f"run_{name}.py"  # not fmpy.py: it would shadow the package
    script.write_text(text)
    r = subprocess.run([sys.executable, str(script), str(ensure_fmu(20)), *args],
                       capture_output=True, text=True, timeout=300)
    if check:
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
        return json.loads(r.stdout.strip().splitlines()[-1])
    return r


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("hosts")
    args = (json.dumps(CASE), str(H), str(STEPS), json.dumps(NAMES))
    return _run(tmp, "libcosim", LIBCOSIM, *args), _run(tmp, "fmpy", FMPY, *args)


def _max_rel(a, b):
    """Largest |a - b| relative to the output's own scale (max |b| over the run, per column)."""
    scale = np.maximum(np.max(np.abs(b), axis=0), 1e-300)
    return float(np.max(np.abs(a - b) / scale))


def test_libcosim_start_values_agree_with_fmpy(runs):
    cosim, ref = runs
    lc = np.array(cosim["rec"])  # after step 1 .. STEPS (libcosim's observer samples after each step)
    low = np.array(ref["low"])  # t = 0, then after step 1 .. STEPS
    assert lc.shape == (STEPS, len(NAMES)) and low.shape == (STEPS + 1, len(NAMES))
    # the case took effect in libcosim: the start values, and the preset for the rest
    assert cosim["scenario"] == [CASE["scenario"]]
    assert cosim["params"] == ([CASE["reals"][k] for k in sorted(CASE["reals"])]
                               + [P.SCENARIOS["swing3d"]["L_T"], P.SCENARIOS["swing3d"]["phi_0"]])
    O = {n: i for i, n in enumerate(NAMES)}
    assert lc[0, O["theta_S"]] == pytest.approx(CASE["reals"]["theta_0"], abs=0.01)
    assert lc[0, O["phi_S"]] == pytest.approx(P.SCENARIOS["swing3d"]["phi_0"], abs=0.01)
    assert np.ptp(lc[:, O["r_P"]]) > 0.0 and np.ptp(lc[:, O["T_S"]]) > 0.0
    # fmpy driven through libcosim's communication points: every output at every step to 1e-9
    # of its scale (measured: identical)
    same = np.array(ref["cosim_points"])
    err = _max_rel(lc, same[1:])
    print(f"libcosim vs fmpy (same communication points): max |diff| / scale = {err:.3g}")
    assert err <= 1e-9, err
    for name in ("r_P", "u_P", "T_S", "W_T"):
        assert np.allclose(lc[:, O[name]], same[1:, O[name]], rtol=1e-9, atol=0.0), name
    # fmpy with t_k = k h, every step exactly 0.1 s: libcosim's steps differ from 0.1 in the last
    # bits (0.09999999999999787 .. 0.10000000000000142), and the tether amplifies that
    # (measured over 30 s: r_P 4e-16, u_P 4e-14, W_T 5e-12, T_S 3e-9, dl_S 2e-7 of their scales)
    steps = np.diff([(k * int(round(H * 1e9))) / 1e9 for k in range(STEPS + 1)])
    assert np.ptp(steps) > 0.0 and np.max(np.abs(steps - H)) < 1e-14
    for name in ("r_P", "u_P", "W_T"):
        assert _max_rel(lc[:, [O[name]]], low[1:, [O[name]]]) <= 1e-9, name
    naive = {n: _max_rel(lc[:, [O[n]]], low[1:, [O[n]]]) for n in NAMES}
    print("libcosim vs fmpy (t = k h):", {n: f"{naive[n]:.2g}" for n in ("r_P", "u_P", "T_S", "W_T", "dl_S")})
    assert max(naive.values()) <= 1e-6, max(naive.items(), key=lambda kv: kv[1])


def test_fmpy_simulate_fmu_agrees_with_the_low_level_api(runs):
    """fmpy's own driver against its low-level API through the same communication points
    (t_k = k h, each step t_k+1 - t_k): to 1e-9 (measured: identical)."""
    _, ref = runs
    same, sim = np.array(ref["fmpy_points"]), np.array(ref["sim"])
    assert np.array_equal(ref["time"], np.arange(STEPS + 1) * H)
    assert sim.shape == same.shape
    err = _max_rel(sim, same)
    print(f"fmpy simulate_fmu vs low-level API (same points): {err:.3g}; vs t = k h with steps of exactly h: "
          f"{_max_rel(sim, np.array(ref['low'])):.3g}")
    assert err <= 1e-9, err


def test_libcosim_invalid_start_value_names_the_parameter(tmp_path):
    """An invalid start value: the FMU's fmi2Fatal names the parameter; libcosim itself then
    ends the process (it throws ``cosim::error`` from its worker thread: std::terminate)."""
    r = _run(tmp_path, "libcosim_bad", LIBCOSIM_BAD, check=False)
    text = "invalid parameter strain_0 = 0.9: valid range [-0.5, 0.5]"
    assert text in r.stderr, r.stderr[-3000:]
    # libcosim's exception text is the last message its fmi2 logger callback received
    assert "Model error: exitInitializationMode: " + text in r.stderr
    assert "stepped" not in r.stdout and r.returncode != 0
    assert "Fatal py exception" not in r.stderr  # pythonfmu's NULL-category message: not sent
