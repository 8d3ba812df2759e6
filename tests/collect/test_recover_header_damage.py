"""`recover` with every field of a chunk header damaged in turn: nothing intact is lost, every loss is reported."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys

import pytest

from collect import messages as M
from collect import RecordingWriter, open_recording
from collect.recover import recover

STEP_NS = 4_166_667  # 240 messages a second: a chunk closes every second, as the recorder's do
N = 2400
#: (offset in the record, size) of every Chunk header field
FIELDS = {"opcode": (0, 1), "record length": (1, 8), "message start time": (9, 8), "message end time": (17, 8),
          "uncompressed size": (25, 8), "uncompressed crc": (33, 4), "compression length": (37, 4),
          "compression": (41, 4), "compressed size": (45, 8)}


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    path = tmp_path_factory.mktemp("damage") / "src.mcap"
    with RecordingWriter(path, metadata={"session": {"user_id": "U01"}}, chunk_size=1 << 20, chunk_seconds=1.0) as w:
        for i in range(N):
            w.write("/health", "cchp.Health", M.health_message(i * STEP_NS, "cam0", "other", i, "d" * 40), i * STEP_NS)
    rec = open_recording(path)
    per_chunk = [[(m.log_time, m.data) for _, _, m in rec.raw_messages(start_ns=c.start_time, end_ns=c.end_time + 1)]
                 for c in rec.chunks]
    assert len(rec.chunks) == 10 and sum(map(len, per_chunk)) == N
    return path, rec.chunks, per_chunk


def _kept(path):
    return {(m.log_time, m.data) for _, _, m in open_recording(path).raw_messages()}


def _damage(data: bytes, at: int, xor: int) -> bytes:
    b = bytearray(data)
    b[at] ^= xor
    return bytes(b)


@pytest.mark.parametrize("name", list(FIELDS))
def test_every_header_field_damaged_in_turn(source, tmp_path, name):
    path, chunks, per_chunk = source
    v = 4
    victim = chunks[v]
    data = path.read_bytes()
    offset, size = FIELDS[name]
    for k, byte in enumerate(sorted({0, size - 1})):
        for xor in (0x01, 0x80, 0xFF):
            damaged = tmp_path / f"d{k}-{xor}.mcap"
            damaged.write_bytes(_damage(data, victim.offset + offset + byte, xor))
            out = tmp_path / f"f{k}-{xor}.mcap"
            rep = recover(damaged, out)
            kept = _kept(out)
            for c, msgs in enumerate(per_chunk):
                if c != v:
                    assert set(msgs) <= kept, f"{name}: intact chunk {c} not recovered"
            victim_msgs = set(per_chunk[v])
            if victim_msgs <= kept:  # kept: the repair is reported, and proven by the chunk's CRC
                assert [r["offset"] for r in rep.repaired_chunks] == [victim.offset], name
                assert rep.repaired_chunks[0]["messages"] == len(victim_msgs)
                assert rep.messages_recovered == N and rep.lossless
            else:  # lost: reported with its messages and time span, and nothing of it half kept
                assert not victim_msgs & kept, name
                (lost,) = rep.lost_chunks
                assert lost.offset == victim.offset and lost.messages == len(victim_msgs) == rep.messages_lost_known
                assert (lost.start_ns, lost.end_ns) == (victim.start_time, victim.end_time)
                assert lost.seconds == pytest.approx(239 * STEP_NS / 1e9)
                assert rep.messages_recovered + rep.messages_lost_known == rep.messages_expected == N
                assert not rep.lossless


def test_which_fields_are_repaired_and_which_lose_the_chunk(source, tmp_path):
    """Everything but the CRC is repairable: the data proves the repair; a damaged CRC proves nothing."""
    path, chunks, per_chunk = source
    data = path.read_bytes()
    found = {}
    for name, (offset, size) in FIELDS.items():
        p = tmp_path / "x.mcap"
        p.write_bytes(_damage(data, chunks[2].offset + offset + size - 1, 0x80))
        rep = recover(p, tmp_path / f"{len(found)}.mcap")
        found[name] = rep.repaired_chunks[0]["fields"] if rep.repaired_chunks else ["lost"]
    assert found == {"opcode": ["opcode"], "record length": ["record length"],
                     "message start time": ["message start time"], "message end time": ["message end time"],
                     "uncompressed size": ["uncompressed size"], "uncompressed crc": ["lost"],
                     "compression length": ["compression"], "compression": ["compression"],
                     "compressed size": ["compressed size"]}


def test_a_chunk_the_scan_cannot_find_is_reported_from_the_summary(source, tmp_path):
    path, chunks, per_chunk = source
    victim = chunks[6]
    b = bytearray(path.read_bytes())
    b[victim.offset + 1:victim.offset + 9] = (2**40).to_bytes(8, "little")  # record length
    b[victim.offset + 45:victim.offset + 53] = (2**41).to_bytes(8, "little")  # and the compressed size
    p = tmp_path / "broken.mcap"
    p.write_bytes(bytes(b))
    rep = recover(p, tmp_path / "fix.mcap")
    assert rep.resyncs >= 1 and rep.index_used
    (lost,) = rep.lost_chunks
    assert (lost.offset, lost.messages, lost.span_from) == (victim.offset, 240, "chunk index")
    assert (lost.start_ns, lost.end_ns) == (victim.start_time, victim.end_time)
    kept = _kept(tmp_path / "fix.mcap")
    assert all(set(m) <= kept for c, m in enumerate(per_chunk) if c != 6)


def test_without_a_summary_the_message_index_counts_the_loss(source, tmp_path):
    """A killed recorder's file (no summary) with a damaged CRC: the chunk's own message index tells."""
    path, chunks, per_chunk = source
    victim = chunks[3]
    data = _damage(path.read_bytes(), victim.offset + 33, 0x01)
    p = tmp_path / "killed.mcap"
    p.write_bytes(data[:chunks[8].offset])  # cut where chunk 8 begins: no summary, no footer
    rep = recover(p, tmp_path / "fix.mcap")
    assert not rep.index_used and rep.messages_expected is None
    (lost,) = rep.lost_chunks
    assert lost.messages == 240 and lost.span_from == "chunk header"
    assert (lost.start_ns, lost.end_ns) == (victim.start_time, victim.end_time)
    assert rep.messages_recovered == 7 * 240
    assert _kept(tmp_path / "fix.mcap") == {m for c in (0, 1, 2, 4, 5, 6, 7) for m in per_chunk[c]}


def test_cli_reports_the_loss_in_one_place(source, tmp_path):
    path, chunks, per_chunk = source
    victim = chunks[5]
    p = tmp_path / "crc.mcap"
    p.write_bytes(_damage(path.read_bytes(), victim.offset + 34, 0x10))
    before = hashlib.sha256(p.read_bytes()).hexdigest()
    r = subprocess.run([sys.executable, "-m", "cchp.cli", "collect", "recover", str(p), "-o", str(tmp_path / "o.mcap")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert f"lost chunk at byte {victim.offset} (240 messages" in r.stdout
    assert "lost 1 chunks, 240 messages, 1.00 s of log time; the input's summary lists 2400 messages" in r.stdout
    r = subprocess.run([sys.executable, "-m", "cchp.cli", "collect", "recover", str(p), "-o", str(tmp_path / "j.mcap"),
                        "--json"], capture_output=True, text=True, timeout=120)
    d = json.loads(r.stdout)
    assert d["messages_lost_known"] == 240 and d["lost_chunks"][0]["seconds"] == pytest.approx(0.9958, abs=1e-3)
    assert hashlib.sha256(p.read_bytes()).hexdigest() == before  # the input is never touched
    meta = open_recording(tmp_path / "j.mcap").metadata["recovery"]
    assert meta["chunks_lost"] == "1" and meta["messages_lost_known"] == "240" and meta["messages_expected"] == "2400"
