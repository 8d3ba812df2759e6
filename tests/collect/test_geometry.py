"""Camera projection agrees with OpenCV; calibration files round-trip and reject junk."""

import cv2
import numpy as np
import pytest

from cchp.core.errors import DataError
from collect.geometry import Calibration, CameraModel


def _camera(rng):
    rvec = rng.normal(size=3) * 0.3
    R, _ = cv2.Rodrigues(rvec)
    K = np.array([[600.0, 0, 320], [0, 610.0, 240], [0, 0, 1]])
    return CameraModel("cam0", 640, 480, K, np.array([0.05, -0.1, 0.001, -0.002, 0.02]), R, np.array([0.1, -0.05, 1.0]))


def test_project_matches_opencv():
    rng = np.random.default_rng(0)
    cam = _camera(rng)
    pts = rng.uniform(-0.3, 0.3, size=(50, 3))
    ours = cam.project(pts)
    ref, _ = cv2.projectPoints(pts, cv2.Rodrigues(cam.R)[0], cam.t, cam.K, cam.dist)
    np.testing.assert_allclose(ours, ref.reshape(-1, 2), atol=1e-6)


def test_project_behind_camera_and_nan_give_nan():
    cam = _camera(np.random.default_rng(1))
    behind = cam.center + cam.R.T @ np.array([0, 0, -1.0])
    out = cam.project(np.array([behind, [np.nan, 0, 0]]))
    assert np.isnan(out).all()


def test_calibration_roundtrip(tmp_path):
    cam = _camera(np.random.default_rng(2))
    cal = Calibration((cam, CameraModel("cam1", 640, 480, cam.K)), {"rms_px": [0.2, 0.3]})
    cal.save(tmp_path / "c.json")
    back = Calibration.load(tmp_path / "c.json")
    np.testing.assert_allclose(back.cameras[0].R, cam.R)
    assert back.metrics == {"rms_px": [0.2, 0.3]}
    assert back.baseline_m == pytest.approx(np.linalg.norm(cam.center))


@pytest.mark.parametrize("text", ["", "[]", '{"format": "x"}', '{"format": "cchp.calibration", "version": 9}',
                                  '{"format": "cchp.calibration", "version": 1, "cameras": [{"name": "a"}]}'])
def test_bad_calibration_files(tmp_path, text):
    (tmp_path / "c.json").write_text(text)
    with pytest.raises(DataError):
        Calibration.load(tmp_path / "c.json")


def test_missing_calibration_file(tmp_path):
    with pytest.raises(DataError, match="not found"):
        Calibration.load(tmp_path / "none.json")
