"""How the lock-step loop reaches the controller.

A transport answers one sample: :meth:`Transport.answer` gets the sample's stamp [ns], the
plant (at t_k) and the sample's encoded state messages (or None when the loop encodes none),
and returns the controller's :class:`control.laws.Command`; :meth:`Transport.message`
gives the command message the recording holds (the bytes received over DDS, or the encoded
command). Two implementations:

* :class:`InProcess` (here): :class:`control.laws.WinchController` in this process, fed
  with the plant's sensors and ``t = stamp * 1e-9`` -- exactly what the ROS controller node
  computes from the header stamp, so an offline run and a live run agree bit for bit;
* ``ros_nodes.bridge.DdsTransport``: publishes the messages over DDS and waits for the
  controller node's answer.

A transport raises :class:`TransportError` when the run cannot go on (the loop ends it as an
error) and ``ValueError`` when the controller refuses a sample (non-finite sensors: the loop
ends it as diverged).
"""
from __future__ import annotations

from control.laws import Command, WinchController
from msgs_conv.cdr import encode_command, encode_command_status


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

    def request_release(self) -> str | None:
        """Hand release, as the controller's ``std_srvs/srv/Trigger``: the next answered sample
        carries ``release = True``. Returns None, or a note when it changes nothing (already
        released). Called between samples; the loop binds the answer anew afterwards."""
        raise TransportError(f"{type(self).__name__} cannot release by hand")

    def message(self, stamp: int, cmd: Command) -> bytes:
        """The command message of the last answer, for the recording (transports that received
        bytes return those)."""
        return encode_command(stamp, cmd[0], cmd[1], cmd[2])


class InProcess(Transport):
    """The controller in this process: ``WinchController(**params)``."""

    needs_messages = False

    def __init__(self, params: dict):
        self.controller = WinchController(**params)
        self._update = self.controller.update

    def message(self, stamp: int, cmd: Command) -> bytes:
        """The encoded command; with stages or the cut set, also the law's status (joints
        ``cut_tether``, ``deploy_stage``) -- what the ROS controller node publishes."""
        c = self.controller
        if c.extended:
            return encode_command_status(stamp, cmd[0], cmd[1], cmd[2], cmd[3], *c.status())
        return encode_command(stamp, cmd[0], cmd[1], cmd[2])

    def answer(self, stamp: int, plant, msgs) -> Command:
        s = plant.mission_sensors()
        # the sample time exactly as the ROS controller node derives it from the stamp; the
        # answer is WinchController.command's, built without its extra calls on this hot path
        c = self.controller
        t = stamp * 1e-9
        F = self._update(t, s[0], s[1], s[2], s[3], s[4], s[5], s[7], s[8])
        rel = c.release.decide(t, s[9], s[8], c.armed)
        if rel:  # the spool holds from the release on (as WinchController.command)
            c.v_reel = 0.0
        return _new_tuple(Command, (F, c.v_reel, rel, c.decide_cut(t)))

    def request_release(self) -> str | None:
        rel = self.controller.release
        if rel.released:
            return f"already released (sample t = {rel.t_decided:.9g} s)"
        rel.request()  # rel.active is now True: bind() gives the answer that decides the release
        return None

    def bind(self, plant):
        c, update, new, cls = self.controller, self._update, _new_tuple, Command
        if c.p["law"] != "deployment" and not c.release.active:
            # the paper's laws without a release rule: no spool or chord sensors, no pay-out
            sensors = plant.sensors

            def answer(stamp: int, msgs) -> Command:  # answer(), with every lookup done once
                s = sensors()
                return new(cls, (update(stamp * 1e-9, s[0], s[1], s[2], s[3], s[4], s[5]), 0.0, False, False))

            return answer
        # law deployment and/or a release rule: the spool sensors and the chord angle as the
        # node gets them from the joint states (joints spool, chord_pitch)
        msensors, decide, cut = plant.mission_sensors, c.release.decide, c.decide_cut

        def answer_mission(stamp: int, msgs) -> Command:
            s = msensors()
            t = stamp * 1e-9
            F = update(t, s[0], s[1], s[2], s[3], s[4], s[5], s[7], s[8])
            rel = decide(t, s[9], s[8], c.armed)
            if rel:  # the spool holds from the release on (as WinchController.command)
                c.v_reel = 0.0
            return new(cls, (F, c.v_reel, rel, cut(t)))

        return answer_mission


_new_tuple = tuple.__new__
