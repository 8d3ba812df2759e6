"""The recorder's live status (tracking rates, latency, time left) and `collect record --json` JSON Lines."""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json

import numpy as np
import pytest

from collect.box import default_box
from collect.cameras import VideoFileSource
from collect.detectors import NoHandDetector, SyntheticDetector
from collect.protocol import CueSpec, Protocol
from collect.recent_pairs import RecentPairs
from collect.recorder import RecorderConfig, RecordStatus, record
from collect.render import stereo_rig, write_videos

pytestmark = pytest.mark.realtime  # paced by the wall clock: no other test runs beside it (tests/conftest.py)

MODEL = default_box()
CALIB = stereo_rig(baseline_m=0.36, distance_m=0.8, height_m=0.4, target=(0.0, 0.0, 0.2))
START = 1_700_000_000 * 10**9
N = 24


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    d = tmp_path_factory.mktemp("status")
    k = np.arange(N) / N
    t = np.stack([0.05 * np.sin(2 * np.pi * k), 0.02 * k, 0.2 + 0 * k], axis=1)
    paths = write_videos(CALIB, MODEL, np.stack([np.eye(3)] * N), t, d, supersample=1)
    CALIB.save(d / "calib.json")
    return d, paths


def _sources(paths):
    return VideoFileSource(paths[0], "cam0", start_ns=START), VideoFileSource(paths[1], "cam1", start_ns=START)


def test_recent_pairs_keeps_the_last_n():
    r = RecentPairs(n=4)
    assert r.figures() == (0.0, 0.0, 0.0, 0.0)
    for box, hand, lat_ms in [(False, False, 90), (True, False, 10), (True, True, 30), (False, True, 20),
                              (True, True, 40)]:
        r.add(box, hand, int(lat_ms * 1e6))
    box_rate, hand_rate, p50, mx = r.figures()  # the first pair (90 ms) has left the window
    assert (box_rate, hand_rate, p50, mx) == (0.75, 0.75, 30.0, 40.0)


def test_status_counts_down_to_the_protocol_end_and_reports_rates_and_latency(videos):
    d, paths = videos
    tiny = Protocol("tiny", (CueSpec(0, "tz+", 0.2, 0.1),), countdown_s=0.1)
    cfg = RecorderConfig("U", "H", lead_in_s=0.1, tail_s=0.05, status_interval_s=0.0)
    seen: list[RecordStatus] = []
    hand = np.array([-0.15, 0.0, 0.25]) + np.zeros((N, 21, 3))
    s = record(d / "tiny.mcap", _sources(paths), CALIB, MODEL, SyntheticDetector(CALIB, hand, noise_px=0.5), tiny,
               cfg, status=lambda st: seen.append(dataclasses.replace(st)))
    assert s.stop_reason == "protocol finished"
    total = cfg.lead_in_s + tiny.total_s + cfg.tail_s
    left = [st.time_left_s for st in seen]
    assert left == sorted(left, reverse=True) and left[-1] == 0.0
    assert all(st.time_left_s == pytest.approx(max(total - st.elapsed_s, 0.0)) for st in seen)
    last = seen[-1]
    assert last.box_rate == 1.0 and last.hand_rate == 1.0
    assert 0 < last.latency_ms_p50 <= last.latency_ms_max
    line = last.line()
    assert "box ok 100%" in line and "hand yes 100%" in line and " lat " in line and "left 0:00" in line


def test_no_limit_no_time_left_and_max_seconds_counts_down(videos, tmp_path):
    d, paths = videos
    seen = []
    record(tmp_path / "a.mcap", _sources(paths), CALIB, MODEL, NoHandDetector(), None,
           RecorderConfig("U", "H", status_interval_s=0.0), status=lambda st: seen.append(dataclasses.replace(st)))
    assert all(st.time_left_s is None for st in seen) and " left " not in seen[-1].line()
    assert seen[-1].hand_rate == 0.0 and "hand no    0%" in seen[-1].line()
    seen.clear()
    record(tmp_path / "b.mcap", _sources(paths), CALIB, MODEL, NoHandDetector(), None,
           RecorderConfig("U", "H", max_seconds=0.4, status_interval_s=0.0),
           status=lambda st: seen.append(dataclasses.replace(st)))
    assert seen[0].time_left_s == pytest.approx(0.4) and seen[-1].time_left_s == 0.0


def _cli(*args):
    from cchp.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in args])
    return code, out.getvalue(), err.getvalue()


def test_json_is_json_lines_status_health_and_a_last_summary(videos, tmp_path):
    d, paths = videos
    for cam in ("cam0", "cam1"):  # OpenPose output with one malformed file: a detector_error health event
        (tmp_path / cam).mkdir()
        for i in range(N):
            body = "{truncated" if (cam == "cam0" and i in (3, 9)) else json.dumps({"people": []})
            (tmp_path / cam / f"v_{i:012d}_keypoints.json").write_text(body)
    code, out, err = _cli("collect", "record", "--cam0", paths[0], "--cam1", paths[1], "--calibration",
                          d / "calib.json", "--user", "U", "--handler", "H", "--protocol", "none", "--detector",
                          f"openpose:{tmp_path / 'cam0'},{tmp_path / 'cam1'}", "-o", tmp_path / "r.mcap", "--json")
    assert code == 0, err
    events = [json.loads(ln) for ln in out.splitlines()]
    kinds = [e["event"] for e in events]
    assert kinds[-1] == "summary" and kinds.count("summary") == 1 and "status" in kinds
    assert all(isinstance(e["wall_ns"], int) for e in events)
    health = [e for e in events if e["event"] == "health"]
    assert [(h["key"], h["source"], h["kind"]) for h in health] == [("cam0.detector_error", "cam0", "detector_error")]
    assert kinds.index("health") < kinds.index("summary")
    summary = events[-1]
    assert summary["pairs"] == N and summary["health"] == {"cam0.detector_error": 2}
    status = [e for e in events if e["event"] == "status"][-1]
    assert status["pairs"] == N and status["box_rate"] == 1.0 and status["latency_ms_max"] > 0
    assert status["time_left_s"] is None and status["health"] == {"cam0.detector_error": 2}
    assert "box ok 100%" in err and " lat " in err  # the status line still goes to stderr
