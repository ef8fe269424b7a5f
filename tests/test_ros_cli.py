"""The upstream ros2 CLI cases against a real controller process over DDS, scripted with rclpy's
own clients (what `ros2 param dump/get/set`, `ros2 service call`, `ros2 node list` and
`ros2 topic list` send): every parameter has a value, the deployment profile is set in one call,
`__ns` and `-r` remapping move the node's names, the deprecated law `off` warns in one line,
and a hand release before the first sample is refused (after it: recorded as by service)."""
import signal

import pytest

rclpy = pytest.importorskip("rclpy")
from rcl_interfaces.msg import ParameterType  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from msgs_conv import cdr  # noqa: E402
from msgs_conv import topics as T  # noqa: E402
from control import laws as C  # noqa: E402
import ros_helpers  # noqa: E402
from ros_helpers import start_controller  # noqa: E402

pytestmark = pytest.mark.usefixtures("free_domain")


def stop(proc):
    return ros_helpers.stop(proc, signal.SIGTERM)


class Cli(ros_helpers.Probe):
    """A ros2-CLI-like node in the test process (own context): parameter client, service
    client, graph queries, and the bridge's side of the lock-step topics under ``ns`` (the five
    state joints; the commands kept as raw CDR)."""

    def __init__(self, ns="", state_topic=None, command_topic=None):
        super().__init__(ns, state_topic, command_topic, raw=True, name="ros2cli_probe")

    def sample(self, stamp_ns, l_S=953.0, dl_S=0.01, L_dep=500.0, dL_dep=8.0):
        return self.publish_sample(stamp_ns, cdr.STATE_JOINT_NAMES, [l_S, 0.0, 0.0, L_dep, 0.0],
                                   [dl_S, 0.0, 0.0, dL_dep, 0.0], [100.0, 0.0, 0.0, 0.0, 0.0])


@pytest.fixture
def cli():
    made = []

    def make(**kw):
        c = Cli(**kw)
        made.append(c)
        return c

    yield make
    for c in made:
        c.close()


def test_param_dump_is_complete_and_profile_is_set_in_one_call(cli):
    proc = start_controller("-p", "law:=deployment")
    try:
        c = cli()
        pc = AsyncParameterClient(c.node, "/tether_controller")
        assert pc.wait_for_services(timeout_sec=30.0)
        # ros2 param dump: ListParameters, then GetParameters on every name
        names = list(c.result(pc.list_parameters()).result.names)
        for want in list(C.PARAM_NAMES) + ["profile", "run_token", "use_sim_time"]:
            assert want in names, want
        values = c.result(pc.get_parameters(names)).values
        assert len(values) == len(names)  # rclpy answers nothing at all if one name has no value
        unset = [n for n, v in zip(names, values) if v.type == ParameterType.PARAMETER_NOT_SET]
        assert unset == []
        byname = dict(zip(names, values))
        for arr in ("profile_t", "profile_L", "profile"):
            assert byname[arr].type == ParameterType.PARAMETER_DOUBLE_ARRAY and list(byname[arr].double_array_value) == []
        assert byname["L_target"].double_value == C.DEFAULTS["L_target"]
        # ros2 param set /tether_controller profile "[0.0, 500.0, 100.0, 700.0]": one call sets the table
        r = c.result(pc.set_parameters([Parameter("profile", Parameter.Type.DOUBLE_ARRAY, [0.0, 500.0, 100.0, 700.0])]))
        assert r.results[0].successful, r.results[0].reason
        got = c.result(pc.get_parameters(["profile_t", "profile_L"])).values
        assert [list(v.double_array_value) for v in got] == [[0.0, 100.0], [500.0, 700.0]]
        ref = C.WinchController(law="deployment", profile_t=[0.0, 100.0], profile_L=[500.0, 700.0])
        c.wait(lambda: c.node.count_subscribers(T.JOINT_STATES) > 0 and c.pub.get_subscription_count() > 0)
        _, _, v, _ = cdr.decode_command(c.sample(0, L_dep=500.0))
        assert v == ref.command(0.0, 953.0, 0.01, 0, 0, 0, 0, 500.0, 8.0).v_reel and 1.9 < v < 2.1
        # the two arrays set together keep `profile` in step; integers accepted (ros2 param set ... [0, 10])
        r = c.result(pc.set_parameters_atomically([Parameter("profile_t", Parameter.Type.INTEGER_ARRAY, [0, 50]),
                                                   Parameter("profile_L", Parameter.Type.DOUBLE_ARRAY, [500.0, 900.0])]))
        assert r.result.successful, r.result.reason
        assert list(c.result(pc.get_parameters(["profile"])).values[0].double_array_value) == [0.0, 500.0, 50.0, 900.0]
        # refused with a reason, nothing changed: odd length, a bad table, one array of another length
        for bad, word in [([0.0, 500.0, 100.0], "pairs"), ([0.0, 500.0, 0.0, 700.0], "increasing")]:
            r = c.result(pc.set_parameters([Parameter("profile", Parameter.Type.DOUBLE_ARRAY, bad)]))
            assert not r.results[0].successful and word in r.results[0].reason, r.results[0].reason
        r = c.result(pc.set_parameters([Parameter("profile_t", Parameter.Type.DOUBLE_ARRAY, [0.0, 1.0, 2.0])]))
        assert not r.results[0].successful and "same length" in r.results[0].reason
        got = c.result(pc.get_parameters(["profile", "profile_t"])).values
        assert list(got[0].double_array_value) == [0.0, 500.0, 50.0, 900.0]
        assert list(got[1].double_array_value) == [0.0, 50.0]
    finally:
        rc, out, err = stop(proc)
    assert rc == 0 and "Traceback" not in err, err


def test_profile_from_a_params_file(cli, tmp_path):
    y = tmp_path / "p.yaml"
    y.write_text("tether_controller:\n  ros__parameters:\n    law: deployment\n    profile: [0, 500, 100, 700]\n")
    proc = start_controller("--params-file", str(y))
    try:
        c = cli()
        pc = AsyncParameterClient(c.node, "/tether_controller")
        assert pc.wait_for_services(timeout_sec=30.0)
        got = c.result(pc.get_parameters(["profile_t", "profile_L", "profile"])).values
        assert [list(v.double_array_value) for v in got] == [[0.0, 100.0], [500.0, 700.0], [0.0, 500.0, 100.0, 700.0]]
    finally:
        rc, out, err = stop(proc)
    assert rc == 0, err


def test_namespace_and_remapping_move_the_names(cli):
    """--ros-args -r __ns:=/sat1 -r tether/winch/effort_command:=winch_cmd: the node, its topics,
    its parameter services and its release service move; a call to the root name finds nothing."""
    proc = start_controller("-r", "__ns:=/sat1", "-r", "tether/winch/effort_command:=winch_cmd")
    try:
        c = cli(ns="/sat1", command_topic="/sat1/winch_cmd")
        assert c.wait(lambda: ("tether_controller", "/sat1") in c.node.get_node_names_and_namespaces(), 30)
        assert c.wait(lambda: c.pub.get_subscription_count() > 0 and c.node.count_publishers("/sat1/winch_cmd") > 0, 30)
        topics = dict(c.node.get_topic_names_and_types())
        assert "/sat1/tether/winch/effort_command" not in topics or not c.node.count_publishers(
            "/sat1/tether/winch/effort_command")
        assert c.node.count_publishers(T.EFFORT_COMMAND) == 0 and c.node.count_subscribers(T.JOINT_STATES) == 0
        def services():
            return {n for n, _ in c.node.get_service_names_and_types()}

        assert c.wait(lambda: {"/sat1/tether_controller/release", "/sat1/tether_controller/get_parameters"}
                      <= services(), 30), services()
        services = services()
        assert "/sat1/tether_controller/release" in services and "/tether_controller/release" not in services
        assert "/sat1/tether_controller/get_parameters" in services
        assert cdr.decode_command(c.sample(0))[0] == 0  # answered over the remapped topic
    finally:
        rc, out, err = stop(proc)
    assert rc == 0, err


def test_hand_release_before_the_first_sample_is_refused(cli):
    proc = start_controller("-p", "law:=passive")
    try:
        c = cli()
        srv = c.node.create_client(Trigger, "/tether_controller/release")
        assert srv.wait_for_service(timeout_sec=30.0)
        r = c.result(srv.call_async(Trigger.Request()))
        assert r.success is False and "no sample answered yet" in r.message
        assert c.wait(lambda: c.pub.get_subscription_count() > 0, 30)
        for k in range(2):  # the refused request latched nothing
            assert cdr.release_by(c.sample(k * 10_000_000)) is None
        r = c.result(srv.call_async(Trigger.Request()))
        assert r.success is True and "at sample t = 0.01 s" in r.message
        cmd = c.sample(2 * 10_000_000)
        assert cdr.decode_command(cmd)[3] is True and cdr.release_by(cmd) == "service"
        assert cdr.release_by(c.sample(3 * 10_000_000)) == "service"  # latched
    finally:
        rc, out, err = stop(proc)
    assert rc == 0, err


def test_release_by_rule_is_recorded_as_controller(cli):
    proc = start_controller("-p", "law:=passive", "-p", "release_rule:=time", "-p", "release_time:=0.01")
    try:
        c = cli()
        assert c.wait(lambda: c.pub.get_subscription_count() > 0, 30)
        assert cdr.release_by(c.sample(0)) is None
        assert cdr.release_by(c.sample(10_000_000)) == "controller"
    finally:
        rc, out, err = stop(proc)
    assert rc == 0, err


@pytest.mark.parametrize("how", [("-p", "law:=off"), ("-p", "law:=passive")])
def test_law_off_warns_once_as_deprecated(cli, how):
    proc = start_controller(*how)
    try:
        c = cli()
        pc = AsyncParameterClient(c.node, "/tether_controller")
        assert pc.wait_for_services(timeout_sec=30.0)
        assert c.result(pc.get_parameters(["law"])).values[0].string_value == "passive"
    finally:
        rc, out, err = stop(proc)
    assert rc == 0, err
    lines = [ln for ln in err.splitlines() if "deprecated" in ln]
    assert len(lines) == (1 if how[1] == "law:=off" else 0), err
