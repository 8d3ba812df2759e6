"""RecordingWriter / open_recording: round trips, chunking, metadata, attachments, errors."""

import hashlib
import json

import numpy as np
import pytest

from collect import RecordingError, RecordingWriter, open_recording
from collect import messages as M
from collect import frame_messages, schemas, topics
from collect.geometry import Calibration, CameraModel
from collect.protocol import default_protocol

K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
T0 = 1_700_000_000_000_000_000


def _calibration():
    return Calibration((CameraModel("cam0", 640, 480, K, serial="A1"),
                        CameraModel("cam1", 640, 480, K, t=np.array([-0.25, 0.0, 0.0]), serial="B2")))


def _write_session(path, n=90, **kw):
    rng = np.random.default_rng(1)
    proto = default_protocol()
    meta = {"session": {"user_id": "U01", "handler_id": "H01", "protocol": proto.name, "software_version": "t",
                        "camera_serials": "A1,B2", "synthetic": "true", "recording_id": "r1",
                        "started_utc": "2026-01-01T00:00:00+00:00"}}
    with RecordingWriter(path, metadata=meta, calibration=_calibration(), protocol=proto, **kw) as w:
        for i in range(n):
            t = T0 + i * 33_333_333
            xyz = rng.normal(scale=0.1, size=(21, 3))
            xyz[i % 21] = np.nan
            w.write_all(frame_messages.hand_messages(t, xyz, rng.uniform(size=21), rng.uniform(size=21)), t,
                        t + 5_000_000)
            for cam in ("cam0", "cam1"):
                uv = rng.uniform(0, 640, size=(21, 2))
                uv[(i + 3) % 21] = np.nan
                w.write(topics.per_camera(topics.HAND_2D, cam), "cchp.HandKeypoints2D",
                        M.hand2d_message(t, cam, uv, rng.uniform(size=21), "synthetic"), t)
            ok = i % 7 != 0
            w.write_all(frame_messages.box_messages(t, rng.normal(size=3) if ok else None,
                                                    np.array([0, 0, 0.6, 0.8]) if ok else None, 4 if ok else 0,
                                                    0.4 if ok else None, [] if ok else ["lost"]), t)
            if i % 30 == 0:
                w.write(topics.CUE, "cchp.Cue", M.cue_message(t, "start", proto.cues[i // 30], proto), t)
    return path


def test_round_trip_topics_metadata_attachments(tmp_path):
    rec = open_recording(_write_session(tmp_path / "a.mcap"))
    tops = rec.topics()
    assert tops["/hand/keypoints"] == ("cchp.HandKeypoints3D", 90)
    assert tops["/hand/scene"] == ("foxglove.SceneUpdate", 90)
    assert tops["/cam1/hand2d"] == ("cchp.HandKeypoints2D", 90)
    assert tops["/box/track"][1] == 90 and tops["/box/pose"][1] == 90 - 13
    assert tops["/cam0/calibration"] == ("foxglove.CameraCalibration", 1)
    assert tops["/tf"][1] == 2 + 77
    assert rec.metadata["session"]["camera_serials"] == "A1,B2"
    assert rec.metadata["end"]["status"] == "ok"
    assert rec.calibration.cameras[1].serial == "B2"
    np.testing.assert_allclose(rec.calibration.cameras[1].t, [-0.25, 0, 0])
    assert rec.protocol == default_protocol()
    assert json.loads(rec.attachments["protocol.json"])["format"] == "cchp.protocol"


def test_null_is_nan_and_times_kept(tmp_path):
    rec = open_recording(_write_session(tmp_path / "a.mcap", n=30))
    hands = list(rec.messages(["/hand/keypoints"]))
    for i, m in enumerate(hands):
        assert m.publish_time_ns == T0 + i * 33_333_333
        assert m.log_time_ns == m.publish_time_ns + 5_000_000
        assert M.stamp_ns(m.data["timestamp"]) == m.publish_time_ns
        assert m.data["keypoints"][i % 21] is None
        assert sum(p is None for p in m.data["keypoints"]) == 1
        assert m.data["version"] == 1


def test_every_written_message_validates_against_its_schema(tmp_path):
    rec = open_recording(_write_session(tmp_path / "a.mcap", n=20))
    seen = set()
    for m in rec.messages():
        schemas.validate(m.schema_name, m.data)
        seen.add(m.schema_name)
    assert {"cchp.HandKeypoints3D", "cchp.HandKeypoints2D", "cchp.BoxTrack", "cchp.Cue", "foxglove.SceneUpdate",
            "foxglove.PoseInFrame", "foxglove.FrameTransform", "foxglove.CameraCalibration"} <= seen


def test_schema_records_hold_the_registry_schema(tmp_path):
    from mcap.reader import make_reader

    _write_session(tmp_path / "a.mcap", n=5)
    with open(tmp_path / "a.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    for s in summary.schemas.values():
        assert s.encoding == "jsonschema"
        assert json.loads(s.data) == schemas.schema(s.name)
    assert all(c.message_encoding == "json" for c in summary.channels.values())


def test_time_range_and_topic_filter(tmp_path):
    rec = open_recording(_write_session(tmp_path / "a.mcap", n=60))
    lo, hi = T0 + 10 * 33_333_333, T0 + 20 * 33_333_333
    got = list(rec.messages(["/box/track"], start_ns=lo, end_ns=hi))
    assert len(got) == 10
    assert all(lo <= m.log_time_ns < hi and m.topic == "/box/track" for m in got)
    all_t = [m.log_time_ns for m in rec.messages()]
    assert all_t == sorted(all_t)


def test_chunks_close_at_one_second_of_log_time(tmp_path):
    rec = open_recording(_write_session(tmp_path / "a.mcap", n=150))  # 5 s
    assert 5 <= len(rec.chunks) <= 6
    assert all(c.end_time - c.start_time < 1_000_000_000 for c in rec.chunks)
    assert all(c.compression == "zstd" for c in rec.chunks)


def test_chunks_close_at_chunk_size(tmp_path):
    path = tmp_path / "big.mcap"
    blob = "x" * 2000
    with RecordingWriter(path, chunk_size=64 * 1024, chunk_seconds=3600) as w:
        for i in range(400):
            w.write("/health", "cchp.Health", M.health_message(i, "cam0", "other", 1, blob), i)
    rec = open_recording(path)
    sizes = [c.uncompressed_size for c in rec.chunks]
    assert len(sizes) >= 12
    assert max(sizes) < 64 * 1024 + 4096
    assert sum(1 for _ in rec.messages()) == 400


def test_generic_write_turns_nan_and_numpy_into_json(tmp_path):
    path = tmp_path / "g.mcap"
    msg = M.health_message(5, "cam0", "late", 2, "x")
    with RecordingWriter(path) as w:
        w.write("/truth/style", "cchp.TruthStyle",
                {"timestamp": M.stamp(5), "user": "U", "family": "mirror",
                 "params": {"gain": np.float32(1.5), "v": np.array([1.0, np.nan]), "z": float("nan")},
                 "lag_s": 0.2, "consistent": True, "version": 1}, 5)
        w.write("/health", "cchp.Health", msg, 6)
    rec = open_recording(path)
    style = next(rec.messages(["/truth/style"])).data
    assert style["params"] == {"gain": 1.5, "v": [1.0, None], "z": None}
    assert next(rec.messages(["/health"])).data == msg


def test_context_manager_finishes_on_exception(tmp_path):
    path = tmp_path / "e.mcap"
    with pytest.raises(RuntimeError):
        with RecordingWriter(path) as w:
            w.write("/health", "cchp.Health", M.health_message(1, "cam0", "stall"), 1)
            raise RuntimeError("camera unplugged")
    rec = open_recording(path)
    assert rec.metadata["end"]["status"] == "error"
    assert "camera unplugged" in rec.metadata["end"]["detail"]
    assert rec.topics()["/health"][1] == 1


def test_context_manager_finishes_on_ctrl_c(tmp_path):
    path = tmp_path / "k.mcap"
    with pytest.raises(KeyboardInterrupt):
        with RecordingWriter(path) as w:
            for i in range(10):
                w.write("/health", "cchp.Health", M.health_message(i, "cam0", "drop"), i)
            raise KeyboardInterrupt
    rec = open_recording(path)
    assert rec.metadata["end"]["status"] == "interrupted"
    assert len(list(rec.messages())) == 10


def test_refuses_to_overwrite(tmp_path):
    path = tmp_path / "a.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(RecordingError, match="never overwritten"):
        RecordingWriter(path)
    assert path.read_bytes() == b"precious"


def test_bad_writes_raise_clear_errors(tmp_path):
    with RecordingWriter(tmp_path / "b.mcap") as w:
        w.write("/health", "cchp.Health", M.health_message(1, "cam0", "drop"), 1)
        with pytest.raises(RecordingError, match="already carries"):
            w.write("/health", "cchp.Cue", {}, 2)
        with pytest.raises(Exception, match="unknown schema"):
            w.write("/x", "cchp.NoSuch", {}, 2)
        with pytest.raises(RecordingError, match="start with '/'"):
            w.write("health", "cchp.Health", {}, 2)
        with pytest.raises(RecordingError, match=">= 0"):
            w.write("/health", "cchp.Health", {}, -1)
        with pytest.raises(RecordingError, match="strings"):
            w.add_metadata("bad", {"n": 3})
    with pytest.raises(RecordingError, match="closed"):
        w.write("/health", "cchp.Health", M.health_message(1, "cam0", "drop"), 1)


def test_content_hash_is_sha256_of_file(tmp_path):
    path = _write_session(tmp_path / "a.mcap", n=5)
    assert open_recording(path).content_hash() == "sha256:" + hashlib.sha256(path.read_bytes()).hexdigest()


def test_open_errors(tmp_path):
    with pytest.raises(RecordingError, match="not found"):
        open_recording(tmp_path / "missing.mcap")
    (tmp_path / "t.txt").write_text("hello world, not mcap")
    with pytest.raises(RecordingError, match="not an MCAP"):
        open_recording(tmp_path / "t.txt")
    path = _write_session(tmp_path / "a.mcap", n=5)
    data = path.read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[:-100])
    with pytest.raises(RecordingError, match="recover"):
        open_recording(tmp_path / "cut.mcap")


def test_chunk_bit_flip_is_detected_on_read(tmp_path):
    path = _write_session(tmp_path / "a.mcap", n=60)
    rec = open_recording(path)
    c = rec.chunks[1]
    data = bytearray(path.read_bytes())
    data[c.offset + c.length - 10] ^= 0x10
    (tmp_path / "f.mcap").write_bytes(bytes(data))
    bad = open_recording(tmp_path / "f.mcap")
    with pytest.raises(RecordingError):
        list(bad.messages())
    with pytest.raises(RecordingError, match="CRC"):
        bad.verify()


def test_file_reads_with_the_mcap_library(tmp_path):
    """Independent check of the file layout: mcap's own readers, CRCs validated, indexes and statistics."""
    from mcap.reader import make_reader
    from mcap.stream_reader import StreamReader

    path = _write_session(tmp_path / "a.mcap", n=120)
    ours = [(m.topic, m.log_time_ns, m.data) for m in open_recording(path).messages()]
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        theirs = [(c.topic, m.log_time, json.loads(m.data)) for _, c, m in reader.iter_messages()]
        summary = reader.get_summary()
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        atts = {a.name for a in reader.iter_attachments()}
    assert sorted(theirs, key=lambda x: (x[1], x[0])) == sorted(ours, key=lambda x: (x[1], x[0]))
    assert summary.statistics.message_count == len(ours)
    assert summary.statistics.chunk_count == len(summary.chunk_indexes) >= 4
    assert meta["session"]["user_id"] == "U01" and atts == {"calibration.json", "protocol.json"}
    with open(path, "rb") as f:
        records = list(StreamReader(f, validate_crcs=True).records)  # checks the data-section CRC too
    assert type(records[-1]).__name__ == "Footer"


def test_clock_makes_files_byte_identical(tmp_path):
    def write(name):
        clock = iter(range(10**9, 10**9 + 100))
        with RecordingWriter(tmp_path / name, calibration=_calibration(), clock_ns=lambda: next(clock)) as w:
            w.write_all(frame_messages.hand_messages(5, np.zeros((21, 3)), np.ones(21)), 5)
        return (tmp_path / name).read_bytes()

    assert write("a.mcap") == write("b.mcap")
    assert open_recording(tmp_path / "a.mcap").metadata["end"]["ended_utc"].startswith("1970-01-01T00:00:01")
