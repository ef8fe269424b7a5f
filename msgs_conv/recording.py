"""MCAP recordings in rosbag2 form, written with the plain ``mcap`` writer.

What a file holds (as ``ros2 bag record -s mcap`` of Jazzy writes it, so ``ros2 bag info``,
``ros2 bag play``, Foxglove and ``rosbags`` open it):

* header profile ``ros2``, library ``tether-sim <version>; mcap-python <version>``;
* one schema per message type: name ``pkg/msg/Name``, encoding ``ros2msg``, the complete
  definition with every dependency (:func:`msgs_conv.schemas.message_definition`);
* one channel per topic: message encoding ``cdr``, metadata ``offered_qos_profiles`` (all keys)
  and ``topic_type_hash``;
* messages with ``log_time = publish_time =`` simulation time [ns] and a per-channel sequence
  number, in zstd-compressed chunks (``chunk_size`` bytes uncompressed, default 512 KiB) with
  message indexes, chunk indexes, statistics and summary offsets;
* a metadata record ``tether_sim`` (everything needed to re-run the case: given by the caller),
  written right after the header so that even a truncated file has it; entries added with
  :meth:`RecordingWriter.update_metadata` go into a second ``tether_sim`` record at close
  (readers merge the records in file order);
* a metadata record ``rosbag2`` with ``serialized_metadata`` (bag metadata version 9, which tells
  rosbag2 how to parse the QoS strings), once at the start and once, complete, at close.

Crash safety: the writer opens the final path directly (no temporary file) and hands every
finished chunk to the operating system at once (no user-space buffering), so a writer process
that is killed (SIGKILL, power cut aside) leaves a file that ends after its last complete chunk
plus perhaps a partial one. Such a file has no summary and no end magic: seeking readers
(``rosbags``, ``ros2 bag``) refuse it, but mcap's non-seeking stream reader -- and
:func:`analysis.recording.read_recording`, which uses it -- recover every message up to the last
complete chunk (at most ``chunk_size`` bytes of messages are lost). :meth:`RecordingWriter.close`
(also on exceptions in a ``with`` block) always writes the summary via ``finish()``.
"""
from __future__ import annotations

import json
import os
from importlib.metadata import PackageNotFoundError, version

from mcap.writer import CompressionType, IndexType, Writer

from .schemas import channel_metadata, message_definition
from .topics import TOPIC_TYPES

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
METADATA_NAME = "tether_sim"
ROSBAG2_METADATA_NAME = "rosbag2"
ROSBAG2_METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
DEFAULT_CHUNK_SIZE = 512 * 1024


def _version(dist: str) -> str:
    try:
        return version(dist)
    except PackageNotFoundError:
        return "unknown"


LIBRARY = f"tether-sim {_version('tether-sim')}; mcap-python {_version('mcap')}"


class RecordingWriteError(RuntimeError):
    """Writing a recording failed (bad topic, closed writer, file system error)."""


class _UnbufferedSink:
    """File sink without user-space buffering: every record batch reaches the OS immediately.

    (The mcap writer batches records itself: messages are written once per chunk.)
    """

    def __init__(self, path):
        self._fd = os.open(os.fspath(path), os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._pos = 0

    def write(self, data) -> int:
        mv = memoryview(data)
        n = len(mv)
        while mv:
            k = os.write(self._fd, mv)
            mv = mv[k:]
        self._pos += n
        return n

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def _as_str_dict(d) -> dict[str, str]:
    out = {}
    for k, v in dict(d or {}).items():
        out[str(k)] = v if isinstance(v, str) else json.dumps(v, sort_keys=True)
    return out


def _yaml_str(s: str) -> str:
    return json.dumps(s)  # a JSON string is a valid YAML double-quoted scalar


def _indent(text: str, n: int) -> str:
    pad = " " * n
    return "\n".join(pad + line for line in text.splitlines())


class RecordingWriter:
    """Write an MCAP recording in rosbag2 form (see the module docstring).

    ``metadata``: str -> str entries of the ``tether_sim`` metadata record (other values are
    stored as JSON text). ``topics``: the topics to register, a list of our topic names or a
    dict topic -> ``pkg/msg/Name`` (default: every topic of :mod:`msgs_conv.topics`).

    Use as a context manager, or call :meth:`close` in a ``finally``.
    """

    def __init__(self, path, metadata: dict[str, str] | None = None, topics=None, *,
                 chunk_size: int = DEFAULT_CHUNK_SIZE, compression: str = "zstd"):
        if topics is None:
            topics = dict(TOPIC_TYPES)
        elif not isinstance(topics, dict):
            unknown = [t for t in topics if t not in TOPIC_TYPES]
            if unknown:
                raise RecordingWriteError(
                    f"unknown topics {unknown}: give a dict topic -> type for topics not in "
                    "msgs_conv.topics")
            topics = {t: TOPIC_TYPES[t] for t in topics}
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE, "": CompressionType.NONE}.get(compression)
        if comp is None:
            raise RecordingWriteError(f"unknown compression {compression!r} (zstd, lz4, none)")
        self.path = os.fspath(path)
        self.topics = dict(topics)
        self.metadata = _as_str_dict(metadata)
        self._extra_metadata: dict[str, str] = {}
        self._compression = "" if comp is CompressionType.NONE else compression
        try:
            self._sink = _UnbufferedSink(self.path)
        except OSError as exc:
            raise RecordingWriteError(f"cannot create recording {self.path}: {exc.strerror}") from None
        self._writer = Writer(self._sink, chunk_size=int(chunk_size), compression=comp,
                              index_types=IndexType.ALL, repeat_channels=True,
                              repeat_schemas=True, use_chunking=True, use_statistics=True,
                              use_summary_offsets=True)
        self._closed = False
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self.counts: dict[str, int] = {t: 0 for t in self.topics}
        self._t_min: int | None = None
        self._t_max = 0
        try:
            self._writer.start(profile=PROFILE, library=LIBRARY)
            self._writer.add_metadata(METADATA_NAME, self.metadata)
            self._writer.add_metadata(ROSBAG2_METADATA_NAME,
                                      {"serialized_metadata": self._bag_metadata(final=False)})
            schema_ids: dict[str, int] = {}
            for topic, type_name in self.topics.items():
                if type_name not in schema_ids:
                    schema_ids[type_name] = self._writer.register_schema(
                        type_name, SCHEMA_ENCODING,
                        message_definition(type_name).encode("utf-8"))
                cid = self._writer.register_channel(
                    topic, MESSAGE_ENCODING, schema_ids[type_name],
                    channel_metadata(topic, type_name))
                self._channels[topic] = cid
                self._seq[cid] = 0
        except BaseException:
            self._sink.close()
            raise
        self._add = self._writer.add_message

    # ---------------------------------------------------------------- writing
    def write(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """Append one serialized message; log_time = publish_time = log_time_ns (sim time)."""
        try:
            cid = self._channels[topic]
        except KeyError:
            if self._closed:
                raise RecordingWriteError(f"recording {self.path} is closed") from None
            raise RecordingWriteError(
                f"topic {topic!r} is not registered in {self.path} "
                f"(registered: {sorted(self._channels)})") from None
        seq = self._seq[cid] + 1
        self._seq[cid] = seq
        self._add(cid, log_time_ns, data, log_time_ns, seq)
        self.counts[topic] += 1
        if self._t_min is None or log_time_ns < self._t_min:
            self._t_min = log_time_ns
        if log_time_ns > self._t_max:
            self._t_max = log_time_ns

    def update_metadata(self, entries: dict) -> None:
        """Entries for a second ``tether_sim`` record written at close (e.g. the run's outcome)."""
        self._extra_metadata.update(_as_str_dict(entries))

    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Write the final metadata, finish the file (summary, indexes, end magic). Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._channels = {}
        try:
            if self._extra_metadata:
                self._writer.add_metadata(METADATA_NAME, self._extra_metadata)
            self._writer.add_metadata(ROSBAG2_METADATA_NAME,
                                      {"serialized_metadata": self._bag_metadata(final=True)})
        finally:
            try:
                self._writer.finish()
            finally:
                self._sink.close()

    def __enter__(self) -> "RecordingWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------- internals
    def _bag_metadata(self, final: bool) -> str:
        """rosbag2 BagMetadata (version 9) as YAML, the content of the ``rosbag2`` record."""
        fname = os.path.basename(self.path)
        start = (self._t_min or 0) if final else 0
        duration = (self._t_max - start) if final and self._t_min is not None else 0
        total = sum(self.counts.values()) if final else 0
        lines = [
            f"version: {ROSBAG2_METADATA_VERSION}",
            "storage_identifier: mcap",
            "duration:",
            f"  nanoseconds: {duration}",
            "starting_time:",
            f"  nanoseconds_since_epoch: {start}",
            f"message_count: {total}",
        ]
        if final and self.topics:
            lines.append("topics_with_message_count:")
            for topic, type_name in self.topics.items():
                meta = channel_metadata(topic, type_name)
                lines += [
                    "  - topic_metadata:",
                    f"      name: {_yaml_str(topic)}",
                    f"      type: {type_name}",
                    f"      serialization_format: {MESSAGE_ENCODING}",
                    "      offered_qos_profiles:",
                    _indent(meta["offered_qos_profiles"], 8),
                    f"      type_description_hash: {meta['topic_type_hash']}",
                    f"    message_count: {self.counts[topic]}",
                ]
        else:
            lines.append("topics_with_message_count: []")
        lines += [
            'compression_format: ""',  # rosbag2 file/message compression: none (chunks are zstd)
            'compression_mode: ""',
            "relative_file_paths:",
            f"  - {_yaml_str(fname)}",
            "files:",
            f"  - path: {_yaml_str(fname)}",
            "    starting_time:",
            f"      nanoseconds_since_epoch: {start}",
            "    duration:",
            f"      nanoseconds: {duration}",
            f"    message_count: {total}",
            "custom_data: ~",
            f"ros_distro: {ROS_DISTRO}",
        ]
        return "\n".join(lines) + "\n"


__all__ = ["RecordingWriter", "RecordingWriteError", "LIBRARY", "METADATA_NAME",
           "DEFAULT_CHUNK_SIZE"]
