"""Entry and landing (orbit package and analysis.entry) against independent references: an own Kepler solver, energy
conservation, vis-viva / angular momentum at the entry interface, IAU 1976 precession + GMST 1982
for the Earth-fixed frame; pymsis and astropy run offline; the release-state adapter and the CLI."""
import json
import math

import numpy as np
import pytest

from analysis import entry as E
from orbit import atmosphere, frames, propagation, twobody
from orbit.constants import MU_EARTH, R_EARTH, WGS84_A, WGS84_E2, WGS84_F
from tether_cli import cmd_entry

MU = MU_EARTH


def _kepler_positions(r0, v0, ts):
    """Independent two-body solution: classical elements, Kepler's equation by Newton, perifocal frame."""
    r0, v0 = np.asarray(r0, float), np.asarray(v0, float)
    r = np.linalg.norm(r0)
    h = np.cross(r0, v0)
    evec = np.cross(v0, h) / MU - r0 / r
    e = np.linalg.norm(evec)
    a = 1 / (2 / r - v0 @ v0 / MU)
    P = evec / e
    W = h / np.linalg.norm(h)
    Q = np.cross(W, P)
    nu0 = math.atan2(r0 @ Q, r0 @ P)
    E0 = 2 * math.atan(math.sqrt((1 - e) / (1 + e)) * math.tan(nu0 / 2))
    M0 = E0 - e * math.sin(E0)
    n = math.sqrt(MU / a ** 3)
    out = []
    for t in ts:
        M = M0 + n * t
        Ek = M
        for _ in range(60):
            Ek -= (Ek - e * math.sin(Ek) - M) / (1 - e * math.cos(Ek))
        out.append(a * (math.cos(Ek) - e) * P + a * math.sqrt(1 - e * e) * math.sin(Ek) * Q)
    return np.array(out)


def _state(perigee_alt, apogee_alt, incl=0.0):
    """A state at the apogee (sphere altitudes) of an orbit inclined by ``incl`` to the XY plane
    (in N: 0 is the station's orbit plane)."""
    ra, rp = R_EARTH + apogee_alt, R_EARTH + perigee_alt
    a = 0.5 * (ra + rp)
    va = math.sqrt(MU * (2 / ra - 1 / a))
    return np.array([ra, 0.0, 0.0]), np.array([0.0, va * math.cos(incl), va * math.sin(incl)])


def test_no_drag_no_entry_and_kepler_match_and_energy():
    r0, v0 = _state(200e3, 400e3, incl=0.9)
    tr = propagation.propagate(r0, v0, atmosphere=None, j2=False, t_max=3.2 * 5500, rtol=1e-12, atol_r=1e-6, atol_v=1e-9)
    assert tr.t_entry is None and tr.t_ground is None and tr.t[-1] == pytest.approx(3.2 * 5500)
    assert tr.h.min() > 120e3
    ref = _kepler_positions(r0, v0, tr.t)
    err = np.linalg.norm(tr.r - ref, axis=1)
    assert err.max() < 1.0, f"max deviation from Kepler {err.max():.3f} m"
    en = propagation.specific_energy(tr.r, tr.v)
    assert np.ptp(en) / abs(en[0]) < 1e-11
    # with J2 the energy including the J2 potential is conserved (and the orbit differs from Kepler)
    tr2 = propagation.propagate(r0, v0, atmosphere=None, j2=True, t_max=3 * 5500, rtol=1e-12, atol_r=1e-6, atol_v=1e-9)
    en2 = propagation.specific_energy(tr2.r, tr2.v, j2=True)
    assert np.ptp(en2) / abs(en2[0]) < 1e-11
    assert np.ptp(propagation.specific_energy(tr2.r, tr2.v, j2=False)) / abs(en2[0]) > 1e-6
    # the report says no entry, with the orbit
    rep = E.entry_from_state(r0, v0, atmosphere="none", max_days=0.1).report
    assert not rep.entered and not rep.landed and rep.entry is None and rep.lifetime_method == "none"
    assert rep.orbit["perigee_alt"] == pytest.approx(200e3, abs=1.0)
    assert rep.final_orbit["perigee_alt"] > 150e3
    json.dumps(rep.to_dict(), allow_nan=False)


def test_steep_entry_speed_and_flight_path_angle_match_vis_viva():
    """Released at 300 km with the perigee 600 km below ground: at the geodetic 120 km crossing, the
    inertial speed and flight-path angle follow from energy and angular momentum at that radius."""
    r0, v0 = _state(-600e3, 300e3)
    res = E.entry_from_state(r0, v0, atmosphere="exponential", j2=False, max_days=0.1, epoch="2026-03-01T06:00:00")
    rep, tr = res.report, res.trajectory
    assert rep.entered and rep.landed and rep.landing.t > rep.entry.t > 0
    r_e = np.linalg.norm(tr.y_entry[:3])
    a = 1 / (2 / np.linalg.norm(r0) - v0 @ v0 / MU)
    v_ref = math.sqrt(MU * (2 / r_e - 1 / a))
    hmom = np.linalg.norm(np.cross(r0, v0))
    fpa_ref = -math.degrees(math.acos(hmom / (r_e * v_ref)))
    assert rep.entry.speed_inertial == pytest.approx(v_ref, abs=0.5)
    assert rep.entry.fpa_inertial == pytest.approx(fpa_ref, abs=0.01)
    assert rep.entry.alt == pytest.approx(120e3, abs=1.0)  # astropy's geodetic height of the event point
    assert rep.entry.speed_rel < rep.entry.speed_inertial  # prograde: the atmosphere moves along
    assert 0 < rep.landing.speed_rel < 300  # subsonic at the ground
    print(f"steep entry: {rep.landing.t:.0f} s of flight in {rep.wall_time:.3f} s wall ({rep.n_rhs} evaluations)")


# ---- the Earth-fixed frame, independently: IAU 1976 precession + GMST 1982 (UT1 ~ UTC) -------------
def _r2(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]])


def _r3(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])


def _julian_date(iso):
    d, t = iso.rstrip("Z").split("T")
    Y, M, D = (int(v) for v in d.split("-"))
    hh, mm, ss = t.split(":")
    if M <= 2:
        Y, M = Y - 1, M + 12
    A = Y // 100
    B = 2 - A + A // 4
    jd0 = math.floor(365.25 * (Y + 4716)) + math.floor(30.6001 * (M + 1)) + D + B - 1524.5
    return jd0 + (int(hh) + int(mm) / 60 + float(ss) / 3600) / 24


def _itrs_reference(r_gcrs, iso):
    jd = _julian_date(iso)
    T = (jd + 69.184 / 86400 - 2451545.0) / 36525  # TT ~ UTC + 69.184 s
    asec = math.pi / (180 * 3600)
    zeta = (2306.2181 * T + 0.30188 * T ** 2 + 0.017998 * T ** 3) * asec
    z = (2306.2181 * T + 1.09468 * T ** 2 + 0.018203 * T ** 3) * asec
    th = (2004.3109 * T - 0.42665 * T ** 2 - 0.041833 * T ** 3) * asec
    Tu = (jd - 2451545.0) / 36525
    gmst = (67310.54841 + (876600 * 3600 + 8640184.812866) * Tu + 0.093104 * Tu ** 2 - 6.2e-6 * Tu ** 3) % 86400
    return _r3(gmst / 86400 * 2 * math.pi) @ _r3(-z) @ _r2(th) @ _r3(-zeta) @ np.asarray(r_gcrs)


def _lat_lon_bowring(r):
    x, y, z = r
    p = math.hypot(x, y)
    lat = math.atan2(z, p * (1 - WGS84_E2))
    for _ in range(10):
        N = WGS84_A / math.sqrt(1 - WGS84_E2 * math.sin(lat) ** 2)
        h = p / math.cos(lat) - N
        lat = math.atan2(z, p * (1 - WGS84_E2 * N / (N + h)))
    return math.degrees(lat), math.degrees(math.atan2(y, x)), h


def test_placement_and_frame_chain_against_gmst():
    incl, raan, u0 = math.radians(51.6), math.radians(40.0), math.radians(30.0)
    R = frames.n_to_gcrs(incl, raan, u0)
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-15)
    # the station's position: latitude asin(sin i sin u0); the orbit normal: (sin i sin raan, -sin i cos raan, cos i)
    x = R @ np.array([1.0, 0, 0])
    assert math.asin(x[2]) == pytest.approx(math.asin(math.sin(incl) * math.sin(u0)), abs=1e-14)
    assert R @ np.array([0, 0, 1.0]) == pytest.approx(
        [math.sin(incl) * math.sin(raan), -math.sin(incl) * math.cos(raan), math.cos(incl)], abs=1e-14)
    earth = frames.EarthFrame("2026-09-10T13:20:00", incl, raan, u0)
    assert earth.notes == []
    assert "outside astropy's bundled IERS table" in frames.EarthFrame("2040-01-01T00:00:00").notes[0]
    for tau in (0.0, 3600.0, 2.5 * 86400):
        iso = earth.utc(tau)
        for rg in (np.array([6.5e6, 1.2e6, 2.0e6]), np.array([-3e6, 4e6, -5.1e6])):
            lat, lon, h = earth.geodetic_astropy(earth.C0 @ rg, tau)
            lat_r, lon_r, h_r = _lat_lon_bowring(_itrs_reference(rg, iso))
            assert lat == pytest.approx(lat_r, abs=0.05) and h == pytest.approx(h_r, abs=2000)
            assert (lon - lon_r + 180) % 360 - 180 == pytest.approx(0, abs=0.05)
            # the frozen-precession rotation of the integration frame vs astropy at that instant
            itrs = earth.q_to_itrs(earth.C0 @ rg, tau)[0]
            lat_q, lon_q, h_q = _lat_lon_bowring(itrs)
            assert lat_q == pytest.approx(lat, abs=1e-3)
            assert (lon_q - lon + 180) % 360 - 180 == pytest.approx(0, abs=1e-3)
            # closed-form geodetic vs the iterative one
            la, hh = frames.geodetic_scalar(*itrs)
            assert math.degrees(la) == pytest.approx(lat_q, abs=1e-9) and hh == pytest.approx(h_q, abs=1e-3)


def test_landing_point_against_independent_frames():
    r0, v0 = _state(-300e3, 250e3)
    res = E.entry_from_state(r0, v0, atmosphere="exponential", j2=True, max_days=0.1,
                             incl=math.radians(51.6), raan=math.radians(120), u0=math.radians(10),
                             epoch="2026-06-21T18:00:00")
    rep, tr, earth = res.report, res.trajectory, res.earth
    assert rep.landed
    r_gcrs = earth.C0.T @ tr.y_ground[:3]
    lat_r, lon_r, h_r = _lat_lon_bowring(_itrs_reference(r_gcrs, rep.landing.utc))
    assert abs(h_r) < 50.0
    assert rep.landing.lat == pytest.approx(lat_r, abs=0.05)
    assert (rep.landing.lon - lon_r + 180) % 360 - 180 == pytest.approx(0, abs=0.05)
    assert (tr.lon[-1] - rep.landing.lon + 180) % 360 - 180 == pytest.approx(0, abs=1e-3)


def test_msis_offline_table_and_fallback():
    earth = frames.EarthFrame()
    r0, v0 = _state(180e3, 380e3)
    msis = atmosphere.MsisAtmosphere(earth)
    table = atmosphere.msis_track_table(msis, r0, v0, 0.0)
    assert table.density(120e3) == pytest.approx(2e-8, rel=0.5)  # order of magnitude at 120 km
    # log-interpolation between grid nodes vs the exact along-track mean there
    ts = np.linspace(0, 5400, 96, endpoint=False)
    pos = np.array([twobody.kepler_position(r0, v0, t) for t in ts])
    it = earth.q_to_itrs(pos, ts)
    lat, _ = frames.geodetic(it[:, 0], it[:, 1], it[:, 2])
    lon = np.degrees(np.arctan2(it[:, 1], it[:, 0]))
    for h in (150.5e3, 202.5e3, 402.5e3):
        exact = msis.density_many(np.full(96, h), np.degrees(lat), lon, ts).mean()
        assert table.density(h) == pytest.approx(exact, rel=0.03)
    # the direct model along the track varies about the table (day/night): the table is a mean
    direct = msis.density_many(np.full(96, 200e3), np.degrees(lat), lon, ts)
    assert direct.min() < table.density(200e3) < direct.max()
    assert direct.max() / direct.min() > 1.3
    warns = []
    with pytest.warns(RuntimeWarning, match="pymsis failed"):
        atm = atmosphere.make_atmosphere("msis", None, r_q0=r0, v_q0=v0, warnings=warns)
    assert isinstance(atm, atmosphere.ExponentialAtmosphere) and warns
    with pytest.raises(E.EntryError, match="atmosphere 'foo'"):
        atmosphere.make_atmosphere("foo", earth)


def test_msis_single_point_path_equals_pymsis_calculate():
    """MsisAtmosphere.density (the entry's integrator below the interface) takes NRLMSIS's own
    routine with the inputs pymsis.calculate builds: the same density, bit for bit, at random
    points and instants (days and a year boundary crossed, negative altitudes clipped)."""
    for epoch in ("2026-01-01T00:00:00Z", "2007-09-25T13:41:07.250Z", "2024-12-31T23:59:30Z"):
        msis = atmosphere.MsisAtmosphere(frames.EarthFrame(epoch=epoch), scale=1.3)
        assert msis._fast is not None, "the single-point path was not taken with this pymsis"
        rng = np.random.default_rng(7)
        for _ in range(300):
            p = (rng.uniform(-1e3, 130e3), rng.uniform(-90, 90), rng.uniform(-180, 180), rng.uniform(0, 4e7))
            assert msis.density(*p) == float(msis.density_many([p[0]], [p[1]], [p[2]], [p[3]])[0]), p


def test_release_from_outputs_adapter():
    n = 5
    out = {"t": np.arange(n) * 0.5, "released": np.array([0, 0, 1, 1, 1.0]), "t_release": np.array([0, 0, 0.9, 0.9, 0.9])}
    for i, k in enumerate(E.RELEASE_STATE):
        out[k] = np.arange(n) * 10.0 + i
    out["perigee_alt_P"] = np.full(n, 186e3)
    case = E.release_from_outputs(out, {"incl_orbit": 0.5, "epoch": "2026-01-02T03:04:05"})
    assert case.t_state == 1.0 and case.t_release == 0.9
    assert list(case.r_N) == [20.0, 21.0, 22.0] and list(case.v_N) == [23.0, 24.0, 25.0]
    assert case.incl == 0.5 and case.epoch == "2026-01-02T03:04:05" and case.plant_perigee_alt == 186e3
    assert set(case.defaults_used) == {"raan_orbit", "u0_orbit"}
    with pytest.raises(E.EntryError, match="never released"):
        E.release_from_outputs({**out, "released": np.zeros(n)}, {})
    with pytest.raises(E.EntryError, match="lack x_P"):
        E.release_from_outputs({k: v for k, v in out.items() if k != "x_P"}, {})
    with pytest.raises(E.EntryError, match="incl_orbit"):
        E.release_from_outputs(out, {"incl_orbit": "steep"})


def test_cli_state_json_plots_and_errors(tmp_path, capsys):
    r0, v0 = _state(-600e3, 300e3)
    st = ",".join(f"{x:.6f}" for x in (*r0, *v0))
    rc = cmd_entry.main(["--state", st, "--atmosphere", "exponential", "--json", "--plots", str(tmp_path),
                         "--incl", "51.6", "--max-days", "0.1"])
    assert rc == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["entered"] and doc["landed"] and -90 <= doc["landing"]["lat"] <= 90
    assert doc["settings"]["incl_orbit"] == pytest.approx(math.radians(51.6))
    assert all((tmp_path / f).stat().st_size > 5000 for f in ("entry_ground_track.png", "entry_altitude.png"))
    assert cmd_entry.main(["--state", "1,2"]) == 2
    assert "six" in capsys.readouterr().err
    assert cmd_entry.main([str(tmp_path / "none.mcap")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert cmd_entry.main(["--state", st, "--beta", "-1"]) == 2
    assert "beta" in capsys.readouterr().err
    assert cmd_entry.main(["--state", st, "--epoch", "yesterday"]) == 2
    assert "epoch 'yesterday'" in capsys.readouterr().err


def test_cli_on_a_recording_without_the_release(capsys):
    """A reference back-swing recording (no release): read by the real reader, then a one-line
    error saying why there is no entry."""
    from pathlib import Path

    rec = Path(__file__).resolve().parents[1] / "recordings" / "backswing_initial.mcap"
    assert cmd_entry.main([str(rec)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "never released" in err  # a back-swing recording without a release


def test_lifetime_estimate_circular_quadrature_and_full_propagation():
    """Circular orbit, exponential profile, polar (no rotation factor): the estimate equals the
    quadrature of da/dt = -rho(a) sqrt(mu a) / beta; and in the ISS case (exponential atmosphere)
    it is within 15 % of the full propagation."""
    from scipy.integrate import quad

    rho0, H, beta = 3e-10, 40e3, 100.0
    R_mean = WGS84_A * (1 - WGS84_F / 2)
    prof = lambda h: rho0 * np.exp(-(np.asarray(h) - 200e3) / H)  # noqa: E731
    a0 = R_mean + 250e3
    est = propagation.lifetime_estimate(a0, 0.0, beta, prof, incl=math.pi / 2, h_stop=150e3)
    ref, _ = quad(lambda a: beta / (prof(a - R_mean) * math.sqrt(MU * a)), R_mean + 150e3, a0, epsrel=1e-10)
    assert est == pytest.approx(ref, rel=1e-3)
    from orbit.release import dynamic_release

    d = dynamic_release(20e3, 0.6)
    r0, v0 = np.array([d.r, 0, 0]), np.array([0, d.v_t, 0])
    full = E.entry_from_state(r0, v0, atmosphere="exponential", max_days=30).report
    short = E.entry_from_state(r0, v0, atmosphere="exponential", max_days=0.5).report
    assert full.entered and full.lifetime_method == "propagated"
    assert not short.entered and short.lifetime_method == "orbit-averaged estimate"
    assert short.lifetime_days == pytest.approx(full.lifetime_days, rel=0.15)
