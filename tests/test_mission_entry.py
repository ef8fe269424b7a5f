"""End to end: a real `static_release` recording made here (`tether simulate`, real FMU, the
controller's rule `time`), then `tether analyse` (mission section) and `tether entry` (release
state from the recording's x_P..vz_P at t_release, orbit placement from its parameters)."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from msgs_conv import topics as T
from msgs_conv.reader import read_recording
from orbit.constants import MU_EARTH as MU



def tether(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "tether_cli.main", *args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """static_release from a 250 km station (perigee ~112 km: the capsule enters and lands)."""
    rec = tmp_path_factory.mktemp("mission") / "static.mcap"
    p = tether("simulate", "static_release", "--t-end", "12", "--law", "passive", "--set", "h_orbit=250e3",
               "--set", "u0_orbit=0.5", "-o", str(rec))
    assert p.returncode == 0, p.stderr[-2000:]
    return rec


def test_analyse_prints_the_mission_section(recording):
    p = tether("analyse", str(recording), "--json")
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    s = doc["recordings"][0]
    m = s["mission"]
    assert m["released"] and m["t_release"] == pytest.approx(10.0, abs=1e-9)
    assert m["release_by"] == "controller"
    assert m["controller_release"] == {"release_rule": "time", "release_time": 10.0}
    o = read_recording(recording).series(T.PLANT_OUTPUTS)
    i = int(np.argmax(o["released"] > 0.5))
    assert m["after"]["perigee_alt_P"] == o["perigee_alt_P"][i]
    txt = tether("analyse", str(recording)).stdout
    assert "mission: released" in txt and "at t = 10 s (by controller)" in txt
    assert f"{o['perigee_alt_P'][i] / 1e3:.2f}" in txt


def test_entry_from_the_recording(recording, tmp_path):
    p = tether("entry", str(recording), "--json", "--plots", str(tmp_path))
    assert p.returncode == 0, p.stderr
    rep = json.loads(p.stdout)
    o = read_recording(recording).series(T.PLANT_OUTPUTS)
    i = int(np.argmax(o["released"] > 0.5))
    r = np.array([o[k][i] for k in ("x_P", "y_P", "z_P")])
    v = np.array([o[k][i] for k in ("vx_P", "vy_P", "vz_P")])
    a = 1.0 / (2.0 / np.linalg.norm(r) - v @ v / MU)  # vis-viva of the recorded release state
    assert rep["t_release"] == pytest.approx(10.0, abs=1e-9)
    assert rep["orbit"]["a"] == pytest.approx(a, rel=1e-9)
    # placement from the recording's parameters: the plant's epoch default, u0 = 0.5 rad as set
    assert rep["settings"]["epoch"].startswith("2026-01-01T00:00:00")
    assert rep["settings"]["u0_orbit"] == 0.5
    assert rep["entered"] and rep["landed"]
    assert rep["entry"]["fpa_rel"] < 0
    assert abs(rep["landing"]["lat"]) <= math.degrees(rep["settings"]["incl_orbit"]) + 0.5
    assert 0 < rep["entry"]["t"] < rep["landing"]["t"] < 2 * rep["orbit"]["period"]
    figs = rep["figures"]
    assert len(figs) == 2 and all(open(f, "rb").read(8) == b"\x89PNG\r\n\x1a\n" for f in figs)
