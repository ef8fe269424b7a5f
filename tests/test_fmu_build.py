"""Building TetherPlant.fmu: fmpy validation, model description, caching, the CLI, fmpy simulate."""
from __future__ import annotations

import csv
import re
import subprocess
import sys
import threading
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

from fmu_tether import layout as L
from fmu_tether import params as P
from fmu_tether.build import build_fmu, cached_fmu_path, ensure_fmu, fmu_guid

BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def fmu20():
    return ensure_fmu(20)


def _md(path) -> ET.Element:
    with zipfile.ZipFile(path) as z:
        return ET.fromstring(z.read("modelDescription.xml"))


def test_fmpy_validate_reports_no_problem(fmu20):
    r = subprocess.run([str(BIN / "fmpy"), "validate", str(fmu20)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "No problems found" in r.stdout


def test_model_description(fmu20):
    root = _md(fmu20)
    assert [c.tag for c in root][:2] == ["CoSimulation", "UnitDefinitions"]
    cs = root.find("CoSimulation")
    assert cs.get("modelIdentifier") == "TetherPlant"
    assert cs.get("canGetAndSetFMUstate") == "true" and cs.get("canSerializeFMUstate") == "true"
    de = root.find("DefaultExperiment")
    assert (float(de.get("startTime")), float(de.get("stopTime")), float(de.get("stepSize"))) == (0.0, 800.0, 0.1)
    assert root.get("guid") == fmu_guid(20)
    units = {u.get("name") for u in root.find("UnitDefinitions")}
    svs = root.find("ModelVariables").findall("ScalarVariable")
    by_name = {sv.get("name"): sv for sv in svs}
    outputs = [sv.get("name") for sv in svs if sv.get("causality") == "output"]
    assert outputs == L.output_names(20)
    for sv in svs:
        assert sv.get("description"), sv.get("name")
        real = sv.find("Real")
        if real is not None and sv.get("name") != "strain_0":
            assert real.get("unit") in units, sv.get("name")
    for name in [*P.PARAMETERS, "scenario", "slack"]:
        assert by_name[name].get("causality") == "parameter"
    assert by_name["D_T"].get("variability") == "tunable" and by_name["L_T"].get("variability") == "fixed"
    assert by_name["F_act"].get("causality") == "input" and by_name["F_act"].find("Real").get("unit") == "N"
    assert by_name["n"].get("variability") == "constant" and by_name["n"].find("Integer").get("start") == "20"
    assert by_name["scenario"].find("String").get("start") == "backswing"
    ms = root.find("ModelStructure")
    idx = [int(u.get("index")) for u in ms.find("Outputs")]
    assert [svs[i - 1].get("name") for i in idx] == outputs
    assert [int(u.get("index")) for u in ms.find("InitialUnknowns")] == idx


def test_guid_depends_on_n_and_is_reproducible(tmp_path):
    assert fmu_guid(20) == fmu_guid(20) != fmu_guid(50)
    p = build_fmu(3, tmp_path)
    assert _md(p).get("guid") == fmu_guid(3)
    assert _md(p).find("ModelVariables")[-1].find("Integer").get("start") == "3"


def test_build_rejects_non_physical_n(tmp_path):
    r = subprocess.run([str(BIN / "tether"), "build-fmu", "--n", "0", "-o", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert "n = 0" in r.stderr and "[1, 2000]" in r.stderr
    assert not list(tmp_path.iterdir())  # nothing written
    with pytest.raises(P.ParameterError, match="n"):
        build_fmu(-3, tmp_path)


def test_cli_build_writes_a_valid_fmu(tmp_path):
    r = subprocess.run([str(BIN / "tether"), "build-fmu", "--n", "4", "-o", str(tmp_path), "--validate"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert (tmp_path / "TetherPlant.fmu").is_file() and "no problems" in r.stdout


def test_cli_build_compile_steps_both_variants_of_the_written_fmu(tmp_path):
    """--compile loads the written FMU through fmpy and steps a vacuum and a J2 + drag case
    (fmu_tether.warm.warm_fmu): its kernels are in the user cache afterwards (cheap when warm)."""
    r = subprocess.run([str(BIN / "tether"), "build-fmu", "--n", "4", "-o", str(tmp_path), "--compile"],
                       capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    assert (tmp_path / "TetherPlant.fmu").is_file()
    assert re.search(r"compiled its kernels into the user cache in \d+\.\d s", r.stdout), r.stdout


def test_concurrent_builds_leave_one_valid_file(tmp_path):
    errors = []

    def build():
        try:
            build_fmu(2, tmp_path)
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=build) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert sorted(p.name for p in tmp_path.iterdir()) == ["TetherPlant.fmu"]  # no partial files
    with zipfile.ZipFile(tmp_path / "TetherPlant.fmu") as z:
        assert z.testzip() is None


def test_ensure_fmu_is_cached(fmu20):
    assert fmu20 == cached_fmu_path(20)
    mtime = fmu20.stat().st_mtime_ns
    assert ensure_fmu(20) == fmu20 and fmu20.stat().st_mtime_ns == mtime
    with pytest.raises(P.ParameterError):
        ensure_fmu(0)


def test_fmpy_simulate_from_the_shell(fmu20, tmp_path):
    out = tmp_path / "sk.csv"
    r = subprocess.run([str(BIN / "fmpy"), "simulate", str(fmu20), "--start-values", "scenario", "stationkeeping",
                        "--stop-time", "120", "--output-interval", "1", "--output-file", str(out)],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    with open(out) as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["time", *L.output_names(20)]
    data = [[float(v) for v in row] for row in rows[1:]]
    assert len(data) == 121 and data[-1][0] == pytest.approx(120.0)
    r_P = [row[1 + L.O["r_P"]] for row in data]
    assert 99e3 < min(r_P) and max(r_P) < 101e3  # stationkeeping: 100 km, vertical
    assert all(abs(v) < 1e20 for row in data for v in row)


def test_fmpy_simulate_bad_parameter_names_it(fmu20, tmp_path):
    r = subprocess.run([str(BIN / "fmpy"), "simulate", str(fmu20), "--start-values", "M_P", "-5",
                        "--stop-time", "1"], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode != 0
    assert "invalid parameter M_P = -5.0: valid range (0, 1e+09] kg" in r.stderr
    assert "status 4 (fatal)" in r.stderr


def test_the_fmu_carries_the_orbit_modules_it_imports(fmu20, tmp_path):
    """The model's ``from orbit.X import`` lines point into the bundle: the zip holds
    ``tether_fmu_<hash>/orbit/constants.py`` and the FMU simulates under fmpy with the project's
    own ``orbit`` made unimportable (a planted package of that name that raises on import)."""
    from fmu_tether.build import orbit_sources, package_name

    assert "constants.py" in orbit_sources()
    pkg = package_name()
    with zipfile.ZipFile(fmu20) as z:
        names = set(z.namelist())
        params_src = z.read(f"resources/{pkg}/params.py").decode()
    assert {f"resources/{pkg}/orbit/__init__.py", f"resources/{pkg}/orbit/constants.py"} <= names
    assert "from .orbit.constants import" in params_src and "\nfrom orbit." not in params_src
    planted = tmp_path / "planted" / "orbit"
    planted.mkdir(parents=True)
    (planted / "__init__.py").write_text("raise ImportError('the project orbit package was imported')\n")
    env = {**__import__("os").environ, "PYTHONPATH": str(planted.parent)}
    r = subprocess.run([str(BIN / "fmpy"), "simulate", str(fmu20), "--stop-time", "2", "--output-interval", "1",
                        "--output-file", str(tmp_path / "o.csv")], capture_output=True, text=True, timeout=300,
                       cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    assert (tmp_path / "o.csv").read_text().count("\n") == 4
