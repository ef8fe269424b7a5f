"""The ROS user's paths: the installed ``ros2 run`` scripts use the install's interpreter, and every
law value works unquoted on the three ways of setting it (parameter file, ``-p``, ``ros2 param
set``); the passive law and its deprecated alias ``off`` offline."""
import os
import subprocess
import sys
from pathlib import Path

import pytest


ROOT = Path(__file__).resolve().parents[1]


# ---------------------------------------------------------------- the ROS user's path
@pytest.mark.parametrize("name", ["controller", "bridge"])
def test_installed_ros2_run_scripts_use_the_install_interpreter(name, tmp_path):
    script = Path(sys.prefix) / "lib" / "tether_sim" / name
    assert script.is_file() and os.access(script, os.X_OK), script
    fake = tmp_path / "bin"  # a python3 first on PATH that is not the venv's
    fake.mkdir()
    (fake / "python3").write_text("#!/bin/sh\necho 'wrong python3' >&2\nexit 97\n")
    (fake / "python3").chmod(0o755)
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    env["PATH"] = f"{fake}:/usr/bin:/bin"
    r = subprocess.run([str(script), "--help"], env=env, capture_output=True, text=True, timeout=60,
                       cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "tether" in r.stdout and "usage" in r.stdout.lower()


LAW_NODE_CLIENT = r'''
import sys, time, yaml, rclpy
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
rclpy.init()
node = rclpy.create_node("law_probe")
def call(fut):
    rclpy.spin_until_future_complete(node, fut, timeout_sec=10)
    assert fut.done(), "no answer"
    return fut.result()
out = {}
for name in sys.argv[1:]:
    cl = AsyncParameterClient(node, name)
    assert cl.wait_for_services(timeout_sec=30), name
    out[name] = [call(cl.get_parameters(["law"])).values[0].string_value]
    for text in ("longitudinal", "passive", "off", "lateral", "nonlinear", "passive"):
        value = yaml.safe_load(text)  # what `ros2 param set NODE law TEXT` sends
        res = call(cl.set_parameters([Parameter("law", value=value)])).results[0]
        got = call(cl.get_parameters(["law"])).values[0].string_value
        out[name].append((text, res.successful, got))
print(repr(out))
'''


def test_every_law_value_works_unquoted_on_the_three_ros_paths(tmp_path):
    import ast

    yml = tmp_path / "p.yaml"
    yml.write_text("ctl_file:\n  ros__parameters:\n    law: passive\n    k2: 5\n")
    yml_off = tmp_path / "o.yaml"
    yml_off.write_text("ctl_off:\n  ros__parameters:\n    law: off\n")
    base = [sys.executable, "-m", "ros_nodes.controller", "--ros-args"]
    cmds = {"ctl_file": base + ["-r", "__node:=ctl_file", "--params-file", str(yml)],
            "ctl_off": base + ["-r", "__node:=ctl_off", "--params-file", str(yml_off)],
            "ctl_p": base + ["-r", "__node:=ctl_p", "-p", "law:=passive"]}
    procs = {n: subprocess.Popen(c, stderr=subprocess.PIPE, text=True) for n, c in cmds.items()}
    try:
        r = subprocess.run([sys.executable, "-c", LAW_NODE_CLIENT, *("/" + n for n in cmds)],
                           capture_output=True, text=True, timeout=120)
        dead = {n: p.poll() for n, p in procs.items() if p.poll() is not None}
        assert not dead, (dead, {n: procs[n].stderr.read() for n in dead})
        assert r.returncode == 0, r.stderr
    finally:
        for p in procs.values():
            p.terminate()
            p.wait(10)
    out = ast.literal_eval(r.stdout.strip().splitlines()[-1])
    for name, (initial, *sets) in out.items():
        assert initial == "passive", (name, initial)
        assert sets == [("longitudinal", True, "longitudinal"), ("passive", True, "passive"),
                        ("off", True, "passive"), ("lateral", True, "lateral"),
                        ("nonlinear", True, "nonlinear"), ("passive", True, "passive")], (name, sets)


def test_passive_law_and_off_alias_offline():
    from control import laws as C

    for law in ("passive", "off"):
        c = C.WinchController(law=law, k1=1e3, k2=1e3, k3=1e3, ks=1e3)
        assert c.params()["law"] == "passive"
        assert c.update(0.0, 952.5, 0.02, 0.3, 0.01, 0.05, -0.02) == 0.0
