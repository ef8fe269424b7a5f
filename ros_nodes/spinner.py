"""The nodes' spinner: :class:`LeanSpinner`, a low-overhead wait on the hot subscriptions (rclpy's
executors rebuild their wait set on every ``spin_once``)."""
from __future__ import annotations

import time

class LeanSpinner:
    """Serve a node's subscriptions with one small rcl wait set, taking messages directly.

    rclpy's executors rebuild their whole wait set (and a timeout timer) in Python on every
    ``spin_once`` -- about 0.3 ms here, as much as a DDS round trip. This spinner waits on a
    fixed list of subscriptions (and, optionally, services) the way ``rclpy.wait_for_message``
    does, takes every queued message and calls the subscription's callback in the order given
    (hot topics first). Anything else (ready services, QoS event waitables) is handed to the
    node's executor: when a service is ready, and at most every ``housekeeping`` seconds.
    """

    def __init__(self, node, subscriptions, executor=None, services=(), housekeeping: float = 1.0,
                 track_node: bool = False):
        self.node = node
        self.executor = executor
        self.housekeeping = housekeeping
        self.track_node = track_node  # follow subscriptions/services added to the node later
        self._next_house = 0.0
        self._hot = list(subscriptions)
        self._build(self._hot, list(services))

    def _build(self, subs, services) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy  # rclpy's C layer, once rclpy is up

        self.subs = list(subs)
        self.services = list(services)
        self._n_node = self._counts()
        self._ws = _rclpy.WaitSet(len(self.subs), 0, 0, 0, len(self.services), 0, self.node.context.handle)
        self._message_only = [s._callback_type is s.CallbackType.MessageOnly for s in self.subs]

    def _counts(self) -> tuple[int, int]:
        node = self.node
        return len(node._subscriptions), len(node._services)  # Node.subscriptions is a generator

    def _refresh(self) -> None:
        """Re-read the node's subscriptions and services (hot ones first) if they changed."""
        if self._counts() != self._n_node:
            subs = list(self.node.subscriptions)
            hot = [s for s in self._hot if s in subs]
            self._build(hot + [s for s in subs if s not in hot], list(self.node.services))

    def spin_once(self, timeout_sec: float) -> int:
        """Wait up to timeout_sec for messages; handle all that are queued; return their number."""
        if self.track_node:
            self._refresh()
        ws = self._ws
        ws.clear_entities()
        for s in self.subs:
            ws.add_subscription(s.handle)
        for s in self.services:
            ws.add_service(s.handle)
        ws.wait(int(timeout_sec * 1e9))
        n = 0
        for i, s in enumerate(self.subs):
            if ws.is_ready("subscription", i):
                with s.handle:
                    while True:
                        m = s.handle.take_message(s.msg_type, s.raw)
                        if m is None:
                            break
                        n += 1
                        if self._message_only[i]:
                            s.callback(m[0])
                        else:
                            s.callback(*m)
        if self.executor is not None:
            service_ready = any(ws.is_ready("service", i) for i in range(len(self.services)))
            now = time.monotonic()
            if service_ready or n == 0 or now > self._next_house:
                self._next_house = now + self.housekeeping
                self.executor.spin_once(timeout_sec=0.0)
        return n
