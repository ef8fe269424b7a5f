"""How the lock-step loop reaches the controller.

A transport answers one sample: :meth:`Transport.answer` gets the sample's stamp [ns], the
plant (at t_k) and the sample's encoded state messages (or None when the loop encodes none),
and returns the controller's :class:`ros_nodes.control.Command` and the encoded command
message (bytes, what the recording holds). Two implementations:

* :class:`InProcess` (here): :class:`ros_nodes.control.WinchController` in this process, fed
  with the plant's sensors and ``t = stamp * 1e-9`` -- exactly what the ROS controller node
  computes from the header stamp, so an offline run and a live run agree bit for bit;
* ``ros_nodes.bridge.DdsTransport``: publishes the messages over DDS and waits for the
  controller node's answer.

A transport raises :class:`TransportError` when the run cannot go on (the loop ends it as an
error) and ``ValueError`` when the controller refuses a sample (non-finite sensors: the loop
ends it as diverged).
"""
from __future__ import annotations

from msgs_conv.cdr import encode_command
from ros_nodes.control import Command, WinchController


class TransportError(RuntimeError):
    """The controller could not be reached or misbehaved (timeout, several controllers)."""


class Transport:
    """Interface of a controller transport (see the module docstring)."""

    #: True if the transport needs the sample's encoded state messages (it publishes them)
    needs_messages: bool = False

    def answer(self, stamp: int, plant, msgs) -> tuple[Command, bytes | None]:
        raise NotImplementedError

    def encode(self, stamp: int, cmd: Command) -> bytes:
        """The command message for a recording (transports that receive bytes return those)."""
        return encode_command(stamp, cmd.F_act, cmd.v_reel, cmd.release)


class InProcess(Transport):
    """The controller in this process: ``WinchController(**params)``."""

    needs_messages = False

    def __init__(self, params: dict):
        self.controller = WinchController(**params)
        self._command = self.controller.command

    def answer(self, stamp: int, plant, msgs):
        s = plant.sensors()
        # the sample time exactly as the ROS controller node derives it from the stamp
        return self._command(stamp * 1e-9, s[0], s[1], s[2], s[3], s[4], s[5]), None
