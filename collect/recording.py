"""Recording files: the MCAP writer and reader of the toolkit.

Layout (see ``docs/recording-format.md``): JSON messages with ``jsonschema``
schemas (:mod:`collect.schemas`), zstd chunks closed at about
``chunk_size`` bytes or ``chunk_seconds`` of log time, whichever comes
first, CRCs on chunks, attachments, summary and the whole data section;
session facts as metadata records; the calibration and protocol as JSON
attachments. Times are int nanoseconds: ``publish_time`` = capture time,
``log_time`` = when the recorder received the message (defaults to the
publish time). A NaN in a message is written as ``null``.

A finished chunk is handed to the operating system at once, so a recorder
killed at any moment loses at most the chunk it was filling; the summary is
written by :meth:`RecordingWriter.close` (also on exceptions and Ctrl-C).
A file without summary is repaired by ``cchp collect recover``.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import heapq
import io
import json
import math
import os
import struct
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import orjson

from cchp.errors import DataError
from collect import schemas as _schemas
from collect.geometry import Calibration
from collect.protocol import Protocol

MAGIC = b"\x89MCAP0\r\n"
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_OP_MESSAGE_INDEX, _OP_CHUNK_INDEX, _OP_ATTACHMENT, _OP_ATTACHMENT_INDEX = 0x07, 0x08, 0x09, 0x0A
_OP_STATISTICS, _OP_METADATA, _OP_METADATA_INDEX, _OP_SUMMARY_OFFSET, _OP_DATA_END = 0x0B, 0x0C, 0x0D, 0x0E, 0x0F
_FOOTER_LEN = 1 + 8 + 20
#: largest decompressed chunk a reader accepts (guards against corrupt size fields)
MAX_CHUNK_BYTES = 1 << 31
_MSG_OVERHEAD = 1 + 8 + 2 + 4 + 8 + 8


class RecordingError(DataError):
    """A recording file is missing, truncated, corrupt or not a toolkit recording."""


def _software_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("cobot-handling")
    except PackageNotFoundError:
        return "0+unknown"


def _plain(obj: Any) -> Any:
    """JSON-ready copy of ``obj``: numpy values to Python, non-finite floats to None."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if hasattr(obj, "tolist") and hasattr(obj, "dtype"):  # numpy array or scalar
        return _plain(obj.tolist())
    return obj


def encode_message(message: Mapping[str, Any]) -> bytes:
    """Compact UTF-8 JSON of ``message``; NaN/inf become ``null`` and numpy values plain numbers.

    orjson writes non-finite floats as ``null`` (the format's rule for a missing
    value) and serialises numpy arrays and scalars natively; anything it cannot
    take (e.g. non-string keys) goes through :func:`_plain` first.
    """
    try:
        return orjson.dumps(message, option=orjson.OPT_SERIALIZE_NUMPY)
    except TypeError:
        return orjson.dumps(_plain(message), option=orjson.OPT_SERIALIZE_NUMPY)


@dataclass(frozen=True)
class WriterConfig:
    """Chunking of a :class:`RecordingWriter`: close a chunk at ``chunk_size`` bytes (uncompressed)
    or ``chunk_seconds`` of log time, whichever comes first."""

    chunk_size: int = 1 << 20
    chunk_seconds: float = 1.0

    def __post_init__(self) -> None:
        if not 1024 <= self.chunk_size <= (1 << 30):
            raise DataError(f"chunk_size must be between 1 KiB and 1 GiB, got {self.chunk_size}")
        if not 0 < self.chunk_seconds <= 3600:
            raise DataError(f"chunk_seconds must be in (0, 3600], got {self.chunk_seconds}")


class _McapStream:
    """A minimal MCAP writer with a cheap per-message path (one ``struct.pack`` per message).

    Same file layout as the ``mcap`` package's Writer with CRCs, zstd chunks,
    message/chunk/metadata/attachment indexes, statistics and summary
    offsets; the rare records are serialised by ``mcap.records``. Chunks are
    closed only by :meth:`flush`, which also hands them to the OS. Every chunk
    repeats the Schema and Channel records known so far, so each chunk can be
    decoded (and recovered) on its own.
    """

    def __init__(self, f: Any, library: str) -> None:
        import zstandard
        from mcap.data_stream import RecordBuilder
        from mcap.records import Header

        self._f = f
        self._zstd = zstandard.ZstdCompressor()
        self._crc = zlib.crc32(MAGIC)
        self._pos = 0
        self._emit(MAGIC, crc=False)
        rb = RecordBuilder()
        Header(profile="", library=library).write(rb)
        self._emit(rb.end())
        self._schemas: list[Any] = []
        self._channels: list[Any] = []
        self._counts: dict[int, int] = {}
        self._chunk = bytearray()
        self._defs = bytearray()  # every Schema and Channel record so far: each chunk starts with them
        self._index: dict[int, list[tuple[int, int]]] = {}
        self._t0 = self._t1 = 0
        self._n_chunk = 0
        self._first = self._last = None
        self._chunk_indexes: list[Any] = []
        self._att_indexes: list[Any] = []
        self._meta_indexes: list[Any] = []

    def _emit(self, data: bytes, crc: bool = True) -> None:
        if crc:
            self._crc = zlib.crc32(data, self._crc)
        self._f.write(data)
        self._pos += len(data)

    def _record(self, rec: Any) -> bytes:
        from mcap.data_stream import RecordBuilder

        rb = RecordBuilder()
        rec.write(rb)
        return rb.end()

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        from mcap.records import Schema

        sch = Schema(id=len(self._schemas) + 1, data=data, encoding=encoding, name=name)
        self._schemas.append(sch)
        rec = self._record(sch)
        self._defs += rec
        self._chunk += rec
        return sch.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        from mcap.records import Channel

        ch = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding, metadata={},
                     schema_id=schema_id)
        self._channels.append(ch)
        self._counts[ch.id] = 0
        rec = self._record(ch)
        self._defs += rec
        self._chunk += rec
        return ch.id

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int) -> None:
        buf = self._chunk
        self._index.setdefault(channel_id, []).append((log_time, len(buf)))
        buf += struct.pack("<BQHIQQ", _OP_MESSAGE, 22 + len(data), channel_id, sequence, log_time, publish_time)
        buf += data
        if self._n_chunk == 0:
            self._t0 = self._t1 = log_time
        elif log_time < self._t0:
            self._t0 = log_time
        elif log_time > self._t1:
            self._t1 = log_time
        self._n_chunk += 1
        self._counts[channel_id] += 1

    def flush(self) -> None:
        """Close the open chunk (if it holds messages) and flush the file."""
        if self._n_chunk:
            self._write_chunk()
        self._f.flush()

    def _write_chunk(self) -> None:
        from mcap.records import Chunk, ChunkIndex

        raw = bytes(self._chunk)
        comp = self._zstd.compress(raw)
        rec = self._record(Chunk(compression="zstd", data=comp, message_start_time=self._t0,
                                 message_end_time=self._t1, uncompressed_crc=zlib.crc32(raw),
                                 uncompressed_size=len(raw)))
        start = self._pos
        self._emit(rec)
        offsets, idx = {}, bytearray()
        for cid, entries in self._index.items():
            offsets[cid] = self._pos + len(idx)
            n = len(entries)
            flat = [v for pair in entries for v in pair]
            idx += struct.pack(f"<BQHI{2 * n}Q", _OP_MESSAGE_INDEX, 6 + 16 * n, cid, 16 * n, *flat)
        self._emit(bytes(idx))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=self._t0, message_end_time=self._t1, chunk_start_offset=start,
            chunk_length=len(rec), message_index_offsets=offsets, message_index_length=len(idx),
            compression="zstd", compressed_size=len(comp), uncompressed_size=len(raw)))
        self._first = self._t0 if self._first is None else min(self._first, self._t0)
        self._last = self._t1 if self._last is None else max(self._last, self._t1)
        self._chunk = bytearray(self._defs)
        self._index = {}
        self._n_chunk = 0

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        from mcap.records import Metadata, MetadataIndex

        rec = self._record(Metadata(name=name, metadata=data))
        self._meta_indexes.append(MetadataIndex(offset=self._pos, length=len(rec), name=name))
        self._emit(rec)

    def add_attachment(self, create_time: int, log_time: int, name: str, media_type: str, data: bytes) -> None:
        from mcap.records import Attachment, AttachmentIndex

        rec = self._record(Attachment(create_time=create_time, log_time=log_time, name=name,
                                      media_type=media_type, data=data))
        self._att_indexes.append(AttachmentIndex(offset=self._pos, length=len(rec), log_time=log_time,
                                                 create_time=create_time, data_size=len(data), name=name,
                                                 media_type=media_type))
        self._emit(rec)

    def finish(self) -> None:
        """Last chunk, DataEnd (data-section CRC), summary with its offsets, footer (summary CRC), magic."""
        from mcap.records import DataEnd, Footer, Statistics, SummaryOffset

        if self._n_chunk:
            self._write_chunk()
        self._emit(self._record(DataEnd(data_section_crc=self._crc)))
        summary_start = self._pos
        stats = Statistics(attachment_count=len(self._att_indexes), channel_count=len(self._channels),
                           channel_message_counts=dict(self._counts), chunk_count=len(self._chunk_indexes),
                           message_count=sum(self._counts.values()), message_end_time=self._last or 0,
                           message_start_time=self._first or 0, metadata_count=len(self._meta_indexes),
                           schema_count=len(self._schemas))
        groups = [(_OP_SCHEMA, self._schemas), (_OP_CHANNEL, self._channels), (_OP_STATISTICS, [stats]),
                  (_OP_CHUNK_INDEX, self._chunk_indexes), (_OP_ATTACHMENT_INDEX, self._att_indexes),
                  (_OP_METADATA_INDEX, self._meta_indexes)]
        summary = bytearray()
        offsets = []
        for op, recs in groups:
            start = len(summary)
            for r in recs:
                summary += self._record(r)
            offsets.append(SummaryOffset(group_opcode=op, group_start=summary_start + start,
                                         group_length=len(summary) - start))
        offsets_start = summary_start + len(summary)
        for o in offsets:
            summary += self._record(o)
        head = struct.pack("<BQQQ", _OP_FOOTER, 20, summary_start, offsets_start)
        crc = zlib.crc32(head, zlib.crc32(bytes(summary)))
        self._emit(bytes(summary), crc=False)
        self._emit(self._record(Footer(summary_start=summary_start, summary_offset_start=offsets_start,
                                       summary_crc=crc)), crc=False)
        self._emit(MAGIC, crc=False)


class RecordingWriter:
    """Write one recording (context manager; the file is finished on exceptions and Ctrl-C).

    ``metadata``: named metadata records of string values (``{"session": {...}}``).
    ``calibration`` / ``protocol``: stored as attachments ``calibration.json``
    / ``protocol.json``; with a calibration, the first message also brings the
    camera topics (``/{cam}/calibration`` and world->camera ``/tf``) that
    viewers need. Refuses to overwrite an existing file (raw recordings are
    never rewritten) unless ``overwrite`` is set. ``clock_ns`` (default: the
    system clock) gives the attachment times and the ``end`` record's time, so
    that a generator can write byte-identical files.
    """

    def __init__(self, path: str | os.PathLike, *, metadata: Mapping[str, Mapping[str, str]] | None = None,
                 calibration: Calibration | None = None, protocol: Protocol | None = None,
                 chunk_size: int = 1 << 20, chunk_seconds: float = 1.0, overwrite: bool = False,
                 clock_ns: Callable[[], int] | None = None) -> None:
        self.config = WriterConfig(chunk_size, chunk_seconds)
        self._clock_ns = clock_ns
        self.path = Path(path)
        self.calibration = calibration
        try:
            self._file = open(self.path, "wb" if overwrite else "xb")
        except FileExistsError as e:
            raise RecordingError(f"{self.path} exists; recordings are never overwritten, choose another "
                                 "name") from e
        except OSError as e:
            raise RecordingError(f"cannot create recording {self.path}: {e.strerror}") from e
        self._mcap = _McapStream(self._file, library=f"cobot-handling/{_software_version()}")
        self._schema_ids: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str]] = {}
        self._sequence: dict[int, int] = {}
        self._chunk_bytes = 0
        self._chunk_t0: int | None = None  # log-time span of the open chunk
        self._chunk_t1 = 0
        self._chunk_ns = int(self.config.chunk_seconds * 1e9)
        self._closed = False
        self._camera_topics_done = calibration is None
        self.message_count = 0
        for name, values in (metadata or {}).items():
            self.add_metadata(name, values)
        if calibration is not None:
            self.add_attachment("calibration.json", calibration.to_json().encode(), "application/json")
        if protocol is not None:
            self.add_attachment("protocol.json", json.dumps(protocol.to_dict(), indent=2).encode(),
                                "application/json")
        self._file.flush()  # header, metadata and attachments reach the OS before any message

    # -- context manager -------------------------------------------------------------
    def __enter__(self) -> "RecordingWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            status = "interrupted" if issubclass(exc_type, KeyboardInterrupt) else "error"
            self.close(status=status, detail=f"{exc_type.__name__}: {exc}"[:500])

    # -- writing ---------------------------------------------------------------------
    def _channel(self, topic: str, schema_name: str) -> int:
        known = self._channels.get(topic)
        if known is not None:
            if known[1] != schema_name:
                raise RecordingError(f"topic {topic} already carries {known[1]}, cannot write {schema_name} on it")
            return known[0]
        if not topic.startswith("/"):
            raise RecordingError(f"topic names start with '/', got {topic!r}")
        sid = self._schema_ids.get(schema_name)
        if sid is None:
            data = _schemas.schema_bytes(schema_name)
            sid = self._mcap.register_schema(schema_name, _schemas.SCHEMA_ENCODING, data)
            self._schema_ids[schema_name] = sid
            self._chunk_bytes += len(data) + 64
        cid = self._mcap.register_channel(topic, _schemas.MESSAGE_ENCODING, sid)
        self._chunk_bytes += len(topic) + 64
        self._channels[topic] = (cid, schema_name)
        self._sequence[cid] = 0
        return cid

    def write(self, topic: str, schema_name: str, message: Mapping[str, Any], publish_time_ns: int,
              log_time_ns: int | None = None) -> None:
        """Write one message on ``topic`` (channel made on first use) with schema ``schema_name``.

        ``publish_time_ns``: capture time; ``log_time_ns``: receive time
        (None: the publish time), both int nanoseconds >= 0.
        """
        pub, log = self._times(publish_time_ns, log_time_ns)
        self._add(topic, schema_name, encode_message(message), pub, log)

    def _times(self, publish_time_ns: int, log_time_ns: int | None) -> tuple[int, int]:
        """Checked (publish, log) times; also brings the camera topics before the first message."""
        if self._closed:
            raise RecordingError(f"{self.path} is closed; open a new RecordingWriter")
        pub = int(publish_time_ns)
        log = pub if log_time_ns is None else int(log_time_ns)
        if pub < 0 or log < 0:
            raise RecordingError(f"message times are nanoseconds >= 0, got publish={pub} log={log}")
        if not self._camera_topics_done:
            self._camera_topics_done = True
            self._write_camera_topics(pub)
        return pub, log

    def _add(self, topic: str, schema_name: str, data: bytes, pub: int, log: int) -> None:
        cid = self._channel(topic, schema_name)
        if self._chunk_t0 is None:
            self._chunk_t0 = self._chunk_t1 = log
        elif max(self._chunk_t1, log) - min(self._chunk_t0, log) >= self._chunk_ns:
            self._close_chunk()
            self._chunk_t0 = self._chunk_t1 = log
        else:
            self._chunk_t0, self._chunk_t1 = min(self._chunk_t0, log), max(self._chunk_t1, log)
        seq = self._sequence[cid]
        self._sequence[cid] = (seq + 1) & 0xFFFFFFFF
        self._mcap.add_message(channel_id=cid, log_time=log, data=data, publish_time=pub, sequence=seq)
        self.message_count += 1
        self._chunk_bytes += len(data) + _MSG_OVERHEAD
        if self._chunk_bytes >= self.config.chunk_size:
            self._close_chunk()

    def write_hand3d(self, t_ns: int, xyz: Any, conf: Any, reproj: Any = None, *,
                     log_time_ns: int | None = None, scene: bool = True) -> None:
        """One triangulated hand frame on ``/hand/keypoints`` and, with ``scene``, its skeleton on
        ``/hand/scene``. ``xyz`` (21, 3) metres, world frame, NaN = missing; ``conf``, ``reproj`` (21,)."""
        from collect import messages, topics, viz

        pub, log = self._times(t_ns, log_time_ns)
        reprs = messages.keypoint_reprs(xyz)
        self._add(topics.HAND_3D, "cchp.HandKeypoints3D",
                  messages.hand3d_message_json(pub, xyz, conf, reproj, reprs), pub, log)
        if scene:
            self._add(topics.HAND_SCENE, "foxglove.SceneUpdate", viz.hand_scene_update_json(pub, xyz, reprs),
                      pub, log)

    def write_box(self, t_ns: int, position: Any, quat_xyzw: Any, n_markers: int, reproj_px: float | None,
                  flags: Any = (), *, log_time_ns: int | None = None, viz_topics: bool = True) -> None:
        """One box track on ``/box/track``; for a valid pose, with ``viz_topics``, also ``/box/pose``
        (PoseInFrame) and the world -> box ``/tf``. ``position`` (3,) m, ``quat_xyzw`` (4,), world frame."""
        from collect import messages, topics, viz

        msg = messages.box_track_message(t_ns, position, quat_xyzw, n_markers, reproj_px, flags)
        self.write(topics.BOX_TRACK, "cchp.BoxTrack", msg, t_ns, log_time_ns)
        if viz_topics and msg["valid"]:
            self.write(topics.BOX_POSE, "foxglove.PoseInFrame", viz.box_pose_in_frame(t_ns, position, quat_xyzw),
                       t_ns, log_time_ns)
            self.write(topics.TF, "foxglove.FrameTransform", viz.box_frame_transform(t_ns, position, quat_xyzw),
                       t_ns, log_time_ns)

    def _close_chunk(self) -> None:
        """Finish the open chunk and hand it to the operating system (survives a SIGKILL)."""
        self._mcap.flush()
        self._chunk_bytes = 0
        self._chunk_t0 = None

    def _write_camera_topics(self, t_ns: int) -> None:
        from collect import viz

        assert self.calibration is not None
        for topic, schema_name, msg in viz.camera_messages(t_ns, self.calibration):
            self.write(topic, schema_name, msg, t_ns)

    def add_metadata(self, name: str, values: Mapping[str, str]) -> None:
        """Add a metadata record ``name`` with string keys and values."""
        if not all(isinstance(k, str) and isinstance(v, str) for k, v in values.items()):
            raise RecordingError(f"metadata {name!r}: keys and values must be strings (JSON-encode structures)")
        self._mcap.add_metadata(name, dict(values))
        self._file.flush()

    def add_attachment(self, name: str, data: bytes, media_type: str) -> None:
        """Attach a file (``data`` bytes) under ``name`` with its media type."""
        now = _now_ns() if self._clock_ns is None else int(self._clock_ns())
        self._mcap.add_attachment(create_time=now, log_time=now, name=name, media_type=media_type,
                                  data=bytes(data))
        self._file.flush()

    def close(self, status: str = "ok", detail: str = "") -> None:
        """Finish the file: last chunk, an ``end`` metadata record, indexes, summary, footer. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            ended = _utc_now() if self._clock_ns is None else _utc_from_ns(int(self._clock_ns()))
            self._mcap.add_metadata("end", {"status": status, "detail": detail, "ended_utc": ended,
                                            "messages": str(self.message_count)})
            self._mcap.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()


def _now_ns() -> int:
    import time

    return time.time_ns()


def _utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _utc_from_ns(t_ns: int) -> str:
    return _dt.datetime.fromtimestamp(t_ns / 1e9, tz=_dt.timezone.utc).isoformat(timespec="seconds")


# ----------------------------------------------------------------------------------
# low-level record parsing shared by the reader and `recover`
# ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class RawMessage:
    """A message record as stored: ``data`` is the undecoded payload."""

    channel_id: int
    sequence: int
    log_time: int
    publish_time: int
    data: bytes


@dataclass(frozen=True)
class ChunkHeader:
    """The fixed fields of a Chunk record; ``records_offset`` indexes the content buffer."""

    start_time: int
    end_time: int
    uncompressed_size: int
    uncompressed_crc: int
    compression: str
    records_offset: int
    records_length: int


def parse_chunk_header(content: memoryview | bytes) -> ChunkHeader:
    """Parse the fields of a Chunk record body (after opcode and length). Raises ValueError."""
    if len(content) < 36:
        raise ValueError("chunk record too short")
    start, end, usize, crc, clen = struct.unpack_from("<QQQII", content, 0)
    if clen > 32 or 36 + clen + 8 > len(content):
        raise ValueError("chunk compression field is corrupt")
    compression = bytes(content[32:32 + clen]).decode("ascii")
    (rlen,) = struct.unpack_from("<Q", content, 32 + clen)
    off = 40 + clen
    if compression not in ("", "zstd", "lz4"):
        raise ValueError(f"unknown chunk compression {compression!r}")
    if usize > MAX_CHUNK_BYTES:
        raise ValueError("chunk size field is corrupt")
    return ChunkHeader(start, end, usize, crc, compression, off, rlen)


def decompress_chunk(head: ChunkHeader, payload: bytes | memoryview, *, partial: bool = False) -> bytes:
    """Decompressed records of a chunk. ``partial``: ``payload`` is a cut prefix; return what it yields."""
    if head.compression == "":
        return bytes(payload)
    if head.compression == "zstd":
        import zstandard

        if partial:
            return zstandard.ZstdDecompressor().decompressobj().decompress(bytes(payload))
        return zstandard.ZstdDecompressor().decompress(bytes(payload), max_output_size=head.uncompressed_size)
    import lz4.frame

    if partial:
        return lz4.frame.LZ4FrameDecompressor().decompress(bytes(payload))
    return lz4.frame.decompress(bytes(payload))


def split_records(data: bytes | memoryview, *, strict: bool = True) -> Iterator[tuple[int, memoryview]]:
    """``(opcode, body)`` of each record in ``data``; a cut last record raises ValueError (or ends, if not strict)."""
    view = memoryview(data)
    pos, n = 0, len(view)
    while pos < n:
        if pos + 9 > n:
            if strict:
                raise ValueError("record cut inside its header")
            return
        op, length = struct.unpack_from("<BQ", view, pos)
        if pos + 9 + length > n:
            if strict:
                raise ValueError("record runs past the end of its container")
            return
        yield op, view[pos + 9:pos + 9 + length]
        pos += 9 + length


def parse_message(body: memoryview) -> RawMessage:
    if len(body) < 22:
        raise ValueError("message record too short")
    cid, seq, log, pub = struct.unpack_from("<HIQQ", body, 0)
    return RawMessage(cid, seq, log, pub, bytes(body[22:]))


def _read_record(cls: Any, body: memoryview) -> Any:
    from mcap.data_stream import ReadDataStream

    return cls.read(ReadDataStream(io.BytesIO(bytes(body))))


def parse_schema(body: memoryview) -> Any:
    from mcap.records import Schema

    return _read_record(Schema, body)


def parse_channel(body: memoryview) -> Any:
    from mcap.records import Channel

    return _read_record(Channel, body)


def attachment_from_body(body: memoryview) -> tuple[str, str, bytes]:
    """``(name, media_type, data)`` of an Attachment record body; ValueError on a CRC mismatch."""
    from mcap.records import Attachment

    att = _read_record(Attachment, body)
    (crc,) = struct.unpack_from("<I", body, len(body) - 4)
    if crc and zlib.crc32(body[:-4]) != crc:
        raise ValueError(f"attachment {att.name!r} fails its CRC check")
    return att.name, att.media_type, bytes(att.data)


# ----------------------------------------------------------------------------------
# the reader
# ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Message:
    """One decoded message. Times are int nanoseconds; ``data`` is the JSON object (null = missing)."""

    topic: str
    schema_name: str
    publish_time_ns: int
    log_time_ns: int
    data: dict
    sequence: int = 0


@dataclass(frozen=True)
class _ChunkRef:
    start_time: int
    end_time: int
    offset: int
    length: int
    compression: str
    uncompressed_size: int


@dataclass(eq=False)
class Recording:
    """An opened, indexed recording (use :func:`open_recording`)."""

    path: Path
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, bytes]
    attachment_types: dict[str, str]
    channels: dict[int, tuple[str, str]]  # channel id -> (topic, schema name)
    counts: dict[int, int]
    chunks: list[_ChunkRef]
    library: str = ""
    data_end: int = 0
    data_crc: int = 0
    _hash: str | None = field(default=None, repr=False)

    @property
    def calibration(self) -> Calibration | None:
        raw = self.attachments.get("calibration.json")
        if raw is None:
            return None
        try:
            return Calibration.from_dict(json.loads(raw))
        except (ValueError, UnicodeDecodeError) as e:
            raise RecordingError(f"{self.path}: calibration.json attachment is not valid JSON: {e}") from e

    @property
    def protocol(self) -> Protocol | None:
        raw = self.attachments.get("protocol.json")
        if raw is None:
            return None
        try:
            return Protocol.from_dict(json.loads(raw))
        except (ValueError, UnicodeDecodeError) as e:
            raise RecordingError(f"{self.path}: protocol.json attachment is not valid JSON: {e}") from e

    def topics(self) -> dict[str, tuple[str, int]]:
        """``{topic: (schema_name, message_count)}``, sorted by topic."""
        out: dict[str, tuple[str, int]] = {}
        for cid, (topic, schema_name) in sorted(self.channels.items(), key=lambda kv: kv[1][0]):
            prev = out.get(topic, (schema_name, 0))[1]
            out[topic] = (schema_name, prev + self.counts.get(cid, 0))
        return out

    def time_range_ns(self) -> tuple[int, int] | None:
        """(first, last) log time over all chunks, or None for an empty recording."""
        if not self.chunks:
            return None
        return min(c.start_time for c in self.chunks), max(c.end_time for c in self.chunks)

    def raw_messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                     end_ns: int | None = None) -> Iterator[tuple[str, str, RawMessage]]:
        """``(topic, schema_name, RawMessage)`` in log-time order, undecoded payloads."""
        wanted = None if topics is None else {cid for cid, (t, _) in self.channels.items() if t in set(topics)}
        lo = -1 if start_ns is None else int(start_ns)
        hi = 1 << 64 if end_ns is None else int(end_ns)
        refs = sorted((c for c in self.chunks if c.end_time >= lo and c.start_time < hi),
                      key=lambda c: (c.start_time, c.offset))
        with open(self.path, "rb") as f:
            for group in _overlapping_groups(refs):
                streams = [self._chunk_messages(f, ref, wanted, lo, hi) for ref in group]
                merged = streams[0] if len(streams) == 1 else heapq.merge(*streams, key=lambda m: m.log_time)
                for m in merged:
                    topic, schema_name = self.channels[m.channel_id]
                    yield topic, schema_name, m

    def _chunk_messages(self, f: Any, ref: _ChunkRef, wanted: set[int] | None, lo: int, hi: int) -> list[RawMessage]:
        f.seek(ref.offset)
        rec = f.read(ref.length)
        try:
            if len(rec) != ref.length or rec[0] != _OP_CHUNK:
                raise ValueError("chunk index points at no chunk")
            body = memoryview(rec)[9:]
            head = parse_chunk_header(body)
            if (head.compression, head.uncompressed_size) != (ref.compression, ref.uncompressed_size):
                raise ValueError("chunk header disagrees with the chunk index")
            if head.records_offset + head.records_length > len(body):
                raise ValueError("chunk data runs past the record")
            data = decompress_chunk(head, body[head.records_offset:head.records_offset + head.records_length])
            if head.uncompressed_crc and zlib.crc32(data) != head.uncompressed_crc:
                raise ValueError("chunk fails its CRC check")
            out = []
            for op, rb in split_records(data):
                if op == _OP_MESSAGE:
                    m = parse_message(rb)
                    if (wanted is None or m.channel_id in wanted) and lo <= m.log_time < hi:
                        if m.channel_id not in self.channels:
                            raise ValueError(f"message on unknown channel {m.channel_id}")
                        out.append(m)
        except Exception as e:  # zstd/lz4/struct/decode errors all mean a corrupt chunk
            raise RecordingError(f"{self.path}: corrupt chunk at byte {ref.offset} ({e}); "
                                 f"run `cchp collect recover {self.path} -o FIXED.mcap`") from e
        out.sort(key=lambda m: m.log_time)
        return out

    def messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                 end_ns: int | None = None) -> Iterator[Message]:
        """Decoded messages on ``topics`` (all if None) with ``start_ns <= log_time < end_ns``, in log-time order."""
        for topic, schema_name, m in self.raw_messages(topics, start_ns, end_ns):
            try:
                data = json.loads(m.data)
            except (ValueError, UnicodeDecodeError) as e:
                raise RecordingError(f"{self.path}: message on {topic} at {m.log_time} ns is not JSON: {e}") from e
            yield Message(topic, schema_name, m.publish_time, m.log_time, data, m.sequence)

    def verify(self) -> None:
        """Check the CRC of the whole data section (every record before the summary). Raises RecordingError."""
        if not self.data_crc:
            return
        crc = 0
        with open(self.path, "rb") as f:
            remaining = self.data_end
            while remaining > 0:
                block = f.read(min(remaining, 1 << 22))
                if not block:
                    break
                crc = zlib.crc32(block, crc)
                remaining -= len(block)
        if crc != self.data_crc:
            raise RecordingError(f"{self.path}: data section fails its CRC check (corrupt file); "
                                 f"run `cchp collect recover {self.path} -o FIXED.mcap`")

    def content_hash(self) -> str:
        """``"sha256:<hex>"`` of the file bytes (names the recording in annotation files)."""
        if self._hash is None:
            h = hashlib.sha256()
            with open(self.path, "rb") as f:
                for block in iter(lambda: f.read(1 << 20), b""):
                    h.update(block)
            self._hash = "sha256:" + h.hexdigest()
        return self._hash


def _overlapping_groups(refs: list[_ChunkRef]) -> Iterator[list[_ChunkRef]]:
    group: list[_ChunkRef] = []
    end = -1
    for r in refs:
        if group and r.start_time > end:
            yield group
            group = []
        group.append(r)
        end = max(end, r.end_time)
    if group:
        yield group


def open_recording(path: str | os.PathLike) -> Recording:
    """Open an indexed recording; raises RecordingError (one line) when it is missing, cut or corrupt."""
    p = Path(path)
    try:
        with open(p, "rb") as f:
            return _open(p, f)
    except FileNotFoundError as e:
        raise RecordingError(f"recording not found: {p}") from e
    except IsADirectoryError as e:
        raise RecordingError(f"{p} is a directory, not a recording") from e
    except RecordingError:
        raise
    except Exception as e:  # struct/unicode/mcap errors in a corrupt summary
        raise RecordingError(f"{p}: corrupt recording ({type(e).__name__}: {e}); "
                             f"run `cchp collect recover {p} -o FIXED.mcap`") from e


def _open(p: Path, f: Any) -> Recording:
    size = os.fstat(f.fileno()).st_size
    fix = f"run `cchp collect recover {p} -o FIXED.mcap`"
    head = f.read(8)
    if head != MAGIC:
        raise RecordingError(f"{p} is not an MCAP recording (bad magic bytes)")
    if size < 8 + _FOOTER_LEN + 8:
        raise RecordingError(f"{p} is truncated ({size} bytes, no footer); {fix}")
    f.seek(size - 8 - _FOOTER_LEN)
    tail = f.read(_FOOTER_LEN + 8)
    if tail[-8:] != MAGIC or tail[0] != _OP_FOOTER or struct.unpack_from("<Q", tail, 1)[0] != 20:
        raise RecordingError(f"{p} is truncated or was left by a killed recorder (no footer); {fix}")
    summary_start, _offsets_start, summary_crc = struct.unpack_from("<QQI", tail, 9)
    footer_pos = size - 8 - _FOOTER_LEN
    if summary_start == 0 or not 8 < summary_start <= footer_pos:
        raise RecordingError(f"{p} has no index (summary section); {fix}")
    f.seek(summary_start)
    summary = f.read(footer_pos - summary_start)
    if summary_crc and zlib.crc32(tail[:25], zlib.crc32(summary)) != summary_crc:
        raise RecordingError(f"{p}: summary section fails its CRC check (corrupt file); {fix}")
    schemas: dict[int, str] = {}
    channels_raw: dict[int, tuple[str, int]] = {}
    counts: dict[int, int] | None = None
    chunks: list[_ChunkRef] = []
    att_index: list[tuple[int, int]] = []
    meta_index: list[tuple[int, int]] = []
    for op, body in split_records(summary):
        if op == _OP_SCHEMA:
            s = parse_schema(body)
            schemas[s.id] = s.name
        elif op == _OP_CHANNEL:
            c = parse_channel(body)
            channels_raw[c.id] = (c.topic, c.schema_id)
        elif op == _OP_STATISTICS:
            from mcap.records import Statistics

            counts = dict(_read_record(Statistics, body).channel_message_counts)
        elif op == _OP_CHUNK_INDEX:
            from mcap.records import ChunkIndex

            ci = _read_record(ChunkIndex, body)
            if ci.chunk_start_offset + ci.chunk_length > summary_start or ci.chunk_start_offset < 8:
                raise RecordingError(f"{p}: chunk index points outside the file; {fix}")
            chunks.append(_ChunkRef(ci.message_start_time, ci.message_end_time, ci.chunk_start_offset,
                                    ci.chunk_length, ci.compression, ci.uncompressed_size))
        elif op == _OP_ATTACHMENT_INDEX:
            off, length = struct.unpack_from("<QQ", body, 0)
            att_index.append((off, length))
        elif op == _OP_METADATA_INDEX:
            off, length = struct.unpack_from("<QQ", body, 0)
            meta_index.append((off, length))
    channels = {cid: (topic, schemas.get(sid, "")) for cid, (topic, sid) in channels_raw.items()}
    if not chunks and counts and sum(counts.values()) > 0:
        raise RecordingError(f"{p} holds messages outside chunks (an unchunked MCAP file); "
                             f"run `cchp collect recover {p} -o CHUNKED.mcap` to rewrite it chunked and indexed")
    metadata, attachments, types = _read_side_records(p, f, summary_start, meta_index, att_index)
    data_end, data_crc = _data_end(f, summary_start)
    f.seek(8)
    library = _header_library(f)
    rec = Recording(p, metadata, attachments, types, channels, counts or {}, chunks, library, data_end, data_crc)
    if counts is None:  # no Statistics record (other writers may omit it): count from the chunks
        for _, _, m in rec.raw_messages():
            rec.counts[m.channel_id] = rec.counts.get(m.channel_id, 0) + 1
    return rec


def _read_side_records(p: Path, f: Any, limit: int, meta_index: list[tuple[int, int]],
                       att_index: list[tuple[int, int]]) -> tuple[dict, dict, dict]:
    from mcap.records import Metadata

    metadata: dict[str, dict[str, str]] = {}
    attachments: dict[str, bytes] = {}
    types: dict[str, str] = {}
    for (off, length), op in [(m, _OP_METADATA) for m in meta_index] + [(a, _OP_ATTACHMENT) for a in att_index]:
        if off < 8 or off + length > limit or length < 9:
            raise RecordingError(f"{p}: an index points outside the data section (corrupt file)")
        f.seek(off)
        rec = f.read(length)
        if rec[0] != op:
            raise RecordingError(f"{p}: an index points at the wrong record (corrupt file)")
        body = memoryview(rec)[9:]
        if op == _OP_METADATA:
            m = _read_record(Metadata, body)
            metadata[m.name] = dict(m.metadata)
        else:
            try:
                name, media_type, data = attachment_from_body(body)
            except ValueError as e:
                raise RecordingError(f"{p}: {e} (corrupt file)") from e
            attachments[name], types[name] = data, media_type
    return metadata, attachments, types


def _data_end(f: Any, summary_start: int) -> tuple[int, int]:
    """(offset of the DataEnd record, its data-section CRC) — (offset, 0) when absent."""
    pos = summary_start - 13
    if pos < 8:
        return summary_start, 0
    f.seek(pos)
    rec = f.read(13)
    if rec[0] != _OP_DATA_END or struct.unpack_from("<Q", rec, 1)[0] != 4:
        return summary_start, 0
    return pos, struct.unpack_from("<I", rec, 9)[0]


def _header_library(f: Any) -> str:
    rec = f.read(9)
    if len(rec) < 9 or rec[0] != _OP_HEADER:
        return ""
    length = struct.unpack_from("<Q", rec, 1)[0]
    body = f.read(min(length, 1 << 16))
    try:
        (plen,) = struct.unpack_from("<I", body, 0)
        (llen,) = struct.unpack_from("<I", body, 4 + plen)
        return bytes(body[8 + plen:8 + plen + llen]).decode("utf-8", "replace")
    except struct.error:
        return ""
