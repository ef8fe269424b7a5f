"""The Python launch file (ament/launch/tether.launch.py, installed as
share/tether_sim/launch/tether.launch.py) and package.xml: the launch arguments map to exactly
the parameters and arguments `tether run` gives the two nodes; package.xml names every message
package the nodes use. launch_ros has no wheel here (composition_interfaces is missing from the
index), so the LaunchDescription itself is built only where launch_ros is installed."""
import importlib.util
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

from msgs_conv import topics as T

ROOT = Path(__file__).resolve().parent.parent
LAUNCH = ROOT / "ament" / "launch" / "tether.launch.py"


def load_launch_module():
    spec = importlib.util.spec_from_file_location("tether_launch", LAUNCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # no launch import at module level
    return mod


def test_launch_arguments_map_to_what_tether_run_passes(tmp_path):
    import argparse

    from tether_cli.arguments import add_run_arguments, config_from_args
    from cosim.live import namespace_args, write_controller_yaml
    from tether_cli.bridge import config_and_options

    mod = load_launch_module()
    plan = mod.node_plan({"scenario": "backswing", "namespace": "sat1", "t_end": "20", "k1n": "-0.275",
                          "k2n": "101.08", "output": str(tmp_path / "x.mcap")})
    p = argparse.ArgumentParser()
    add_run_arguments(p)
    cfg = config_from_args(p.parse_args(["backswing", "--t-end", "20", "--k1n", "-0.275", "--k2n", "101.08"]))
    want = yaml.safe_load(write_controller_yaml(cfg, tmp_path / "c.yaml", None, "/sat1").read_text())
    assert plan["namespace"] == "/sat1"
    assert plan["controller_parameters"] == want["/sat1/tether_controller"]["ros__parameters"]
    assert plan["controller_parameters"]["l_ref"] == pytest.approx(cfg.reference_length(), rel=0, abs=0)
    assert ["-r", "/clock:=clock"] == namespace_args("/sat1")[2:] and plan["remappings"] == [("/clock", "clock")]
    bcfg, opts = config_and_options(plan["bridge_arguments"])
    assert bcfg.to_metadata() == cfg.to_metadata() and opts.output == str(tmp_path / "x.mcap")
    # the root namespace: no remapping; bad values are one clear error
    assert mod.node_plan({"scenario": "deployment"})["remappings"] == []
    with pytest.raises(ValueError, match="namespace"):
        mod.node_plan({"namespace": "9sat"})


def test_launch_file_and_package_xml_are_installed():
    share = Path(sys.prefix) / "share" / "tether_sim"
    assert (share / "launch" / "tether.launch.py").read_text() == LAUNCH.read_text()
    deps = {e.text for e in ET.parse(ROOT / "ament" / "package.xml").getroot().iter("exec_depend")}
    used = {t.split("/")[0] for t in list(T.TOPIC_TYPES.values()) + list(T.EVENT_TOPIC_TYPES.values())}
    assert used | {"rclpy", "std_srvs", "launch", "launch_ros"} <= deps, sorted(deps)
    assert (share / "package.xml").read_text() == (ROOT / "ament" / "package.xml").read_text()


def test_launch_description_where_launch_ros_is_installed():
    pytest.importorskip("launch_ros", reason="launch_ros has no wheel on the index (composition_interfaces)")
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument

    ld = load_launch_module().generate_launch_description()
    assert isinstance(ld, LaunchDescription)
    names = {a.name for a in ld.entities if isinstance(a, DeclareLaunchArgument)}
    assert {"scenario", "namespace", "t_end", "output"} <= names


def test_tf2_msgs_build_without_cmake_warns_in_one_line_and_succeeds(tmp_path):
    """scripts/build_tf2_msgs.sh on a machine without cmake: exit 0, one warning line, the venv
    untouched (the bridge then records /tf without publishing it: tests/test_ros_rigs.py)."""
    import os
    import shutil
    import subprocess

    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for tool in ("bash", "mktemp", "cmp", "env", "rm", "nproc", "dirname"):
        path = shutil.which(tool)
        if path:
            (bin_dir / tool).symlink_to(path)
    before = sorted(p.name for p in (Path(sys.prefix) / "lib").iterdir())
    p = subprocess.run([str(bin_dir / "bash"), str(ROOT / "scripts" / "build_tf2_msgs.sh")],
                       env=dict(os.environ, PATH=str(bin_dir), TF2_MSGS_REBUILD="1"),
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "warning: tf2_msgs not built (no cmake on PATH" in lines[0], p.stderr
    assert "recorded, not published live" in lines[0]
    assert sorted(p.name for p in (Path(sys.prefix) / "lib").iterdir()) == before
