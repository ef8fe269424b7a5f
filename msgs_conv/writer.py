"""MCAP recordings in rosbag2 form.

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
:func:`msgs_conv.reader.read_recording`, which uses it -- recover every message up to the last
complete chunk (at most ``chunk_size`` bytes of messages are lost). :meth:`RecordingWriter.close`
(also on exceptions in a ``with`` block) always writes the summary.

How it is written: the per-message path is ours -- :meth:`RecordingWriter.write` packs the
Message record (opcode 0x05: channel id u16, sequence u32, log time u64, publish time u64,
data) with one ``struct`` call into a ``bytearray`` chunk buffer and appends (log time, offset)
to the channel's index list; a full chunk is compressed, CRC'd and written with its
MessageIndex records in one ``os.write``. Every other record (header, metadata, schemas,
channels, statistics, chunk/metadata indexes, summary offsets, footer) is serialized by the
``mcap`` package's record classes. The file is byte for byte what ``mcap.writer.Writer``
(chunked, ``IndexType.ALL``, statistics, summary offsets, summary CRC, no data-section CRC)
writes for the same calls -- schemas and channels inside the first chunk, the closing metadata
records before the last chunk -- which a test checks; only the cost differs (the per-message
path takes about a tenth of ``Writer.add_message``'s time, see docs/recordings.md).
"""
from __future__ import annotations

import errno
import fcntl
import json
import os
import stat
import struct
import zlib
from importlib.metadata import PackageNotFoundError, version

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Channel, ChunkIndex, DataEnd, Footer, Header, Metadata, MetadataIndex,
                          Schema, Statistics, SummaryOffset)
from mcap.writer import MCAP0_MAGIC

import yaml

from . import files as _files
from .schemas import channel_metadata, message_definition, qos_profile_dicts, topic_qos, topic_type_hash
from .topics import TOPIC_TYPES

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
METADATA_NAME = "tether_sim"
ROSBAG2_METADATA_NAME = "rosbag2"
ROSBAG2_METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
DEFAULT_CHUNK_SIZE = 512 * 1024

# Message record head: opcode 0x05, record length u64, channel id u16, sequence u32,
# log time u64, publish time u64 (then the data).
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_HEAD_LEN = _MESSAGE_HEAD.size - 9  # content bytes before the data: 22
# Chunk record head: opcode 0x06, record length u64, message start/end time u64,
# uncompressed size u64, uncompressed CRC32 u32 (then the compression string and the records).
_CHUNK_HEAD = struct.Struct("<BQQQQI")
# MessageIndex record head: opcode 0x07, record length u64, channel id u16, records length u32.
_INDEX_HEAD = struct.Struct("<BQHI")


def _version(dist: str) -> str:
    try:
        return version(dist)
    except PackageNotFoundError:
        return "unknown"


LIBRARY = f"tether-sim {_version('tether-sim')}; mcap-python {_version('mcap')}"


class RecordingWriteError(RuntimeError):
    """Writing a recording failed (bad topic, closed writer, file system error)."""


class RecordingBusyError(RecordingWriteError):
    """Another run is writing the same recording (its ``.partial`` file is locked)."""


PARTIAL_SUFFIX = ".partial"


def partial_path(path) -> str:
    """Where a staged recording of ``path`` is written while its run goes on: ``path.partial``
    (a run that is killed leaves its partial recording there)."""
    return os.fspath(path) + PARTIAL_SUFFIX


class _UnbufferedSink:
    """File sink without user-space buffering: every record batch reaches the OS immediately.

    (The writer batches records itself: messages are written once per chunk.)
    ``lock``: hold an exclusive ``flock`` on the file while it is open (RecordingBusyError if
    another process holds it); ``stale_ok``: an existing unlocked file (a dead run's) may be
    truncated, else RecordingWriteError.
    """

    def __init__(self, path, lock: bool = False, stale_ok: bool = True):
        path = os.fspath(path)
        if not lock:
            self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        else:
            existed = False
            try:
                fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                existed = True
                # never through a planted link, never blocking on a FIFO; a regular file only
                try:
                    fd = os.open(path, os.O_WRONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
                except OSError as e:
                    if e.errno in (errno.ELOOP, errno.ENXIO, errno.EISDIR):
                        raise RecordingWriteError(f"{path} is not a regular file (a link, FIFO, folder "
                                                  "or device): move it away") from None
                    raise
                if not stat.S_ISREG(os.fstat(fd).st_mode):
                    os.close(fd)
                    raise RecordingWriteError(f"{path} is not a regular file: move it away") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as e:
                os.close(fd)
                if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    raise RecordingBusyError(f"{path} is being written by another run: "
                                             "choose another -o/--output") from None
                raise
            if existed and not stale_ok:
                os.close(fd)
                raise RecordingWriteError(f"{path} holds the partial recording of a run that died: "
                                          "move it away or pass --overwrite")
            os.ftruncate(fd, 0)
            self._fd = fd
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


def _compressor(compression: str):
    """The chunk compression function of ``compression`` (None: uncompressed), as mcap's Writer
    compresses (``zstandard.compress`` at its default level, ``lz4.frame.compress``)."""
    if compression in ("none", ""):
        return None
    if compression == "zstd":
        try:
            import zstandard
        except ImportError:
            raise RecordingWriteError("zstd compression needs the zstandard package") from None
        return zstandard.compress
    if compression == "lz4":
        try:
            import lz4.frame
        except ImportError:
            raise RecordingWriteError("lz4 compression needs the lz4 package") from None
        return lz4.frame.compress
    raise RecordingWriteError(f"unknown compression {compression!r} (zstd, lz4, none)")


class RecordingWriter:
    """Write an MCAP recording in rosbag2 form (see the module docstring).

    ``metadata``: str -> str entries of the ``tether_sim`` metadata record (other values are
    stored as JSON text). ``topics``: the topics to register, a list of our topic names or a
    dict topic -> ``pkg/msg/Name`` (default: every topic of :mod:`msgs_conv.topics`).

    Use as a context manager, or call :meth:`close` in a ``finally``.
    """

    def __init__(self, path, metadata: dict[str, str] | None = None, topics=None, *,
                 chunk_size: int = DEFAULT_CHUNK_SIZE, compression: str = "zstd", staged: bool = False,
                 overwrite: bool = True):
        if topics is None:
            topics = dict(TOPIC_TYPES)
        elif not isinstance(topics, dict):
            unknown = [t for t in topics if t not in TOPIC_TYPES]
            if unknown:
                raise RecordingWriteError(
                    f"unknown topics {unknown}: give a dict topic -> type for topics not in "
                    "msgs_conv.topics")
            topics = {t: TOPIC_TYPES[t] for t in topics}
        compress = _compressor(compression)
        self.path = os.fspath(path)
        self.topics = dict(topics)
        self.metadata = _as_str_dict(metadata)
        self._extra_metadata: dict[str, str] = {}
        self._compression = "" if compress is None else compression
        self._compress = compress
        self._chunk_size = int(chunk_size)
        self.staged = bool(staged)
        self.overwrite = bool(overwrite)
        self.write_path = partial_path(self.path) if self.staged else self.path
        self.error: str | None = None  # the first write error (then nothing more is written)
        if self.staged:  # a link, folder, device... is never replaced, a too long name refused now
            why = _files.target_problem(self.path)
            if why:
                raise RecordingWriteError(why)
        try:
            self._sink = _UnbufferedSink(self.write_path, lock=self.staged, stale_ok=self.overwrite)
        except OSError as exc:
            raise RecordingWriteError(f"cannot create recording {self.write_path}: {exc.strerror}") from None
        self._closed = False
        self.counts: dict[str, int] = {t: 0 for t in self.topics}  # = last sequence number
        # topic -> (channel id, [log_time, offset, log_time, offset, ...] of the open chunk)
        self._channels: dict[str, tuple[int, list[int]]] = {}
        self._index_lists: list[tuple[int, list[int]]] = []  # (channel id, list), id order
        self._schemas: list[Schema] = []
        self._channel_records: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._stat_order: list[int] = []  # channel ids in order of their first message
        self._chunk_count = 0
        self._t_min: int | None = None  # over the written chunks
        self._t_max = 0
        self._buf = bytearray()  # the open chunk's records (uncompressed)
        try:
            self._write_bytes(MCAP0_MAGIC)
            self._write_record(Header(PROFILE, LIBRARY))
            self._add_metadata(METADATA_NAME, self.metadata)
            self._add_metadata(ROSBAG2_METADATA_NAME,
                               {"serialized_metadata": self._bag_metadata(final=False)})
            # each topic's schema (when new) then its channel, into the first chunk (as mcap's
            # chunked Writer does with register_schema/register_channel)
            rb = RecordBuilder()
            schema_ids: dict[str, int] = {}
            for topic, type_name in self.topics.items():
                if type_name not in schema_ids:
                    schema = Schema(id=len(self._schemas) + 1, name=type_name,
                                    encoding=SCHEMA_ENCODING,
                                    data=message_definition(type_name).encode("utf-8"))
                    schema.write(rb)
                    self._schemas.append(schema)
                    schema_ids[type_name] = schema.id
                channel = Channel(id=len(self._channel_records) + 1, topic=topic,
                                  message_encoding=MESSAGE_ENCODING,
                                  schema_id=schema_ids[type_name],
                                  metadata=channel_metadata(topic, type_name))
                channel.write(rb)
                self._channel_records.append(channel)
                entry = (channel.id, [])
                self._channels[topic] = entry
                self._index_lists.append(entry)
            self._buf += rb.end()
        except BaseException:
            self._sink.close()
            if self.staged:  # nothing of a run in it yet
                try:
                    os.unlink(self.write_path)
                except OSError:
                    pass
            raise
        self.write = self._make_write()

    # ---------------------------------------------------------------- writing
    def write(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """Append one serialized message; log_time = publish_time = log_time_ns (sim time).

        (Each writer's ``write`` is the fast function made by :meth:`_make_write`, which
        shadows this method on the instance; this is the same thing, for the class.)
        """
        self.write(topic, data, log_time_ns)

    def _make_write(self):
        """The per-message path as a closure (local lookups instead of attribute lookups:
        about 0.4 us less per message than a method). Per message: one ``struct`` pack of the
        Message record head, two ``bytearray`` appends, (log time, offset) appended to the
        channel's index list of the open chunk, the sequence number (= count) bumped."""
        channels = self._channels  # cleared (not rebound) by close()
        counts = self.counts
        buf = self._buf  # the open chunk; _finish_chunk empties it in place
        chunk_size = self._chunk_size
        finish_chunk = self._finish_chunk
        pack = _MESSAGE_HEAD.pack
        head_len = _MESSAGE_HEAD_LEN
        closed_error = self._closed_error

        def write(topic: str, data: bytes, log_time_ns: int) -> None:
            """Append one serialized message; log_time = publish_time = log_time_ns (sim time)."""
            nonlocal buf
            try:
                cid, index = channels[topic]
            except KeyError:
                raise closed_error(topic) from None
            offset = len(buf)
            seq = counts[topic] + 1
            try:
                buf += pack(5, head_len + len(data), cid, seq, log_time_ns, log_time_ns)
                buf += data
            except struct.error:  # a time that is no u64: leave the chunk as it was
                del buf[offset:]
                raise RecordingWriteError(f"log time {log_time_ns!r} of a message on {topic} is not an "
                                          "unsigned 64-bit number of ns") from None
            except BaseException:  # bad data: leave the chunk as it was
                del buf[offset:]
                raise
            counts[topic] = seq
            index += (log_time_ns, offset)
            if len(buf) > chunk_size:
                finish_chunk()

        return write

    def _closed_error(self, topic) -> RecordingWriteError:
        if self._closed:
            return RecordingWriteError(f"recording {self.path} is closed")
        return RecordingWriteError(
            f"topic {topic!r} is not registered in {self.path} "
            f"(registered: {sorted(self._channels)})")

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
        self._channels.clear()  # write() now fails with "closed"
        try:
            if self.error is None:
                try:
                    if self._extra_metadata:
                        self._add_metadata(METADATA_NAME, self._extra_metadata)
                    self._add_metadata(ROSBAG2_METADATA_NAME,
                                       {"serialized_metadata": self._bag_metadata(final=True)})
                finally:
                    self._finish()
        finally:
            try:
                if self.staged:
                    self._publish()
            finally:
                self._sink.close()

    def _publish(self) -> None:
        """Move the staged file to its final path (atomic; still under the lock): replace an
        existing regular file only with ``overwrite`` and only after a complete write (a
        failed one -- disk full -- keeps the old file and leaves the new one in the
        ``.partial``); never a link, folder or device; else leave the ``.partial`` and say so."""
        if self.error is not None and _files.lexists(self.path):
            return  # the old recording stays; self.error already says where the new one is
        try:
            _files.publish(self.write_path, self.path, self.overwrite and self.error is None)
        except (OSError, _files.UnsafeOutputError) as exc:
            why = exc.strerror if isinstance(exc, OSError) else str(exc)
            raise RecordingWriteError(f"cannot move the recording {self.write_path} to {self.path}: "
                                      f"{why}; the recording is left in {self.write_path}") from None

    def __enter__(self) -> "RecordingWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------- internals
    def _write_bytes(self, data) -> None:
        if self.error is not None:
            raise RecordingWriteError(self.error)
        try:
            self._sink.write(data)
        except OSError as exc:  # disk full, I/O error: the file keeps what fitted
            if self.staged and _files.lexists(self.path):  # a failed replacement: the old one stays
                self.error = (f"writing the recording {self.write_path} failed: {exc.strerror or exc}; "
                              f"{self.path} is left as it was, {self.write_path} holds the new run "
                              "up to what fitted")
            else:
                self.error = (f"writing the recording {self.path} failed: {exc.strerror or exc}; "
                              "it holds the run up to what fitted")
            raise RecordingWriteError(self.error) from None

    def _write_record(self, record) -> int:
        """Serialize one mcap record outside chunks; returns its length in bytes."""
        rb = RecordBuilder()
        record.write(rb)
        data = rb.end()
        self._write_bytes(data)
        return len(data)

    def _add_metadata(self, name: str, data: dict[str, str]) -> None:
        offset = self._sink.tell()
        length = self._write_record(Metadata(name=name, metadata=data))
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=name))

    def _pending_lists(self):
        """(first offset, channel id, index list) of the open chunk's channels, in order of
        their first message in the chunk."""
        return sorted((lst[1], cid, lst) for cid, lst in self._index_lists if lst)

    def _time_range(self) -> tuple[int | None, int]:
        """(min, max) log time of everything written so far, open chunk included."""
        t_min, t_max = self._t_min, self._t_max
        for _, _, lst in self._pending_lists():
            times = lst[0::2]
            lo, hi = min(times), max(times)
            t_min = lo if t_min is None or lo < t_min else t_min
            t_max = hi if hi > t_max else t_max
        return t_min, t_max

    def _finish_chunk(self) -> None:
        """Compress the open chunk; write the Chunk and its MessageIndex records at once."""
        present = self._pending_lists()
        if not present:
            return
        chunk_data = self._buf
        t_start = min(min(lst[0::2]) for _, _, lst in present)
        t_end = max(max(lst[0::2]) for _, _, lst in present)
        compressed = bytes(chunk_data) if self._compress is None else self._compress(chunk_data)
        comp = self._compression.encode("utf-8")
        head = _CHUNK_HEAD.pack(
            0x06, 8 + 8 + 8 + 4 + 4 + len(comp) + 8 + len(compressed),
            t_start, t_end, len(chunk_data), zlib.crc32(chunk_data))
        out = bytearray(head)
        out += struct.pack("<I", len(comp))
        out += comp
        out += struct.pack("<Q", len(compressed))
        out += compressed
        chunk_start = self._sink.tell()
        chunk_length = len(out)
        index_offsets: dict[int, int] = {}
        for _, cid, lst in present:
            index_offsets[cid] = chunk_start + len(out)
            out += _INDEX_HEAD.pack(0x07, 2 + 4 + 8 * len(lst), cid, 8 * len(lst))
            out += struct.pack(f"<{len(lst)}Q", *lst)
        self._write_bytes(out)
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=t_start, message_end_time=t_end, chunk_start_offset=chunk_start,
            chunk_length=chunk_length, message_index_offsets=index_offsets,
            message_index_length=len(out) - chunk_length,
            compression=self._compression, compressed_size=len(compressed),
            uncompressed_size=len(chunk_data)))
        self._chunk_count += 1
        seen = set(self._stat_order)
        self._stat_order += [cid for _, cid, _ in present if cid not in seen]
        if self._t_min is None or t_start < self._t_min:
            self._t_min = t_start
        if t_end > self._t_max:
            self._t_max = t_end
        for _, _, lst in present:
            lst.clear()
        del chunk_data[:]  # in place: the write closure holds this bytearray

    def _finish(self) -> None:
        """Last chunk, DataEnd, summary (schemas, channels, statistics, chunk, attachment and
        metadata indexes, summary offsets), Footer with the summary CRC, end magic."""
        self._finish_chunk()
        self._write_record(DataEnd(0))
        summary_start = self._sink.tell()
        rb = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode, records) -> None:
            start = rb.count
            for r in records:
                r.write(rb)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                         group_length=rb.count - start))

        cid_topic = {c.id: c.topic for c in self._channel_records}
        t_min = 0 if self._t_min is None else self._t_min
        stats = Statistics(
            message_count=sum(self.counts.values()), schema_count=len(self._schemas),
            channel_count=len(self._channel_records), attachment_count=0,
            metadata_count=len(self._metadata_indexes), chunk_count=self._chunk_count,
            message_start_time=t_min, message_end_time=self._t_max,
            channel_message_counts={cid: self.counts[cid_topic[cid]] for cid in self._stat_order})
        group(Opcode.SCHEMA, self._schemas)
        group(Opcode.CHANNEL, self._channel_records)
        group(Opcode.STATISTICS, [stats])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, [])
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        summary_offset_start = summary_start + rb.count
        for o in offsets:
            o.write(rb)
        summary = rb.end()
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start,
                                     summary_offset_start), zlib.crc32(summary))
        self._write_bytes(summary)
        rb.end()
        Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
               summary_crc=crc).write(rb)
        self._write_bytes(rb.end() + MCAP0_MAGIC)

    def _bag_metadata(self, final: bool) -> str:
        """rosbag2 BagMetadata (version 9) as YAML, the content of the ``rosbag2`` record."""
        fname = os.path.basename(self.path)
        t_min, t_max = self._time_range() if final else (None, 0)
        start = t_min or 0
        duration = (t_max - start) if t_min is not None else 0
        total = sum(self.counts.values()) if final else 0
        topics = []
        if final:
            for topic, type_name in self.topics.items():
                topics.append({"topic_metadata": {
                    "name": topic, "type": type_name, "serialization_format": MESSAGE_ENCODING,
                    "offered_qos_profiles": qos_profile_dicts(topic_qos(topic)),
                    "type_description_hash": topic_type_hash(type_name)},
                    "message_count": self.counts[topic]})
        bag = {
            "version": ROSBAG2_METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": total,
            "topics_with_message_count": topics,
            "compression_format": "",  # rosbag2 file/message compression: none (chunks are zstd)
            "compression_mode": "",
            "relative_file_paths": [fname],
            "files": [{"path": fname, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": total}],
            "custom_data": None,
            "ros_distro": ROS_DISTRO,
        }
        return yaml.safe_dump(bag, sort_keys=False)


__all__ = ["RecordingWriter", "RecordingWriteError", "LIBRARY", "METADATA_NAME",
           "DEFAULT_CHUNK_SIZE"]
