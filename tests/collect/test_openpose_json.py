"""OpenPose JSON backend (finished and live folders) and the synthetic backend."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest

from collect.detectors import DetectorError, OpenPoseJsonDetector, SyntheticDetector, parse_openpose_json
from collect.render import stereo_rig


def _doc(uv, conf, extra_people=()):
    flat = np.concatenate([uv, conf[:, None]], axis=1).ravel().tolist()
    people = [{"person_id": [-1], "hand_right_keypoints_2d": flat, "hand_left_keypoints_2d": [0.0] * 63}]
    return json.dumps({"version": 1.3, "people": list(extra_people) + people})


def _write(folder, cam, i, text):
    (folder / f"{cam}_{i:012d}_keypoints.json").write_text(text)


def test_parse_picks_most_confident_right_hand_and_marks_zero_conf_missing():
    rng = np.random.default_rng(0)
    uv = rng.uniform(0, 600, (21, 2))
    conf = np.full(21, 0.8)
    conf[4] = 0.0
    weak = {"hand_right_keypoints_2d": [1.0, 1.0, 0.1] * 21}
    kp = parse_openpose_json(_doc(uv, conf, [weak]))
    np.testing.assert_allclose(kp.uv[:4], uv[:4])
    assert np.all(np.isnan(kp.uv[4])) and kp.conf[4] == 0 and kp.conf[0] == pytest.approx(0.8)


def test_no_people_means_not_seen():
    kp = parse_openpose_json('{"version": 1.3, "people": []}')
    assert not kp.seen and np.all(np.isnan(kp.uv))


@pytest.mark.parametrize("text,match", [("{", "malformed"), ('{"people": 3}', "people"),
                                        ('{"people": [{"hand_right_keypoints_2d": [1, 2, 3]}]}', "63")])
def test_malformed_json_raises_detector_error(text, match):
    with pytest.raises(DetectorError, match=match):
        parse_openpose_json(text, "x.json")


def test_finished_folder_by_frame_index(tmp_path):
    d0, d1 = tmp_path / "c0", tmp_path / "c1"
    d0.mkdir(), d1.mkdir()
    uv = np.tile(np.arange(21.0)[:, None], (1, 2))
    for i in range(3):
        _write(d0, "video0", i, _doc(uv + i, np.full(21, 0.9)))
        _write(d1, "video1", i, _doc(uv - i, np.full(21, 0.9)))
    det = OpenPoseJsonDetector({"cam0": d0, "cam1": d1})
    assert det.detect("cam0", 2, 0).uv[0, 0] == 2.0
    assert det.detect("cam1", 1, 0).uv[0, 0] == -1.0
    assert not det.detect("cam0", 7, 0).seen  # no file for that frame: not detected
    _write(d0, "video0", 3, "{broken")
    det = OpenPoseJsonDetector({"cam0": d0, "cam1": d1})
    with pytest.raises(DetectorError, match="malformed"):
        det.detect("cam0", 3, 0)


def test_live_folder_waits_for_the_file(tmp_path):
    uv = np.zeros((21, 2)) + 5.0

    def writer():
        time.sleep(0.15)
        _write(tmp_path, "v", 0, _doc(uv, np.full(21, 0.7)))

    th = threading.Thread(target=writer)
    th.start()
    det = OpenPoseJsonDetector({"cam0": tmp_path}, live=True, timeout_s=2.0)
    kp = det.detect("cam0", 0, 0)
    th.join()
    assert kp.seen and kp.uv[0, 0] == 5.0
    with pytest.raises(DetectorError, match="within"):
        OpenPoseJsonDetector({"cam0": tmp_path}, live=True, timeout_s=0.05).detect("cam0", 1, 0)


def test_missing_folders_are_clear_errors(tmp_path):
    with pytest.raises(DetectorError, match="not found"):
        OpenPoseJsonDetector({"cam0": tmp_path / "nope"})
    with pytest.raises(DetectorError, match="no \\*_keypoints.json"):
        OpenPoseJsonDetector({"cam0": tmp_path})


def test_synthetic_detector_projects_truth():
    calib = stereo_rig()
    xyz = np.zeros((2, 21, 3)) + np.array([0.0, 0.0, 0.1])
    det = SyntheticDetector(calib, xyz, noise_px=0.0)
    kp = det.detect("cam1", 0, 0)
    np.testing.assert_allclose(kp.uv, np.tile(calib.camera("cam1").project(xyz[0, 0]), (21, 1)))
    assert not det.detect("cam1", 5, 0).seen
