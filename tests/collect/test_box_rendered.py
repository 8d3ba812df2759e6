"""Box tracking on rendered images (acceptance: 0.5-1.2 m, median < 3 mm and < 1 deg; occlusions)."""

from __future__ import annotations

import numpy as np
import pytest

from collect.box import default_box, detect_markers, estimate_box_pose, make_detector
from cchp.core.so3 import exp_map
from collect.render import RenderEffects, box_views, stereo_rig

MODEL = default_box()


def _angle(Ra, Rb):
    return np.degrees(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1)))


def _random_pose(calib, rng, dist_range=(0.5, 1.2)):
    cams = calib.cameras
    mid = 0.5 * (cams[0].center + cams[1].center)
    fwd = np.mean([c.R[2] for c in cams], axis=0)
    fwd /= np.linalg.norm(fwd)
    t = mid + rng.uniform(*dist_range) * fwd + rng.uniform(-0.05, 0.05, 3)
    return exp_map(rng.normal(size=3)), t


@pytest.fixture(scope="module")
def calib():
    return stereo_rig(baseline_m=0.36, distance_m=0.8, height_m=0.4, target=(0.0, 0.0, 0.2))


def test_rendered_pose_accuracy_over_05_to_12_m(calib):
    rng = np.random.default_rng(0)
    det = make_detector(MODEL)
    pe, ae = [], []
    for i in range(24):
        R, t = _random_pose(calib, rng)
        eff = RenderEffects(blur_px=rng.uniform(0.3, 1.0), noise=rng.uniform(1, 4), gain=rng.uniform(0.7, 1.2),
                            ramp=rng.uniform(-0.3, 0.3))
        imgs = box_views(calib, MODEL, R, t, rng, eff)
        p = estimate_box_pose(calib.cameras, [detect_markers(det, im, MODEL.marker_ids) for im in imgs], MODEL)
        if p.valid:
            pe.append(np.linalg.norm(p.position - t))
            ae.append(_angle(p.R, R))
    assert len(pe) >= 22  # nearly every frame tracked
    assert np.median(pe) < 0.003 and np.median(ae) < 1.0


def test_one_camera_occluded_still_tracked(calib):
    rng = np.random.default_rng(1)
    det = make_detector(MODEL)
    R, t = exp_map([0.4, -0.3, 0.6]), np.array([0.0, 0.0, 0.2])
    blocked = RenderEffects(occluders=((320, 240, 400, 300),))
    imgs = box_views(calib, MODEL, R, t, rng, [RenderEffects(noise=2), blocked])
    dets = [detect_markers(det, im, MODEL.marker_ids) for im in imgs]
    assert dets[1] == {}
    p = estimate_box_pose(calib.cameras, dets, MODEL)
    assert p.valid and "single_camera" in p.flags
    assert np.linalg.norm(p.position - t) < 0.006 and _angle(p.R, R) < 2.0


def test_partial_occlusion_keeps_tracking(calib):
    rng = np.random.default_rng(2)
    det = make_detector(MODEL)
    R, t = exp_map([0.4, -0.3, 0.6]), np.array([0.0, 0.0, 0.2])
    c = calib.cameras[0].project(t)
    partial = RenderEffects(noise=2, occluders=((c[0] - 30, c[1], 30, 80),))
    imgs = box_views(calib, MODEL, R, t, rng, [partial, RenderEffects(noise=2)])
    p = estimate_box_pose(calib.cameras, [detect_markers(det, im, MODEL.marker_ids) for im in imgs], MODEL)
    assert p.valid and np.linalg.norm(p.position - t) < 0.004


def test_all_markers_occluded_gives_nan_and_flag(calib):
    rng = np.random.default_rng(3)
    det = make_detector(MODEL)
    R, t = exp_map([0.1, 0.2, 0.3]), np.array([0.0, 0.0, 0.2])
    blocked = RenderEffects(occluders=((320, 240, 400, 300),))
    imgs = box_views(calib, MODEL, R, t, rng, blocked)
    prior = estimate_box_pose(calib.cameras, [detect_markers(det, im, MODEL.marker_ids)
                                              for im in box_views(calib, MODEL, R, t, rng)], MODEL)
    assert prior.valid
    p = estimate_box_pose(calib.cameras, [detect_markers(det, im, MODEL.marker_ids) for im in imgs], MODEL,
                          prior=prior)
    assert not p.valid and p.flags == ("no_markers",) and p.n_markers == 0
    assert np.all(np.isnan(p.position)) and np.all(np.isnan(p.quat_xyzw)) and np.isnan(p.reproj_px)
