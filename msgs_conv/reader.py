"""Fast reader of tether-sim MCAP recordings (rosbag2 form, see ``docs/recordings.md``).

``read_recording(path)`` returns a :class:`Recording`: its ``metadata`` (the ``tether_sim``
metadata records, merged in file order), ``topics`` (name -> :class:`TopicInfo`: type, count,
QoS, type hash) and ``series(topic)``: a dict of numpy arrays per topic:

==================================  =========================================================
topic                               series keys
==================================  =========================================================
``/clock``                          ``t``
``/tether/winch/joint_states``      ``t``, ``l_S``, ``dl_S``, ``theta_S``, ``dtheta_S``,
                                    ``phi_S``, ``dphi_S``, ``T_S``
``/tether/winch/effort_command``    ``t``, ``F_act``
``/tether/payload/pose``            ``t``, ``r_P``, ``u_P``, ``w_P``, ``beta_P``, ``gamma_P``
``/tether/beads``                   ``t``, ``r``, ``u``, ``w`` (each of shape (k, n))
``/tether/plant/outputs``           ``t`` and every output name of the layout label
==================================  =========================================================

The pose and bead positions are stored in the LVLH frame ``station_orbital`` as (x, y, z) =
(u, -w, r) and the attitude as a quaternion (see :mod:`msgs_conv.cdr`); the reader maps them back,
so ``r``/``u``/``w`` and ``beta_P``/``gamma_P`` are exactly the FMU's outputs.

``t`` [s] is the header stamp for stamped messages and the log time (= simulation time) for
the others; every series also has ``t_ns`` (int64 [ns]) and ``log_time_ns``.

Framing: a finished file is read with mcap's seeking reader (``mcap.reader.make_reader``: the
summary's schemas and channels, the metadata index, the chunk indexes; chunks decompressed and
CRC-checked by mcap); the payloads are ours to decode: the fixed-layout messages of a topic are
decoded together with one ``np.frombuffer`` over their concatenated payloads (a structured
dtype at the offsets of :data:`msgs_conv.cdr.LAYOUTS`, the constant bytes checked); messages of
another layout (e.g. from another writer) fall back to the per-message CDR decoders.

Errors are :class:`RecordingError` (a ``ValueError``) with a clear message: missing file, not an
MCAP file, a damaged file, a requested topic the recording lacks. A file whose writer died before
``finish()`` (no footer / end magic) is read in recovery mode with mcap's non-seeking
:class:`mcap.stream_reader.StreamReader`: everything up to the last complete chunk is returned,
``complete`` is False and ``warnings`` says what happened. Nothing is ever unpickled.
"""
from __future__ import annotations

import json
import struct
from io import BytesIO
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, DataEnd, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from msgs_conv import cdr
from msgs_conv import topics as T
from msgs_conv.writer import METADATA_NAME

MAGIC = b"\x89MCAP0\r\n"
OP_FOOTER = 0x02

#: a chunk may decompress to at most this many times its compressed size (+ CHUNK_SLACK bytes),
#: all chunks together to at most this many times the file's size (+ TOTAL_SLACK): our
#: recordings compress about 3x; a file that claims more is refused as implausible (a zstd bomb)
MAX_EXPANSION = 100
CHUNK_SLACK = 64 * 1024
TOTAL_SLACK = 16 * 1024 * 1024


class _Budget:
    """Bounds memory and time of a file's decompression by its real content (its size)."""

    def __init__(self, p: Path, file_size: int):
        self.p = p
        self.left = MAX_EXPANSION * file_size + TOTAL_SLACK

    def chunk(self, chunk: Chunk, where: str = "") -> bytes:
        """The decompressed, CRC-checked records of ``chunk``; RecordingError for a chunk that
        claims (or turns out) to decompress to more than its bound or its own size field."""
        n, size = len(chunk.data), int(chunk.uncompressed_size)
        bound = min(MAX_EXPANSION * n + CHUNK_SLACK, self.left)
        at = f" {where}" if where else ""
        if size > bound:
            raise RecordingError(
                f"{self.p}: a chunk{at} claims {size} bytes uncompressed from {n} compressed bytes "
                f"(more than {MAX_EXPANSION}x, or beyond {MAX_EXPANSION}x the file size): implausible, refused")
        if chunk.compression == "zstd":
            import zstandard

            with zstandard.ZstdDecompressor().stream_reader(chunk.data, read_across_frames=True) as r:
                parts, got = [], 0
                while got <= size:
                    b = r.read(min(size + 1 - got, 1 << 20))
                    if not b:
                        break
                    parts.append(b)
                    got += len(b)
            data = b"".join(parts)
        elif chunk.compression == "lz4":
            import lz4.frame

            data = lz4.frame.LZ4FrameDecompressor().decompress(chunk.data, max_length=size + 1)
        elif chunk.compression == "":
            data = bytes(chunk.data)
        else:
            raise RecordingError(f"{self.p}: a chunk{at} has unknown compression {chunk.compression!r}")
        if len(data) != size:
            raise RecordingError(f"{self.p}: a chunk{at} decompresses to "
                                 f"{'more than' if len(data) > size else ''} {len(data)} bytes, "
                                 f"not the {size} its header says: damaged or hostile, refused")
        if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
            raise RecordingError(f"{self.p}: a chunk{at} fails its CRC check")
        self.left -= size
        return data


class _Capped:
    """A file whose reads never ask for more than what is left in it (a record length field
    claiming terabytes must not make Python allocate them)."""

    def __init__(self, f, size: int):
        self._f, self._size = f, size

    def read(self, n: int = -1) -> bytes:
        left = max(0, self._size - self._f.tell())
        return self._f.read(left if n is None or n < 0 else min(n, left))

    def __getattr__(self, name):
        return getattr(self._f, name)


class RecordingError(ValueError):
    """A recording that cannot be read as asked (the message says why)."""


@dataclass
class TopicInfo:
    """One channel of a recording."""

    name: str
    type: str
    count: int = 0
    message_encoding: str = "cdr"
    offered_qos_profiles: str = ""
    topic_type_hash: str = ""
    channel_id: int = 0

    def __repr__(self) -> str:
        return f"TopicInfo({self.name!r}, {self.type!r}, count={self.count})"


@dataclass
class Recording:
    """A recording read into memory (raw messages per topic, decoded on demand)."""

    path: str
    profile: str = ""
    library: str = ""
    metadata: dict = field(default_factory=dict)
    topics: dict = field(default_factory=dict)
    complete: bool = True
    warnings: list = field(default_factory=list)
    duplicates: dict = field(default_factory=dict)  # topic -> samples with the previous log time
    out_of_order: dict = field(default_factory=dict)  # topic -> samples earlier than the previous
    schemas: dict = field(default_factory=dict)  # type name -> (encoding, definition text)
    _raw: dict = field(default_factory=dict, repr=False)  # topic -> (list[int], list[bytes])
    _series: dict = field(default_factory=dict, repr=False)
    streamed: bool = False  # read with stream=True: series decoded while reading, no payloads kept
    _parts: dict = field(default_factory=dict, repr=False)  # streamed: topic -> [partial series]
    _streamed_topics: set = field(default_factory=set, repr=False)  # decoded while read, bytes dropped
    _times_only: set = field(default_factory=set, repr=False)  # streamed: log times kept, nothing else

    # ------------------------------------------------------------ access
    def _check(self, topic: str):
        if topic not in self.topics:
            raise RecordingError(f"recording {self.path} has no topic {topic!r} "
                                 f"(topics: {', '.join(sorted(self.topics)) or 'none'})")
        if topic not in self._raw:
            raise RecordingError(f"topic {topic!r} of {self.path} was not loaded "
                                 f"(read_recording(..., topics=...) excluded it)")

    def messages(self, topic: str) -> list[tuple[int, bytes]]:
        """(log_time_ns, CDR bytes) of every message of ``topic``, in file order."""
        self._check(topic)
        if topic in self._streamed_topics:
            raise RecordingError(f"{self.path} was read with stream=True: its messages were decoded "
                                 "and not kept (use series(), or read it without stream)")
        times, datas = self._raw[topic]
        return list(zip(times, datas))

    def log_times(self, topic: str) -> np.ndarray:
        """Log times [ns] of the messages of ``topic``."""
        self._check(topic)
        return np.asarray(self._raw[topic][0], dtype=np.int64)

    def series(self, topic: str) -> dict[str, np.ndarray]:
        """Decoded arrays of ``topic`` (see the module docstring); cached."""
        self._check(topic)
        if topic in self._times_only:
            raise RecordingError(f"topic {topic!r} of {self.path} was read for its log times only (times_only=)")
        if topic not in self._series:
            times, datas = self._raw[topic]
            info = self.topics[topic]
            try:
                self._series[topic] = _decode_series(topic, info.type, times, datas)
            except cdr.CdrError as exc:
                raise RecordingError(f"{self.path}: cannot decode topic {topic}: {exc}") from None
        return self._series[topic]

    @property
    def message_count(self) -> int:
        return sum(len(v[0]) for v in self._raw.values())

    @property
    def t_end(self) -> float:
        """Largest log time [s] of the loaded messages (0 for an empty recording)."""
        ends = [max(v[0]) for v in self._raw.values() if len(v[0])]
        return max(ends) / 1e9 if ends else 0.0

    def metadata_value(self, key: str, default=None):
        """A ``tether_sim`` metadata entry parsed as JSON when it is JSON, else the string."""
        if key not in self.metadata:
            return default
        v = self.metadata[key]
        try:
            return json.loads(v)
        except (TypeError, ValueError):
            return v


# ---------------------------------------------------------------- reading
def _resolve(path) -> Path:
    p = Path(path)
    if p.is_dir():  # a rosbag2 bag directory holding one .mcap
        files = sorted(p.glob("*.mcap"))
        if len(files) != 1:
            raise RecordingError(f"{p} is a directory with {len(files)} .mcap files; "
                                 "give the file itself")
        p = files[0]
    if not p.exists():
        raise RecordingError(f"no such recording: {p}")
    if not p.is_file():
        raise RecordingError(f"{p} is not a regular file")
    return p


#: streamed reading decodes the wanted messages whenever this many payload bytes are pending
STREAM_BATCH_BYTES = 8 << 20


def read_recording(path, topics=None, *, stream: bool = False, times_only=()) -> Recording:
    """Read an MCAP recording (only ``topics`` if given: an iterable of topic names).

    ``stream``: decode the wanted topics' series batch by batch while reading (every
    :data:`STREAM_BATCH_BYTES` of payload) and drop the message bytes: memory is then the decoded
    arrays (8 bytes per value) plus one batch and one chunk, instead of every payload kept as a
    Python ``bytes`` object and then decoded once more. :meth:`Recording.series` and
    :meth:`Recording.log_times` work as before; :meth:`Recording.messages` is not available.
    ``times_only`` (with ``stream``): topics of which only the log times are kept (counts, the
    order check), neither decoded nor their bytes kept."""
    p = _resolve(path)
    try:
        with open(p, "rb") as f:  # the start magic and the footer decide how to read
            head = f.read(8)
            size = f.seek(0, 2)
            f.seek(max(0, size - 37))
            tail = f.read(37)
    except OSError as exc:
        raise RecordingError(f"cannot read {p}: {exc.strerror}") from None
    if head != MAGIC:
        what = "is empty" if not head else f"starts with {head!r}"
        raise RecordingError(f"{p} is not an MCAP file (it {what}; an MCAP file starts with "
                             f"{MAGIC!r})")
    want = None if topics is None else set(topics)
    rec = Recording(path=str(p))
    rec.streamed = bool(stream)
    rec._times_only = set(times_only) if stream else set()
    budget = _Budget(p, size)
    if size >= 8 + 9 + 20 + 8 and tail[-8:] == MAGIC and tail[0] == OP_FOOTER:
        try:
            _scan(p, rec, want, budget)
        except RecordingError:
            raise
        except (McapError, struct.error, ValueError, IndexError, KeyError, EOFError) as exc:
            raise RecordingError(f"{p} is a damaged MCAP file: {exc}") from None
        except Exception as exc:  # noqa: BLE001 - zstd errors of a damaged chunk and the like
            raise RecordingError(f"{p} is a damaged MCAP file: {type(exc).__name__}: {exc}") from None
    else:
        _recover(p, rec, want, budget)
    if stream:
        _finish_stream(rec)
    for info in rec.topics.values():
        if info.name in rec._raw:
            info.count = len(rec._raw[info.name][0])
    _check_order(rec)
    if want is not None:
        missing = sorted(want - set(rec.topics))
        if missing:
            raise RecordingError(f"recording {p} has no topic {', '.join(map(repr, missing))} "
                                 f"(topics: {', '.join(sorted(rec.topics)) or 'none'})")
    return rec


class _State:
    """Schemas/channels seen so far and the per-channel message lists being filled."""

    def __init__(self, rec: Recording, want):
        self.rec = rec
        self.want = want
        self.schemas: dict[int, tuple[str, str, str]] = {}
        self.channels: dict[int, str] = {}
        self.lists: dict[int, tuple[list, list]] = {}  # wanted channel id -> (times, datas)
        self.n_msgs = 0  # messages read (all channels), stream reading only

        self.pending = 0  # bytes read into the lists since the last flush (an upper bound)

    def flush(self, added: int = 0, force: bool = False) -> None:
        """Streamed reading: decode the pending messages of every wanted topic into a partial
        series and drop their bytes (when more than STREAM_BATCH_BYTES are pending, or ``force``)."""
        rec = self.rec
        if not rec.streamed:
            return
        self.pending += added
        if not force and self.pending < STREAM_BATCH_BYTES:
            return
        self.pending = 0
        for cid, (times, datas) in self.lists.items():
            if not datas:
                continue
            topic = self.channels[cid]
            info = rec.topics[topic]
            if topic in rec._times_only:
                rec._parts.setdefault(topic, []).append({"log_time_ns": np.asarray(times, np.int64)})
                times.clear()
                datas.clear()
                continue
            if info.type not in _SERIES_TYPES:  # no series decoder (e.g. /tf): its bytes are kept
                continue
            try:
                part = _decode_series(topic, info.type, times, datas)
            except cdr.CdrError as exc:
                raise RecordingError(f"{rec.path}: cannot decode topic {topic}: {exc}") from None
            rec._parts.setdefault(topic, []).append(part)
            times.clear()
            datas.clear()

    def schema(self, sid, name, encoding, data: bytes):
        self.schemas[sid] = (name, encoding, data)
        self.rec.schemas[name] = (encoding, data.decode("utf-8", "replace"))

    def channel(self, cid, sid, topic, encoding, meta):
        if cid in self.channels:
            return
        type_name = self.schemas.get(sid, ("",))[0]
        self.channels[cid] = topic
        self.rec.topics[topic] = TopicInfo(
            topic, type_name, 0, encoding, meta.get("offered_qos_profiles", ""),
            meta.get("topic_type_hash", ""), cid)
        if self.want is None or topic in self.want:
            lists = self.rec._raw.setdefault(topic, ([], []))
            self.lists[cid] = lists

    def metadata(self, name, meta):
        if name == METADATA_NAME:
            self.rec.metadata.update(meta)


_MSG_HEAD = struct.Struct("<BQHIQ")  # opcode, record length, channel id, sequence, log time
_OP_MESSAGE = 0x05


def _chunk_messages(buf: bytes, lists: dict) -> None:
    """Append (log time, payload) of the wanted channels' Message records of one decompressed
    chunk. The one piece of MCAP framing done here: a chunk's records are walked with one
    struct unpack each (mcap's ``breakup_chunk`` builds a record object per message, ~10x
    slower); other records in a chunk (schemas, channels) come from the summary."""
    unpack = _MSG_HEAD.unpack_from
    pos, end = 0, len(buf)
    while pos < end:
        if pos + 9 > end:
            raise RecordingError(f"chunk record at offset {pos} is truncated")
        if buf[pos] == _OP_MESSAGE and pos + 31 <= end:
            _, ln, cid, _seq, lt = unpack(buf, pos)
            nxt = pos + 9 + ln
            lst = lists.get(cid)
            if lst is not None:
                lst[0].append(lt)
                lst[1].append(buf[pos + 31:nxt])
        else:
            (ln,) = struct.unpack_from("<Q", buf, pos + 1)
            nxt = pos + 9 + ln
        if nxt > end:
            raise RecordingError(f"chunk record at offset {pos} runs past the chunk")
        pos = nxt


def _scan(p: Path, rec: Recording, want, budget: _Budget) -> None:
    """A finished file, with mcap's seeking reader: header, the summary's schemas and channels,
    the metadata records (metadata index); then, in file order, every chunk that holds a
    wanted channel (chunk indexes), read as mcap ``Chunk`` records and decompressed and
    CRC-checked by mcap (``get_chunk_data_stream``)."""
    st = _State(rec, want)
    with open(p, "rb") as raw:
        f = _Capped(raw, budget_size(raw))
        reader = make_reader(f, validate_crcs=True)
        header = reader.get_header()
        rec.profile, rec.library = header.profile, header.library
        summary = reader.get_summary()
        if summary is None or not summary.chunk_indexes:  # unchunked or unindexed: read linearly
            f.seek(0)
            _stream_records(f, st, budget)
            st.flush(force=True)
            return
        for s in summary.schemas.values():
            st.schema(s.id, s.name, s.encoding, bytes(s.data))
        for c in summary.channels.values():
            st.channel(c.id, c.schema_id, c.topic, c.message_encoding, dict(c.metadata))
        for m in reader.iter_metadata():
            st.metadata(m.name, dict(m.metadata))
        lists = st.lists
        if not lists:
            return
        for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            if ci.message_index_offsets and not (ci.message_index_offsets.keys() & lists.keys()):
                continue  # no wanted channel in this chunk
            f.seek(ci.chunk_start_offset + 9)  # past the record's opcode and length
            chunk = Chunk.read(ReadDataStream(f))
            data = budget.chunk(chunk, f"at offset {ci.chunk_start_offset}")
            del chunk
            _chunk_messages(data, lists)
            st.flush(len(data))
        st.flush(force=True)


def _chunk_records(data: bytes):
    """The Schema, Channel and Message records of a decompressed chunk (as mcap's breakup_chunk)."""
    stream, n = ReadDataStream(BytesIO(data)), len(data)
    while stream.count < n:
        opcode = stream.read1()
        length = stream.read8()
        if length > n - stream.count:
            raise RecordingError("a chunk record runs past its chunk")
        if opcode == Opcode.CHANNEL:
            yield Channel.read(stream)
        elif opcode == Opcode.MESSAGE:
            yield Message.read(stream, length)
        elif opcode == Opcode.SCHEMA:
            yield Schema.read(stream)
        else:
            stream.read(length)


def _records(reader: StreamReader, budget: _Budget):
    for r in reader.records:
        if isinstance(r, Chunk):
            yield from _chunk_records(budget.chunk(r))
        else:
            yield r


def _stream_records(f, st: "_State", budget: _Budget) -> bool:
    """Every record of a stream with mcap's non-seeking stream reader (chunks decompressed
    within the file's budget and CRC-checked; ``st.n_msgs`` counts the messages); True if it
    ended at DataEnd."""
    reader = StreamReader(f, skip_magic=False, emit_chunks=True, validate_crcs=True)
    rec = st.rec
    for r in _records(reader, budget):
        if isinstance(r, Message):
            lst = st.lists.get(r.channel_id)
            if lst is not None:
                lst[0].append(r.log_time)
                lst[1].append(bytes(r.data))
                st.flush(len(r.data) + 31)
            st.n_msgs += 1
        elif isinstance(r, Schema):
            st.schema(r.id, r.name, r.encoding, bytes(r.data))
        elif isinstance(r, Channel):
            st.channel(r.id, r.schema_id, r.topic, r.message_encoding, dict(r.metadata))
        elif isinstance(r, Metadata):
            st.metadata(r.name, dict(r.metadata))
        elif isinstance(r, Header):
            rec.profile, rec.library = r.profile, r.library
        elif isinstance(r, DataEnd):
            return True
    return False


def _recover(p: Path, rec: Recording, want, budget: _Budget) -> None:
    """Recovery of a file without footer, with mcap's non-seeking stream reader."""
    rec.complete = False
    st = _State(rec, want)
    reason = "the file ends without the MCAP footer (its writer did not finish)"
    with open(p, "rb") as raw:
        f = _Capped(raw, budget_size(raw))
        try:
            if _stream_records(f, st, budget):
                reason = "the file ends after its data section (no summary/footer)"
        except RecordingError as exc:  # an implausible chunk: refused, never reported complete
            reason += f"; reading stopped: {exc}"
        except (McapError, EOFError, struct.error, ValueError, zlib.error) as exc:
            detail = str(exc) or type(exc).__name__
            reason += f"; reading stopped at a truncated or damaged record ({detail})"
        except Exception as exc:  # noqa: BLE001 - zstd errors and the like: keep what was read
            reason += f"; reading stopped at a damaged record ({type(exc).__name__}: {exc})"
        st.flush(force=True)
    rec.warnings.append(f"{p}: incomplete recording: {reason}; recovered {st.n_msgs} messages "
                        "up to the last complete chunk")


def _finish_stream(rec: Recording) -> None:
    """Streamed reading: join each topic's partial series (in file order) into its series."""
    for topic, parts in rec._parts.items():
        keys = list(parts[0])
        if any(list(p) != keys for p in parts[1:]):
            raise RecordingError(f"{rec.path}: the messages of {topic} change their fields within the recording")
        try:
            merged = {k: np.concatenate([p[k] for p in parts]) for k in keys}
        except ValueError as exc:
            raise RecordingError(f"{rec.path}: the messages of {topic} change their shape within the "
                                 f"recording ({exc})") from None
        if topic not in rec._times_only:
            rec._series[topic] = merged
        rec._raw[topic] = (merged["log_time_ns"], [])
        rec._streamed_topics.add(topic)
    rec._parts.clear()


#: topics with one message per sample: their log times must rise strictly
ORDERED_TOPICS = (T.JOINT_STATES, T.EFFORT_COMMAND, T.CLOCK, T.PAYLOAD_POSE, T.PLANT_OUTPUTS)


def _check_order(rec: Recording) -> None:
    """Count duplicate (equal) and out-of-order (earlier) samples of the one-per-sample topics:
    such a recording is not a complete run (``complete`` False, ``duplicates``,
    ``out_of_order`` and a warning per topic)."""
    for topic in ORDERED_TOPICS:
        if topic not in rec._raw or len(rec._raw[topic][0]) < 2:
            continue
        d = np.diff(np.asarray(rec._raw[topic][0], dtype=np.int64))
        dup, back = int(np.count_nonzero(d == 0)), int(np.count_nonzero(d < 0))
        if dup or back:
            rec.complete = False
            rec.duplicates[topic], rec.out_of_order[topic] = dup, back
            rec.warnings.append(f"{rec.path}: {topic} has {dup} duplicate and {back} out-of-order samples: "
                                "not one complete run")


def budget_size(f) -> int:
    pos = f.tell()
    size = f.seek(0, 2)
    f.seek(pos)
    return size


# -------------------------------------------------------------- decoding
_SEC = 1e-9


def _fixed(datas, layout: cdr.FixedLayout):
    """Structured array of equal-length fixed-layout payloads, or None if any differs."""
    size = layout.size
    if not datas or any(len(d) != size for d in datas):
        return None
    raw = np.frombuffer(b"".join(datas), np.uint8).reshape(len(datas), size)
    if not _prefix_ok(raw, layout):
        return None
    return raw.reshape(-1).view(layout.dtype())


def _stamp(a) -> np.ndarray:
    return a["sec"].astype(np.int64) * 1_000_000_000 + a["nanosec"].astype(np.int64)


def _times(out: dict, t_ns: np.ndarray, log_ns: np.ndarray) -> dict:
    out["t_ns"] = t_ns
    out["t"] = t_ns * _SEC
    out["log_time_ns"] = log_ns
    return out


#: message types :func:`_decode_series` decodes
_SERIES_TYPES = ("rosgraph_msgs/msg/Clock", "sensor_msgs/msg/JointState", "geometry_msgs/msg/PoseStamped",
                 "geometry_msgs/msg/PoseArray", "std_msgs/msg/Float64MultiArray")


def _decode_series(topic: str, type_name: str, times, datas) -> dict[str, np.ndarray]:
    log_ns = np.asarray(times, dtype=np.int64)
    n = len(datas)
    if type_name == "rosgraph_msgs/msg/Clock":
        a = _fixed(datas, cdr.CLOCK_LAYOUT)
        t = _stamp(a) if a is not None else np.array([cdr.decode_clock(d) for d in datas], np.int64)
        return _times({}, t, log_ns)
    if type_name == "sensor_msgs/msg/JointState" and topic == T.EFFORT_COMMAND:
        a = _fixed(datas, cdr.COMMAND_LAYOUT)
        if a is not None:
            return _times({"F_act": a["F_act"].copy(), "v_reel": a["v_reel"].copy(),
                           "release": a["release"] > 0.5}, _stamp(a), log_ns)
        a = _fixed(datas, cdr.COMMAND_STATUS_LAYOUT)
        if a is not None:  # with the controller's status: the tether cut and the deployment stage
            return _times({"F_act": a["F_act"].copy(), "v_reel": a["v_reel"].copy(),
                           "release": a["release"] > 0.5, "cut_tether": a["cut"] > 0.5,
                           "deploy_stage": a["stage"].copy(), "v_ref": a["v_ref"].copy(), "err": a["err"].copy()},
                          _stamp(a), log_ns)
        t = np.empty(n, np.int64)
        F = np.empty(n)
        v = np.empty(n)
        rel = np.empty(n, bool)
        for i, d in enumerate(datas):
            t[i], F[i], v[i], rel[i] = cdr.decode_command(d)
        return _times({"F_act": F, "v_reel": v, "release": rel}, t, log_ns)
    if type_name == "sensor_msgs/msg/JointState":
        keys = ("l_S", "dl_S", "theta_S", "dtheta_S", "phi_S", "dphi_S", "T_S", "L_dep", "dL_dep", "theta_P",
                "dtheta_P")
        a = _fixed(datas, cdr.STATE_LAYOUT)
        if a is not None:
            return _times({k: a[k].copy() for k in keys}, _stamp(a), log_ns)
        t = np.empty(n, np.int64)
        v = np.empty((n, len(keys)))
        for i, d in enumerate(datas):  # other layouts (older recordings: no mission joints -> 0)
            t[i], pos, vel, eff = cdr.decode_joint_states(d)
            v[i] = (pos[0], vel[0], pos[1], vel[1], pos[2], vel[2], eff[0], pos[3], vel[3], pos[4], vel[4])
        return _times({k: v[:, j].copy() for j, k in enumerate(keys)}, t, log_ns)
    if type_name == "geometry_msgs/msg/PoseStamped":
        a = _fixed(datas, cdr.POSE_LAYOUT)
        if a is not None:
            t = _stamp(a)
            x, y, z = (a[k].copy() for k in ("x", "y", "z"))
            q = [a[k] for k in ("qx", "qy", "qz", "qw")]
        else:
            t = np.empty(n, np.int64)
            v = np.empty((n, 7))
            for i, d in enumerate(datas):
                t[i], _, p, qq = cdr.decode_pose_stamped(d)
                v[i, :3], v[i, 3:] = p, qq
            x, y, z = v[:, 0].copy(), v[:, 1].copy(), v[:, 2].copy()
            q = [v[:, 3], v[:, 4], v[:, 5], v[:, 6]]
        r, u, w = cdr.position_to_ruw(x, y, z)  # LVLH (x, y, z) = (u, -w, r)
        beta, gamma = cdr.quaternion_to_pitch_roll(*q)
        return _times({"r_P": r, "u_P": u, "w_P": w, "beta_P": beta, "gamma_P": gamma},
                      t, log_ns)
    if type_name == "geometry_msgs/msg/PoseArray":
        return _decode_pose_array(datas, log_ns)
    if type_name == "std_msgs/msg/Float64MultiArray":
        return _decode_multiarray(datas, log_ns)
    raise RecordingError(f"no series decoder for topic {topic} of type {type_name or '?'}")


def _prefix_ok(raw: np.ndarray, layout: cdr.FixedLayout) -> bool:
    """Whether every row's prefix matches the constant (non-padding) bytes of ``layout``."""
    m = layout.const_mask()
    m[2:4] = False  # encapsulation options may differ
    tmpl = np.frombuffer(layout.template(), np.uint8)
    return bool((raw[:, :layout.size][:, m] == tmpl[m]).all())


def _decode_pose_array(datas, log_ns):
    n_msg = len(datas)
    if n_msg == 0:
        z = np.zeros((0, 0))
        return _times({"r": z, "u": z, "w": z}, np.zeros(0, np.int64), log_ns)
    _, _, first = cdr.decode_pose_array(datas[0])
    k = len(first)
    enc = cdr.BeadsEncoder(k)
    size, pre = enc.size, enc.prefix_size
    if all(len(d) == size for d in datas):
        raw = np.frombuffer(b"".join(datas), np.uint8).reshape(n_msg, size)
        if _prefix_ok(raw, enc.prefix_layout):
            a = raw.reshape(-1).view(np.dtype({"names": ["sec", "nanosec"], "formats": ["<i4", "<u4"],
                                               "offsets": [4, 8], "itemsize": size}))
            poses = np.frombuffer(raw[:, pre:].tobytes(), "<f8").reshape(n_msg, k, 7)
            r, u, w = cdr.position_to_ruw(poses[:, :, 0], poses[:, :, 1], poses[:, :, 2])
            return _times({"r": r.copy(), "u": u.copy(), "w": w}, _stamp(a), log_ns)
    t = np.empty(n_msg, np.int64)
    r, u, w = (np.empty((n_msg, k)) for _ in range(3))
    for i, d in enumerate(datas):
        t[i], _, poses = cdr.decode_pose_array(d)
        if len(poses) != k:
            raise cdr.CdrError(f"PoseArray message {i} has {len(poses)} poses, the first has {k}")
        r[i], u[i], w[i] = cdr.position_to_ruw(poses[:, 0], poses[:, 1], poses[:, 2])
    return _times({"r": r, "u": u, "w": w}, t, log_ns)


def _decode_multiarray(datas, log_ns):
    if not datas:
        return _times({}, np.zeros(0, np.int64), log_ns)
    names, _ = cdr.decode_outputs(datas[0])
    enc = cdr.OutputsEncoder(names)
    n_msg, size, k = len(datas), enc.size, len(names)
    out: dict[str, np.ndarray] = {}
    vals = None
    if all(len(d) == size for d in datas):
        raw = np.frombuffer(b"".join(datas), np.uint8).reshape(n_msg, size)
        if _prefix_ok(raw, enc.prefix_layout):
            vals = np.frombuffer(raw[:, enc.prefix_size:].tobytes(), "<f8").reshape(n_msg, k)
    if vals is None:
        vals = np.empty((n_msg, k))
        for i, d in enumerate(datas):
            nm_i, v = cdr.decode_outputs(d)
            if nm_i != names:
                raise cdr.CdrError(f"outputs message {i} has other names than the first")
            vals[i] = v
    for j, nm in enumerate(names):
        out[nm] = vals[:, j].copy()
    return _times(out, log_ns.copy(), log_ns)


__all__ = ["RecordingError", "Recording", "TopicInfo", "read_recording"]
