"""The bridge's side of the lock-step topics in a test process: a real controller process over
DDS (:func:`start_controller`, :func:`stop`) and :class:`Probe`, an rclpy node in its own context
that publishes joint-state samples and collects the controller's commands (what
tests/test_controller.py and tests/test_ros_cli.py talk to the node with)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState

from msgs_conv import topics as T
from ros_nodes.qos import profile


def start_controller(*ros_args, stderr=subprocess.PIPE):
    """``python -m ros_nodes.controller --ros-args ...`` in its own session (killable as a group)."""
    cmd = [sys.executable, "-m", "ros_nodes.controller", "--ros-args", *ros_args]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=stderr, text=True, start_new_session=True)


def stop(proc, sig=signal.SIGINT, timeout=10.0):
    """Stop a child on every path (``sig``, then SIGKILL to its group); return (rc, stdout, stderr)."""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
    return proc.returncode, out, err


class Probe:
    """The bridge's side of the handshake in this process (own rclpy context): publishes
    ``JointState`` samples on ``state_topic`` and keeps every command from ``command_topic``
    in :attr:`got` (raw CDR bytes with ``raw=True``); topics default to the plain names under
    ``ns``. Graph queries, parameter and service clients go through :attr:`node`."""

    def __init__(self, ns: str = "", state_topic: str | None = None, command_topic: str | None = None, *,
                 raw: bool = False, name: str = "probe"):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node(name, context=self.ctx)
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.got = []
        self.cmd_topic = command_topic or ns + T.EFFORT_COMMAND
        self.sub = self.node.create_subscription(JointState, self.cmd_topic, self.got.append,
                                                 profile(T.EFFORT_COMMAND), raw=raw)
        self.pub = self.node.create_publisher(JointState, state_topic or ns + T.JOINT_STATES, profile(T.JOINT_STATES))

    def wait(self, cond, timeout: float = 20.0) -> bool:
        """Spin until ``cond()`` (True) or ``timeout`` s (False)."""
        t0 = time.monotonic()
        while not cond():
            if time.monotonic() - t0 > timeout:
                return False
            self.ex.spin_once(timeout_sec=0.02)
        return True

    def result(self, fut, timeout: float = 20.0):
        assert self.wait(fut.done, timeout)
        return fut.result()

    def wait_matched(self, timeout: float = 20.0) -> None:
        # matched both ways from this side (not merely listed in the graph): a sample published
        # before the controller's reader matched, or an answer before ours did, would be lost
        assert self.wait(lambda: self.pub.get_subscription_count() > 0
                         and self.sub.get_publisher_count() > 0, timeout), "controller not discovered"

    def publish_sample(self, stamp_ns: int, names, position, velocity, effort, timeout: float = 10.0,
                       exactly_one: bool = False):
        """Publish one joint-state sample stamped ``stamp_ns`` and return the command it was
        answered with (``exactly_one``: and no other command arrived meanwhile)."""
        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
        m.name = list(names)
        m.position, m.velocity, m.effort = list(position), list(velocity), list(effort)
        n0 = len(self.got)
        self.pub.publish(m)
        assert self.wait(lambda: len(self.got) > n0, timeout), f"no command for the sample at {stamp_ns} ns"
        if exactly_one:
            assert len(self.got) == n0 + 1
        return self.got[-1]

    def close(self) -> None:
        self.ex.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)
