"""Reading a recording: :func:`open_recording` and the indexed :class:`Recording`.

The summary section (footer, statistics, chunk/metadata/attachment indexes)
is read and CRC-checked when the file is opened; chunks are decompressed,
CRC-checked and merged in log-time order only while messages are iterated.
Every failure is one :class:`~collect.mcap_parse.RecordingError` line that
says how to repair the file (``cchp collect recover``).
"""

from __future__ import annotations

import heapq
import json
import os
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cchp.core.errors import DataError
from cchp.core.files import file_sha256
from collect.geometry import Calibration
from collect.mcap_parse import (
    FOOTER_LEN,
    MAGIC,
    OP_ATTACHMENT,
    OP_ATTACHMENT_INDEX,
    OP_CHANNEL,
    OP_CHUNK,
    OP_CHUNK_INDEX,
    OP_DATA_END,
    OP_FOOTER,
    OP_HEADER,
    OP_MESSAGE,
    OP_METADATA,
    OP_METADATA_INDEX,
    OP_SCHEMA,
    OP_STATISTICS,
    RawMessage,
    RecordingError,
    attachment_from_body,
    decompress_chunk,
    parse_channel,
    parse_chunk_header,
    parse_message,
    parse_schema,
    read_record,
    split_records,
)
from collect.protocol import Protocol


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
        except RecordingError:
            raise
        except DataError as e:
            raise RecordingError(f"{self.path}: calibration.json attachment: {e}") from e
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
            if len(rec) != ref.length or rec[0] != OP_CHUNK:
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
                if op == OP_MESSAGE:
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
            self._hash = file_sha256(self.path)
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
    if size < 8 + FOOTER_LEN + 8:
        raise RecordingError(f"{p} is truncated ({size} bytes, no footer); {fix}")
    f.seek(size - 8 - FOOTER_LEN)
    tail = f.read(FOOTER_LEN + 8)
    if tail[-8:] != MAGIC or tail[0] != OP_FOOTER or struct.unpack_from("<Q", tail, 1)[0] != 20:
        raise RecordingError(f"{p} is truncated or was left by a killed recorder (no footer); {fix}")
    summary_start, _offsets_start, summary_crc = struct.unpack_from("<QQI", tail, 9)
    footer_pos = size - 8 - FOOTER_LEN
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
        if op == OP_SCHEMA:
            s = parse_schema(body)
            schemas[s.id] = s.name
        elif op == OP_CHANNEL:
            c = parse_channel(body)
            channels_raw[c.id] = (c.topic, c.schema_id)
        elif op == OP_STATISTICS:
            from mcap.records import Statistics

            counts = dict(read_record(Statistics, body).channel_message_counts)
        elif op == OP_CHUNK_INDEX:
            from mcap.records import ChunkIndex

            ci = read_record(ChunkIndex, body)
            if ci.chunk_start_offset + ci.chunk_length > summary_start or ci.chunk_start_offset < 8:
                raise RecordingError(f"{p}: chunk index points outside the file; {fix}")
            chunks.append(_ChunkRef(ci.message_start_time, ci.message_end_time, ci.chunk_start_offset,
                                    ci.chunk_length, ci.compression, ci.uncompressed_size))
        elif op == OP_ATTACHMENT_INDEX:
            off, length = struct.unpack_from("<QQ", body, 0)
            att_index.append((off, length))
        elif op == OP_METADATA_INDEX:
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
    for (off, length), op in [(m, OP_METADATA) for m in meta_index] + [(a, OP_ATTACHMENT) for a in att_index]:
        if off < 8 or off + length > limit or length < 9:
            raise RecordingError(f"{p}: an index points outside the data section (corrupt file)")
        f.seek(off)
        rec = f.read(length)
        if rec[0] != op:
            raise RecordingError(f"{p}: an index points at the wrong record (corrupt file)")
        body = memoryview(rec)[9:]
        if op == OP_METADATA:
            m = read_record(Metadata, body)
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
    if rec[0] != OP_DATA_END or struct.unpack_from("<Q", rec, 1)[0] != 4:
        return summary_start, 0
    return pos, struct.unpack_from("<I", rec, 9)[0]


def _header_library(f: Any) -> str:
    rec = f.read(9)
    if len(rec) < 9 or rec[0] != OP_HEADER:
        return ""
    length = struct.unpack_from("<Q", rec, 1)[0]
    body = f.read(min(length, 1 << 16))
    try:
        (plen,) = struct.unpack_from("<I", body, 0)
        (llen,) = struct.unpack_from("<I", body, 4 + plen)
        return bytes(body[8 + plen:8 + plen + llen]).decode("utf-8", "replace")
    except struct.error:
        return ""
