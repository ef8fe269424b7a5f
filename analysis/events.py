"""The ROS events of a ``tether run`` recording: parameter changes (``/parameter_events``) and log
lines (``/rosout``), decoded with the schemas the recording itself carries (mcap-ros2-support's
dynamic decoder: rcl_interfaces/msg/ParameterEvent and Log, the rosbag2 definitions).

Times are the recording's log times: the simulation time [s] of the sample in progress when the
bridge received the message (the ROS stamps inside are the node's clock, see docs/recordings.md).
Recordings without these topics (``tether simulate``, older runs) have no events.
"""
from __future__ import annotations

from mcap_ros2._dynamic import generate_dynamic

from msgs_conv import topics as T

#: rcl_interfaces/msg/ParameterType -> the ParameterValue field holding the value
_VALUE_FIELD = {1: "bool_value", 2: "integer_value", 3: "double_value", 4: "string_value",
                5: "byte_array_value", 6: "bool_array_value", 7: "integer_array_value",
                8: "double_array_value", 9: "string_array_value"}
#: rcl_interfaces/msg/Log severities
LEVELS = {10: "DEBUG", 20: "INFO", 30: "WARN", 40: "ERROR", 50: "FATAL"}


def _decoder(rec, topic: str):
    info = rec.topics.get(topic)
    if info is None or topic not in rec._raw:
        return None
    enc, text = rec.schemas.get(info.type, ("", ""))
    if enc != "ros2msg" or not text:
        return None
    return generate_dynamic(info.type, text)[info.type]


def parameter_value(v):
    """The Python value of an rcl_interfaces/msg/ParameterValue (None if not set)."""
    field = _VALUE_FIELD.get(int(v.type))
    if field is None:
        return None
    x = getattr(v, field)
    return list(x) if isinstance(x, (list, tuple, bytes)) else x


def parameter_changes(rec) -> list[dict]:
    """Every parameter set, added or removed during the run, in recording order: dicts with
    ``t`` [s] (log time), ``node`` (fully qualified), ``name``, ``value`` and ``kind``
    (``changed`` | ``new`` | ``deleted``)."""
    dec = _decoder(rec, T.PARAMETER_EVENTS)
    if dec is None:
        return []
    out = []
    for t_ns, data in rec.messages(T.PARAMETER_EVENTS):
        try:
            ev = dec(data)
        except Exception:  # noqa: BLE001 - a damaged message: skipped (reported as a count)
            continue
        for kind, params in (("new", ev.new_parameters), ("changed", ev.changed_parameters),
                             ("deleted", ev.deleted_parameters)):
            for p in params:
                out.append({"t": t_ns * 1e-9, "node": ev.node, "name": p.name,
                            "value": parameter_value(p.value), "kind": kind})
    return out


def log_lines(rec) -> list[dict]:
    """The /rosout messages: dicts with ``t`` [s] (log time), ``level``, ``name`` (logger) and ``msg``."""
    dec = _decoder(rec, T.ROSOUT)
    if dec is None:
        return []
    out = []
    for t_ns, data in rec.messages(T.ROSOUT):
        try:
            m = dec(data)
        except Exception:  # noqa: BLE001
            continue
        out.append({"t": t_ns * 1e-9, "level": LEVELS.get(int(m.level), str(m.level)), "name": m.name,
                    "msg": m.msg})
    return out
