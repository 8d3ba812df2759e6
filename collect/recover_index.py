"""What a damaged MCAP file held, by its own summary: the chunks its index lists and their messages.

A complete file ends with a summary (chunk indexes, statistics) covered by the
footer's CRC. When that CRC holds, the summary says exactly which chunks the
data section had, where they start, their log-time span and (through the
message index records each chunk index points at) how many messages each held;
``recover`` compares it with what it could keep, so a chunk it could not even
find is still reported, with its messages and time span.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

from collect import mcap_parse as R


@dataclass(frozen=True)
class IndexedChunk:
    """One chunk as the summary lists it: ``offset`` in the file, log-time span (ns), ``messages`` (-1 unknown)."""

    offset: int
    start_ns: int
    end_ns: int
    messages: int


@dataclass(frozen=True)
class FileIndex:
    """The summary's chunk list and the statistics' message count (None when the file has no statistics)."""

    chunks: tuple[IndexedChunk, ...]
    message_count: int | None


def _footer(view: memoryview) -> tuple[int, int] | None:
    """``(summary start, footer offset)`` when the file ends in a footer whose summary CRC holds."""
    n = len(view)
    fpos = n - 8 - R.FOOTER_LEN
    if fpos < 8 or bytes(view[n - 8:]) != R.MAGIC or view[fpos] != R.OP_FOOTER:
        return None
    summary_start, _, crc = struct.unpack_from("<QQI", view, fpos + 9)
    if not 8 < summary_start <= fpos or crc == 0 or zlib.crc32(view[summary_start:fpos + 25]) != crc:
        return None
    return summary_start, fpos


def _index_messages(view: memoryview, offsets: dict[int, int], chunk_end: int) -> int:
    """Messages the chunk's message index records announce (-1 when one of them does not read back)."""
    total = 0
    for channel, off in offsets.items():
        if not chunk_end <= off <= len(view) - 15:
            return -1
        op, length, cid, nbytes = struct.unpack_from("<BQHI", view, off)
        if op != R.OP_MESSAGE_INDEX or cid != channel or nbytes != length - 6 or nbytes % 16:
            return -1
        total += nbytes // 16
    return total


def read_index(view: memoryview) -> FileIndex | None:
    """The file's own account of its chunks (module docstring); None without a CRC-checked summary."""
    from mcap.records import ChunkIndex, Statistics

    found = _footer(view)
    if found is None:
        return None
    start, fpos = found
    chunks, count = [], None
    try:
        for op, body in R.split_records(view[start:fpos]):
            if op == R.OP_CHUNK_INDEX:
                ci = R.read_record(ChunkIndex, body)
                end = ci.chunk_start_offset + ci.chunk_length
                chunks.append(IndexedChunk(ci.chunk_start_offset, ci.message_start_time, ci.message_end_time,
                                           _index_messages(view, dict(ci.message_index_offsets), end)))
            elif op == R.OP_STATISTICS:
                count = R.read_record(Statistics, body).message_count
    except Exception:  # a summary that passes its CRC but does not parse: not this writer's; use none of it
        return None
    return FileIndex(tuple(chunks), count)
