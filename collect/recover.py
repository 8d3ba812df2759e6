"""Salvage a cut, killed or corrupt MCAP file into a valid, indexed one, and say exactly what was lost.

Works on any chunked (or unchunked) MCAP file, not only the toolkit's: the
input is walked record by record from the start. Every chunk that
decompresses and passes its CRC is kept whole, also when a damaged header
field (opcode, record length, times, sizes, compression) had to be repaired
to read it (:mod:`collect.recover_chunk`; the repair is proven by the CRC
and reported). A chunk that cannot be kept is reported with its offset,
reason, messages (from the message index records that follow it) and
log-time span; where the framing itself is broken the scan resynchronises on
the next valid chunk record. When the file's summary is intact (CRC
checked), it is the reference (:mod:`collect.recover_index`): every chunk it
lists that was not kept is reported lost, with its message count and time
span, even one the scan never found. A chunk cut by the end of the file
gives the messages its readable prefix decompresses to (reported as
unverified: no CRC can cover them). Schemas, channels, metadata and
(CRC-checked) attachments are carried over; a ``recovery`` metadata record
names the source file and what was lost. The output is written to a
temporary name and moved into place, so it is either complete or absent.
"""

from __future__ import annotations

import mmap
import os
import struct
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, cast

from cchp.core.files import atomic_open
from cchp.core.public import software_version
from collect import mcap_parse as R
from collect.mcap_parse import RecordingError
from collect.recording import _utc_now
from collect.recover_chunk import chunk_records, looks_like_chunk, read_chunk
from collect.recover_index import FileIndex, read_index

_VALID_OPS = set(range(0x01, 0x10))


@dataclass
class LostChunk:
    """A chunk that could not be used: ``offset`` in the input, log-time range (ns), messages it held
    (-1 if unknown), why, and where the numbers come from (``span_from``: chunk index, chunk header,
    message index or unknown)."""

    offset: int
    start_ns: int
    end_ns: int
    messages: int
    reason: str
    span_from: str = "chunk header"

    @property
    def seconds(self) -> float | None:
        """Log-time span of the lost messages, seconds (None when unknown)."""
        return None if self.span_from == "unknown" else (self.end_ns - self.start_ns) / 1e9


@dataclass
class RecoveryReport:
    """What ``recover`` kept and what it lost (JSON-able with :meth:`to_dict`).

    ``repaired_chunks``: chunks kept after a damaged header field was repaired (``offset``, ``fields``,
    ``messages``); ``messages_expected``: the input summary's message count (None without an intact
    summary); ``index_used``: whether that summary was the reference for the lost chunks.
    """

    input: str
    output: str
    input_bytes: int
    had_footer: bool = False
    chunks_recovered: int = 0
    messages_recovered: int = 0
    messages_unverified: int = 0
    messages_lost_known: int = 0
    messages_orphaned: int = 0
    messages_expected: int | None = None
    lost_chunks: list[LostChunk] = field(default_factory=list)
    repaired_chunks: list[dict[str, Any]] = field(default_factory=list)
    cut_chunk_offset: int | None = None
    bytes_unread: int = 0
    resyncs: int = 0
    index_used: bool = False
    attachments_recovered: int = 0
    attachments_lost: int = 0
    metadata_records: int = 0
    topics: dict[str, int] = field(default_factory=dict)
    time_range_ns: tuple[int, int] | None = None

    @property
    def lossless(self) -> bool:
        """True when the input was complete and nothing was dropped (repaired headers lose nothing)."""
        return (self.had_footer and not self.lost_chunks and self.cut_chunk_offset is None
                and self.messages_orphaned == 0 and self.attachments_lost == 0 and self.bytes_unread == 0)

    @property
    def lost_seconds(self) -> float:
        """Summed log-time span of the lost chunks whose span is known, seconds."""
        return sum(c.seconds or 0.0 for c in self.lost_chunks)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for c, lc in zip(d["lost_chunks"], self.lost_chunks):
            c["seconds"] = lc.seconds
        d["lossless"] = self.lossless
        d["lost_seconds"] = self.lost_seconds
        return d


@dataclass
class _State:
    schemas: dict[int, Any] = field(default_factory=dict)
    channels: dict[int, Any] = field(default_factory=dict)
    messages: list[R.RawMessage] = field(default_factory=list)
    metadata: list[tuple[str, dict[str, str]]] = field(default_factory=list)
    attachments: list[tuple[int, int, str, str, bytes]] = field(default_factory=list)
    profile: str = ""
    pending_index: LostChunk | None = None
    kept: set[int] = field(default_factory=set)


def recover(src: str | os.PathLike, out: str | os.PathLike, *, overwrite: bool = False,
            on_progress: Callable[[int, int], None] | None = None) -> RecoveryReport:
    """Salvage ``src`` into a new indexed MCAP file ``out``; returns what was kept and lost.

    ``on_progress(bytes_scanned, total_bytes)`` is called as the scan advances (for a progress bar).
    """
    src_p, out_p = Path(src), Path(out)
    if not src_p.is_file():
        raise RecordingError(f"input recording not found: {src_p}")
    if out_p.exists() and (out_p.resolve() == src_p.resolve() or not overwrite):
        raise RecordingError(f"output {out_p} exists; recover never overwrites (pass --force to replace it, "
                             "never the input itself)")
    with open(src_p, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if size < 8:
            raise RecordingError(f"{src_p} is too short to be an MCAP file ({size} bytes)")
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            view = memoryview(mm)
            try:
                if bytes(view[:8]) != R.MAGIC:
                    raise RecordingError(f"{src_p} is not an MCAP file (bad magic bytes)")
                report = RecoveryReport(str(src_p), str(out_p), size)
                state = _State()
                _scan(view, state, report, on_progress)
                if report.had_footer:
                    _summary_fallback(view, state)
                _account(read_index(view), state, report)
            finally:
                view.release()
    _write(state, report, out_p, src_p)
    return report


def _placed(op: int, length: int, pos: int, n: int) -> bool:
    """Records that may only stand in one place, with one size, stand there (else the byte is damaged)."""
    if op == R.OP_HEADER:
        return pos == 8
    if op == R.OP_FOOTER:
        return length == 20 and pos == n - 8 - R.FOOTER_LEN
    if op == R.OP_DATA_END:
        return length == 4
    return True


def _scan(view: memoryview, st: _State, rep: RecoveryReport,
          on_progress: Callable[[int, int], None] | None = None) -> None:
    n, pos = len(view), 8
    while pos < n:
        if on_progress is not None:
            on_progress(pos, n)
        if pos + 9 > n:
            rep.bytes_unread += n - pos
            return
        op, length = struct.unpack_from("<BQ", view, pos)
        if op == R.OP_CHUNK or looks_like_chunk(view, pos):
            nxt = _chunk(view, pos, st, rep)
            if nxt is None:
                return
            pos = nxt
            continue
        end = pos + 9 + length
        if op not in _VALID_OPS or end > n or not _placed(op, length, pos, n):
            pos = _resync(view, pos, rep)
            continue
        try:
            stop = _handle(op, view[pos + 9:end], st, rep)
        except Exception:  # a corrupt small record (struct, unicode, mcap errors)
            pos = _resync(view, pos, rep)
            continue
        if stop:
            rep.had_footer = op == R.OP_FOOTER or _has_footer(view)
            return
        pos = end


def _handle(op: int, body: memoryview, st: _State, rep: RecoveryReport) -> bool:
    """Process one top-level record other than a chunk; True when the data section ends here."""
    if op != R.OP_MESSAGE_INDEX:
        st.pending_index = None
    if op == R.OP_MESSAGE_INDEX:
        _message_index(body, st.pending_index)
    elif op == R.OP_SCHEMA:
        s = R.parse_schema(body)
        st.schemas.setdefault(s.id, s)
    elif op == R.OP_CHANNEL:
        c = R.parse_channel(body)
        st.channels.setdefault(c.id, c)
    elif op == R.OP_MESSAGE:
        st.messages.append(R.parse_message(body))
    elif op == R.OP_METADATA:
        from mcap.records import Metadata

        m = R.read_record(Metadata, body)
        st.metadata.append((m.name, dict(m.metadata)))
    elif op == R.OP_ATTACHMENT:
        try:
            name, media_type, data = R.attachment_from_body(body)
            log_time, create_time = struct.unpack_from("<QQ", body, 0)
            st.attachments.append((log_time, create_time, name, media_type, data))
        except ValueError:
            rep.attachments_lost += 1
    elif op == R.OP_HEADER:
        (plen,) = struct.unpack_from("<I", body, 0)
        st.profile = bytes(body[4:4 + plen]).decode("utf-8", "replace")
    elif op in (R.OP_DATA_END, R.OP_FOOTER):
        return True
    return False


def _message_index(body: memoryview, lost: LostChunk | None) -> None:
    """A message index record after a lost chunk: count its messages, and take their log times when the
    chunk's header gave none."""
    if lost is None or len(body) < 6:
        return
    (nbytes,) = struct.unpack_from("<I", body, 2)
    k = min(nbytes, len(body) - 6) // 16
    lost.messages = max(lost.messages, 0) + k
    if k:
        logs = struct.unpack_from(f"<{2 * k}Q", body, 6)[::2]
        if lost.span_from in ("unknown", "message index"):
            lo = min(logs) if lost.span_from == "unknown" else min(lost.start_ns, min(logs))
            hi = max(logs) if lost.span_from == "unknown" else max(lost.end_ns, max(logs))
            lost.start_ns, lost.end_ns, lost.span_from = lo, hi, "message index"


def _chunk(view: memoryview, pos: int, st: _State, rep: RecoveryReport) -> int | None:
    """The chunk at ``pos``: kept (header repaired where the CRC proves it), salvaged when cut by the end of
    the file (then None: the data ends), or reported lost; returns where the scan goes on."""
    st.pending_index = None
    got = read_chunk(view, pos)
    if got.ok:
        schemas, channels, messages = got.records
        for s in schemas:
            st.schemas.setdefault(s.id, s)
        for c in channels:
            st.channels.setdefault(c.id, c)
        st.messages.extend(messages)
        st.kept.add(pos)
        rep.chunks_recovered += 1
        if got.repaired:
            rep.repaired_chunks.append({"offset": pos, "fields": got.repaired, "messages": len(messages)})
        return got.end
    (length,) = struct.unpack_from("<Q", view, pos + 1)
    n = len(view)
    if view[pos] == R.OP_CHUNK and pos + 9 + length > n and _cut_chunk_header_ok(view[pos + 9:], length):
        _salvage_cut_chunk(view[pos + 9:], pos, st, rep)
        rep.bytes_unread += n - pos
        return None
    lost = LostChunk(pos, got.start_ns, got.end_ns, -1, got.reason, "chunk header" if got.consistent else "unknown")
    rep.lost_chunks.append(lost)
    if got.end is not None:
        st.pending_index = lost
        return got.end
    return _resync(view, pos, rep)


def _account(index: FileIndex | None, st: _State, rep: RecoveryReport) -> None:
    """With an intact summary: every chunk it lists that was not kept is lost, with the index's numbers."""
    if index is None:
        return
    rep.index_used = True
    rep.messages_expected = index.message_count
    by_offset = {c.offset: c for c in rep.lost_chunks}
    for ic in index.chunks:
        if ic.offset in st.kept:
            continue
        lost = by_offset.get(ic.offset)
        if lost is None:
            lost = LostChunk(ic.offset, 0, 0, -1, "not readable where the index puts it (damaged framing)")
            rep.lost_chunks.append(lost)
        lost.start_ns, lost.end_ns, lost.span_from = ic.start_ns, ic.end_ns, "chunk index"
        if ic.messages >= 0:
            lost.messages = ic.messages
    rep.lost_chunks.sort(key=lambda c: c.offset)


def _cut_chunk_header_ok(body: memoryview, length: int) -> bool:
    """True when a chunk running past the end of the file has a self-consistent header (a real cut)."""
    try:
        head = R.parse_chunk_header(body)
    except (ValueError, UnicodeDecodeError, struct.error):
        return len(body) < 48  # too little left to tell: treat as a cut
    return head.records_offset + head.records_length == length and head.start_time <= head.end_time


def _salvage_cut_chunk(body: memoryview, pos: int, st: _State, rep: RecoveryReport) -> None:
    """A chunk cut by the end of the file: keep what its readable prefix decompresses to."""
    rep.cut_chunk_offset = pos
    try:
        head = R.parse_chunk_header(body)
        payload = body[head.records_offset:head.records_offset + head.records_length]
        data = R.decompress_chunk(head, payload, partial=True)
        schemas, channels, messages = chunk_records(data, strict=False)
    except Exception:  # a cut or corrupt prefix simply yields nothing
        return
    for s in schemas:
        st.schemas.setdefault(s.id, s)
    for c in channels:
        st.channels.setdefault(c.id, c)
    st.messages.extend(messages)
    rep.messages_unverified += len(messages)


def _plausible_chunk(view: memoryview, q: int) -> bool:
    n = len(view)
    if q + 9 + 40 > n:
        return False
    (length,) = struct.unpack_from("<Q", view, q + 1)
    if q + 9 + length > n:
        return False
    try:
        head = R.parse_chunk_header(view[q + 9:q + 9 + length])
    except (ValueError, UnicodeDecodeError, struct.error):
        return False
    return head.records_offset + head.records_length == length and head.start_time <= head.end_time


def _resync(view: memoryview, pos: int, rep: RecoveryReport) -> int:
    """Offset of the next plausible chunk record after ``pos`` (or the end of the file)."""
    rep.resyncs += 1
    obj = cast("bytes | mmap.mmap", view.obj)
    q = pos + 1
    n = len(view)
    while True:
        q = obj.find(b"\x06", q)
        if q < 0 or q >= n:
            rep.bytes_unread += n - pos
            return n
        if _plausible_chunk(view, q):
            rep.bytes_unread += q - pos
            return q
        q += 1


def _has_footer(view: memoryview) -> bool:
    n = len(view)
    return n >= 8 + R.FOOTER_LEN + 8 and bytes(view[n - 8:]) == R.MAGIC and view[n - 8 - R.FOOTER_LEN] == R.OP_FOOTER


def _summary_fallback(view: memoryview, st: _State) -> None:
    """Take schemas and channels repeated in an intact summary (they may have lived in a lost chunk)."""
    n = len(view)
    fpos = n - 8 - R.FOOTER_LEN
    (summary_start,) = struct.unpack_from("<Q", view, fpos + 9)
    if not 8 < summary_start <= fpos:
        return
    try:
        for op, body in R.split_records(view[summary_start:fpos]):
            if op == R.OP_SCHEMA:
                s = R.parse_schema(body)
                st.schemas.setdefault(s.id, s)
            elif op == R.OP_CHANNEL:
                c = R.parse_channel(body)
                st.channels.setdefault(c.id, c)
    except Exception:  # a corrupt summary adds nothing
        return


def _write(st: _State, rep: RecoveryReport, out: Path, src: Path) -> None:
    from mcap.writer import CompressionType, Writer

    with atomic_open(out) as f:
        w = Writer(f, chunk_size=1 << 20, compression=CompressionType.ZSTD, enable_crcs=True,
                   enable_data_crcs=True)
        w.start(profile=st.profile, library=f"cobot-handling/{software_version()} recover")
        schema_ids = {sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in st.schemas.items()}
        channel_ids: dict[int, int] = {}
        for cid, c in st.channels.items():
            if c.schema_id != 0 and c.schema_id not in schema_ids:
                continue
            channel_ids[cid] = w.register_channel(c.topic, c.message_encoding,
                                                  schema_ids.get(c.schema_id, 0), dict(c.metadata))
        lo, hi = None, None
        for m in st.messages:
            new = channel_ids.get(m.channel_id)
            if new is None:
                rep.messages_orphaned += 1
                continue
            w.add_message(channel_id=new, log_time=m.log_time, data=m.data, publish_time=m.publish_time,
                          sequence=m.sequence)
            rep.messages_recovered += 1
            topic = st.channels[m.channel_id].topic
            rep.topics[topic] = rep.topics.get(topic, 0) + 1
            lo = m.log_time if lo is None else min(lo, m.log_time)
            hi = m.log_time if hi is None else max(hi, m.log_time)
        rep.time_range_ns = None if lo is None or hi is None else (lo, hi)
        rep.messages_lost_known = sum(max(c.messages, 0) for c in rep.lost_chunks)
        for name, values in st.metadata:
            w.add_metadata(name, values)
        for log_time, create_time, name, media_type, data in st.attachments:
            w.add_attachment(create_time=create_time, log_time=log_time, name=name, media_type=media_type,
                             data=data)
        rep.attachments_recovered = len(st.attachments)
        rep.metadata_records = len(st.metadata)
        w.add_metadata("recovery", _recovery_record(rep, src))
        w.finish()


def _recovery_record(rep: RecoveryReport, src: Path) -> dict[str, str]:
    return {"source": src.name, "source_bytes": str(rep.input_bytes), "had_footer": str(rep.had_footer).lower(),
            "messages_recovered": str(rep.messages_recovered), "messages_unverified": str(rep.messages_unverified),
            "messages_lost_known": str(rep.messages_lost_known), "chunks_lost": str(len(rep.lost_chunks)),
            "messages_expected": "" if rep.messages_expected is None else str(rep.messages_expected),
            "lost_seconds": f"{rep.lost_seconds:.3f}", "chunks_repaired": str(len(rep.repaired_chunks)),
            "bytes_unread": str(rep.bytes_unread), "recovered_utc": _utc_now()}
