"""SIGINT/SIGTERM as a flag that a node's loop polls (shared by the controller and the bridge).

rclpy's own signal handlers are off in both nodes, so a signal never lands inside rclpy's wait
and the node always shuts down the same way: the loop sees ``signum`` and ends cleanly.
"""
from __future__ import annotations

import signal


class SignalFlag:
    """Installs handlers for SIGINT and SIGTERM that record the signal; ``restore()`` puts the
    previous handlers back."""

    def __init__(self):
        self.signum = None
        self._old = {s: signal.signal(s, self._handler) for s in (signal.SIGINT, signal.SIGTERM)}

    def _handler(self, signum, frame):
        self.signum = signum

    def restore(self):
        for s, h in self._old.items():
            signal.signal(s, h)
