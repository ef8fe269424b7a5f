"""The live view: a run streamed to Foxglove over its WebSocket protocol (``foxglove-sdk``).

:class:`LiveServer` serves, on ``ws://HOST:PORT`` (127.0.0.1 unless told otherwise), three
channels in Foxglove's own schemas, and three client services:

=========================== ============================ =====================================================
topic                       schema (encoding)            content, one message per displayed sample
=========================== ============================ =====================================================
``/tether/live/tf``         ``foxglove.FrameTransforms`` the frame tree of the recordings' ``/tf`` and
                            (protobuf)                   ``/tf_static`` (:mod:`msgs_conv.viz`): ``earth_inertial``
                                                         -> ``station_orbital`` -> ``capsule_body``, and
                                                         ``station_orbital`` -> ``station_body`` (identity)
``/tether/live/scene``      ``foxglove.SceneUpdate``     entity ``tether`` in ``station_orbital``: a line strip of
                            (protobuf)                   n + 2 points (station attachment = origin, the n beads
                                                         at (u, -w, r), the capsule at (u_P, -w_P, r_P)) and the
                                                         beads as spheres; ``station`` (a cube at the origin);
                                                         ``capsule`` (a cylinder in ``capsule_body``). Sizes scale
                                                         with ``s = max(d_SP, 1 m) / 100`` as the markers do
``/tether/live/outputs``    ``tether.PlantOutputs``      ``t`` [s], every scalar output by name (``T_S``, ``W_T``,
                            (json, JSON schema)          ``L_dep``, ...; the Plot panel reads
                                                         ``/tether/live/outputs.T_S``) and the bead arrays ``r``,
                                                         ``u``, ``w`` [m]; a non-finite value is ``null``
=========================== ============================ =====================================================

Every message is stamped (log time and the entities' and transforms' timestamps) with the
sample time ``t_k`` [ns], and the server broadcasts it as its time (capability ``time``), so
the Foxglove app's clock is the simulation clock.

Services (capability ``services``, request and response JSON, named like ``std_srvs/srv/Trigger``:
the response is ``{"success": bool, "message": str}``): ``release`` (the hand release; only
where the run has a controller), ``pause`` and ``resume``. The handlers run on the server's
threads and only hand the request to :class:`LiveControls`; the run acts on it at its next
sample (:mod:`cosim.liveview`).

The server speaks the SDK's subprotocol ``foxglove.sdk.v1`` (the successor of
``foxglove.websocket.v1``, same messages; foxglove-sdk 0.30 refuses a handshake that offers
only the old name).
"""
from __future__ import annotations

import json
import math
import threading
import time

import numpy as np

from fmu_tether import layout as L

from . import topics as T
from .viz import orbital_frame, payload_quaternion

TOPIC_TF = "/tether/live/tf"
TOPIC_SCENE = "/tether/live/scene"
TOPIC_OUTPUTS = "/tether/live/outputs"
OUTPUTS_SCHEMA_NAME = "tether.PlantOutputs"
SERVICES = ("release", "pause", "resume")
SERVICE_TYPE = "std_srvs/srv/Trigger"
DEFAULT_HOST, DEFAULT_PORT = "127.0.0.1", 8765
#: s a service call waits for the run to act (pause: to hold; release: to send it) before answering
ANSWER_WAIT = 2.0

TETHER_COLOR = (1.0, 0.85, 0.2, 1.0)
BEAD_COLOR = (1.0, 0.6, 0.1, 1.0)
STATION_COLOR = (0.7, 0.7, 0.75, 1.0)
CAPSULE_COLOR = (0.9, 0.9, 0.95, 1.0)


def parse_address(text: str | None) -> tuple[str, int]:
    """``HOST:PORT``, ``:PORT``, ``PORT`` or ``HOST`` -> (host, port); ValueError if invalid.
    Port 0 asks the system for a free port (the server reports the one it got)."""
    if text is None or text == "":
        return DEFAULT_HOST, DEFAULT_PORT
    s = str(text).strip()
    host, port = DEFAULT_HOST, DEFAULT_PORT
    if s.startswith("["):  # [::1]:8765
        end = s.find("]")
        if end < 0:
            raise ValueError(f"--live {text!r}: a bracketed IPv6 address needs its ']'")
        host, rest = s[1:end], s[end + 1:]
        if rest:
            if not rest.startswith(":"):
                raise ValueError(f"--live {text!r}: expected HOST:PORT")
            port = rest[1:]
    elif s.count(":") == 1:
        h, port = s.split(":")
        host = h or DEFAULT_HOST
    elif s.isdigit():
        port = s
    elif ":" in s:
        raise ValueError(f"--live {text!r}: write an IPv6 address as [ADDR]:PORT")
    else:
        host = s
    try:
        p = int(port)
    except (TypeError, ValueError):
        raise ValueError(f"--live {text!r}: the port must be a number in 0..65535") from None
    if not 0 <= p <= 65535:
        raise ValueError(f"--live {text!r}: the port must be a number in 0..65535")
    if not host:
        raise ValueError(f"--live {text!r}: empty host")
    return host, p


# ------------------------------------------------------------------ pure conversions
def outputs_schema(names=L.SCALAR_NAMES) -> dict:
    """JSON schema of ``/tether/live/outputs`` (fields by output name, units in descriptions)."""
    units = {s[0]: (s[1], s[2]) for s in L.SCALAR_OUTPUTS}
    props = {"t": {"type": "number", "description": "sample time t_k [s]"}}
    for nm in names:
        unit, desc = units.get(nm, ("", ""))
        props[nm] = {"type": ["number", "null"], "description": f"{desc} [{unit}]" if unit else desc}
    for nm, what in (("r", "depth"), ("u", "along-track"), ("w", "out-of-plane")):
        props[nm] = {"type": "array", "items": {"type": ["number", "null"]},
                     "description": f"bead {what} coordinates in the station's orbital frame [m]"}
    return {"title": OUTPUTS_SCHEMA_NAME, "type": "object", "properties": props}


def _clean(values) -> list:
    """Floats for JSON: a non-finite value becomes None (JSON has no NaN)."""
    a = np.asarray(values, dtype=float)
    out = a.tolist()
    if not np.isfinite(a).all():
        out = [v if math.isfinite(v) else None for v in out]
    return out


def outputs_record(stamp_ns: int, scalars, r, u, w, names=L.SCALAR_NAMES) -> dict:
    """The ``/tether/live/outputs`` message of one sample as a dict."""
    d = {"t": stamp_ns * 1e-9}
    d.update(zip(names, _clean(scalars)))
    d["r"], d["u"], d["w"] = _clean(r), _clean(u), _clean(w)
    return d


class SampleView:
    """The geometry of one sample from the outputs (scalars by the layout's index ``O``, bead
    arrays r, u, w [m]): the tether points (n + 2, 3) in ``station_orbital``, the capsule's
    position and attitude, the orbital frame's pose in ``earth_inertial``, the size unit s [m]."""

    __slots__ = ("capsule", "orbital", "points", "q_capsule", "q_orbital", "scale")

    def __init__(self, stamp_ns: int, scalars, r, u, w, index=L.O):
        O = index
        g = scalars.__getitem__
        rP, uP, wP = float(g(O["r_P"])), float(g(O["u_P"])), float(g(O["w_P"]))
        R_S = None
        if all(k in O for k in ("x_S", "y_S", "z_S")):
            R_S = [float(g(O[k])) for k in ("x_S", "y_S", "z_S")]
            if not all(math.isfinite(c) for c in R_S) or not any(R_S):
                R_S = None
        self.orbital, self.q_orbital = orbital_frame(stamp_ns * 1e-9, float(g(O["Omega_orb"])), R_S)
        self.capsule = (uP, -wP, rP)
        self.q_capsule = payload_quaternion(float(g(O["beta_P"])), float(g(O["gamma_P"])))
        n = len(r)
        pts = np.empty((n + 2, 3))
        pts[0] = 0.0
        pts[1:-1, 0] = u
        pts[1:-1, 1] = -np.asarray(w, dtype=float)
        pts[1:-1, 2] = r
        pts[-1] = self.capsule
        self.points = pts
        d = float(g(O["d_SP"]))
        self.scale = max(abs(d), 1.0) / 100.0 if math.isfinite(d) else 1.0


def frame_transforms(stamp_ns: int, v: SampleView):
    """``foxglove.FrameTransforms`` of the sample: the recordings' frame tree."""
    from foxglove.messages import FrameTransform, FrameTransforms, Quaternion, Timestamp, Vector3

    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    ts = Timestamp(sec=sec, nsec=nsec)

    def tf(parent, child, p, q):
        return FrameTransform(timestamp=ts, parent_frame_id=parent, child_frame_id=child,
                              translation=Vector3(x=p[0], y=p[1], z=p[2]),
                              rotation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))

    return FrameTransforms(transforms=[
        tf(T.FRAME_INERTIAL, T.FRAME_ORBITAL, v.orbital, v.q_orbital),
        tf(T.FRAME_ORBITAL, T.FRAME_CAPSULE, v.capsule, v.q_capsule),
        tf(T.FRAME_ORBITAL, T.FRAME_STATION, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))])


def scene_update(stamp_ns: int, v: SampleView):
    """``foxglove.SceneUpdate`` of the sample: entities ``tether``, ``station``, ``capsule``."""
    from foxglove.messages import (
        Color,
        CubePrimitive,
        CylinderPrimitive,
        LinePrimitive,
        LinePrimitiveLineType,
        Point3,
        Pose,
        Quaternion,
        SceneEntity,
        SceneUpdate,
        SpherePrimitive,
        Timestamp,
        Vector3,
    )

    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    ts = Timestamp(sec=sec, nsec=nsec)
    s = v.scale
    ident = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
    pts = v.points.tolist()
    def col(c):
        return Color(r=c[0], g=c[1], b=c[2], a=c[3])
    bead_size = Vector3(x=0.4 * s, y=0.4 * s, z=0.4 * s)
    bead_col = col(BEAD_COLOR)
    tether = SceneEntity(
        timestamp=ts, frame_id=T.FRAME_ORBITAL, id="tether", frame_locked=True,
        lines=[LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=0.15 * s,
                             points=[Point3(x=p[0], y=p[1], z=p[2]) for p in pts],
                             color=col(TETHER_COLOR))],
        spheres=[SpherePrimitive(pose=Pose(position=Vector3(x=p[0], y=p[1], z=p[2]), orientation=ident),
                                 size=bead_size, color=bead_col) for p in pts[1:-1]])
    station = SceneEntity(
        timestamp=ts, frame_id=T.FRAME_STATION, id="station", frame_locked=True,
        cubes=[CubePrimitive(pose=Pose(position=Vector3(), orientation=ident),
                             size=Vector3(x=2 * s, y=2 * s, z=2 * s), color=col(STATION_COLOR))])
    capsule = SceneEntity(
        timestamp=ts, frame_id=T.FRAME_CAPSULE, id="capsule", frame_locked=True,
        cylinders=[CylinderPrimitive(pose=Pose(position=Vector3(), orientation=ident),
                                     size=Vector3(x=s, y=s, z=1.5 * s), bottom_scale=1.0, top_scale=1.0,
                                     color=col(CAPSULE_COLOR))])
    return SceneUpdate(entities=[tether, station, capsule])


# ------------------------------------------------------------------ controls
class LiveControls:
    """What the clients asked for, handed from the server's threads to the run's loop.

    The handlers set flags under a lock; the loop polls :attr:`pending` (a plain attribute,
    one read per sample) and, when set, calls :meth:`take` at the top of its next sample.
    """

    def __init__(self, start_paused: bool = False, can_release: bool = True):
        self.cond = threading.Condition()
        self.paused = bool(start_paused)
        self.release_wanted = False
        self.can_release = bool(can_release)
        self.released_at: float | None = None  # s, sample time the hand release went out with
        self.release_note: str | None = None  # the transport's note (e.g. released before by the rule)
        self.released_by_rule: float | None = None
        self.held_at: float | None = None  # s, sample time the run is held at (paused), else None
        self.running = True  # False once the run has ended: calls answer at once
        self.pending = self.paused

    # ---- called by the server's handlers
    def _answer(self, ok: bool, message: str) -> bytes:
        return json.dumps({"success": bool(ok), "message": message}).encode("utf-8")

    def pause(self) -> bytes:
        with self.cond:
            if not self.running:
                return self._answer(False, "the run has ended")
            self.paused = True
            self.pending = True
            self.cond.notify_all()
            self.cond.wait_for(lambda: self.held_at is not None or not self.running, ANSWER_WAIT)
            if self.held_at is not None:
                return self._answer(True, f"paused at the sample t = {self.held_at:.9g} s")
            return self._answer(True, "pause requested: the run holds at its next sample")

    def resume(self) -> bytes:
        with self.cond:
            if not self.running:
                return self._answer(False, "the run has ended")
            was = self.held_at
            carries = self.release_wanted
            self.paused = False
            self.cond.notify_all()
            if was is not None:  # answer once the loop has left the held sample (and sent its release)
                self.cond.wait_for(lambda: (self.held_at is None and (not carries or self.released_at is not None))
                                   or not self.running, ANSWER_WAIT)
            return self._answer(True, "resumed" + (f" at the sample t = {was:.9g} s" if was is not None else ""))

    def release(self) -> bytes:
        with self.cond:
            if not self.can_release:
                return self._answer(False, "this stream has no controller to release")
            if self.released_at is not None:
                return self._answer(True, f"already released (sample t = {self.released_at:.9g} s)")
            if not self.running:
                return self._answer(False, "the run has ended")
            self.release_wanted = True
            self.pending = True
            self.cond.notify_all()
            if self.held_at is not None:
                return self._answer(True, f"release requested: the held sample t = {self.held_at:.9g} s "
                                          "carries it when the run resumes")
            self.cond.wait_for(lambda: self.released_at is not None or not self.running, ANSWER_WAIT)
            if self.released_at is not None:
                if self.release_note:
                    return self._answer(True, self.release_note)
                return self._answer(True, f"released with the sample t = {self.released_at:.9g} s")
            return self._answer(True, "release requested: the next answered sample carries it")

    # ---- called by the loop
    def hold(self, stamp_ns: int, resend=None, check=None, every: float = 0.5) -> float:
        """Hold the run at the sample ``stamp_ns`` while :attr:`paused`; called by the loop with
        :attr:`cond` held. ``resend()``: publishes the held sample again (for clients that
        connect meanwhile) every ``every`` s of wall time; ``check()``: called between waits
        without the lock (a signal ends a paused run too). Marks :attr:`held_at` and notifies the
        handlers (``pause`` answers once the run is held, ``resume`` once it has left). Returns
        the wall time held [s]."""
        t_hold = time.perf_counter()
        self.held_at = stamp_ns * 1e-9
        self.cond.notify_all()
        last = -math.inf
        while self.paused:
            now = time.perf_counter()
            if resend is not None and now - last >= every:
                last = now
                resend()
            self.cond.wait(0.1)
            if check is not None:
                self.cond.release()
                try:
                    check()
                finally:
                    self.cond.acquire()
        self.held_at = None
        self.cond.notify_all()  # a resume waits for this
        return time.perf_counter() - t_hold

    def ended(self) -> None:
        with self.cond:
            self.running = False
            self.held_at = None
            self.cond.notify_all()


# ------------------------------------------------------------------ the server
class LiveServer:
    """A Foxglove WebSocket server with the live channels and services (module docstring).

    ``host``, ``port`` (0: a free port; :attr:`port` is the one bound); ``controls``: the
    :class:`LiveControls` the services act on; ``name``: shown by the app. Raises ValueError
    when the address cannot be bound.
    """

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, *,
                 controls: LiveControls | None = None, name: str = "tether-sim"):
        import foxglove
        from foxglove import Capability, Schema, Service, ServiceSchema
        from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel

        self.controls = controls if controls is not None else LiveControls()
        self.ctx = foxglove.Context()
        c = self.controls
        handlers = {"release": c.release, "pause": c.pause, "resume": c.resume}
        names = [s for s in SERVICES if s != "release" or c.can_release]
        services = [Service(nm, schema=ServiceSchema(SERVICE_TYPE),
                            handler=(lambda req, f=handlers[nm]: f())) for nm in names]
        try:
            self.server = foxglove.start_server(
                name=name, host=host, port=int(port), context=self.ctx,
                capabilities=[Capability.Services, Capability.Time], supported_encodings=["json"],
                services=services)
        except Exception as e:  # the SDK raises its own error types (address in use, bad host)
            raise ValueError(f"cannot serve the live view on {host}:{port}: {e}") from None
        self.host = host
        self.port = int(self.server.port)
        self.ch_tf = FrameTransformsChannel(TOPIC_TF, context=self.ctx)
        self.ch_scene = SceneUpdateChannel(TOPIC_SCENE, context=self.ctx)
        schema = json.dumps(outputs_schema()).encode("utf-8")
        self.ch_out = foxglove.Channel(TOPIC_OUTPUTS, context=self.ctx, message_encoding="json",
                                       schema=Schema(name=OUTPUTS_SCHEMA_NAME, encoding="jsonschema", data=schema))
        self.published = 0

    @property
    def url(self) -> str:
        h = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{h}:{self.port}"

    def watched(self) -> bool:
        """True if a client subscribes to any of the channels."""
        return self.ch_scene.has_sinks() or self.ch_tf.has_sinks() or self.ch_out.has_sinks()

    def publish(self, stamp_ns: int, scalars, r, u, w) -> None:
        """One sample on every subscribed channel (the messages are built only for those)."""
        stamp_ns = int(stamp_ns)
        self.server.broadcast_time(stamp_ns)
        tf, sc, out = self.ch_tf.has_sinks(), self.ch_scene.has_sinks(), self.ch_out.has_sinks()
        if tf or sc:
            v = SampleView(stamp_ns, scalars, r, u, w)
            if tf:
                self.ch_tf.log(frame_transforms(stamp_ns, v), log_time=stamp_ns)
            if sc:
                self.ch_scene.log(scene_update(stamp_ns, v), log_time=stamp_ns)
        if out:
            self.ch_out.log(json.dumps(outputs_record(stamp_ns, scalars, r, u, w)).encode("utf-8"),
                            log_time=stamp_ns)
        self.published += 1

    def status(self, message: str) -> None:
        """A status line shown by the app (info level)."""
        from foxglove import StatusLevel

        self.server.publish_status(message, StatusLevel.Info)

    def close(self, linger: float = 0.3) -> None:
        """Stop serving; with a client subscribed, first ``linger`` s for the last messages to go
        out (the SDK sends from its own queue and has no flush)."""
        self.controls.ended()
        try:
            if linger > 0 and self.watched():
                import time

                time.sleep(linger)
        except Exception:  # noqa: BLE001 - a server that already stopped
            pass
        try:
            self.server.stop()
        finally:
            for ch in (self.ch_tf, self.ch_scene, self.ch_out):
                try:
                    ch.close()
                except Exception:  # noqa: BLE001 - closing a channel of a stopped server
                    pass


__all__ = [
    "SERVICES",
    "TOPIC_OUTPUTS",
    "TOPIC_SCENE",
    "TOPIC_TF",
    "LiveControls",
    "LiveServer",
    "SampleView",
    "frame_transforms",
    "outputs_record",
    "outputs_schema",
    "parse_address",
    "scene_update",
]
