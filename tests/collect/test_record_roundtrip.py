"""`record` on rendered video files: contents, info/recover round trip, SIGKILL, bad input."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from cchp.core.errors import DataError
from collect.box import default_box
from cchp.core.so3 import exp_map
from collect.cameras import FrameSource, VideoFileSource
from collect.detectors import NoHandDetector, OpenPoseJsonDetector, SyntheticDetector
from collect.protocol import CueSpec, Protocol
from collect.messages import health_message
from collect.recorder import RecorderConfig, record
from collect import open_recording
from collect.render import stereo_rig, write_videos
from collect.streams import read_box_track, read_cues, read_hand3d

pytestmark = pytest.mark.realtime  # paced by the wall clock: no other test runs beside it (tests/conftest.py)

MODEL = default_box()
CALIB = stereo_rig(baseline_m=0.36, distance_m=0.8, height_m=0.4, target=(0.0, 0.0, 0.2))
START = 1_700_000_000 * 10**9
N = 40


def _motion(n):
    s = np.arange(n) / 30.0
    k = np.minimum(np.arange(n) % 60, 59 - np.arange(n) % 60) / 30.0  # back and forth
    t = np.stack([0.08 * np.sin(2 * k), 0.04 * k, 0.2 + 0 * k], axis=1)
    R = np.stack([exp_map([0.3, 0.4 * v, 0.2]) for v in k])
    return R, t, s


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    d = tmp_path_factory.mktemp("videos")
    R, t, _ = _motion(N)
    paths = write_videos(CALIB, MODEL, R, t, d, supersample=1)
    CALIB.save(d / "calib.json")
    return d, paths, R, t


def _protocol():
    return Protocol("short", (CueSpec(0, "tx+", 0.5, 0.2), CueSpec(1, "ry-", 0.5, 0.2)), countdown_s=0.2)


def test_record_writes_every_stream(videos, tmp_path):
    d, paths, R, t = videos
    hand = np.array([-0.15, 0.0, 0.25]) + np.random.default_rng(0).uniform(-0.08, 0.08, (N, 21, 3))
    srcs = (VideoFileSource(paths[0], "cam0", start_ns=START), VideoFileSource(paths[1], "cam1", start_ns=START))
    cfg = RecorderConfig("U01", "H07", save_images=True, lead_in_s=0.1)
    out = tmp_path / "rec.mcap"
    seen_events, ticks = [], []
    summary = record(out, srcs, CALIB, MODEL, SyntheticDetector(CALIB, hand, noise_px=1.0), _protocol(), cfg,
                     cue_sink=seen_events.append, clock=ticks.append)
    assert summary.pairs == N and summary.stop_reason == "cam0: end of file"
    assert len(ticks) == N and ticks == sorted(ticks) and len(seen_events) == summary.cues_written
    rec = open_recording(out)
    topics = rec.topics()
    for topic in ("/box/track", "/hand/keypoints", "/cam0/aruco", "/cam1/hand2d", "/cam0/image", "/cue"):
        assert topic in topics, topic
    assert topics["/box/track"][1] == N and topics["/cam1/image"] == ("foxglove.CompressedImage", N)
    session = rec.metadata["session"]
    assert session["user_id"] == "U01" and session["handler_id"] == "H07" and session["protocol"] == "short"
    assert rec.calibration is not None and rec.protocol.name == "short"
    bt = read_box_track(rec)
    assert bt.valid.all() and np.median(np.linalg.norm(bt.position - t, axis=1)) < 0.003
    _, xyz, _ = read_hand3d(rec)
    assert np.nanmedian(np.linalg.norm(xyz - hand, axis=-1)) < 0.005
    events = [(c.event, c.label) for c in read_cues(rec)]
    assert events[:3] == [("countdown", "tx+"), ("start", "tx+"), ("end", "tx+")]


def test_on_pair_sees_each_pair_and_writes_into_the_same_file_and_tap_sees_every_message(videos, tmp_path):
    d, paths, R, t = videos
    hand = np.array([-0.15, 0.0, 0.25]) + np.random.default_rng(1).uniform(-0.08, 0.08, (N, 21, 3))
    srcs = (VideoFileSource(paths[0], "cam0", start_ns=START), VideoFileSource(paths[1], "cam1", start_ns=START))
    pairs, tapped = [], []

    def on_pair(p, writer):
        pairs.append(p)
        writer.write("/policy/probe", "cchp.Health", health_message(p.t_ns, "probe", "drop", 1, ""), p.t_ns)

    out = tmp_path / "hooks.mcap"
    summary = record(out, srcs, CALIB, MODEL, SyntheticDetector(CALIB, hand, noise_px=1.0), None,
                     RecorderConfig("U", "H"), on_pair=on_pair,
                     tap=lambda topic, schema, data, pub: tapped.append((topic, schema, json.loads(data), pub)))
    assert len(pairs) == summary.pairs == N
    assert all(p.xyz.shape == (21, 3) and p.conf.shape == (21,) for p in pairs)
    assert [p.t_ns for p in pairs] == sorted(p.t_ns for p in pairs)
    # the box a consumer sees is the previous pair's (the hand goes first): invalid for the first pair only
    assert all(p.arrival_ns > 0 for p in pairs) and not pairs[0].box.valid and sum(p.box.valid for p in pairs) == N - 1
    assert np.nanmedian(np.linalg.norm(np.stack([p.xyz for p in pairs]) - hand, axis=-1)) < 0.005
    rec = open_recording(out)
    assert rec.topics()["/policy/probe"][1] == N
    counts = {}
    for topic, *_ in tapped:
        counts[topic] = counts.get(topic, 0) + 1
    assert {k: v[1] for k, v in rec.topics().items()} == counts  # the tap saw exactly what was stored


def _cli(*args):
    """Run `cchp` in this process; returns (exit code, stdout, stderr)."""
    import contextlib
    import io

    from cchp.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    return subprocess.CompletedProcess(args, code, out.getvalue(), err.getvalue())


def test_cli_record_info_recover_round_trip(videos, tmp_path):
    d, paths, _, _ = videos
    out = tmp_path / "rec.mcap"
    r = _cli("collect", "record", "--cam0", str(paths[0]), "--cam1", str(paths[1]), "--calibration",
             str(d / "calib.json"), "--user", "U02", "--handler", "H01", "--protocol", "none", "-o", str(out), "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout.splitlines()[-1])["pairs"] == N  # JSON Lines: the summary comes last
    r = _cli("collect", "info", str(out), "--json")
    assert r.returncode == 0, r.stderr
    assert "/box/track" in r.stdout
    cut = tmp_path / "cut.mcap"
    data = out.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])  # a crashed recorder's file: no summary, no footer
    with pytest.raises(DataError):
        list(open_recording(cut).messages())
    fixed = tmp_path / "fixed.mcap"
    r = _cli("collect", "recover", str(cut), "-o", str(fixed), "--json")
    assert r.returncode == 0, r.stderr
    rec = open_recording(fixed)
    assert rec.metadata["session"]["user_id"] == "U02"
    assert 0 < rec.topics()["/box/track"][1] <= N


@pytest.mark.slow
def test_sigkill_loses_at_most_the_last_second(videos, tmp_path):
    d, paths, R, t = videos
    # a 10 s stream: the rendered frames, back and forth, replayed in real time
    long = []
    import cv2

    for p in paths:
        cap = cv2.VideoCapture(str(p))
        frames = []
        while (ok := cap.read())[0]:
            frames.append(ok[1])
        q = tmp_path / p.name
        w = cv2.VideoWriter(str(q), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (640, 480))
        for _ in range(8):
            for f in frames + frames[::-1]:
                w.write(f)
        w.release()
        long.append(q)
    out = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "cchp.cli", "collect", "record", "--cam0", str(long[0]),
                             "--cam1", str(long[1]), "--calibration", str(d / "calib.json"), "--user", "U",
                             "--handler", "H", "--protocol", "none", "--realtime", "-o", str(out)],
                            stderr=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
    time.sleep(5.0)
    os.kill(proc.pid, signal.SIGKILL)
    killed_ns = time.time_ns()
    proc.wait()
    fixed = tmp_path / "fixed.mcap"
    r = subprocess.run([sys.executable, "-m", "cchp.cli", "collect", "recover", str(out), "-o", str(fixed)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    # log time = when the recorder received the frame: what the recorder had done before the kill
    last = max(m.log_time_ns for m in open_recording(fixed).messages(["/box/track"]))
    n = open_recording(fixed).topics()["/box/track"][1]
    lost_s = (killed_ns - last) / 1e9
    assert n > 30 and lost_s <= 1.0, f"lost {lost_s:.2f} s of {n} pairs"


class _Stalling(FrameSource):
    """A live camera that stops after ``n`` frames (paced at its fps, as a camera is)."""

    live = True

    def __init__(self, inner: VideoFileSource, n: int) -> None:
        super().__init__(inner.name, inner.fps)
        self.inner, self.n = inner, n

    def _open(self):
        self.inner.open()

    def _read(self):
        if self._index >= self.n:
            self.end_reason = "camera stopped delivering (no frame for 2.0 s)"
            return None
        time.sleep(1.0 / self.fps)
        f = self.inner.read()
        return f.image, f.t_ns

    def _close(self):
        self.inner.close()


def test_stalled_camera_keeps_the_recording_and_logs_health(videos, tmp_path):
    d, paths, _, _ = videos
    srcs = (VideoFileSource(paths[0], "cam0", start_ns=START),
            _Stalling(VideoFileSource(paths[1], "cam1", start_ns=START), 20))
    out = tmp_path / "stall.mcap"
    summary = record(out, srcs, CALIB, MODEL, NoHandDetector(), None, RecorderConfig("U", "H"))
    assert summary.stop_reason.startswith("camera cam1") and summary.health["cam1.stall"] == 1
    rec = open_recording(out)
    kinds = [m.data["kind"] for m in rec.messages(["/health"])]
    assert "stall" in kinds and rec.topics()["/box/track"][1] >= 19


def test_malformed_openpose_json_becomes_health_event(videos, tmp_path):
    d, paths, _, _ = videos
    for cam in ("cam0", "cam1"):
        (tmp_path / cam).mkdir()
        for i in range(N):
            body = "{truncated" if (cam == "cam0" and i == 5) else json.dumps({"people": []})
            (tmp_path / cam / f"v_{i:012d}_keypoints.json").write_text(body)
    det = OpenPoseJsonDetector({"cam0": tmp_path / "cam0", "cam1": tmp_path / "cam1"})
    srcs = (VideoFileSource(paths[0], "cam0", start_ns=START), VideoFileSource(paths[1], "cam1", start_ns=START))
    summary = record(tmp_path / "op.mcap", srcs, CALIB, MODEL, det, None, RecorderConfig("U", "H"))
    assert summary.pairs == N and summary.health == {"cam0.detector_error": 1}


def test_mismatched_image_size_is_refused_before_writing(videos, tmp_path):
    d, paths, _, _ = videos
    from dataclasses import replace

    cams = (CALIB.cameras[0], replace(CALIB.cameras[1], width=1280, height=720))
    from collect.geometry import Calibration

    bad = Calibration(cams)
    srcs = (VideoFileSource(paths[0], "cam0"), VideoFileSource(paths[1], "cam1"))
    with pytest.raises(DataError, match="calibrated for 1280x720"):
        record(tmp_path / "x.mcap", srcs, bad, MODEL, NoHandDetector(), None, RecorderConfig("U", "H"))
    assert not (tmp_path / "x.mcap").exists()


def test_cli_bad_inputs_one_line(videos, tmp_path):
    d, paths, _, _ = videos
    (tmp_path / "bad.json").write_text("{oops")
    (tmp_path / "bad.avi").write_bytes(b"not a video")
    base = ["collect", "record", "--user", "U", "--handler", "H", "--protocol", "none"]
    cases = [
        (["--cam0", str(paths[0]), "--cam1", str(paths[1]), "--calibration", str(tmp_path / "nope.json")], "not found"),
        (["--cam0", str(paths[0]), "--cam1", str(paths[1]), "--calibration", str(tmp_path / "bad.json")], "cannot read"),
        (["--cam0", str(tmp_path / "bad.avi"), "--cam1", str(paths[1]), "--calibration", str(d / "calib.json")],
         "cannot read video"),
    ]
    for extra, msg in cases:
        r = _cli(*base, *extra, "-o", str(tmp_path / "o.mcap"))
        assert r.returncode == 1 and msg in r.stderr and "Traceback" not in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_ctrl_c_finishes_the_file_cleanly(videos, tmp_path):
    d, paths, _, _ = videos
    out = tmp_path / "int.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "cchp.cli", "collect", "record", "--cam0", str(paths[0]),
                             "--cam1", str(paths[1]), "--calibration", str(d / "calib.json"), "--user", "U",
                             "--handler", "H", "--protocol", "none", "--realtime", "-o", str(out), "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 30
    while not out.exists() and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 0, stderr
    summary = json.loads(stdout.splitlines()[-1])
    assert summary["event"] == "summary" and summary["stop_reason"] == "stopped"
    rec = open_recording(out)  # complete: readable without recover
    assert rec.metadata["end"]["status"] == "ok" and rec.topics()["/box/track"][1] > 0


def test_stops_at_max_seconds_and_at_the_end_of_the_protocol(videos, tmp_path):
    d, paths, _, _ = videos

    def srcs():
        return (VideoFileSource(paths[0], "cam0", start_ns=START), VideoFileSource(paths[1], "cam1", start_ns=START))

    s = record(tmp_path / "a.mcap", srcs(), CALIB, MODEL, NoHandDetector(), None,
               RecorderConfig("U", "H", max_seconds=0.5))
    assert s.stop_reason == "max_seconds reached" and 15 <= s.pairs <= 17
    tiny = Protocol("tiny", (CueSpec(0, "tz+", 0.3, 0.1),), countdown_s=0.1)
    s = record(tmp_path / "b.mcap", srcs(), CALIB, MODEL, NoHandDetector(), tiny,
               RecorderConfig("U", "H", lead_in_s=0.1, tail_s=0.1))
    assert s.stop_reason == "protocol finished" and s.cues_written == 3 and s.pairs < N


class _Slowed(VideoFileSource):
    """A file replayed in real time whose every frame takes 70 ms more to arrive (a slow camera)."""

    def _read(self):
        time.sleep(0.07)
        return super()._read()


def test_two_cameras_one_slowed_the_other_keeps_its_rate_and_pairing_reports_the_drops(videos, tmp_path):
    d, paths, _, _ = videos
    srcs = (VideoFileSource(paths[0], "cam0", start_ns=START, realtime=True),
            _Slowed(paths[1], "cam1", start_ns=START, realtime=True))
    t0 = time.monotonic()
    summary = record(tmp_path / "slow.mcap", srcs, CALIB, MODEL, NoHandDetector(), None, RecorderConfig("U", "H"))
    wall = time.monotonic() - t0
    assert summary.frames["cam0"] == N  # every frame of the fast camera, at its own rate
    assert wall < N * 0.07 + 1.0  # not paced by the slow one alone ...
    assert summary.stop_reason == "cam0: end of file"
    assert summary.frames["cam1"] < N and sum(v for k, v in summary.health.items() if k.endswith(".drop")) > 0
    kinds = [m.data["kind"] for m in open_recording(tmp_path / "slow.mcap").messages(["/health"])]
    assert "drop" in kinds
