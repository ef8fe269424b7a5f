"""Watching a run: the live view's observer of :func:`cosim.loop.run_loop`, ``--pace``, and the
replay of a recording (``tether replay``).

:class:`LiveView` is the loop's optional ``observer``. At the top of every sample k (before the
sample's state is read for the recording or the controller) the loop calls the observer's
per-sample function; it

1. acts on the clients' requests (:class:`msgs_conv.live.LiveControls`): **pause** holds the
   loop at this sample (the held state is re-sent every 0.5 s, so a client that connects
   meanwhile sees it) until **resume**; a hand **release** goes to the transport
   (:meth:`cosim.transport.Transport.request_release`: in process the controller's release
   latch, over DDS the controller node's ``std_srvs/srv/Trigger``), so the answer to this
   sample carries ``release = True`` -- the ROS Trigger's "next answered sample";
2. paces the run (``pace`` X: sample t_k is not started before ``t_k / X`` s of wall time since
   the start, pauses excluded; None: as fast as it goes);
3. publishes the sample (:class:`msgs_conv.live.LiveServer`) when ``1 / rate`` s of wall time
   have passed since the last one published (20 Hz: every k-th sample, k = X / (20 h) when
   paced), and only if a client is subscribed. An unpaced run also keeps the publishing within
   :data:`CPU_BUDGET` (3 %) of the loop thread's CPU time: a tick comes only after the loop has
   spent 1 / 0.03 times the last publication's cost since it, so on a loaded machine the display
   rate drops instead of the loop slowing down.

It only reads the plant's outputs (``fmi2GetReal``) and never changes the plant or the
controller unless a client asks for a release, so a run's results are bit-identical with and
without the live view. After the loop, ``end`` publishes the final state t_N.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass

DEFAULT_RATE = 20.0  # Hz of wall time
#: unpaced runs: publishing may take at most this share of the loop thread's CPU time (on a loaded
#: machine the display rate drops below ``rate`` rather than slowing the loop)
CPU_BUDGET = 0.03
HOLD_RESEND = 0.5  # s, the held state is re-sent this often while paused


@dataclass
class LiveOptions:
    live: str | None = None  # HOST:PORT or None (no server)
    pace: float | None = None
    rate: float = DEFAULT_RATE
    start_paused: bool = False

    def check(self) -> LiveOptions:
        if self.pace is not None and not (self.pace > 0 and self.pace < float("inf")):
            raise ValueError(f"--pace must be a finite number > 0, not {self.pace!r}")
        if not (self.rate > 0 and self.rate <= 1000):
            raise ValueError(f"--live-rate must be in (0, 1000] Hz, not {self.rate!r}")
        if self.start_paused and self.live is None:
            raise ValueError("--start-paused needs --live")
        if self.live is not None:
            from msgs_conv.live import parse_address

            parse_address(self.live)
        return self

    @property
    def active(self) -> bool:
        return self.live is not None or self.pace is not None

    def argv(self) -> list[str]:
        """The same options as command-line arguments (for the bridge process)."""
        a = []
        if self.live is not None:
            a += ["--live", self.live]
        if self.pace is not None:
            a += ["--pace", repr(float(self.pace))]
        if self.rate != DEFAULT_RATE:
            a += ["--live-rate", repr(float(self.rate))]
        if self.start_paused:
            a.append("--start-paused")
        return a


def start_server(opts: LiveOptions, *, can_release: bool = True, prog: str = "tether", err=sys.stderr):
    """The :class:`msgs_conv.live.LiveServer` of ``opts`` (None without ``--live``); prints its
    address on ``err`` as ``PROG: live view on ws://HOST:PORT``. ValueError if it cannot bind."""
    if opts.live is None:
        return None
    from msgs_conv.live import LiveControls, LiveServer, parse_address

    host, port = parse_address(opts.live)
    server = LiveServer(host, port, controls=LiveControls(opts.start_paused, can_release=can_release))
    print(f"{prog}: live view on {server.url} (Foxglove: Open connection -> Foxglove WebSocket"
          + ("; held at t = 0 until the service resume" if opts.start_paused else "") + ")",
          file=err, flush=True)
    return server


class LiveView:
    """The loop's observer (module docstring): ``server`` (a LiveServer, or None to pace only),
    ``pace`` (X times real time, or None), ``rate`` [Hz of wall time]."""

    def __init__(self, server=None, pace: float | None = None, rate: float = DEFAULT_RATE):
        from msgs_conv.live import LiveControls

        self.server = server
        self.controls = server.controls if server is not None else LiveControls(can_release=False)
        self.pace = pace
        self.rate = float(rate)
        self.held = 0.0  # s of wall time spent paused
        self.skipped_budget = 0  # display ticks skipped to keep within CPU_BUDGET
        self._publish = None

    def bind(self, plant, transport, check=None):
        """The per-sample function ``f(k, stamp_ns) -> bool`` for one run on ``plant`` (True: the
        transport's state changed, the loop re-binds its answer)."""
        from fmu_tether.layout import N_SCALAR_OUT

        ctl, server = self.controls, self.server
        ns, n = N_SCALAR_OUT, int(plant.n)
        outputs = plant.outputs
        perf, sleep = time.perf_counter, time.sleep
        period = 1.0 / self.rate
        inv_pace = 1e-9 / self.pace if self.pace else 0.0
        t_start = perf()
        next_pub = t_start

        def publish(stamp: int) -> None:
            a = outputs()
            server.publish(stamp, a[:ns], a[ns:ns + n], a[ns + n:ns + 2 * n], a[ns + 2 * n:ns + 3 * n])

        self._publish = publish if server is not None else None
        watched = server.watched if server is not None else None

        def hold(stamp: int) -> bool:
            """The requests at this sample (pause: wait here; release: to the transport)."""
            nonlocal next_pub
            rebind = False
            with ctl.cond:
                ctl.pending = False
                if ctl.paused:
                    self.held += ctl.hold(stamp, (lambda: publish(stamp)) if server is not None else None, check,
                                          HOLD_RESEND)
                    next_pub = perf() + period
                want = ctl.release_wanted
                ctl.release_wanted = False
            if want:
                note = transport.request_release()
                with ctl.cond:
                    ctl.released_at = stamp * 1e-9
                    ctl.release_note = note
                    ctl.cond.notify_all()
                rebind = True
            return rebind

        cpu = time.thread_time
        budget = CPU_BUDGET if not inv_pace else 0.0
        cpu_ready = 0.0

        def on_sample(k: int, stamp: int) -> bool:
            nonlocal next_pub, cpu_ready
            rebind = hold(stamp) if ctl.pending else False
            if inv_pace:
                ahead = t_start + stamp * inv_pace + self.held - perf()
                if ahead > 0.002:
                    sleep(ahead)
            if server is not None:
                now = perf()
                if now >= next_pub:
                    next_pub = now + period
                    if budget:  # unpaced: publishing takes at most CPU_BUDGET of this thread's time
                        c0 = cpu()
                        if c0 >= cpu_ready and watched():
                            publish(stamp)
                            c1 = cpu()
                            cpu_ready = c1 + (c1 - c0) / budget
                        elif c0 < cpu_ready:
                            self.skipped_budget += 1
                    elif watched():
                        publish(stamp)
            return rebind

        return on_sample

    def end(self, stamp: int) -> None:
        """After the loop: publish the final state (t_N) and mark the run ended."""
        try:
            if self._publish is not None:
                self._publish(stamp)
        except Exception:  # noqa: BLE001 - a plant that failed has no final state to show
            pass
        finally:
            self.controls.ended()


def replay(path, server, pace: float = 1.0, rate: float = DEFAULT_RATE, *, t_start: float | None = None,
           progress=None) -> int:
    """Stream the recording ``path`` to ``server`` (a LiveServer) at ``pace`` times real time:
    one message per ``/tether/beads`` sample (with the ``/tether/plant/outputs`` of the same
    stamp), at most ``rate`` per second of wall time; the services pause/resume act between
    samples. Returns the number of samples published. RecordingError for a recording without
    beads or outputs."""
    import numpy as np

    from fmu_tether import layout as L
    from msgs_conv import topics as T
    from msgs_conv.reader import RecordingError, read_recording

    rec = read_recording(path, topics=[T.BEADS, T.PLANT_OUTPUTS])
    for topic in (T.BEADS, T.PLANT_OUTPUTS):
        if topic not in rec.topics:
            raise RecordingError(f"{path}: the recording has no {topic}: nothing to show")
    beads = rec.series(T.BEADS)
    outs = rec.series(T.PLANT_OUTPUTS)
    bt, ot = beads["t_ns"], outs["t_ns"]
    if len(bt) == 0:
        raise RecordingError(f"{path}: the recording has no bead samples")
    scal = np.full((len(ot), len(L.SCALAR_NAMES)), np.nan)
    for j, nm in enumerate(L.SCALAR_NAMES):
        if nm in outs:
            scal[:, j] = outs[nm]
    idx = np.searchsorted(ot, bt)
    ok = (idx < len(ot)) & (ot[np.minimum(idx, len(ot) - 1)] == bt)
    first = int(np.argmax(bt >= int(round(t_start * 1e9)))) if t_start else 0
    ctl = server.controls
    perf = time.perf_counter
    period = 1.0 / float(rate)
    t0, s0 = perf(), int(bt[first])
    held, next_pub, sent = 0.0, t0, 0
    last = len(bt) - 1
    for i in range(first, len(bt)):
        stamp = int(bt[i])
        if ctl.pending:
            with ctl.cond:
                ctl.pending = False
                if ctl.paused:
                    def resend(i=i, stamp=stamp):  # the held sample, again for clients that connect meanwhile
                        server.publish(stamp, scal[idx[i]], beads["r"][i], beads["u"][i], beads["w"][i])

                    held += ctl.hold(stamp, resend if ok[i] else None, None, HOLD_RESEND)
        while True:  # sleep in slices: Ctrl-C and pause stay responsive
            ahead = t0 + (stamp - s0) * 1e-9 / pace + held - perf()
            if ahead <= 0.002 or ctl.pending:
                break
            time.sleep(min(ahead, 0.1))
        now = perf()
        if (now >= next_pub or i == last) and ok[i]:
            next_pub = now + period
            server.publish(stamp, scal[idx[i]], beads["r"][i], beads["u"][i], beads["w"][i])
            sent += 1
        if progress is not None:
            progress(i + 1 - first, len(bt) - first)
    ctl.ended()
    return sent


__all__ = ["LiveOptions", "LiveView", "replay", "start_server"]


def __getattr__(name):
    if name in ("add_live_arguments", "live_options"):  # the command line's (the core has no argparse)
        raise ImportError(f"cosim.liveview.{name} moved to tether_cli.arguments.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
