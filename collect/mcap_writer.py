"""The low-level MCAP writer of a recording: chunk building, indexes, summary, and message encoding.

:class:`McapStream` writes the records; :class:`collect.recording.RecordingWriter`
decides when chunks close and what goes in them. :func:`encode_message` is the
one JSON encoding of every message (NaN -> ``null``).
"""

from __future__ import annotations

import math
import struct
import zlib
from collections.abc import Mapping
from typing import Any

import orjson

from collect.mcap_parse import (
    MAGIC,
    OP_ATTACHMENT_INDEX,
    OP_CHANNEL,
    OP_CHUNK_INDEX,
    OP_FOOTER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_METADATA_INDEX,
    OP_SCHEMA,
    OP_STATISTICS,
)

#: bytes a message record adds to a chunk besides its payload (opcode, length, fixed fields)
MSG_OVERHEAD = 1 + 8 + 2 + 4 + 8 + 8
_MESSAGE_HEAD = struct.Struct("<BQHIQQ").pack  # opcode, record length, channel, sequence, log and publish time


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


class McapStream:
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
        self._first: int | None = None
        self._last: int | None = None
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
        index = self._index.get(channel_id)
        if index is None:
            index = self._index[channel_id] = []
        index.append((log_time, len(buf)))
        buf += _MESSAGE_HEAD(OP_MESSAGE, 22 + len(data), channel_id, sequence, log_time, publish_time)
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
            idx += struct.pack(f"<BQHI{2 * n}Q", OP_MESSAGE_INDEX, 6 + 16 * n, cid, 16 * n, *flat)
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
        groups = [(OP_SCHEMA, self._schemas), (OP_CHANNEL, self._channels), (OP_STATISTICS, [stats]),
                  (OP_CHUNK_INDEX, self._chunk_indexes), (OP_ATTACHMENT_INDEX, self._att_indexes),
                  (OP_METADATA_INDEX, self._meta_indexes)]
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
        head = struct.pack("<BQQQ", OP_FOOTER, 20, summary_start, offsets_start)
        crc = zlib.crc32(head, zlib.crc32(bytes(summary)))
        self._emit(bytes(summary), crc=False)
        self._emit(self._record(Footer(summary_start=summary_start, summary_offset_start=offsets_start,
                                       summary_crc=crc)), crc=False)
        self._emit(MAGIC, crc=False)
