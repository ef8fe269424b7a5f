"""Release of the capsule (real TetherPlant.fmu under fmpy): the osculating orbit outputs against
an independent vis-viva computation from the FMU's absolute state, the static release's perigee
about 7 L below the station, and the dynamic release at the vertical against a rigid-rod estimate.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_helpers import O
from fmu_tether.host import PlantFMU, ensure_fmu
from orbit.constants import MU_EARTH as MU
from orbit.constants import R_EARTH as R_E

N = 20


def run(scenario, overrides, t_end, h, until_released=False, release_at=None):
    with PlantFMU(ensure_fmu(N), scenario, overrides) as plant:
        rows = [plant.scalars()]
        for k in range(int(round(t_end / h))):
            rel = True if release_at is not None and k * h >= release_at else None
            assert plant.step(0.0, h, release=rel), f"step {k} discarded"
            rows.append(plant.scalars())
            if until_released and rows[-1][O["released"]] == 1.0:
                break
        return plant.orbital_rate, np.arange(len(rows)) * h, np.array(rows)


def state(row, body):
    x = np.array([row[O[f"x_{body}"]], row[O[f"y_{body}"]], row[O[f"z_{body}"]]])
    v = np.array([row[O[f"vx_{body}"]], row[O[f"vy_{body}"]], row[O[f"vz_{body}"]]])
    return x, v


def vis_viva(x, v):
    """(perigee altitude, apogee altitude [m], e) from semi-major axis (vis-viva) and e from the
    angular momentum: a = 1/(2/r - v^2/mu), e = sqrt(1 - h^2/(mu a))."""
    r = np.linalg.norm(x)
    a = 1.0 / (2.0 / r - (v @ v) / MU)
    e = math.sqrt(max(0.0, 1.0 - np.linalg.norm(np.cross(x, v)) ** 2 / (MU * a)))
    return a * (1.0 - e) - R_E, a * (1.0 + e) - R_E, e


@pytest.fixture(scope="module")
def static_release():
    return run("static_release", None, 60.0, 1.0)


def test_static_release_at_the_time_with_vis_viva_perigee_7L_below(static_release):
    Om, t, rec = static_release
    rel = rec[:, O["released"]]
    i = int(np.argmax(t == 10.0))
    assert np.all(rel[:i] == 0.0) and np.all(rel[i:] == 1.0)
    assert np.all(rec[:i, O["t_release"]] == -1.0) and np.all(rec[i:, O["t_release"]] == 10.0)
    x, v = state(rec[i], "P")
    rp, ra, e = vis_viva(x, v)
    print(f"static: perigee {rec[i, O['perigee_alt_P']]:.3f} m, vis-viva {rp:.3f} m")
    assert rec[i, O["perigee_alt_P"]] == pytest.approx(rp, abs=1.0)
    assert rec[i, O["apogee_alt_P"]] == pytest.approx(ra, abs=1.0)
    assert rec[i, O["ecc_P"]] == pytest.approx(e, rel=1e-6)
    # the capsule flies freely: its two-body orbit stays put (gravity-gradient force ~1e-11 N)
    assert np.ptp(rec[i:, O["perigee_alt_P"]]) < 1.0
    # released from rest relative to the rotating system, at its apogee, perigee ~7 L lower
    xS, _ = state(rec[i], "S")
    h_S = np.linalg.norm(xS) - R_E
    drop = (h_S - rp) / 20.0e3
    print(f"static: station at {h_S:.0f} m, perigee {drop:.3f} L below")
    assert 6.5 < drop < 7.5
    assert ra == pytest.approx(np.linalg.norm(x) - R_E, abs=50.0)
    # the tether's free end stays with the station: its segment 0 still pulls (tension > 0),
    # while the capsule's distance grows away from the tether's end
    assert rec[-1, O["T_S"]] >= 0.0 and rec[-1, O["d_SP"]] != rec[i, O["d_SP"]]


def test_release_input_releases_at_the_communication_point():
    Om, t, rec = run("backswing", None, 8.0, 1.0, release_at=5.0)
    rel = rec[:, O["released"]]
    assert np.all(rel[:6] == 0.0) and np.all(rel[6:] == 1.0)
    assert rec[-1, O["t_release"]] == 5.0


def test_dynamic_release_at_the_vertical_is_lower_than_static(static_release):
    Om, t, rec = run("dynamic_release", None, 1200.0, 1.0, until_released=True)
    last = rec[-1]
    assert last[O["released"]] == 1.0
    t_r = last[O["t_release"]]
    th_before, th_at = rec[-2, O["theta_P"]], last[O["theta_P"]]
    assert th_before > 0.0 >= th_at  # released where the chord crossed the vertical swinging back
    x, v = state(last, "P")
    rp_dyn = vis_viva(x, v)[0]
    assert last[O["perigee_alt_P"]] == pytest.approx(rp_dyn, abs=1.0)
    _, t_s, rec_s = static_release
    rp_static = rec_s[-1, O["perigee_alt_P"]]
    # rigid rod (length L(1 + strain_0), station on its circular orbit) released at the vertical:
    # swing rate -sqrt(3) Om sin(theta_0) (energy of the libration), capsule speed Om r + L theta'
    Lr = 20.0e3 * (1.0 + 2.0e-4)
    xS, _ = state(last, "S")
    r = np.linalg.norm(xS) - Lr
    v_rod = Om * r + Lr * (-math.sqrt(3.0) * Om * math.sin(0.6))
    rp_rod = vis_viva(np.array([r, 0.0, 0.0]), np.array([0.0, v_rod, 0.0]))[0]
    print(f"dynamic: released at {t_r:.0f} s, perigee {rp_dyn:.0f} m, rigid rod {rp_rod:.0f} m, "
          f"static {rp_static:.0f} m")
    assert rp_dyn < rp_static - 50.0e3
    assert rp_dyn == pytest.approx(rp_rod, abs=1.5e3)


def test_fmu_state_carries_the_deployment_and_the_release():
    """get/set and serialize/deserialize FMU state across a pay-out and a release (rule time at
    10 s): re-running from a state taken before gives bit-identical outputs, released included."""
    over = {"release_rule": "time", "release_time": 10.0, "L_max": 20.1e3}

    def run_from(plant, k0, k1):
        return np.array([plant.scalars() for _ in range(k0, k1) if plant.step(0.0, 1.0, v_reel=2.0)])

    with PlantFMU(ensure_fmu(N), "backswing", over) as plant:
        run_from(plant, 0, 5)
        s = plant.get_state()
        blob = plant.serialize_state()
        a = run_from(plant, 5, 20)
        plant.set_state(s)
        b = run_from(plant, 5, 20)
        plant.deserialize_state(blob)
        c = run_from(plant, 5, 20)
    assert a[3, O["released"]] == 0.0 and a[4, O["released"]] == 1.0 and a[-1, O["t_release"]] == 10.0  # t = 9, 10
    assert a[-1, O["L_dep"]] == pytest.approx(20.0e3 + 2.0 * 20, abs=1e-6)
    assert np.array_equal(a, b) and np.array_equal(a, c)
