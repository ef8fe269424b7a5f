"""Writes one step's messages of the lock-step loop to an MCAP recording.

The order within a step is the bridge's publishing order: joint states, clock, payload pose,
plant outputs, beads (every ``beads_every`` steps), then the command that answered the sample.
The final state at t_N is written without a command. Closing entries: ``status`` (ok |
diverged | error | interrupted), ``message``, ``steps_done`` and ``outcome`` (the criteria at
the end, JSON).
"""
from __future__ import annotations

import json
import time

from cosim.config import recording_metadata
from msgs_conv.topics import EFFORT_COMMAND, TOPIC_TYPES
from msgs_conv.writer import RecordingWriter


class Recorder:
    """One recording of one run (``source``: "tether simulate" or "tether run")."""

    def __init__(self, path, cfg, plant, source: str, record_every: int = 1, overwrite: bool = True,
                 extra_topics: dict | None = None):
        """``extra_topics``: topic -> type of channels besides the rig's (``tether run``:
        ``/rosout`` and ``/parameter_events``), registered after them (:meth:`event`)."""
        md = recording_metadata(cfg, plant, source)
        if record_every != 1:
            md["record_every"] = str(record_every)
        topics = dict(TOPIC_TYPES, **extra_topics) if extra_topics else None
        # staged: written to path.partial under an exclusive lock, moved to path when closed
        self.writer = RecordingWriter(str(path), md, topics=topics, staged=True, overwrite=overwrite)
        self._write = self.writer.write
        self.seconds = 0.0  # s of wall time spent in the writer

    def state(self, stamp: int, msgs) -> None:
        """The state topics of the sample stamped ``stamp`` [ns] (log time = stamp)."""
        t0 = time.perf_counter()
        write = self._write
        for topic, data in msgs:
            write(topic, data, stamp)
        self.seconds += time.perf_counter() - t0

    def command(self, stamp: int, data: bytes) -> None:
        """The encoded command that answered the sample stamped ``stamp``."""
        t0 = time.perf_counter()
        self._write(EFFORT_COMMAND, data, stamp)
        self.seconds += time.perf_counter() - t0

    def event(self, topic: str, data: bytes, stamp: int) -> None:
        """One message of an extra topic (``/rosout``, ``/parameter_events``) as received,
        logged at ``stamp`` [ns]: the simulation time of the sample in progress."""
        t0 = time.perf_counter()
        self._write(topic, data, stamp)
        self.seconds += time.perf_counter() - t0

    def outcome(self, res) -> None:
        """The closing entries of a finished (ok, diverged or failed) run."""
        self.writer.update_metadata({
            "status": res.status, "message": res.message, "steps_done": str(res.steps),
            "outcome": json.dumps({k: v for k, v in res.as_dict().items() if k != "recording"}, default=str),
        })

    def interrupted(self, steps: int, message: str = "") -> None:
        self.writer.update_metadata({"status": "interrupted",
                                     "message": message or f"interrupted at step {steps}",
                                     "steps_done": str(steps)})

    def close(self) -> None:
        self.writer.close()
