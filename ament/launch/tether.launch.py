"""Launch the live closed loop the ROS way: ``ros2 launch tether_sim tether.launch.py
scenario:=backswing [namespace:=sat1] [t_end:=120] [law:=longitudinal] [k1n:=-0.275]
[k2n:=101.08] [output:=backswing_live.mcap] [overwrite:=true]``.

Two nodes, as ``tether run`` starts them: ``tether_controller`` (parameters: the run's law, gains,
PT1 time constant, limits, release rule and ``l_ref``, the scenario's equilibrium length, from
:func:`cosim.config.controller_parameters`; ``use_sim_time`` true) and ``tether_bridge`` (the
scenario and run options; it writes the recording). With ``namespace:=sat1`` both go to /sat1
(topics /sat1/tether/..., service /sat1/tether_controller/release, /sat1/clock: the controller's
/clock is remapped to its rig's). Unlike ``tether run`` it picks no free ROS_DOMAIN_ID and pairs
the nodes by namespace only (no run token): run one rig per namespace and domain.

Needs launch and launch_ros (a ROS 2 installation), and tether-sim importable by the launch
process's Python. :func:`node_plan` is plain Python (no launch import), so the mapping from
launch arguments to the two nodes' parameters and arguments can be checked without launch_ros.
"""
from __future__ import annotations

#: launch arguments and their defaults ("" = the scenario's own default / the bridge's)
ARGUMENTS = {
    "scenario": ("backswing", "the paper's case (tether run's SCENARIO)"),
    "namespace": ("", "ROS namespace of both nodes (empty: the root namespace)"),
    "t_end": ("", "simulated time [s] (default: the scenario's horizon)"),
    "step": ("0.01", "communication step [s]"),
    "law": ("", "controller law (default: the scenario's)"),
    "k1n": ("", "k1/c1 (normalised stiffness gain)"),
    "k2n": ("", "k2/d1 (normalised damping gain)"),
    "output": ("", "MCAP recording (default <scenario>_live.mcap)"),
    "overwrite": ("false", "replace an existing recording"),
}


def node_plan(values: dict) -> dict:
    """The two nodes for launch argument ``values`` (names of :data:`ARGUMENTS`): a dict with
    ``namespace`` (absolute, "/" at the root), ``controller_parameters`` (dict),
    ``remappings`` (list of pairs) and ``bridge_arguments`` (list of str). ValueError for bad values."""
    import argparse

    from cosim.config import controller_parameters
    from tether_cli.arguments import add_run_arguments, config_from_args
    from msgs_conv.topics import check_namespace

    v = {k: str(values.get(k, d)) for k, (d, _) in ARGUMENTS.items()}
    run_args = [v["scenario"], "--step", v["step"]]
    for name, opt in (("t_end", "--t-end"), ("law", "--law"), ("k1n", "--k1n"), ("k2n", "--k2n")):
        if v[name]:
            run_args += [opt, v[name]]
    p = argparse.ArgumentParser(prog="tether.launch.py")
    add_run_arguments(p)
    cfg = config_from_args(p.parse_args(run_args))
    ns = check_namespace(v["namespace"])
    bridge = list(run_args) + ["-o", v["output"] or f"{cfg.scenario}_live.mcap"]
    if v["overwrite"].lower() in ("true", "1", "yes"):
        bridge.append("--overwrite")
    return {"namespace": ns, "controller_parameters": dict(controller_parameters(cfg), use_sim_time=True),
            "remappings": [] if ns == "/" else [("/clock", "clock")], "bridge_arguments": bridge}


def _nodes(context):
    from launch_ros.actions import Node

    plan = node_plan({k: context.launch_configurations.get(k, d) for k, (d, _) in ARGUMENTS.items()})
    ns = "" if plan["namespace"] == "/" else plan["namespace"]
    return [
        Node(package="tether_sim", executable="controller", name="tether_controller", namespace=ns,
             parameters=[plan["controller_parameters"]], remappings=plan["remappings"], output="screen"),
        Node(package="tether_sim", executable="bridge", name="tether_bridge", namespace=ns,
             arguments=plan["bridge_arguments"], remappings=plan["remappings"], output="screen"),
    ]


def generate_launch_description():
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    return LaunchDescription(
        [DeclareLaunchArgument(k, default_value=d, description=desc) for k, (d, desc) in ARGUMENTS.items()]
        + [OpaqueFunction(function=_nodes)])
