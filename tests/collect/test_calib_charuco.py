"""Stereo calibration on rendered ChArUco views (acceptance: focal < 0.5 %, RMS < 0.5 px, baseline < 2 mm)."""

from __future__ import annotations

import numpy as np
import pytest

from cchp.core.errors import DataError
from collect.board import BoardSpec, corners_board_frame, printable_image
from collect.calibrate import CalibrationConfig, calibrate_stereo
from collect.geometry import Calibration
from collect.render import RenderEffects, charuco_views, stereo_rig

SPEC = BoardSpec()


@pytest.fixture(scope="module")
def rendered():
    truth = stereo_rig(distance_m=0.6, height_m=0.6, target=(0.14, -0.1, 0.0), dist=[-0.12, 0.05, 0, 0, 0])
    rng = np.random.default_rng(0)
    a, b = charuco_views(truth, SPEC, 12, rng, RenderEffects(blur_px=0.6, noise=2.0, ramp=0.15),
                         distance_m=(0.55, 0.8))
    return truth, a, b, calibrate_stereo(a, b, SPEC)


def test_calibration_meets_acceptance(rendered, tmp_path):
    truth, a, b, cal = rendered
    for est, ref in zip(cal.cameras, truth.cameras):
        assert abs(est.K[0, 0] / ref.K[0, 0] - 1) < 0.005
        assert abs(est.K[1, 1] / ref.K[1, 1] - 1) < 0.005
        assert cal.metrics["rms_px"][est.name] < 0.5
        # world frame from the table view: camera centres within 5 mm
        assert np.linalg.norm(est.center - ref.center) < 0.005
    assert abs(cal.baseline_m - truth.baseline_m) < 0.002
    assert cal.metrics["epipolar_px"] < 0.5
    cal.save(tmp_path / "calib.json")
    again = Calibration.load(tmp_path / "calib.json")
    np.testing.assert_allclose(again.cameras[1].K, cal.cameras[1].K)


def test_world_frame_puts_the_table_board_at_z0(rendered):
    truth, a, b, cal = rendered
    from collect.board import board_to_world

    pts = board_to_world(corners_board_frame(SPEC))
    # the board corners project to the same pixels with the estimated and the true cameras
    for est, ref in zip(cal.cameras, truth.cameras):
        assert np.max(np.linalg.norm(est.project(pts) - ref.project(pts), axis=1)) < 1.0


def test_corrupted_view_is_rejected_as_outlier(rendered):
    import cv2

    truth, a, b, _ = rendered
    a = list(a)
    h, w = a[7].shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    # a wavy, non-projective warp (a bent board / rolling shutter): no camera model explains it
    a[7] = cv2.remap(a[7], u + 4 * np.sin(v / 25), v + 4 * np.cos(u / 25), cv2.INTER_LINEAR, borderValue=110)
    cal = calibrate_stereo(a, b, SPEC)
    assert cal.metrics["views_rejected"]["cam0"] >= 1
    assert cal.metrics["rms_px"]["cam0"] < 0.5


def test_refuses_when_threshold_exceeded(rendered):
    truth, a, b, _ = rendered
    with pytest.raises(DataError, match="refused"):
        calibrate_stereo(a[:7], b[:7], SPEC, CalibrationConfig(max_rms_px=0.01))


def test_bad_inputs_raise_clear_errors(rendered):
    truth, a, b, _ = rendered
    with pytest.raises(DataError, match="same"):
        calibrate_stereo(a, b[:-1], SPEC)
    small = [img[:240, :320] for img in b]
    with pytest.raises(DataError, match="size"):
        calibrate_stereo(a, small, SPEC)
    blank = [np.full_like(img, 110) for img in a]
    with pytest.raises(DataError, match="usable board views"):
        calibrate_stereo(blank, b, SPEC)


def test_printable_board_has_true_scale():
    img = printable_image(SPEC, dpi=200)
    px_per_m = 200 / 0.0254
    margin = int(round(0.01 * px_per_m))
    assert img.shape[1] == int(round(0.28 * px_per_m)) + 2 * margin
    assert img.dtype == np.uint8 and img.min() == 0 and img.max() == 255
