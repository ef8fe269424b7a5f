"""FMI 2.0 Initialization Mode and logging, through fmpy's low-level API in a subprocess:

* parameters set *after* outputs were read in Initialization Mode (what libcosim's ``setup()``
  does) take effect: the outputs at t = 0 and after steps equal those of an instance that was
  given the same parameters before initialisation;
* every message the FMU logs reaches the importer's logger with a non-NULL category, also on
  the exception path (fmi2Fatal), where pythonfmu 0.7.0's own message would carry NULL.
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

SCRIPT = textwrap.dedent(r"""
    import json, os, sys
    from ctypes import byref
    from fmpy import read_model_description, extract, calloc, free
    from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, \
        fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE
    from fmpy.logging import addLoggerProxy

    path, mode = sys.argv[1], sys.argv[2]
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    outs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    unzip = extract(path)
    log = []  # (instance, status, category or None, message)

    def logger(env, name, status, cat, msg):
        log.append((name.decode(), int(status), None if cat is None else cat.decode(), msg.decode()))

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(byref(cb))

    def new(name):
        fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier="TetherPlant", instanceName=name)
        fmu.instantiate(callbacks=cb, loggingOn=True)
        fmu.setupExperiment(startTime=0.0)
        return fmu

    def status(f):
        try:
            f()
            return 0
        except Exception as exc:
            return getattr(exc, "status", -1)

    def set_case(fmu, case):
        fmu.setString([vr["scenario"]], [case["scenario"]])
        for k, v in case["reals"].items():
            fmu.setReal([vr[k]], [v])

    def run(fmu, steps, h):
        rec = [fmu.getReal(outs)]
        for k in range(steps):
            fmu.doStep(k * h, h)
            rec.append(fmu.getReal(outs))
        return rec

    res = {}
    if mode == "late_set":
        case, steps, h = json.loads(sys.argv[3]), int(sys.argv[4]), float(sys.argv[5])
        # A: enter Initialization Mode, read every output (defaults), then set the case
        a = new("late")
        a.enterInitializationMode()
        res["early"] = a.getReal(outs)
        res["early_L_T"] = a.getReal([vr["L_T"]])[0]
        set_case(a, case)
        res["late_t0_init"] = a.getReal(outs)  # still in Initialization Mode
        res["late_params"] = a.getReal([vr[k] for k in sorted(case["reals"])] + [vr["L_T"]])
        a.exitInitializationMode()
        res["late"] = run(a, steps, h)
        # B: the same case given before Initialization Mode
        b = new("before")
        set_case(b, case)
        b.enterInitializationMode()
        b.exitInitializationMode()
        res["before"] = run(b, steps, h)
        # C: set in Initialization Mode, outputs read twice in between, values changed twice
        c = new("twice")
        c.enterInitializationMode()
        c.setReal([vr["theta_0"]], [0.1])
        c.getReal(outs)
        c.setString([vr["scenario"]], ["stationkeeping"])
        c.getReal(outs)
        set_case(c, case)
        c.exitInitializationMode()
        res["twice"] = run(c, steps, h)
        # after initialisation: fixed parameters stay fixed, the tunable D_T stays tunable
        res["fixed_after"] = status(lambda: c.setReal([vr["theta_0"]], [0.2]))
        res["fixed_after_string"] = status(lambda: b.setString([vr["scenario"]], ["swing3d"]))
        res["tunable_after"] = status(lambda: a.setReal([vr["D_T"]], [0.0]))
        res["D_T_after"] = a.getReal([vr["D_T"]])[0]
        for f in (a, b, c):
            f.fmi2FreeInstance(f.component)
    elif mode == "logging":
        # 1. an invalid parameter set in Initialization Mode after reading outputs: fmi2Fatal at exit
        f = new("badexit")
        f.enterInitializationMode()
        f.getReal(outs)
        f.setReal([vr["L_T"]], [-5.0])
        res["bad_exit"] = status(f.exitInitializationMode)
        f.fmi2FreeInstance(f.component)
        # 2. a fixed parameter after initialisation (fatal from setReal), then a diverging step
        #    on the same (surviving) instance: its discard message still arrives
        f = new("fixed")
        f.setReal([vr["max_step"]], [5.0])
        f.enterInitializationMode()
        f.exitInitializationMode()
        res["fixed_set"] = status(lambda: f.setReal([vr["M_P"]], [200.0]))
        st, k = 0, 0
        while st == 0 and k < 200:
            st = status(lambda: f.doStep(k * 1.0, 1.0))
            k += 1
        res["diverged_status"] = st
        f.fmi2FreeInstance(f.component)
        # 3. a host category filter (fmi2SetDebugLogging with categories): respected
        f = new("filtered")
        f.setDebugLogging(True, ["logStatusWarning"])
        f.setString([vr["scenario"]], ["moonshot"])
        f.enterInitializationMode()
        res["filtered_exit"] = status(f.exitInitializationMode)
        f.fmi2FreeInstance(f.component)
        # 4. the host survives: a valid instance runs
        f = new("after")
        f.enterInitializationMode()
        f.exitInitializationMode()
        for k in range(10):
            f.doStep(k * 0.1, 0.1)
        res["after_r_P"] = f.getReal([vr["r_P"]])[0]
        f.terminate()
        f.fmi2FreeInstance(f.component)
        res["log"] = log
    print(json.dumps(res), flush=True)
""")


def _run(tmp_path, *args):
    script = tmp_path / "initmode.py"
    script.write_text(SCRIPT)
    r = subprocess.run([sys.executable, str(script), str(ensure_fmu(20)), *args],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1]), r.stderr


CASE = {"scenario": "swing3d", "reals": {"theta_0": 0.35, "strain_0": 1.0e-4, "D_T": 1500.0}}


def test_parameters_set_after_reading_outputs_in_initialization_mode(tmp_path):
    steps, h = 50, 0.1
    res, _ = _run(tmp_path, "late_set", json.dumps(CASE), str(steps), str(h))
    O = L.O
    early, late, before, twice = (np.array(res[k]) for k in ("early", "late", "before", "twice"))
    assert late.shape == (steps + 1, L.n_outputs(20))
    # the early read is the default case (backswing, 0.6 rad ahead), the later one the new case
    assert res["early_L_T"] == P.PARAMETERS["L_T"][0]
    assert early[O["theta_S"]] == pytest.approx(0.6, abs=0.01)
    t0 = np.array(res["late_t0_init"])
    assert t0[O["theta_S"]] == pytest.approx(CASE["reals"]["theta_0"], abs=0.01)
    assert t0[O["phi_S"]] == pytest.approx(P.SCENARIOS["swing3d"]["phi_0"], abs=0.01)  # the preset
    assert res["late_params"] == [CASE["reals"][k] for k in sorted(CASE["reals"])] + [P.SCENARIOS["swing3d"]["L_T"]]
    # identical to the instance given the case before initialisation, at t = 0 and every step
    assert np.array_equal(t0, before[0])
    assert np.array_equal(late, before)
    assert np.array_equal(twice, before)
    assert not np.allclose(early, before[0])
    assert np.ptp(before[:, O["r_P"]]) > 0.0  # it moved
    # after initialisation
    assert res["fixed_after"] == 4 and res["fixed_after_string"] == 4
    assert res["tunable_after"] == 0 and res["D_T_after"] == 0.0


def test_every_log_message_has_a_category(tmp_path):
    res, stderr = _run(tmp_path, "logging")
    log = res["log"]
    assert log, "no messages logged"
    assert all(cat is not None and cat != "" for _, _, cat, _ in log), [m for m in log if not m[2]]
    declared = {"logStatusWarning", "logStatusDiscard", "logStatusError", "logStatusFatal", "logAll"}
    assert {cat for _, _, cat, _ in log} <= declared

    def msgs(inst):
        return [(s, c, m) for i, s, c, m in log if i == inst]

    # 1. the invalid parameter: fmi2Fatal at exitInitializationMode, the message names it
    assert res["bad_exit"] == 4
    assert (4, "logStatusFatal", "exitInitializationMode: invalid parameter L_T = -5.0: "
            "valid range (0, 1e+07] m") in msgs("badexit")
    assert "invalid parameter L_T = -5.0" in stderr
    # 2. the fixed parameter after initialisation, then a discard on the same instance
    assert res["fixed_set"] == 4
    assert any(s == 4 and c == "logStatusFatal" and "invalid parameter M_P = 200.0: fixed after initialisation" in m
               for s, c, m in msgs("fixed"))
    assert res["diverged_status"] == 2
    assert any(s == 2 and c == "logStatusDiscard" and "diverged" in m for s, c, m in msgs("fixed"))
    # 3. with the host's filter (warnings only) the fatal message is not sent, but the status is
    assert res["filtered_exit"] == 4 and msgs("filtered") == []
    assert "invalid parameter scenario = 'moonshot'" in stderr
    # pythonfmu's own "Fatal py exception" message (NULL category) never reached the host
    assert not any("Fatal py exception" in m for *_, m in log)
    # 4. the host carries on
    assert res["after_r_P"] > 0.0
