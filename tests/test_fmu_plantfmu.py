"""PlantFMU (the fmpy host wrapper) and the FMU's FMI behaviour: interface, start values,
FMU state, divergence, bad input (the FMU's own error status and message; the host survives)."""
from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap
import zipfile

import numpy as np
import pytest

from fmu_tether import layout as L
from fmu_tether import params as P
from fmu_tether.host import PlantError, PlantFMU, ensure_fmu

H = 0.01


@pytest.fixture(scope="module")
def fmu20():
    return ensure_fmu(20)


def test_interface(fmu20):
    from fmpy import read_model_description

    with PlantFMU(fmu20, "backswing", {"D_T": 0.0}, instance_name="iface") as plant:
        vals = P.resolve("backswing", {"D_T": 0.0}, 20)
        eq = P.equilibrium(vals, 20)
        assert plant.n == 20 and plant.params == vals
        assert plant.guid == read_model_description(str(fmu20)).guid
        assert plant.output_names == L.output_names(20)
        assert plant.orbital_rate == eq.Omega and plant.l_S_eq == eq.seg_len[0]
        assert plant.time == 0.0
        for _k in range(1, 51):
            assert plant.step(0.5, H)
        assert plant.time_ns == 50 * 10_000_000
        out = plant.outputs()
        assert out.shape == (L.n_outputs(20),) and np.all(np.isfinite(out))
        assert np.array_equal(plant.scalars(), out[:L.N_SCALAR_OUT])
        assert np.array_equal(plant.beads(), out[L.N_SCALAR_OUT:].reshape(3, 20))
        sens = plant.sensors()
        assert sens == tuple(out[L.O[k]] for k in ("l_S", "dl_S", "theta_S", "dtheta_S", "phi_S", "dphi_S", "T_S"))
        assert out[L.O["theta_S"]] == pytest.approx(0.6, abs=0.01)  # backswing starts 0.6 rad ahead
        assert out[L.O["W_act"]] != 0.0  # the input reached the model


def test_time_is_integer_ns_and_stamps_never_drift(fmu20):
    """h = 0.1 s is no binary fraction: k*h (float) and the stamp k*h_ns drift apart. The FMU
    is called at t_k = (k*h_ns)/1e9 exactly -- the stamp's time -- with fmi2DoStep's
    noSetFMUStatePriorCommunicationPoint = False (the loop rewinds with set_state), and the
    FMU's own time (in its state snapshot) is the stamp's time after every step."""
    from fmu_tether.model import snapshot_header

    h, h_ns, N = 0.1, 100_000_000, 300
    assert any(k * h != (k * h_ns) / 1e9 for k in range(N))  # the premise: float k*h drifts
    with PlantFMU(fmu20) as plant:
        real = plant._fDoStep
        calls = []

        def do_step(c, t, step, no_set_prior):  # the real FMI call, its arguments recorded
            calls.append((t, step, no_set_prior))
            return real(c, t, step, no_set_prior)

        plant._fDoStep = do_step
        for k in range(N):
            assert plant.time_ns == k * h_ns and plant.time == (k * h_ns) / 1e9
            assert plant.step(1.0, h)
        assert [c[0] for c in calls] == [(k * h_ns) / 1e9 for k in range(N)]
        assert {c[1] for c in calls} == {h} and {int(c[2]) for c in calls} == {0}
        _, t_fmu, _ = snapshot_header(plant.serialize_state()[12:])
        assert abs(t_fmu - N * h_ns / 1e9) <= 4e-15 * N * h  # the FMU's time: the stamp's, to an ulp
        with pytest.raises(ValueError, match="whole number of nanoseconds"):
            plant.step(0.0, 1.0 / 3.0)
        with pytest.raises(ValueError, match="whole number of nanoseconds"):
            plant.step(0.0, -0.01)
        assert plant.time_ns == N * h_ns  # the refused steps changed nothing


def test_bad_parameters_rejected_before_the_fmu(fmu20):
    with pytest.raises(P.ParameterError, match=r"L_T = -1.0: valid range \(0, 1e\+07\] m"):
        PlantFMU(fmu20, "backswing", {"L_T": -1.0})
    with pytest.raises(P.ParameterError, match="scenario"):
        PlantFMU(fmu20, "nonsense")
    with pytest.raises(P.ParameterError, match="M_S"):
        PlantFMU(fmu20, "backswing", {"M_S": -4.0e5})


def test_bad_fmu_files(tmp_path):
    with pytest.raises(PlantError, match="not found"):
        PlantFMU(tmp_path / "missing.fmu")
    junk = tmp_path / "junk.fmu"
    junk.write_bytes(b"not a zip file")
    with pytest.raises(PlantError, match="not a valid FMU"):
        PlantFMU(junk)
    empty = tmp_path / "empty.fmu"
    with zipfile.ZipFile(empty, "w") as z:
        z.writestr("readme.txt", "no model description")
    with pytest.raises(PlantError, match="not a valid FMU"):
        PlantFMU(empty)


def test_override_equal_to_declared_start(fmu20):
    # stationkeeping with L_T = 20 km (the declared start, which the FMU treats as "not set")
    with PlantFMU(fmu20, "stationkeeping", {"L_T": 20.0e3}) as plant:
        assert plant.params["L_T"] == 20.0e3 and plant.params["M_P"] == 500.0
        assert plant.l_S_eq == P.equilibrium(plant.params, 20).seg_len[0]
        assert plant.scalars()[L.O["r_P"]] == pytest.approx(20.0e3, rel=0.01)


def test_get_set_state_reproduces_bitwise(fmu20):
    def run(plant, k):
        return np.array([(plant.step(10.0 * math.sin(0.3 * i), H), plant.outputs())[1] for i in range(k)])

    with PlantFMU(fmu20) as plant:
        run(plant, 20)
        s = plant.get_state()
        t = plant.time
        a = run(plant, 30)
        plant.set_state(s)
        assert plant.time == t
        b = run(plant, 30)
        assert np.array_equal(a, b)

        blob = plant.serialize_state()
        c = run(plant, 30)
        with PlantFMU(fmu20, instance_name="other") as other:
            other.deserialize_state(blob)
            assert other.time == t + 30 * H
            d = run(other, 30)
            assert other.time == plant.time
        assert np.array_equal(c, d)
        assert b"pickle" not in blob and blob[:4] == b"TPH2"

        with pytest.raises(ValueError):
            plant.deserialize_state(b"garbage" * 10)
        with pytest.raises(ValueError, match="wrong size|n = "):  # a state of an n = 21 plant
            plant.deserialize_state(blob[:12] + blob[12:].replace(b"\x14\x00\x00\x00", b"\x15\x00\x00\x00", 1))
        assert plant.step(0.0, H)  # a rejected state changed nothing


def test_state_with_nan_is_refused_by_the_fmu(fmu20):
    import struct
    with PlantFMU(fmu20) as plant:
        blob = bytearray(plant.serialize_state())
        head = struct.calcsize("<4sq") + struct.calcsize("<4sidd")
        blob[head:head + 8] = struct.pack("<d", math.nan)
        with pytest.raises(PlantError, match="non-finite"):
            plant.deserialize_state(bytes(blob))


def test_divergence_is_a_discard_without_nan(fmu20):
    # max_step far above the stability limit (about 0.05 s here)
    with PlantFMU(fmu20, "backswing", {"max_step": 5.0}) as plant:
        ok, k = True, 0
        while ok and k < 200:
            before = plant.outputs()
            t = plant.time
            ok = plant.step(0.0, 1.0)
            k += 1
        assert not ok, "the unstable integration never diverged"
        assert plant.time == t
        after = plant.outputs()
        # state not committed; the last committed state is huge but finite: only the outputs
        # that square it (energies) or the payload's osculating orbit may overflow there
        big = [L.O[k] for k in ("E_kin_rel", "E_mech", "perigee_alt_P", "apogee_alt_P", "ecc_P")]
        assert np.all(np.isfinite(np.delete(after, big))) and np.array_equal(before, after, equal_nan=True)
        assert any(s == 2 and "diverged" in m for s, m in plant.messages)
    with PlantFMU(fmu20) as plant:
        before = plant.outputs()
        assert not plant.step(math.nan, H)
        assert not plant.step(1e300, H)  # an absurd winch force
        assert np.array_equal(plant.outputs(), before) and plant.time == 0.0
        assert plant.step(0.0, H)  # and it carries on


def test_two_instances_are_independent(fmu20):
    with PlantFMU(fmu20, instance_name="a") as a, PlantFMU(fmu20, "backswing", {"D_T": 0.0}, instance_name="b") as b:
        for _ in range(100):
            a.step(1.0, H)
            b.step(0.0, H)
        ra, rb = a.outputs(), b.outputs()
    with PlantFMU(fmu20, instance_name="c") as c:
        for _ in range(100):
            c.step(1.0, H)
        assert np.array_equal(c.outputs(), ra) and not np.array_equal(ra, rb)


# Raw FMI through fmpy, bypassing the host's own validation, in a separate process: the
# FMU's error status and message for each non-physical input, and that the host survives.
RAW = textwrap.dedent(r"""
    import json, sys
    from fmpy import read_model_description, extract
    from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, \
        fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE
    from fmpy import calloc, free
    path = sys.argv[1]
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(path)
    msgs = []
    def logger(env, name, status, cat, msg):
        msgs.append((status, msg.decode()))
    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    from fmpy.logging import addLoggerProxy
    from ctypes import byref
    addLoggerProxy(byref(cb))
    cases = json.loads(sys.argv[2])
    results = {}
    for label, (kind, name, value) in cases.items():
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier="TetherPlant", instanceName=label)
        fmu.instantiate(callbacks=cb, loggingOn=True)
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        del msgs[:]
        status = 0
        try:
            if kind == "real":
                fmu.setReal([vr[name]], [value])
            elif kind == "string":
                fmu.setString([vr[name]], [value])
            elif kind == "all_starts":  # an importer that writes every declared start value
                for v in md.modelVariables:
                    if v.causality == "parameter" and v.type == "Real":
                        fmu.setReal([v.valueReference], [float(v.start)])
                fmu.setString([vr["scenario"]], [value])
            fmu.exitInitializationMode()
            fmu.doStep(0.0, 0.01)
            got = fmu.getReal([vr["L_T"], vr["r_P"]])
        except Exception as exc:
            status = getattr(exc, "status", -1)
            got = None
        results[label] = dict(status=status, messages=[m for s, m in msgs if s >= 2], got=got)
        fmu.fmi2FreeInstance(fmu.component)  # safe even after fmi2Fatal
    # the host survives: a fresh, valid instance runs
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier="TetherPlant", instanceName="after")
    fmu.instantiate(callbacks=cb, loggingOn=True)
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    for k in range(10):
        fmu.doStep(k * 0.01, 0.01)
    results["after"] = fmu.getReal([vr["r_P"]])
    fmu.terminate()
    fmu.fmi2FreeInstance(fmu.component)
    print(json.dumps(results), flush=True)
""")


def test_raw_fmi_bad_inputs_error_status_and_message(fmu20, tmp_path):
    cases = {
        "L_T_zero": ["real", "L_T", 0.0],
        "L_T_negative": ["real", "L_T", -100.0],
        "M_P_negative": ["real", "M_P", -5.0],
        "M_S_negative": ["real", "M_S", -1.0],
        "rho_T_negative": ["real", "rho_T", -0.3e-3],
        "unknown_scenario": ["string", "scenario", "moonshot"],
        "all_starts_stationkeeping": ["all_starts", "scenario", "stationkeeping"],
    }
    script = tmp_path / "raw.py"
    script.write_text(RAW)
    r = subprocess.run([sys.executable, str(script), str(fmu20), json.dumps(cases)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]  # incl. a clean interpreter exit
    res = json.loads(r.stdout.strip().splitlines()[-1])
    expect = {
        "L_T_zero": "invalid parameter L_T = 0.0: valid range (0, 1e+07] m",
        "L_T_negative": "invalid parameter L_T = -100.0: valid range (0, 1e+07] m",
        "M_P_negative": "invalid parameter M_P = -5.0: valid range (0, 1e+09] kg",
        "M_S_negative": "invalid parameter M_S = -1.0: valid range (0, 1e+12] kg",
        "rho_T_negative": "invalid parameter rho_T = -0.0003: valid range (0, 100] kg/m",
        "unknown_scenario": "invalid parameter scenario = 'moonshot': must be one of stationkeeping, swing3d, backswing",
    }
    for label, text in expect.items():
        assert res[label]["status"] == 4, (label, res[label])  # fmi2Fatal from exitInitializationMode
        assert any(text in m for m in res[label]["messages"]), (label, res[label]["messages"])
        assert text in r.stderr  # and on stderr, for a plain `fmpy simulate`
    # every start value written (the declared ones) + a scenario: the preset wins
    sk = res["all_starts_stationkeeping"]
    assert sk["status"] == 0 and sk["got"][0] == 100.0e3 and sk["got"][1] == pytest.approx(100.0e3, rel=0.01)
    assert res["after"][0] == pytest.approx(20.0e3 * math.cos(0.6), rel=0.01)  # backswing, 0.6 rad ahead


def test_tunable_and_fixed_parameters_during_the_simulation(fmu20, tmp_path, capsys):
    """D_T is tunable (damping switched off mid-run stops the dissipation); L_T is fixed
    (setting it after initialisation is an error naming it)."""
    from fmpy import extract, read_model_description
    from fmpy.fmi1 import FMICallException
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu20))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu20), unzipdir=str(tmp_path / "x")),
                    modelIdentifier="TetherPlant", instanceName="tunable")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    for k in range(100):
        fmu.doStep(k * 0.1, 0.1)
    W1 = fmu.getReal([vr["W_diss"]])[0]
    assert W1 > 0.0
    fmu.setReal([vr["D_T"]], [0.0])
    assert fmu.getReal([vr["D_T"]]) == [0.0]
    for k in range(100, 200):
        fmu.doStep(k * 0.1, 0.1)
    W2 = fmu.getReal([vr["W_diss"]])[0]
    assert abs(W2 - W1) < 1e-6 * W1  # no damping, taut tether: nothing dissipated
    with pytest.raises(FMICallException, match="status 4"):
        fmu.setReal([vr["L_T"]], [1.0e4])
    assert "invalid parameter L_T = 10000.0: fixed after initialisation" in capsys.readouterr().err
    fmu.fmi2FreeInstance(fmu.component)
