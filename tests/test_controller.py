"""The controller node as a real process over DDS (the test process is the other end)."""
import signal
from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402

from msgs_conv import topics as T  # noqa: E402
from control import laws as C  # noqa: E402
import ros_helpers  # noqa: E402
from ros_helpers import start_controller, stop  # noqa: E402

YAML = """\
tether_controller:
  ros__parameters:
    law: longitudinal
    k1: -9.1
    k2: 265
    tau: 0.5
    l_ref: 952.0
    f_min: -500.0
    f_max: 500.0
"""


#: every test here on a ROS domain no other DDS participant uses (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("free_domain")


class Probe(ros_helpers.Probe):
    """The bridge's side of the handshake: samples with the four state joints."""

    def sample(self, stamp_ns, l_S, dl_S, theta=0.0, dtheta=0.0, phi=0.0, dphi=0.0, timeout=10.0,
               L_dep=0.0, dL_dep=0.0):
        return self.publish_sample(stamp_ns, [j for j, _, _ in T.STATE_JOINTS], [l_S, theta, phi, L_dep],
                                   [dl_S, dtheta, dphi, dL_dep], [100.0, 0.0, 0.0, 0.0], timeout, exactly_one=True)


@pytest.fixture
def probe():
    p = Probe()
    try:
        yield p
    finally:
        p.close()


@pytest.fixture
def params_yaml(tmp_path):
    path = tmp_path / "controller.yaml"
    path.write_text(YAML)
    return path


def expected_controller():
    return C.WinchController(law="longitudinal", k1=-9.1, k2=265.0, tau=0.5, l_ref=952.0, f_min=-500.0, f_max=500.0)


def test_commands_answer_samples_with_their_stamp_and_yaml_gains(probe, params_yaml):
    proc = start_controller("--params-file", str(params_yaml))
    try:
        probe.wait_matched()
        ref = expected_controller()
        h_ns = 10_000_000
        for k in range(30):
            stamp = 5 * 1_000_000_000 + k * h_ns  # crosses no second boundary issue: also test sec+nanosec
            l_S, dl_S = 953.0 + 0.1 * k, 0.02 * (k % 7) - 0.05
            cmd = probe.sample(stamp, l_S, dl_S, theta=0.1, dtheta=0.001)
            assert cmd.header.stamp.sec * 1_000_000_000 + cmd.header.stamp.nanosec == stamp
            assert list(cmd.name) == [T.COMMAND_JOINT, "release"]
            F = ref.update(C.stamp_to_time(stamp), l_S, dl_S, 0.1, 0.001)
            assert cmd.effort[0] == F  # the same code, bit for bit
            assert cmd.velocity[0] == 0.0 and cmd.position[1] == 0.0  # no pay-out, no release
        assert any(abs(c.effort[0]) > 1.0 for c in probe.got)
    finally:
        rc, out, err = stop(proc)
    assert rc == 0, err
    assert "Traceback" not in err


def test_runtime_parameter_change_and_rejection(probe, params_yaml):
    proc = start_controller("--params-file", str(params_yaml))
    try:
        probe.wait_matched()
        client = AsyncParameterClient(probe.node, "tether_controller")
        assert client.wait_for_services(timeout_sec=20.0)
        got = client.get_parameters(["k2", "tau", "use_sim_time"])
        assert probe.wait(got.done, 10.0)
        assert [v.double_value for v in got.result().values[:2]] == [265.0, 0.5]
        assert got.result().values[2].bool_value is True  # use_sim_time defaults to true

        ref = expected_controller()
        for k in range(3):
            cmd = probe.sample(k * 10_000_000, 953.0, 0.01)
            assert cmd.effort[0] == ref.update(k * 0.01, 953.0, 0.01, 0, 0)

        fut = client.set_parameters([Parameter("k2", Parameter.Type.DOUBLE, 100.0),
                                     Parameter("law", Parameter.Type.STRING, "longitudinal")])
        assert probe.wait(fut.done, 10.0)
        assert all(r.successful for r in fut.result().results)
        ref.set_params(k2=100.0)
        cmd = probe.sample(3 * 10_000_000, 953.0, 0.01)
        assert cmd.effort[0] == ref.update(0.03, 953.0, 0.01, 0, 0)  # took effect on the next sample

        # out of range (descriptor range and the controller's own checks) and wrong type: rejected
        for bad, word in [(Parameter("k2", Parameter.Type.DOUBLE, -5.0), "k2"),
                          (Parameter("tau", Parameter.Type.DOUBLE, 0.0), "tau"),
                          (Parameter("law", Parameter.Type.STRING, "pid"), "law"),
                          (Parameter("k1", Parameter.Type.STRING, "abc"), "type")]:
            fut = client.set_parameters([bad])
            assert probe.wait(fut.done, 10.0)
            res = fut.result().results[0]
            assert not res.successful and res.reason, bad
            assert word in res.reason.lower() or "range" in res.reason.lower(), res.reason
        # an integer for a double parameter is accepted (ros2 param set ... k1 -5)
        fut = client.set_parameters([Parameter("k1", Parameter.Type.INTEGER, -5)])
        assert probe.wait(fut.done, 10.0)
        assert fut.result().results[0].successful, fut.result().results[0].reason
        ref.set_params(k1=-5.0)
        cmd = probe.sample(4 * 10_000_000, 953.0, 0.01)
        assert cmd.effort[0] == ref.update(0.04, 953.0, 0.01, 0, 0)  # rejected values changed nothing
    finally:
        rc, out, err = stop(proc, signal.SIGTERM)
    assert rc == 0, err
    assert "Traceback" not in err


def test_deployment_law_parameters_at_run_time(probe):
    """law deployment from a parameter file with a (t, L) table (config/deployment_profile.yaml):
    v_reel answers the spool joint bit for bit like control.laws; the profile arrays and
    the law's numbers change at run time, invalid ones are rejected with a reason."""
    yaml_file = Path(__file__).resolve().parent.parent / "config" / "deployment_profile.yaml"
    proc = start_controller("--params-file", str(yaml_file), "-p", "law:=deployment")
    try:
        probe.wait_matched()
        client = AsyncParameterClient(probe.node, "tether_controller")
        assert client.wait_for_services(timeout_sec=20.0)
        import yaml

        prm = yaml.safe_load(yaml_file.read_text())["tether_controller"]["ros__parameters"]
        ref = C.WinchController(law="deployment", **prm)
        for k in range(3):
            L = 500.0 + 0.08 * k
            cmd = probe.sample(k * 10_000_000, 24.0, 0.4, L_dep=L, dL_dep=8.0)
            want = ref.command(k * 0.01, 24.0, 0.4, 0.0, 0.0, 0.0, 0.0, L, 8.0)
            assert (cmd.effort[0], cmd.velocity[0]) == (want.F_act, want.v_reel) and want.v_reel > 7.9
        for bad, word in [([Parameter("profile_t", Parameter.Type.DOUBLE_ARRAY, [0.0, 1.0])], "same length"),
                          ([Parameter("L_target", Parameter.Type.DOUBLE, -1.0)], "l_target"),
                          ([Parameter("deployer", Parameter.Type.STRING, "spring")], "deployer")]:
            fut = client.set_parameters(bad)
            assert probe.wait(fut.done, 10.0)
            res = fut.result().results[0]
            assert not res.successful and word in res.reason.lower(), res.reason
        # both arrays at once (validated together), integers accepted for the lengths
        fut = client.set_parameters_atomically([Parameter("profile_t", Parameter.Type.DOUBLE_ARRAY, [0.0, 100.0]),
                                                Parameter("profile_L", Parameter.Type.INTEGER_ARRAY, [500, 700])])
        assert probe.wait(fut.done, 10.0)
        assert fut.result().result.successful, fut.result().result.reason
        ref.set_params(profile_t=[0.0, 100.0], profile_L=[500.0, 700.0])
        cmd = probe.sample(3 * 10_000_000, 24.0, 0.4, L_dep=500.24, dL_dep=8.0)
        want = ref.command(0.03, 24.0, 0.4, 0.0, 0.0, 0.0, 0.0, 500.24, 8.0)
        assert cmd.velocity[0] == want.v_reel and want.v_reel < 2.1  # the new table: 2 m/s
    finally:
        rc, out, err = stop(proc, signal.SIGTERM)
    assert rc == 0, err
    assert "Traceback" not in err


@pytest.mark.parametrize("text,word", [
    ("tether_controller:\n  ros__parameters:\n    tau: 0.0\n", "tau"),
    ("tether_controller:\n  ros__parameters:\n    k2: -3.0\n", "k2"),
    ("tether_controller:\n  ros__parameters:\n    law: bang_bang\n", "law"),
])
def test_invalid_params_file_is_a_clear_error(tmp_path, text, word):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    proc = start_controller("--params-file", str(path))
    try:
        out, err = proc.communicate(timeout=30)
    finally:
        stop(proc, signal.SIGKILL)
    assert proc.returncode == 1
    assert "invalid parameters" in err and word in err
    assert "Traceback" not in err
