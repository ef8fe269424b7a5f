"""Who may answer the bridge: the pairing of a bridge with its controller on a DDS domain that
strangers may share (rclpy adapters and one small pure decision class).

What the lock-step promises (docs/ros.md, "Strangers on the domain"):

* **keyed** (``tether run``: a run token, the label, plus a run key, a per-run secret given to
  both nodes in their environment as ``TETHER_RUN_KEY``, never sent): a command enters the loop
  only if it carries the run's token, a valid keyed tag (:func:`msgs_conv.cdr.open_run_tag`) and
  comes from the publisher (GID) whose tagged answer came first. Messages without the token are
  another run's or a stranger's: ignored and counted. A message with the token but without a
  valid tag (a node that copied the token) or a tagged one from another publisher ends the run
  at once, before it is used. Other publishers on the command topic are allowed (another run on
  the same domain).
* **unkeyed** (a bridge started by hand): the bridge cannot tell its controller from anybody
  else's, so it insists on being alone: more than one publisher of the command topic -- in the
  graph or matched, at the start or at any answer -- or an answer from a publisher other than
  the one seen at the start ends the run at once, before that answer is used.

The sender of every command is known exactly: rclpy 7.1.6 (Jazzy) hands no publisher GID to a
subscription (its ``MessageInfo`` has the timestamps and sequence numbers only), so
:class:`CommandTaker` takes the serialized message with rcl's own
``rcl_take_serialized_message``, whose ``rmw_message_info_t`` carries ``publisher_gid`` (the
DDS writer GUID, the GID the graph lists in ``get_publishers_info_by_topic``).
"""
from __future__ import annotations

import ctypes
import os

from msgs_conv.cdr import RUN_KEY_ENV  # the run key (hex) of ``tether run``'s two nodes

GID_LEN = 16  # RMW_GID_STORAGE_SIZE in Jazzy


def run_key_from_env(env=None) -> bytes | None:
    """The run key of ``TETHER_RUN_KEY`` (ValueError if malformed), or None if unset."""
    from msgs_conv import cdr

    value = (os.environ if env is None else env).get(RUN_KEY_ENV)
    if not value:
        return None
    try:
        return cdr.check_run_key(value)
    except ValueError as e:
        raise ValueError(f"{RUN_KEY_ENV}: {e}") from None


def gid_text(gid: bytes | None) -> str:
    return "?" if gid is None else gid.hex(".", 4)


class AnswerGate:
    """The decision on each command the bridge receives (pure: no ROS).

    ``keyed``: the bridge has a run key. ``pinned``: the GID of the controller's publisher
    (unkeyed: set from the graph at the start; keyed: by the first validly tagged answer).
    :meth:`check` returns None (use the message) or the one-line reason that ends the run;
    a stranger's message is reported by :meth:`stranger` (ignored, counted).
    """

    def __init__(self, keyed: bool, topic: str, domain: str, names=None):
        self.keyed = keyed
        self.topic = topic
        self.domain = domain
        self.pinned: bytes | None = None
        self.names = names or (lambda gid: "")  # gid -> node name for messages

    def _who(self, gid) -> str:
        name = self.names(gid) if gid is not None else ""
        return f"publisher {gid_text(gid)}" + (f" of node {name}" if name else "")

    def publishers(self, count: int, where: str) -> str | None:
        """Unkeyed: more than one publisher of the command topic ends the run."""
        if self.keyed or count <= 1:
            return None
        return (f"{count} publishers of {self.topic} on ROS_DOMAIN_ID={self.domain} ({where}): another "
                f"controller is running, and without a run key its answers cannot be told from this "
                f"run's; stop the others or use another domain (tether run pairs its nodes by a run key)")

    def forged(self, gid) -> str:
        return (f"a command carrying this run's token without its controller's tag ({self._who(gid)}) on "
                f"{self.topic}, ROS_DOMAIN_ID={self.domain}: another node answers for this run's "
                f"controller; run stopped before using it")

    def check(self, gid) -> str | None:
        """An answer (keyed: validly tagged) from ``gid`` (None: unknown)."""
        if gid is None:
            return None
        if self.pinned is None:
            if self.keyed:
                self.pinned = gid
                return None
            return (f"a command from {self._who(gid)}, not the controller seen at the start, on "
                    f"{self.topic}, ROS_DOMAIN_ID={self.domain}: another controller is running; run stopped "
                    f"before using it")
        if gid != self.pinned:
            what = "a second publisher holds this run's key" if self.keyed else "another controller is running"
            return (f"a command from {self._who(gid)}, not this run's controller ({gid_text(self.pinned)}), on "
                    f"{self.topic}, ROS_DOMAIN_ID={self.domain}: {what}; run stopped before using it")
        return None


# ---------------------------------------------------------------- rcl: take with the sender's GID
class _Allocator(ctypes.Structure):
    _fields_ = [("allocate", ctypes.c_void_p), ("deallocate", ctypes.c_void_p), ("reallocate", ctypes.c_void_p),
                ("zero_allocate", ctypes.c_void_p), ("state", ctypes.c_void_p)]


class _Uint8Array(ctypes.Structure):  # rcutils_uint8_array_t = rcl_serialized_message_t
    _fields_ = [("buffer", ctypes.c_void_p), ("buffer_length", ctypes.c_size_t),
                ("buffer_capacity", ctypes.c_size_t), ("allocator", _Allocator)]


class _Gid(ctypes.Structure):  # rmw_gid_t (Jazzy: 16 bytes of data)
    _fields_ = [("implementation_identifier", ctypes.c_char_p), ("data", ctypes.c_uint8 * GID_LEN)]


class _MessageInfo(ctypes.Structure):  # rmw_message_info_t
    _fields_ = [("source_timestamp", ctypes.c_int64), ("received_timestamp", ctypes.c_int64),
                ("publication_sequence_number", ctypes.c_uint64), ("reception_sequence_number", ctypes.c_uint64),
                ("publisher_gid", _Gid), ("from_intra_process", ctypes.c_bool)]


def _loaded_library(name: str):
    """The already loaded copy of ``name`` (rclpy loaded it), by its path in /proc/self/maps."""
    with open("/proc/self/maps") as f:
        for line in f:
            path = line.rstrip().rsplit(" ", 1)[-1]
            if os.path.basename(path) == name:
                return ctypes.CDLL(path)
    raise OSError(f"{name} is not loaded")


class CommandTaker:
    """Wait on one raw subscription and take its messages with their publisher's GID.

    ``spin_once(timeout)`` waits up to timeout s, then calls ``callback(data, gid)`` for every
    queued message (bytes, 16-byte GID). Uses ``rcl_take_serialized_message`` through ctypes
    (see the module docstring); ``gid_known`` is False if that is unavailable (then rclpy's take,
    gid None: the publisher counts still apply).
    """

    def __init__(self, node, sub, callback):
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

        self.node, self.sub, self.callback = node, sub, callback
        self._ws = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, node.context.handle)
        self._rmw = None
        try:
            import rclpy

            self._rmw = rclpy.get_rmw_implementation_identifier().encode()
            rcl = _loaded_library("librcl.so")
            rcutils = _loaded_library("librcutils.so")
            rcutils.rcutils_get_default_allocator.restype = _Allocator
            rcutils.rcutils_uint8_array_init.argtypes = [ctypes.POINTER(_Uint8Array), ctypes.c_size_t,
                                                         ctypes.POINTER(_Allocator)]
            rcutils.rcutils_uint8_array_fini.argtypes = [ctypes.POINTER(_Uint8Array)]
            rcl.rcl_take_serialized_message.argtypes = [ctypes.c_void_p, ctypes.POINTER(_Uint8Array),
                                                        ctypes.POINTER(_MessageInfo), ctypes.c_void_p]
            self._alloc = rcutils.rcutils_get_default_allocator()
            self._buf = _Uint8Array()
            if rcutils.rcutils_uint8_array_init(ctypes.byref(self._buf), 4096, ctypes.byref(self._alloc)) != 0:
                raise OSError("rcutils_uint8_array_init failed")
            self._rcl, self._rcutils = rcl, rcutils
            self._info = _MessageInfo()
            self.gid_known = True
        except (OSError, AttributeError):  # pragma: no cover - another rcl build
            self.gid_known = False

    def _take(self):
        """(bytes, gid) of the next queued message, or None."""
        sub = self.sub
        if not self.gid_known:
            with sub.handle:
                m = sub.handle.take_message(sub.msg_type, True)
            return None if m is None else (m[0], None)
        info = self._info
        with sub.handle:
            rc = self._rcl.rcl_take_serialized_message(sub.handle.pointer, ctypes.byref(self._buf),
                                                       ctypes.byref(info), None)
        if rc != 0:  # RCL_RET_SUBSCRIPTION_TAKE_FAILED: nothing queued (or an error: nothing taken)
            return None
        gid = info.publisher_gid
        if gid.implementation_identifier != self._rmw:  # the struct is not what we think: no GID
            return ctypes.string_at(self._buf.buffer, self._buf.buffer_length), None
        return ctypes.string_at(self._buf.buffer, self._buf.buffer_length), bytes(gid.data)

    def spin_once(self, timeout_sec: float) -> int:
        ws = self._ws
        ws.clear_entities()
        ws.add_subscription(self.sub.handle)
        ws.wait(int(timeout_sec * 1e9))
        n = 0
        if ws.is_ready("subscription", 0):
            while (m := self._take()) is not None:
                n += 1
                self.callback(*m)
        return n

    def close(self) -> None:
        if self.gid_known:
            self._rcutils.rcutils_uint8_array_fini(ctypes.byref(self._buf))
            self.gid_known = False


def publishers_of(node, topic: str) -> dict[bytes, str]:
    """{GID: node name} of the publishers of ``topic`` in ``node``'s graph."""
    out = {}
    for info in node.get_publishers_info_by_topic(topic):
        ns = info.node_namespace.rstrip("/")
        known = not info.node_name.startswith("_NODE_NAME_UNKNOWN")  # its node not yet announced
        out[bytes(info.endpoint_gid)[:GID_LEN]] = f"{ns}/{info.node_name}" if known else ""
    return out


def hidden_from_executors():
    """A callback group that no executor waits on or takes from for subscriptions (their
    messages are taken by a :class:`CommandTaker` only); other entities (the subscription's
    QoS event handlers) run as usual."""
    from rclpy.callback_groups import ReentrantCallbackGroup
    from rclpy.subscription import Subscription

    class _Hidden(ReentrantCallbackGroup):
        def can_execute(self, entity) -> bool:
            return not isinstance(entity, Subscription) and super().can_execute(entity)

    return _Hidden()
