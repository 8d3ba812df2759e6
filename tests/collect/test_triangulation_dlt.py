"""Triangulation: agreement with cv2.triangulatePoints, accuracy under noise, missing views."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cchp.core.errors import DataError
from collect.render import stereo_rig
from collect.triangulation import TriangulationConfig, triangulate


def _hand_points(rng, T, center=(0.0, 0.0, 0.1)):
    return np.asarray(center) + rng.uniform(-0.1, 0.1, size=(T, 21, 3))


def _observe(cams, X, rng, noise_px=0.0):
    uv = np.stack([c.project(X) for c in cams])
    return uv + rng.normal(0, noise_px, uv.shape) if noise_px else uv


def test_noise_free_matches_truth_and_opencv():
    rng = np.random.default_rng(0)
    cams = stereo_rig().cameras
    X = _hand_points(rng, 5)
    uv = _observe(cams, X, rng)
    out = triangulate(cams, uv, np.ones(uv.shape[:-1]))
    assert out.xyz.shape == (5, 21, 3) and out.conf.shape == (5, 21) and out.reproj_px.shape == (5, 21)
    np.testing.assert_allclose(out.xyz, X, atol=1e-9)
    ref = cv2.triangulatePoints(cams[0].P, cams[1].P, uv[0].reshape(-1, 2).T, uv[1].reshape(-1, 2).T)
    np.testing.assert_allclose(out.xyz.reshape(-1, 3), (ref[:3] / ref[3]).T, atol=1e-7)
    assert np.all(out.reproj_px < 1e-6)


def test_distorted_cameras_are_undistorted_first():
    rng = np.random.default_rng(1)
    cams = stereo_rig(dist=[-0.2, 0.05, 0.001, -0.001, 0.0]).cameras
    X = _hand_points(rng, 3)
    uv = _observe(cams, X, rng)
    out = triangulate(cams, uv, np.ones(uv.shape[:-1]))
    np.testing.assert_allclose(out.xyz, X, atol=1e-6)


def test_one_pixel_noise_at_08m_median_below_5mm():
    rng = np.random.default_rng(2)
    cams = stereo_rig(distance_m=0.8, height_m=0.0).cameras
    X = _hand_points(rng, 200)
    uv = _observe(cams, X, rng, noise_px=1.0)
    out = triangulate(cams, uv, np.ones(uv.shape[:-1]))
    err = np.linalg.norm(out.xyz - X, axis=-1)
    assert np.median(err) < 0.005


def test_zero_confidence_or_nan_in_one_view_gives_nan():
    rng = np.random.default_rng(3)
    cams = stereo_rig().cameras
    X = _hand_points(rng, 4)
    uv = _observe(cams, X, rng)
    conf = np.ones(uv.shape[:-1])
    conf[1, 2, 5] = 0.0
    uv[0, 3, 7] = np.nan
    out = triangulate(cams, uv, conf)
    assert np.all(np.isnan(out.xyz[2, 5])) and out.conf[2, 5] == 0 and np.isnan(out.reproj_px[2, 5])
    assert np.all(np.isnan(out.xyz[3, 7])) and out.conf[3, 7] == 0
    assert np.isfinite(out.xyz).sum() == (4 * 21 - 2) * 3


def test_inconsistent_views_rejected_by_reprojection_threshold():
    rng = np.random.default_rng(4)
    cams = stereo_rig().cameras
    X = _hand_points(rng, 2)
    uv = _observe(cams, X, rng)
    uv[1, 0, 0] += (0.0, 60.0)  # a wrong match: 60 px off the epipolar line
    out = triangulate(cams, uv, np.ones(uv.shape[:-1]), TriangulationConfig(max_reproj_px=5.0))
    assert np.all(np.isnan(out.xyz[0, 0]))
    assert np.all(np.isfinite(out.xyz[1]))


def test_three_views_drop_the_outlier_view():
    rng = np.random.default_rng(5)
    two = stereo_rig().cameras
    from collect.render import look_at

    cams = (*two, look_at("cam2", (0.0, -0.6, 1.0), (0.0, 0.0, 0.1)))
    X = _hand_points(rng, 2)
    uv = _observe(cams, X, rng)
    uv[2, 1, 3] += (80.0, 0.0)
    out = triangulate(cams, uv, np.ones(uv.shape[:-1]), TriangulationConfig(max_reproj_px=3.0))
    np.testing.assert_allclose(out.xyz[1, 3], X[1, 3], atol=1e-6)
    assert out.n_views[1, 3] == 2 and out.n_views[0, 0] == 3


def test_output_confidence_is_mean_of_view_confidences():
    rng = np.random.default_rng(6)
    cams = stereo_rig().cameras
    X = _hand_points(rng, 1)
    uv = _observe(cams, X, rng)
    conf = np.stack([np.full((1, 21), 0.9), np.full((1, 21), 0.3)])
    out = triangulate(cams, uv, conf)
    np.testing.assert_allclose(out.conf, 0.6)


def test_bad_shapes_raise():
    cams = stereo_rig().cameras
    with pytest.raises(DataError):
        triangulate(cams, np.zeros((2, 3, 21)), np.zeros((2, 3)))
    with pytest.raises(DataError):
        triangulate(cams, np.zeros((2, 3, 21, 2)), np.zeros((2, 3, 20)))
    with pytest.raises(DataError):
        triangulate(cams[:1], np.zeros((1, 3, 21, 2)), np.zeros((1, 3, 21)))


@settings(max_examples=15, deadline=None)
@given(st.floats(0.1, 0.6), st.floats(0.5, 1.2), st.floats(-0.3, 0.6), st.integers(0, 2**16))
def test_property_exact_recovery_for_any_rig(baseline, distance, height, seed):
    rng = np.random.default_rng(seed)
    cams = stereo_rig(baseline_m=baseline, distance_m=distance, height_m=height).cameras
    X = _hand_points(rng, 2)
    uv = _observe(cams, X, rng)
    conf = rng.uniform(0.05, 1.0, uv.shape[:-1])
    out = triangulate(cams, uv, conf)
    np.testing.assert_allclose(out.xyz, X, atol=1e-7)
    assert np.all(out.reproj_px < 1e-5) and np.all((out.conf > 0) & (out.conf <= 1))
