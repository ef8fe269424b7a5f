"""MCAP schema and channel metadata exactly as rosbag2 (Jazzy) writes them.

* :func:`message_definition` -- the ``ros2msg`` schema text: the top-level ``.msg`` file, then
  for every dependency (depth first, each type once, dependencies of a type in sorted order) a
  newline, a line of 80 ``=``, a line ``MSG: pkg/Name`` and that type's ``.msg`` text. This is
  rosbag2's ``LocalMessageDefinitionSource::get_full_text`` (dependencies found with the same
  field-type regular expression, type names as spelled in the .msg file).
* :func:`topic_type_hash` -- the ``RIHS01_...`` type description hash, read from the
  ``share/<pkg>/msg/<Name>.json`` type description the ROS packages install.
* :func:`offered_qos_profiles` -- the channel's ``offered_qos_profiles`` YAML with every key
  rosbag2 writes (metadata version 9: policy names as strings, durations as sec/nsec).

The ``.msg`` files are looked up through the ament index (``AMENT_PREFIX_PATH``), then under
``sys.prefix/share``; embedded copies in ``msgs_conv/msg/`` (and the hashes below) are the
fallback when no ROS packages are installed, so recordings can be written without ROS.
"""
from __future__ import annotations

import json
import os
import re
import sys
from functools import lru_cache
from pathlib import Path

import yaml

from .topics import EVENT_TOPIC_TYPES, TOPIC_QOS, TOPIC_TYPES, QoS

SEPARATOR = "=" * 80
_EMBEDDED = Path(__file__).with_name("msg")

#: rosbag2's MSG_FIELD_TYPE_REGEX (std::regex, ECMAScript: ``^`` = start of text only)
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
                         "uint16", "int32", "uint32", "int64", "uint64", "string"})

#: fallback hashes (from the Jazzy packages' type descriptions), used only without ROS packages
EMBEDDED_TYPE_HASHES = {
    "rosgraph_msgs/msg/Clock":
        "RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564",
    "sensor_msgs/msg/JointState":
        "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
    "geometry_msgs/msg/PoseStamped":
        "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    "geometry_msgs/msg/PoseArray":
        "RIHS01_af0cc36d190e104d546d168d6b39df04fa4b4ccecf59cb4c9ed328d3d5004aa0",
    "std_msgs/msg/Float64MultiArray":
        "RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f",
    # tf2_msgs has no wheel on the package index (scripts/build_tf2_msgs.sh builds it at set-up:
    # then its installed TFMessage.json gives this same hash); it equals rosbags'
    # Typestore(ROS2_JAZZY).hash_rihs01 (tests/test_viz_topics.py)
    "tf2_msgs/msg/TFMessage":
        "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
    "rcl_interfaces/msg/Log":
        "RIHS01_e28ce254ca8abc06abf92773b74602cdbf116ed34fbaf294fb9f81da9f318eac",
    "rcl_interfaces/msg/ParameterEvent":
        "RIHS01_043e627780fcad87a22d225bc2a037361dba713fca6a6b9f4b869a5aa0393204",
    "visualization_msgs/msg/MarkerArray":
        "RIHS01_86cb8800b6fb05b5eff1abd7a56f62a5641d3ae9a1c29e78e67e704f1d067dcf",
}


class SchemaError(LookupError):
    """A message definition or type description that cannot be found."""


def _split(type_name: str) -> tuple[str, str, str]:
    parts = type_name.split("/")
    if len(parts) == 2:
        return parts[0], "msg", parts[1]
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    raise SchemaError(f"invalid ROS type name {type_name!r} (expected pkg/Name or pkg/msg/Name)")


def _share_dirs(pkg: str):
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            yield Path(prefix) / "share" / pkg
    yield Path(sys.prefix) / "share" / pkg


def _find(pkg: str, ns: str, name: str, ext: str) -> Path | None:
    for d in _share_dirs(pkg):
        p = d / ns / f"{name}.{ext}"
        if p.is_file():
            return p
    return None


@lru_cache(maxsize=None)
def msg_text(type_name: str) -> str:
    """The ``.msg`` text of a type (``pkg/Name`` or ``pkg/msg/Name``), exactly as installed."""
    pkg, ns, name = _split(type_name)
    p = _find(pkg, ns, name, "msg")
    if p is None:
        p = _EMBEDDED / f"{pkg}__{name}.msg"
        if not p.is_file():
            raise SchemaError(f"no .msg definition for {type_name} (looked in the ament index, "
                              f"{sys.prefix}/share and {_EMBEDDED})")
    return p.read_text(encoding="utf-8")


def _dependencies(text: str, pkg: str) -> list[str]:
    deps = set()
    for m in _FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVES:
            continue
        deps.add(t if "/" in t else f"{pkg}/{t}")
    return sorted(deps)  # std::set<std::string> order


@lru_cache(maxsize=None)
def message_definition(type_name: str) -> str:
    """The complete ``ros2msg`` definition of ``type_name`` as rosbag2 writes it."""
    seen: set[str] = set()

    def rec(t: str, depth: int) -> str:
        if depth <= 0:
            raise SchemaError(f"maximum recursion depth resolving {type_name}")
        pkg = _split(t)[0]
        text = msg_text(t)
        out = text
        for dep in _dependencies(text, pkg):
            if dep not in seen:
                seen.add(dep)
                out += f"\n{SEPARATOR}\nMSG: {dep}\n" + rec(dep, depth - 1)
        return out

    return rec(type_name, 50)


def dependency_types(type_name: str) -> list[str]:
    """Every type name (as written after ``MSG:``) in the definition of ``type_name``."""
    return re.findall(r"^MSG: (\S+)$", message_definition(type_name), flags=re.M)


@lru_cache(maxsize=None)
def topic_type_hash(type_name: str) -> str:
    """RIHS01 type description hash of ``type_name`` (``pkg/msg/Name``)."""
    pkg, ns, name = _split(type_name)
    full = f"{pkg}/{ns}/{name}"
    p = _find(pkg, ns, name, "json")
    if p is not None:
        try:
            for h in json.loads(p.read_text(encoding="utf-8")).get("type_hashes", []):
                if h.get("type_name") == full:
                    return h["hash_string"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise SchemaError(f"unreadable type description {p}: {exc}") from None
    if full in EMBEDDED_TYPE_HASHES:
        return EMBEDDED_TYPE_HASHES[full]
    raise SchemaError(f"no type description hash for {full}")


# ------------------------------------------------------------------------- QoS
#: "infinite" duration as rmw/Fast DDS report it (RMW_DURATION_INFINITE)
INFINITE_SEC = 9223372036
INFINITE_NSEC = 854775807


def qos_profile_dicts(qos: QoS | list[QoS]) -> list[dict]:
    """The offered QoS profiles as rosbag2 Jazzy writes them (every key): deadline, lifespan
    and liveliness lease infinite, liveliness automatic -- what a default rclpy publisher
    offers."""
    profiles = [qos] if isinstance(qos, QoS) else list(qos)
    inf = {"sec": INFINITE_SEC, "nsec": INFINITE_NSEC}
    def span(q):
        if q.lifespan_ns is None:
            return dict(inf)
        return {"sec": int(q.lifespan_ns // 1_000_000_000), "nsec": int(q.lifespan_ns % 1_000_000_000)}

    return [{"history": q.history, "depth": int(q.depth), "reliability": q.reliability,
             "durability": q.durability, "deadline": dict(inf), "lifespan": span(q),
             "liveliness": "automatic", "liveliness_lease_duration": dict(inf),
             "avoid_ros_namespace_conventions": False} for q in profiles]


def offered_qos_profiles(qos: QoS | list[QoS]) -> str:
    """The ``offered_qos_profiles`` YAML of a channel (:func:`qos_profile_dicts`)."""
    return yaml.safe_dump(qos_profile_dicts(qos), sort_keys=False).rstrip("\n")


def topic_qos(topic: str) -> QoS:
    """QoS of one of our topics (default reliable/volatile/keep-last 10 for others)."""
    return TOPIC_QOS.get(topic, QoS())


def channel_metadata(topic: str, type_name: str | None = None) -> dict[str, str]:
    """MCAP channel metadata of a topic: ``offered_qos_profiles`` and ``topic_type_hash``."""
    type_name = type_name or TOPIC_TYPES.get(topic) or EVENT_TOPIC_TYPES[topic]
    return {"offered_qos_profiles": offered_qos_profiles(topic_qos(topic)),
            "topic_type_hash": topic_type_hash(type_name)}
