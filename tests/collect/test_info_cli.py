"""`cchp collect info` / `recover`: counts, rates, gaps and drops; one clean line on cut or corrupt files."""

import json
import random
import subprocess
import sys

import numpy as np
import pytest

from cchp.cli import main
from collect import RecordingError
from collect import frame_messages
from collect import messages as M
from collect.info import InfoConfig, recording_info, topic_stats
from collect.recording import RecordingWriter

NS = 1_000_000_000


def _recording(path, drop=(), n=300):
    """30 Hz hand keypoints for n frames (frames in ``drop`` missing), 2 health events, a session record."""
    with RecordingWriter(path, metadata={"session": {"user_id": "U02", "synthetic": "true"}}) as w:
        w.add_attachment("calibration-notes.txt", b"abc", "text/plain")
        for i in range(n):
            if i in drop:
                continue
            t = 5 * NS + i * NS // 30
            w.write_all(frame_messages.hand_messages(t, np.zeros((21, 3)), np.ones(21)), t)
        w.write("/health", "cchp.Health", M.health_message(6 * NS, "cam0", "drop", 3, "usb"), 6 * NS)
        w.write("/health", "cchp.Health", M.health_message(7 * NS, "cam1", "late", 1), 7 * NS)
    return path


def test_info_counts_rates_gaps_and_drops(tmp_path):
    drop = set(range(100, 110)) | {200}
    info = recording_info(_recording(tmp_path / "a.mcap", drop=drop))
    hand = info["topics"]["/hand/keypoints"]
    assert hand["schema"] == "cchp.HandKeypoints3D" and hand["count"] == 300 - 11
    assert hand["rate_hz"] == pytest.approx(288 / (299 / 30), rel=1e-6)
    assert hand["median_period_s"] == pytest.approx(1 / 30, rel=1e-6)
    assert hand["gaps"] == 1  # the single missing frame 200 is a 2x interval, under the 2.5x threshold
    assert hand["dropped_estimate"] == 10
    assert hand["max_gap_s"] == pytest.approx(11 / 30, rel=1e-6)
    assert info["topics"]["/hand/scene"]["count"] == 289
    assert info["health"] == {"drop": 3, "late": 1}
    assert info["metadata"]["session"]["user_id"] == "U02"
    assert {"name": "calibration-notes.txt", "media_type": "text/plain", "bytes": 3} in info["attachments"]
    assert info["duration_s"] == pytest.approx(299 / 30, rel=1e-6)
    assert info["content_hash"].startswith("sha256:")


def test_topic_stats_against_hand_computation():
    t = np.cumsum(np.r_[0, np.full(50, 10_000_000), 45_000_000, np.full(20, 10_000_000)]).astype(np.int64)
    s = topic_stats(t, np.r_[np.arange(40), np.arange(42, 74)], InfoConfig(gap_factor=2.5))
    assert s["count"] == 72 and s["gaps"] == 1 and s["dropped_estimate"] == 3 and s["sequence_jumps"] == 2
    assert s["rate_hz"] == pytest.approx(71 / (t[-1] - t[0]) * 1e9)
    lat = topic_stats(t, np.arange(72), log_ns=t + np.r_[np.full(71, 2_000_000), 9_000_000])
    assert lat["latency_median_s"] == pytest.approx(0.002) and lat["latency_max_s"] == pytest.approx(0.009)
    assert s["latency_median_s"] is None
    ahead = topic_stats(t, np.arange(72), log_ns=t - 40_000_000)  # a file source's media clock ahead of the log
    assert ahead["latency_median_s"] is None and ahead["latency_max_s"] is None and ahead["count"] == 72
    with pytest.raises(Exception, match="gap_factor"):
        InfoConfig(gap_factor=0.5)


def test_info_cli_json_and_text(tmp_path, capsys):
    path = _recording(tmp_path / "a.mcap", n=60)
    assert main(["collect", "info", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["topics"]["/hand/keypoints"]["count"] == 60
    assert main(["collect", "info", str(path)]) == 0
    text = capsys.readouterr().out
    assert "/hand/keypoints" in text and "cchp.HandKeypoints3D" in text and "session" in text


def test_recover_cli(tmp_path, capsys):
    path = _recording(tmp_path / "a.mcap", n=200)
    data = path.read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[:len(data) // 2])
    assert main(["collect", "recover", str(tmp_path / "cut.mcap"), "-o", str(tmp_path / "fix.mcap"), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["had_footer"] is False and rep["messages_recovered"] > 0 and rep["lossless"] is False
    assert main(["collect", "info", str(tmp_path / "fix.mcap"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["messages"] == rep["messages_recovered"] and info["metadata"]["recovery"]["had_footer"] == "false"
    assert main(["collect", "recover", str(tmp_path / "cut.mcap"), "-o", str(tmp_path / "fix.mcap")]) == 1
    assert "--force" in capsys.readouterr().err


def _damaged(data, rng, k):
    if k % 2 == 0:
        return data[:rng.randrange(0, len(data))]
    b = bytearray(data)
    for _ in range(rng.choice([1, 1, 3])):
        b[rng.randrange(0, len(b))] ^= 1 << rng.randrange(8)
    return bytes(b)


def _one_clean_line(err):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    return len(lines) == 1 and lines[0].startswith("cchp: error:") and "Traceback" not in err


def test_info_on_cut_and_flipped_files_in_process(tmp_path, capsys):
    data = _recording(tmp_path / "a.mcap", n=150).read_bytes()
    rng = random.Random(11)
    errors = 0
    for k in range(30):
        p = tmp_path / f"d{k}.mcap"
        p.write_bytes(_damaged(data, rng, k))
        code = main(["collect", "info", str(p), "--json"])
        cap = capsys.readouterr()
        if code == 0:  # a flip in a byte nothing covers (e.g. the header's library string) may pass
            json.loads(cap.out)
        else:
            assert code == 1 and _one_clean_line(cap.err), cap.err
            errors += 1
    assert errors >= 24


def test_info_on_cut_and_flipped_files_subprocess(tmp_path):
    data = _recording(tmp_path / "a.mcap", n=150).read_bytes()
    rng = random.Random(3)
    for k in range(2):
        p = tmp_path / f"s{k}.mcap"
        p.write_bytes(_damaged(data, rng, k))
        proc = subprocess.run([sys.executable, "-m", "cchp.cli", "collect", "info", str(p)], capture_output=True,
                              text=True, timeout=60)
        assert proc.returncode in (0, 1)
        if proc.returncode == 1:
            assert _one_clean_line(proc.stderr), proc.stderr


def test_info_errors_name_the_fix(tmp_path):
    data = _recording(tmp_path / "a.mcap", n=30).read_bytes()
    (tmp_path / "c.mcap").write_bytes(data[:-5])
    with pytest.raises(RecordingError, match="cchp collect recover"):
        recording_info(tmp_path / "c.mcap")
    with pytest.raises(RecordingError, match="not found"):
        recording_info(tmp_path / "nothing.mcap")
