"""The Foxglove layouts shipped in ``config/``, made from the topic and output tables.

``python -m msgs_conv.foxglove [OUT.json]`` writes the recordings' layout (default
``config/foxglove_layout.json``), ``python -m msgs_conv.foxglove --live [OUT.json]`` the live
view's (:func:`live_layout`, default ``config/foxglove_live_layout.json``);
``tests/test_viz_topics.py`` and ``tests/test_live.py`` check that the shipped files are what this
module makes, so a change of the FMU's outputs (the indices of ``/tether/plant/outputs.data[i]``,
the names of ``/tether/live/outputs``) cannot leave them stale.

Panels (Foxglove's layout JSON: ``configById`` panel id -> config, ``layout`` the mosaic tree):

* ``3D``: follows ``station_orbital`` (``follow-pose``), shows ``/tether/markers`` and the
  transforms (``/tf``, ``/tf_static``), camera far plane large enough for a 100 km tether;
* ``Plot`` capsule motion: ``r_P``, ``u_P`` (``/tether/payload/pose``: z = r, x = u);
* ``Plot`` tether: ``T_S`` (``/tether/winch/joint_states.effort[0]``) and ``W_T``
  (``/tether/plant/outputs.data[i]``);
* ``Plot`` winch command: ``F_act`` (``/tether/winch/effort_command.effort[0]``);
* ``Plot`` mission state: those of ``L_dep``, ``released``, ``perigee_alt_P``, ``d_SP`` the plant
  reports, from ``/tether/plant/outputs``.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from fmu_tether import layout as L

from . import topics as T

DEFAULT_PATH = Path(__file__).resolve().parents[1] / "config" / "foxglove_layout.json"
LIVE_PATH = Path(__file__).resolve().parents[1] / "config" / "foxglove_live_layout.json"
#: topics of the live view (msgs_conv.live; plain strings here: this module needs no foxglove-sdk)
LIVE_TF, LIVE_SCENE, LIVE_OUTPUTS = "/tether/live/tf", "/tether/live/scene", "/tether/live/outputs"
MISSION_OUTPUTS = ("L_dep", "released", "perigee_alt_P", "d_SP")


def output_path(name: str) -> str:
    """Foxglove message path of a scalar FMU output in ``/tether/plant/outputs``."""
    return f"{T.PLANT_OUTPUTS}.data[{L.SCALAR_NAMES.index(name)}]"


def _series(value: str, label: str) -> dict:
    return {"value": value, "enabled": True, "timestampMethod": "receiveTime", "label": label}


def _plot(title: str, series: list[dict]) -> dict:
    return {"title": title, "paths": series, "showXAxisLabels": True, "showYAxisLabels": True,
            "showLegend": True, "legendDisplay": "floating", "showPlotValuesInLegend": True,
            "isSynced": True, "xAxisVal": "timestamp", "sidebarDimension": 240}


def _three_d(topics: dict) -> dict:
    return {
        "cameraState": {"perspective": True, "distance": 60000.0, "phi": 70.0,
                        "thetaOffset": 90.0, "targetOffset": [0.0, 0.0, 10000.0],
                        "target": [0.0, 0.0, 0.0], "targetOrientation": [0.0, 0.0, 0.0, 1.0],
                        "fovy": 45.0, "near": 1.0, "far": 1.0e7},
        "followMode": "follow-pose",
        "followTf": T.FRAME_ORBITAL,
        "scene": {"transforms": {"showLabel": True, "axisScale": 500.0, "lineWidth": 2.0},
                  "backgroundColor": "#10131a"},
        "transforms": {},
        "topics": topics,
        "layers": {"grid": {"visible": True, "frameLocked": True, "label": "Grid",
                            "instanceId": "grid", "layerId": "foxglove.Grid",
                            "frameId": T.FRAME_ORBITAL, "size": 40000, "divisions": 20,
                            "lineWidth": 1, "color": "#248eff40", "position": [0, 0, 0],
                            "rotation": [0, 0, 0], "order": 1}},
        "publish": {"type": "point", "poseTopic": "/move_base_simple/goal",
                    "pointTopic": "/clicked_point", "poseEstimateTopic": "/initialpose",
                    "poseEstimateXDeviation": 0.5, "poseEstimateYDeviation": 0.5,
                    "poseEstimateThetaDeviation": 0.26179939}}


def layout() -> dict:
    """The recordings' layout as a dict (deterministic)."""
    three_d = _three_d({T.MARKERS: {"visible": True}, T.BEADS: {"visible": False},
                        T.PAYLOAD_POSE: {"visible": False}})
    mission = [_series(output_path(nm), nm) for nm in MISSION_OUTPUTS if nm in L.SCALAR_NAMES]
    panels = {
        "3D!tether": three_d,
        "Plot!motion": _plot("capsule: r_P (depth), u_P (along-track) [m]", [
            _series(f"{T.PAYLOAD_POSE}.pose.position.z", "r_P"),
            _series(f"{T.PAYLOAD_POSE}.pose.position.x", "u_P")]),
        "Plot!tether": _plot("tether: T_S [N], W_T [J]", [
            _series(f"{T.JOINT_STATES}.effort[0]", "T_S"),
            _series(output_path("W_T"), "W_T")]),
        "Plot!command": _plot("winch command F_act [N]", [
            _series(f"{T.EFFORT_COMMAND}.effort[0]", "F_act")]),
        "Plot!mission": _plot("mission state", mission),
    }
    mosaic = {
        "direction": "row", "splitPercentage": 55, "first": "3D!tether",
        "second": {
            "direction": "column", "splitPercentage": 50,
            "first": {"direction": "column", "splitPercentage": 50,
                      "first": "Plot!motion", "second": "Plot!tether"},
            "second": {"direction": "column", "splitPercentage": 50,
                       "first": "Plot!command", "second": "Plot!mission"}}}
    return {"configById": panels, "globalVariables": {}, "userNodes": {},
            "playbackConfig": {"speed": 1.0}, "layout": mosaic}


def live_path(name: str) -> str:
    """Foxglove message path of a scalar FMU output in the live view's named JSON outputs."""
    return f"{LIVE_OUTPUTS}.{name}"


def _call(service: str, text: str, color: str, tooltip: str) -> dict:
    return {"serviceName": service, "requestPayload": "{}", "layout": "horizontal",
            "buttonText": text, "buttonTooltip": tooltip, "buttonColor": color}


def live_layout() -> dict:
    """The live view's layout as a dict (deterministic): the 3-D scene and transforms of
    ``/tether/live/scene`` and ``/tether/live/tf``, plots by output name from
    ``/tether/live/outputs``, and buttons calling the services ``release``, ``pause``, ``resume``."""
    three_d = _three_d({LIVE_SCENE: {"visible": True}, LIVE_TF: {"visible": True}})
    names = L.SCALAR_NAMES

    def plot(title, outs):
        return _plot(title, [_series(live_path(nm), nm) for nm in outs if nm in names])

    panels = {
        "3D!live": three_d,
        "Plot!livemotion": plot("capsule: r_P (depth), u_P (along-track), w_P [m]", ("r_P", "u_P", "w_P")),
        "Plot!livetether": plot("tether: T_S [N], W_T [J]", ("T_S", "W_T")),
        "Plot!liveangles": plot("chord and attitude [rad]: theta_P, beta_P, gamma_P", ("theta_P", "beta_P", "gamma_P")),
        "Plot!livemission": plot("mission state", MISSION_OUTPUTS),
        "CallService!release": _call("release", "Release", "#c0392b",
                                     "hand release: the next sample carries it (as the controller's Trigger)"),
        "CallService!pause": _call("pause", "Pause", "#7f8c8d", "hold the run at its next sample"),
        "CallService!resume": _call("resume", "Resume", "#27ae60", "go on from the held sample"),
    }
    mosaic = {
        "direction": "row", "splitPercentage": 55,
        "first": {"direction": "column", "splitPercentage": 85, "first": "3D!live",
                  "second": {"direction": "row", "splitPercentage": 33, "first": "CallService!release",
                             "second": {"direction": "row", "splitPercentage": 50,
                                        "first": "CallService!pause", "second": "CallService!resume"}}},
        "second": {
            "direction": "column", "splitPercentage": 50,
            "first": {"direction": "column", "splitPercentage": 50,
                      "first": "Plot!livemotion", "second": "Plot!livetether"},
            "second": {"direction": "column", "splitPercentage": 50,
                       "first": "Plot!liveangles", "second": "Plot!livemission"}}}
    return {"configById": panels, "globalVariables": {}, "userNodes": {},
            "playbackConfig": {"speed": 1.0}, "layout": mosaic}


def dumps(live: bool = False) -> str:
    return json.dumps(live_layout() if live else layout(), indent=2) + "\n"


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    live = "--live" in argv
    argv = [a for a in argv if a != "--live"]
    out = Path(argv[0]) if argv else (LIVE_PATH if live else DEFAULT_PATH)
    out.write_text(dumps(live), encoding="utf-8")
    print(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
