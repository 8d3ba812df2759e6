"""`recover` on files cut at any byte, bit-flipped, complete, and written by other MCAP writers."""

import json
import random

import pytest
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from collect import RecordingError, open_recording
from collect import messages as M
from collect.recover import recover
from collect.recording import RecordingWriter


def _recording(path, n=400, chunk_size=4096, chunk_seconds=1.0):
    with RecordingWriter(path, metadata={"session": {"user_id": "U07"}}, chunk_size=chunk_size,
                         chunk_seconds=chunk_seconds) as w:
        w.add_attachment("notes.txt", b"hello", "text/plain")
        for i in range(n):
            w.write("/health", "cchp.Health", M.health_message(i * 10_000_000, "cam0", "other", i, "d" * 40),
                    i * 10_000_000)
    return path


def _chunk_ends(data: bytes) -> list[int]:
    """Where each chunk record of an intact file ends (byte offsets), from its summary (the mcap library's)."""
    import io

    from mcap.reader import make_reader

    summary = make_reader(io.BytesIO(data)).get_summary()
    return [c.chunk_start_offset + c.chunk_length for c in summary.chunk_indexes]


def _reference(data, chunk_ends):
    """Messages of every complete, CRC-valid chunk in ``data`` (the mcap library's reader, stopping at the cut).

    The reader may stop only as a cut file ends (EndOfFile, or struct.error inside a cut record), and only
    after every chunk that ends before the cut (``chunk_ends``: byte offsets in the intact file): anything
    else fails the test instead of giving a short reference."""
    import io
    import struct

    from mcap.exceptions import EndOfFile

    out, chunks = [], 0
    try:
        for rec in StreamReader(io.BytesIO(data), emit_chunks=True).records:
            if type(rec).__name__ == "Chunk":
                chunks += 1
                out += [(r.log_time, bytes(r.data)) for r in breakup_chunk(rec, validate_crc=True)
                        if type(r).__name__ == "Message"]
    except (EndOfFile, struct.error):
        pass
    complete = sum(1 for end in chunk_ends if end <= len(data))
    assert chunks == complete, f"the reference reader read {chunks} chunks of the {complete} before the cut"
    return out


def _messages(path):
    return [(m.log_time, m.data) for _, _, m in open_recording(path).raw_messages()]


def test_complete_file_is_recovered_losslessly(tmp_path):
    src = _recording(tmp_path / "a.mcap")
    rep = recover(src, tmp_path / "b.mcap")
    assert rep.lossless and rep.had_footer
    assert rep.messages_recovered == 400 and rep.topics == {"/health": 400}
    assert _messages(tmp_path / "b.mcap") == _messages(src)
    out = open_recording(tmp_path / "b.mcap")
    assert out.attachments["notes.txt"] == b"hello"
    assert out.metadata["session"] == {"user_id": "U07"}
    assert out.metadata["recovery"]["messages_recovered"] == "400"
    out.verify()


def test_cut_at_many_bytes_keeps_every_complete_chunk(tmp_path):
    src = _recording(tmp_path / "a.mcap")
    data = src.read_bytes()
    chunk_ends = _chunk_ends(data)
    rng = random.Random(5)
    cuts = sorted(set([8, 9, 30, 100, len(data) - 1, len(data) - 30] + rng.sample(range(8, len(data)), 40)))
    for k, cut in enumerate(cuts):
        p = tmp_path / f"cut{k}.mcap"
        p.write_bytes(data[:cut])
        with pytest.raises(RecordingError, match="recover"):
            open_recording(p)
        out = tmp_path / f"fix{k}.mcap"
        rep = recover(p, out)
        got = _messages(out)
        ref = _reference(data[:cut], chunk_ends)
        assert set(ref) <= set(got), f"cut at {cut}: lost a complete chunk's message"
        assert got == _messages(src)[:len(got)], f"cut at {cut}: not a prefix of the original"
        assert rep.messages_recovered == len(got)
        assert rep.messages_recovered - rep.messages_unverified >= len(ref)


def test_cut_chunk_prefix_is_salvaged_unverified(tmp_path):
    src = _recording(tmp_path / "a.mcap", n=3000, chunk_size=1 << 20, chunk_seconds=60)  # one chunk, 4 zstd blocks
    data = src.read_bytes()
    rec = open_recording(src)
    (c,) = rec.chunks
    p = tmp_path / "cut.mcap"
    p.write_bytes(data[:c.offset + c.length * 3 // 4])
    rep = recover(p, tmp_path / "fix.mcap")
    assert rep.cut_chunk_offset == c.offset
    assert 0 < rep.messages_unverified == rep.messages_recovered < 3000


def test_bit_flip_in_a_chunk_loses_that_chunk_only(tmp_path):
    src = _recording(tmp_path / "a.mcap")
    rec = open_recording(src)
    victim = rec.chunks[3]
    data = bytearray(src.read_bytes())
    data[victim.offset + victim.length - 20] ^= 0x04
    p = tmp_path / "flip.mcap"
    p.write_bytes(bytes(data))
    rep = recover(p, tmp_path / "fix.mcap")
    assert [c.offset for c in rep.lost_chunks] == [victim.offset]
    lost = [m for _, _, m in rec.raw_messages(start_ns=victim.start_time, end_ns=victim.end_time + 1)]
    assert rep.lost_chunks[0].messages == len(lost) == rep.messages_lost_known
    assert rep.messages_recovered == 400 - len(lost)
    assert not rep.lossless


def test_an_absurd_chunk_length_is_repaired_from_the_compressed_size(tmp_path):
    src = _recording(tmp_path / "a.mcap")
    rec = open_recording(src)
    victim = rec.chunks[2]
    data = bytearray(src.read_bytes())
    data[victim.offset + 1:victim.offset + 9] = (2**40).to_bytes(8, "little")  # absurd chunk length
    p = tmp_path / "frame.mcap"
    p.write_bytes(bytes(data))
    rep = recover(p, tmp_path / "fix.mcap")
    assert rep.repaired_chunks == [{"offset": victim.offset, "fields": ["record length"],
                                    "messages": sum(1 for _ in rec.raw_messages(start_ns=victim.start_time,
                                                                                 end_ns=victim.end_time + 1))}]
    assert rep.messages_recovered == 400 and rep.lossless and _messages(tmp_path / "fix.mcap") == _messages(src)


def test_broken_framing_resynchronises_on_next_chunk(tmp_path):
    src = _recording(tmp_path / "a.mcap")
    rec = open_recording(src)
    victim = rec.chunks[2]
    data = bytearray(src.read_bytes())
    data[victim.offset + 1:victim.offset + 9] = (2**40).to_bytes(8, "little")  # absurd chunk length
    data[victim.offset + 45:victim.offset + 53] = (2**39).to_bytes(8, "little")  # and compressed size
    p = tmp_path / "frame.mcap"
    p.write_bytes(bytes(data))
    rep = recover(p, tmp_path / "fix.mcap")
    assert rep.resyncs >= 1
    n_victim = sum(1 for _ in rec.raw_messages(start_ns=victim.start_time, end_ns=victim.end_time + 1))
    assert rep.messages_recovered == 400 - n_victim
    assert [(c.offset, c.messages) for c in rep.lost_chunks] == [(victim.offset, n_victim)]


def test_foreign_mcap_files(tmp_path):
    """Not ours: lz4 or uncompressed chunks, no CRCs, several channels, a schemaless channel."""
    for comp in (CompressionType.LZ4, CompressionType.NONE):
        path = tmp_path / f"foreign-{comp.name}.mcap"
        with open(path, "wb") as f:
            w = Writer(f, chunk_size=2048, compression=comp, enable_crcs=False)
            w.start(profile="ros2", library="someone-else")
            sid = w.register_schema("pkg/Msg", "jsonschema", b"{}")
            a = w.register_channel("/a", "json", sid)
            b = w.register_channel("/b", "cbor", 0)
            for i in range(300):
                w.add_message(a, i, json.dumps({"i": i}).encode(), i)
                w.add_message(b, i, bytes([i % 256]) * 7, i)
            w.add_metadata("x", {"k": "v"})
            w.finish()
        data = path.read_bytes()
        cut = tmp_path / f"cut-{comp.name}.mcap"
        cut.write_bytes(data[:len(data) * 2 // 3])
        rep = recover(cut, tmp_path / f"fix-{comp.name}.mcap")
        ref = _reference(data[:len(data) * 2 // 3], _chunk_ends(data))
        assert rep.messages_recovered >= len(ref) > 100
        out = open_recording(tmp_path / f"fix-{comp.name}.mcap")
        assert set(out.topics()) == {"/a", "/b"}
        full = recover(path, tmp_path / f"full-{comp.name}.mcap")
        assert full.lossless and full.messages_recovered == 600


def test_recover_refuses_bad_arguments(tmp_path):
    src = _recording(tmp_path / "a.mcap", n=10)
    with pytest.raises(RecordingError, match="never overwrites"):
        recover(src, src, overwrite=True)
    (tmp_path / "exists.mcap").write_bytes(b"x")
    with pytest.raises(RecordingError, match="--force"):
        recover(src, tmp_path / "exists.mcap")
    recover(src, tmp_path / "exists.mcap", overwrite=True)
    assert open_recording(tmp_path / "exists.mcap").topics()["/health"][1] == 10
    with pytest.raises(RecordingError, match="not found"):
        recover(tmp_path / "none.mcap", tmp_path / "o.mcap")
    (tmp_path / "junk").write_bytes(b"0123456789abcdef")
    with pytest.raises(RecordingError, match="not an MCAP"):
        recover(tmp_path / "junk", tmp_path / "o.mcap")
    assert not (tmp_path / "o.mcap").exists()


def test_reader_handles_files_without_statistics_and_unchunked_files(tmp_path):
    path = tmp_path / "nostats.mcap"
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=512, use_statistics=False)
        w.start()
        cid = w.register_channel("/a", "json", w.register_schema("s", "jsonschema", b"{}"))
        for i in range(50):
            w.add_message(cid, i, b"{}", i)
        w.finish()
    assert open_recording(path).topics() == {"/a": ("s", 50)}
    flat = tmp_path / "flat.mcap"
    with open(flat, "wb") as f:
        w = Writer(f, use_chunking=False)
        w.start()
        cid = w.register_channel("/a", "json", w.register_schema("s", "jsonschema", b"{}"))
        for i in range(20):
            w.add_message(cid, i, b"{}", i)
        w.finish()
    with pytest.raises(RecordingError, match="unchunked"):
        open_recording(flat)
    rep = recover(flat, tmp_path / "chunked.mcap")
    assert rep.messages_recovered == 20 and open_recording(tmp_path / "chunked.mcap").topics()["/a"][1] == 20
