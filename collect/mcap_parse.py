"""The MCAP record layout and the low-level parsing shared by the reader and ``collect.recover``.

Opcodes and fixed sizes of the MCAP records the toolkit writes and reads,
the error every reading step raises (:class:`RecordingError`), and parsers
that take a record *body* (the bytes after its 1-byte opcode and 8-byte
length) or a chunk's decompressed records. Parsers raise ValueError on
malformed input; their callers turn it into a :class:`RecordingError` that
says what to do. No file access here: callers own the file.
"""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from cchp.core.errors import DataError

#: the 8 bytes that open and close every MCAP file
MAGIC = b"\x89MCAP0\r\n"
#: record opcodes (MCAP specification)
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_ATTACHMENT, OP_ATTACHMENT_INDEX = 0x07, 0x08, 0x09, 0x0A
OP_STATISTICS, OP_METADATA, OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = 0x0B, 0x0C, 0x0D, 0x0E, 0x0F
#: bytes of a Footer record (opcode, length, summary start, summary-offset start, summary CRC)
FOOTER_LEN = 1 + 8 + 20
#: largest decompressed chunk a reader accepts (guards against corrupt size fields)
MAX_CHUNK_BYTES = 1 << 31


class RecordingError(DataError):
    """A recording file is missing, truncated, corrupt or not a toolkit recording."""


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
    """The Message record in ``body`` (payload copied). Raises ValueError when it is too short."""
    if len(body) < 22:
        raise ValueError("message record too short")
    cid, seq, log, pub = struct.unpack_from("<HIQQ", body, 0)
    return RawMessage(cid, seq, log, pub, bytes(body[22:]))


def read_record(cls: Any, body: memoryview) -> Any:
    """Parse ``body`` as the ``mcap.records`` class ``cls`` (for the rare records: schema, metadata, ...)."""
    from mcap.data_stream import ReadDataStream

    return cls.read(ReadDataStream(io.BytesIO(bytes(body))))


def parse_schema(body: memoryview) -> Any:
    """The ``mcap.records.Schema`` in a Schema record body."""
    from mcap.records import Schema

    return read_record(Schema, body)


def parse_channel(body: memoryview) -> Any:
    """The ``mcap.records.Channel`` in a Channel record body."""
    from mcap.records import Channel

    return read_record(Channel, body)


def attachment_from_body(body: memoryview) -> tuple[str, str, bytes]:
    """``(name, media_type, data)`` of an Attachment record body; ValueError on a CRC mismatch."""
    from mcap.records import Attachment

    att = read_record(Attachment, body)
    (crc,) = struct.unpack_from("<I", body, len(body) - 4)
    if crc and zlib.crc32(body[:-4]) != crc:
        raise ValueError(f"attachment {att.name!r} fails its CRC check")
    return att.name, att.media_type, bytes(att.data)
