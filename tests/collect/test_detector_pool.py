"""DetectorPool: the built-in detector in a process per camera, frames it cannot take in time dropped and
counted; the recorder feeding it as frames arrive."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.realtime  # paced by the wall clock: no other test runs beside it (tests/conftest.py)

cv2 = pytest.importorskip("cv2")

from collect.detectors.mediapipe import MediaPipeDetector  # noqa: E402
from collect.detectors.pool import DetectorPool  # noqa: E402


def _zidane_frames(n: int) -> list[np.ndarray]:
    spec = importlib.util.spec_from_file_location("cchp_tests_photos", Path(__file__).parents[1] / "photos.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    img = cv2.imread(str(mod.photo("zidane.jpg")))
    return [np.ascontiguousarray(img[160:640, 600 + i:1240 + i]) for i in range(n)]


@pytest.fixture(scope="module")
def pool():
    p = DetectorPool("mediapipe", ["cam0", "cam1"], hand="left")
    yield p
    p.close()


def test_each_camera_detects_in_its_own_process_as_the_in_process_detector_does(pool):
    frames = _zidane_frames(6)
    ref = MediaPipeDetector("lite", hand="left")
    try:
        for i, f in enumerate(frames):
            for cam in ("cam0", "cam1"):
                assert pool.submit(cam, i, i * 33_000_000, f, block=True)
            for cam in ("cam0", "cam1"):
                got = pool.detect(cam, i, i * 33_000_000, f)
                want = ref.detect(cam, i, i * 33_000_000, f)
                np.testing.assert_allclose(got.uv, want.uv, atol=1e-3)
                np.testing.assert_allclose(got.conf, want.conf, atol=1e-6)
    finally:
        ref.close()
    assert pool.name == "mediapipe:lite" and pool.pop_drops() == {}


def test_frames_it_cannot_take_are_dropped_counted_and_a_gap(pool):
    frames = _zidane_frames(1) * 12
    base = 1000
    took = [pool.submit("cam0", base + i, (base + i) * 33_000_000, f) for i, f in enumerate(frames)]
    assert took[0] and not all(took)  # two in flight at most, and the rest come too fast
    kps = [pool.detect("cam0", base + i, (base + i) * 33_000_000, f) for i, f in enumerate(frames)]
    assert [k.seen for k in kps] == took
    drops = pool.pop_drops()
    assert drops == {"cam0": took.count(False)} and pool.pop_drops() == {}
    st = pool.stats()
    assert st["cam0"]["drops"] == took.count(False) and st["cam0"]["rate_hz"] > 0


def test_a_slow_detector_keeps_the_same_pairs_in_both_cameras(pool):
    import time

    frame = _zidane_frames(1)[0]
    period = 33_333_333
    base = 5000
    taken = {"cam0": [], "cam1": []}
    for i in range(12):
        for cam in ("cam0", "cam1"):
            pool._cams[cam].busy_s = 0.05  # as if each frame took 50 ms: only every second pair fits
        t0 = (base + i) * period
        taken["cam0"].append(pool.submit("cam0", base + i, t0, frame))
        taken["cam1"].append(pool.submit("cam1", base + i, t0 + period // 3, frame))  # unsynced cameras
        time.sleep(0.06)  # the workers keep up with every second pair
    for i in range(12):
        for cam in ("cam0", "cam1"):
            pool.detect(cam, base + i, (base + i) * period, frame)
    assert taken["cam0"] == taken["cam1"]  # the same pairs kept in both cameras: each has both views
    assert 4 <= sum(taken["cam0"]) <= 8
    pool.pop_drops()


def test_a_live_frame_not_back_in_time_is_dropped_and_its_late_keypoints_discarded(pool):
    import time

    frame = _zidane_frames(1)[0]
    pool.pop_drops()
    pool.live_timeout_s = 0.0  # nothing comes back in time
    try:
        for cam in ("cam0", "cam1"):
            pool._cams[cam].busy_s = 0.0
        assert pool.submit("cam0", 9000, 9000 * 33_333_333, frame)
        kp = pool.detect("cam0", 9000, 9000 * 33_333_333, frame)
    finally:
        pool.live_timeout_s = 0.08
    assert not kp.seen and pool.pop_drops() == {"cam0": 1}
    deadline = time.monotonic() + 5
    while pool._cams["cam0"].expired and time.monotonic() < deadline:  # the late result arrives, is dropped
        time.sleep(0.01)
    assert not pool._cams["cam0"].expired and 9000 not in pool._cams["cam0"].results
    assert pool.submit("cam0", 9001, 9001 * 33_333_333, frame, block=True)  # files: no deadline
    assert pool.detect("cam0", 9001, 9001 * 33_333_333, frame).seen


def test_recorder_feeds_the_pool_and_reports_its_rate(tmp_path):
    from collect.box import default_box
    from collect.cameras import ImageFolderSource
    from collect.recorder import RecorderConfig, record
    from collect import open_recording
    from collect.render import stereo_rig

    frames = _zidane_frames(20)
    for cam in ("cam0", "cam1"):
        (tmp_path / cam).mkdir()
        for i, f in enumerate(frames):
            cv2.imwrite(str(tmp_path / cam / f"f{i:03d}.png"), f)
    srcs = tuple(ImageFolderSource(tmp_path / c, c, start_ns=10**18) for c in ("cam0", "cam1"))
    calib = stereo_rig()
    statuses = []
    det = DetectorPool("mediapipe", ["cam0", "cam1"], hand="left")
    try:
        s = record(tmp_path / "rec.mcap", srcs, calib, default_box(), det, None, RecorderConfig("U", "H"),
                   status=statuses.append)
    finally:
        det.close()
    assert s.pairs == 20 and not any(k.endswith("detector.drop") for k in s.health)  # files: nothing dropped
    assert set(statuses[-1].detector) == {"cam0", "cam1"} and "det cam0" in statuses[-1].line()
    hand2d = [m.data for m in open_recording(tmp_path / "rec.mcap").messages(["/cam1/hand2d"])]
    assert len(hand2d) == 20 and all(h["keypoints"][0] is not None for h in hand2d)
    assert hand2d[0]["detector"] == "mediapipe:lite"
    from collect.info import format_info, recording_info

    info = recording_info(tmp_path / "rec.mcap")
    d = info["detectors"]["cam0"]
    assert (d["detector"], d["frames"], d["with_hand"], d["drops"]) == ("mediapipe:lite", 20, 20, 0)
    assert d["rate_hz"] > 0 and "detector    cam0: mediapipe:lite" in format_info(info)


def test_info_counts_the_detector_drops_of_each_camera(tmp_path):
    from collect.info import recording_info
    from collect.messages import hand2d_message, health_message
    from collect.recording import RecordingWriter

    with RecordingWriter(tmp_path / "r.mcap") as w:
        for i in range(31):
            t = 10**18 + i * 33_333_333
            uv = np.full((21, 2), np.nan) if i % 3 else np.ones((21, 2))
            w.write("/cam0/hand2d", "cchp.HandKeypoints2D", hand2d_message(t, "cam0", uv, np.ones(21), "mediapipe:full"), t)
        w.write("/health", "cchp.Health", health_message(t, "cam0.detector", "drop", 20, "busy"), t)
    d = recording_info(tmp_path / "r.mcap")["detectors"]["cam0"]
    assert (d["frames"], d["with_hand"], d["drops"]) == (31, 11, 20)
    assert d["rate_hz"] == pytest.approx(11 / 1.0, rel=0.01)


def test_collect_record_with_the_built_in_detector(tmp_path, cli):
    import json

    from collect import open_recording
    from collect.render import stereo_rig

    for cam in ("cam0", "cam1"):
        (tmp_path / cam).mkdir()
        for i, f in enumerate(_zidane_frames(12)):
            cv2.imwrite(str(tmp_path / cam / f"f{i:03d}.png"), f)
    stereo_rig().save(tmp_path / "calib.json")
    r = cli("collect", "record", "--cam0", tmp_path / "cam0", "--cam1", tmp_path / "cam1", "--calibration",
            tmp_path / "calib.json", "--user", "U", "--handler", "H", "--protocol", "none", "--detector",
            "mediapipe", "--hand", "left", "-o", tmp_path / "rec.mcap", "--json")
    assert r.code == 0, r.err
    events = [json.loads(line) for line in r.out.splitlines()]
    status = [e for e in events if e["event"] == "status"]
    assert status and set(status[-1]["detector"]) == {"cam0", "cam1"}  # rate and drops per camera
    assert events[-1]["event"] == "summary" and events[-1]["pairs"] == 12
    rec = open_recording(tmp_path / "rec.mcap")
    assert "/cam0/image" not in rec.topics()  # a live detector named: frames are not stored by default
    hand2d = [m.data for m in rec.messages(["/cam0/hand2d"])]
    assert len(hand2d) == 12 and all(h["detector"] == "mediapipe:lite" and h["keypoints"][8] for h in hand2d)
