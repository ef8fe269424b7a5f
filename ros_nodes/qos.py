"""The rclpy QoS profiles of the project's topics, built from the plain-data profiles of
:mod:`msgs_conv.topics` (:func:`profile`)."""
from __future__ import annotations


from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from msgs_conv import topics as T

_REL = {"reliable": ReliabilityPolicy.RELIABLE, "best_effort": ReliabilityPolicy.BEST_EFFORT}
_DUR = {"volatile": DurabilityPolicy.VOLATILE, "transient_local": DurabilityPolicy.TRANSIENT_LOCAL}
_HIST = {"keep_last": HistoryPolicy.KEEP_LAST, "keep_all": HistoryPolicy.KEEP_ALL}


def to_rclpy(q: T.QoS) -> QoSProfile:
    """The rclpy profile of a :class:`msgs_conv.topics.QoS`."""
    return QoSProfile(reliability=_REL[q.reliability], durability=_DUR[q.durability],
                      history=_HIST[q.history], depth=q.depth)


def profile(topic: str) -> QoSProfile:
    """The QoS profile of one of the project's topics (KeyError for an unknown topic)."""
    return to_rclpy(T.TOPIC_QOS[topic])
