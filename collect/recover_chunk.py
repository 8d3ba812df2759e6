"""Reading one Chunk record of a damaged MCAP file, repairing its header where the data proves it.

A Chunk record is ``opcode (1) | record length (8) | message start time (8) |
message end time (8) | uncompressed size (8) | uncompressed CRC (4) |
compression length (4) | compression (n) | compressed size (8) | records``.
A damaged header byte makes a reader lose the chunk (and, for the length or
the opcode, its place in the file) although its data is intact. So
:func:`read_chunk` tries every reading of the header that a single damaged
field allows (the record length from the compressed size or the other way
round; the compression from its known names ``zstd``, ``lz4``, ``""``; any
opcode) and keeps the chunk only when its decompressed records pass the
chunk's CRC: the repair is then proven, and the fields that disagreed are
reported. Times and sizes that are not covered by the CRC are taken from the
messages themselves. A chunk without a CRC (other writers) is kept only when
its header is self-consistent and its records parse.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field

from collect import mcap_parse as R

_COMPRESSIONS = ("zstd", "lz4", "")
_FIXED = 40  # start, end, uncompressed size, crc, compression length, then (after the name) compressed size


@dataclass
class ChunkRead:
    """What :func:`read_chunk` found at ``offset``: ``end`` (offset after the record, None when its extent is
    unknown), the decoded ``records`` (schemas, channels, messages) when ``ok``, the header fields it had to
    repair, and ``reason`` when not ``ok``. ``start_ns``/``end_ns``: the header's time range when plausible."""

    offset: int
    end: int | None = None
    ok: bool = False
    records: tuple[Sequence, Sequence, Sequence] = ((), (), ())
    repaired: list[str] = field(default_factory=list)
    reason: str = ""
    start_ns: int = 0
    end_ns: int = 0
    consistent: bool = False


def _compressions(body: memoryview) -> list[tuple[int, str, bool]]:
    """Readings of the compression field: ``(name length, name, as stored)``."""
    (clen,) = struct.unpack_from("<I", body, 28)
    out = []
    if clen <= 8 and 32 + clen <= len(body):
        stored = bytes(body[32:32 + clen])
        if stored.decode("ascii", "replace") in _COMPRESSIONS:
            out.append((clen, stored.decode("ascii"), True))
        else:
            out += [(clen, c, False) for c in _COMPRESSIONS if len(c) == clen]  # the name itself damaged
    for c in _COMPRESSIONS:
        if (len(c), c, True) not in out and bytes(body[32:32 + len(c)]) == c.encode():
            out.append((len(c), c, False))  # the length field damaged
    return out


def _layouts(view: memoryview, pos: int) -> list[tuple[int, str, int, int, list[str]]]:
    """Candidate ``(name length, compression, compressed size, record length, repaired fields)``."""
    n = len(view)
    (length,) = struct.unpack_from("<Q", view, pos + 1)
    body = view[pos + 9:]  # the header fields are read from here; every length is checked against the file
    if len(body) < _FIXED + 4:
        return []
    out = []
    for clen, comp, stored in _compressions(body):
        fixed = [] if stored else ["compression"]
        off = _FIXED + clen
        if off > len(body):
            continue
        (rlen,) = struct.unpack_from("<Q", body, off - 8)
        if off + rlen == length:
            out.append((clen, comp, rlen, length, fixed))
            continue
        if pos + 9 + length <= n and length >= off:
            out.append((clen, comp, length - off, length, fixed + ["compressed size"]))
        if pos + 9 + off + rlen <= n:
            out.append((clen, comp, rlen, off + rlen, fixed + ["record length"]))
    return out


def _decompress(comp: str, payload: memoryview, usize: int) -> bytes:
    """Decompressed records; without trusting ``usize`` when the exact call fails."""
    head = R.ChunkHeader(0, 0, min(usize, R.MAX_CHUNK_BYTES), 0, comp, 0, len(payload))
    try:
        return R.decompress_chunk(head, payload)
    except Exception:  # a damaged size field: stream the whole payload instead
        return R.decompress_chunk(head, payload, partial=True)


def chunk_records(data: bytes, strict: bool = True) -> tuple[list, list, list]:
    """``(schemas, channels, messages)`` of a chunk's decompressed records (ValueError on broken records)."""
    schemas, channels, messages = [], [], []
    for op, rb in R.split_records(data, strict=strict):
        if op == R.OP_MESSAGE:
            messages.append(R.parse_message(rb))
        elif op == R.OP_SCHEMA:
            schemas.append(R.parse_schema(rb))
        elif op == R.OP_CHANNEL:
            channels.append(R.parse_channel(rb))
    return schemas, channels, messages


def _try(view: memoryview, pos: int, layout, op_ok: bool) -> ChunkRead | None:
    """Decode one candidate layout; a ChunkRead when its CRC (or, without one, its layout) proves it."""
    clen, comp, rlen, length, repaired = layout
    if pos + 9 + length > len(view):
        return None
    body = view[pos + 9:pos + 9 + length]
    start, end, usize, crc = struct.unpack_from("<QQQI", body, 0)
    off = _FIXED + clen
    try:
        data = _decompress(comp, body[off:off + rlen], usize)
        records = chunk_records(data)
    except Exception:
        return None
    if crc == 0 and (repaired or not op_ok):
        return None  # nothing proves a repair of a chunk without a CRC
    if crc and zlib.crc32(data) != crc:
        return None
    fixed = repaired + ([] if op_ok else ["opcode"]) + ([] if len(data) == usize else ["uncompressed size"])
    logs = [m.log_time for m in records[2]]
    if logs and (start, end) != (0, 0):  # some writers leave the times at 0
        fixed += [f for f, a, b in (("message start time", start, min(logs)), ("message end time", end, max(logs)))
                  if a != b]
    t0, t1 = (min(logs), max(logs)) if logs else (start, end)
    return ChunkRead(pos, pos + 9 + length, True, records, fixed, "", t0, t1, True)


def _next_ok(view: memoryview, end: int) -> bool:
    """A record can start at ``end``: the end of the file, or a known opcode whose record fits in the file."""
    n = len(view)
    if end == n:
        return True
    if end + 9 > n or not 0x01 <= view[end] <= 0x0F:
        return False
    (length,) = struct.unpack_from("<Q", view, end + 1)
    return end + 9 + length <= n


def _stored(layouts) -> tuple | None:
    """The layout as written (no field repaired), if the header is self-consistent."""
    return next((lay for lay in layouts if not lay[4]), None)


def looks_like_chunk(view: memoryview, pos: int) -> bool:
    """True when the record at ``pos`` (whatever its opcode) has a self-consistent chunk header that fits in
    the file: a known compression name (an uncompressed chunk: equal sizes) and ordered times."""
    try:
        stored = _stored(_layouts(view, pos))
        if stored is None or pos + 9 + stored[3] > len(view):
            return False
        start, end, usize = struct.unpack_from("<QQQ", view, pos + 9)
        return start <= end and (stored[1] != "" or usize == stored[2])
    except struct.error:
        return False


def _why(view: memoryview, pos: int, layout) -> str:
    """Why the self-consistent chunk at ``pos`` cannot be kept."""
    clen, comp, rlen, length, _ = layout
    body = view[pos + 9:pos + 9 + length]
    usize, crc = struct.unpack_from("<QI", body, 16)
    try:
        data = _decompress(comp, body[_FIXED + clen:_FIXED + clen + rlen], usize)
    except Exception as e:
        return f"does not decompress ({type(e).__name__}: {e})"[:200]
    if crc and zlib.crc32(data) != crc:
        return "fails its CRC check (its data or its CRC field is damaged)"
    return "its records do not parse"


def read_chunk(view: memoryview, pos: int) -> ChunkRead:
    """The chunk record at ``pos`` (module docstring): kept when proven, else why not and, where the header
    is self-consistent, where it ends (``end``) and its time range."""
    n = len(view)
    if pos + 9 + _FIXED > n:
        return ChunkRead(pos, None, reason="cut inside its header")
    try:
        layouts = _layouts(view, pos)
    except struct.error:
        layouts = []
    op_ok = view[pos] == R.OP_CHUNK
    proven = []
    for lay in layouts:
        got = _try(view, pos, lay, op_ok)
        if got is not None and got.end is not None and _next_ok(view, got.end):
            return got
        if got is not None:
            proven.append(got)
    if proven:  # every proven reading ends where no record starts: keep the data, the scan resynchronises
        return proven[0]
    stored = _stored(layouts)
    if stored is None or pos + 9 + stored[3] > n:
        return ChunkRead(pos, None, reason="its header is damaged beyond repair")
    start, end = struct.unpack_from("<QQ", view, pos + 9)
    times = (start, end) if start <= end else (0, 0)
    return ChunkRead(pos, pos + 9 + stored[3], False, reason=_why(view, pos, stored), start_ns=times[0],
                     end_ns=times[1], consistent=True)
