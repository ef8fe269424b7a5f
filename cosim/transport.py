"""How the lock-step loop reaches the controller.

A transport answers one sample: :meth:`Transport.answer` gets the sample's stamp [ns], the
plant (at t_k) and the sample's encoded state messages (or None when the loop encodes none),
and returns the controller's :class:`ros_nodes.control.Command`; :meth:`Transport.message`
gives the command message the recording holds (the bytes received over DDS, or the encoded
command). Two implementations:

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

    def answer(self, stamp: int, plant, msgs) -> Command:
        raise NotImplementedError

    def bind(self, plant):
        """``answer`` for one plant as a function ``f(stamp, msgs) -> Command`` (what the loop
        calls; a transport may return a faster closure)."""
        answer = self.answer
        return lambda stamp, msgs: answer(stamp, plant, msgs)

    def message(self, stamp: int, cmd: Command) -> bytes:
        """The command message of the last answer, for the recording (transports that received
        bytes return those)."""
        return encode_command(stamp, cmd.F_act, cmd.v_reel, cmd.release)


class InProcess(Transport):
    """The controller in this process: ``WinchController(**params)``."""

    needs_messages = False

    def __init__(self, params: dict):
        self.controller = WinchController(**params)
        self._update = self.controller.update

    def answer(self, stamp: int, plant, msgs) -> Command:
        if self.controller.release.active:
            return self.bind(plant)(stamp, msgs)
        s = plant.sensors()
        # the sample time exactly as the ROS controller node derives it from the stamp; the
        # answer is WinchController.command's (force only), built without its two extra calls
        # on this hot path
        return _new_tuple(Command, (self._update(stamp * 1e-9, s[0], s[1], s[2], s[3], s[4], s[5]), 0.0, False))

    def bind(self, plant):
        sensors, update, new, cls = plant.sensors, self._update, _new_tuple, Command
        decider = self.controller.release
        if decider.active:  # a release rule: the chord angle and the pay-out rate as the node gets them
            mission, decide = plant.mission_sensors, decider.decide

            def answer_release(stamp: int, msgs) -> Command:
                s = sensors()
                t = stamp * 1e-9
                F = update(t, s[0], s[1], s[2], s[3], s[4], s[5])
                th, dL = mission()
                return new(cls, (F, 0.0, decide(t, th, dL)))

            return answer_release

        def answer(stamp: int, msgs) -> Command:  # answer(), with every lookup done once
            s = sensors()
            return new(cls, (update(stamp * 1e-9, s[0], s[1], s[2], s[3], s[4], s[5]), 0.0, False))

        return answer


_new_tuple = tuple.__new__
