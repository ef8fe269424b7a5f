"""The Foxglove layout shipped in ``config/foxglove_layout.json``, made from the topic table.

``python -m msgs_conv.foxglove [OUT.json]`` writes it (default ``config/foxglove_layout.json``);
``tests/test_viz_topics.py`` checks that the shipped file is what this module makes, so a change of
the FMU's outputs (the indices of ``/tether/plant/outputs.data[i]``) cannot leave it stale.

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


def layout() -> dict:
    """The layout as a dict (deterministic)."""
    three_d = {
        "cameraState": {"perspective": True, "distance": 60000.0, "phi": 70.0,
                        "thetaOffset": 90.0, "targetOffset": [0.0, 0.0, 10000.0],
                        "target": [0.0, 0.0, 0.0], "targetOrientation": [0.0, 0.0, 0.0, 1.0],
                        "fovy": 45.0, "near": 1.0, "far": 1.0e7},
        "followMode": "follow-pose",
        "followTf": T.FRAME_ORBITAL,
        "scene": {"transforms": {"showLabel": True, "axisScale": 500.0, "lineWidth": 2.0},
                  "backgroundColor": "#10131a"},
        "transforms": {},
        "topics": {T.MARKERS: {"visible": True}, T.BEADS: {"visible": False},
                   T.PAYLOAD_POSE: {"visible": False}},
        "layers": {"grid": {"visible": True, "frameLocked": True, "label": "Grid",
                            "instanceId": "grid", "layerId": "foxglove.Grid",
                            "frameId": T.FRAME_ORBITAL, "size": 40000, "divisions": 20,
                            "lineWidth": 1, "color": "#248eff40", "position": [0, 0, 0],
                            "rotation": [0, 0, 0], "order": 1}},
        "publish": {"type": "point", "poseTopic": "/move_base_simple/goal",
                    "pointTopic": "/clicked_point", "poseEstimateTopic": "/initialpose",
                    "poseEstimateXDeviation": 0.5, "poseEstimateYDeviation": 0.5,
                    "poseEstimateThetaDeviation": 0.26179939}}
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


def dumps() -> str:
    return json.dumps(layout(), indent=2) + "\n"


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0]) if argv else DEFAULT_PATH
    out.write_text(dumps(), encoding="utf-8")
    print(out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
