"""Box model file, marker geometry and fused pose estimation on projected corners."""

from __future__ import annotations

import numpy as np
import pytest

from cchp.core.errors import DataError
from collect.box import (BoxModel, BoxPose, default_box, estimate_box_pose, marker_corners_box_frame,
                         from_matrix, to_matrix, exp_map)
from collect.render import stereo_rig


def _visible(cam, R, t, face):
    n = R @ face.R[:, 2]
    c = R @ face.t + t
    v = cam.center - c
    return n @ v / np.linalg.norm(v) > 0.25


def _detections(cams, model, R, t, rng, noise=0.3):
    cb = marker_corners_box_frame(model)
    return [{f.marker_id: cam.project(cb[f.marker_id] @ R.T + t) + rng.normal(0, noise, (4, 2))
             for f in model.faces if _visible(cam, R, t, f)} for cam in cams]


def _angle(Ra, Rb):
    return np.degrees(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1)))


def test_default_box_json_round_trip(tmp_path):
    m = default_box()
    m.save(tmp_path / "box.json")
    m2 = BoxModel.load(tmp_path / "box.json")
    assert m2.marker_ids == (0, 1, 2, 3, 4, 5) and m2.dictionary == "DICT_4X4_50"
    for a, b in zip(m.faces, m2.faces):
        np.testing.assert_allclose(a.R, b.R)
        np.testing.assert_allclose(a.t, b.t)


def test_marker_corners_lie_on_their_faces_in_aruco_order():
    m = default_box(side_m=0.1, marker_size_m=0.07)
    cb = marker_corners_box_frame(m)
    for f in m.faces:
        c = cb[f.marker_id]
        n = f.R[:, 2]
        np.testing.assert_allclose(c @ n, 0.05)  # on the face plane
        # TL->TR->BR is clockwise seen from outside: (TR-TL) x (BL-TL) points into the box... check normal
        assert np.cross(c[1] - c[0], c[3] - c[0]) @ n < 0
        np.testing.assert_allclose(np.linalg.norm(c[1] - c[0]), 0.07)


def test_bad_box_files_raise(tmp_path):
    (tmp_path / "b.json").write_text("{not json")
    with pytest.raises(DataError):
        BoxModel.load(tmp_path / "b.json")
    with pytest.raises(DataError):
        BoxModel.load(tmp_path / "missing.json")
    d = default_box().to_dict()
    d["faces"][1]["marker_id"] = 0
    with pytest.raises(DataError):
        BoxModel.from_dict(d)


def test_quaternion_helpers_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(50):
        R = exp_map(rng.normal(size=3))
        q = from_matrix(R)
        assert q[3] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-12
        np.testing.assert_allclose(to_matrix(q), R, atol=1e-12)


def test_pose_accuracy_on_noisy_corners():
    rng = np.random.default_rng(1)
    cams = stereo_rig().cameras
    m = default_box()
    pe, ae = [], []
    for _ in range(60):
        R = exp_map(rng.normal(size=3))
        t = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.3, 0.3), rng.uniform(0.05, 0.3)])
        p = estimate_box_pose(cams, _detections(cams, m, R, t, rng), m)
        assert p.valid and p.n_markers >= 2
        pe.append(np.linalg.norm(p.position - t))
        ae.append(_angle(p.R, R))
    assert np.median(pe) < 0.002 and np.median(ae) < 0.7


def test_one_camera_occluded_still_tracked():
    rng = np.random.default_rng(2)
    cams = stereo_rig().cameras
    m = default_box()
    R, t = exp_map([0.3, -0.4, 0.5]), np.array([0.02, 0.0, 0.15])
    dets = _detections(cams, m, R, t, rng)
    p = estimate_box_pose(cams, [dets[0], {}], m)
    assert p.valid and "single_camera" in p.flags
    assert np.linalg.norm(p.position - t) < 0.005


def test_nothing_usable_gives_nan_and_flag():
    cams = stereo_rig().cameras
    p = estimate_box_pose(cams, [{}, {}], default_box())
    assert not p.valid and "no_markers" in p.flags
    assert np.all(np.isnan(p.position)) and np.all(np.isnan(p.quat_xyzw))
    # unknown ids only -> also nothing usable
    p = estimate_box_pose(cams, [{42: np.zeros((4, 2))}, {}], default_box())
    assert not p.valid


def test_outlier_marker_rejected():
    rng = np.random.default_rng(3)
    cams = stereo_rig().cameras
    m = default_box()
    R, t = exp_map([0.5, 0.2, -0.3]), np.array([0.0, 0.05, 0.15])
    dets = _detections(cams, m, R, t, rng, noise=0.1)
    victim = next(iter(dets[0]))
    dets[0][victim] = dets[0][victim] + np.array([25.0, -10.0])  # a misplaced marker
    p = estimate_box_pose(cams, dets, m)
    assert p.valid and "outlier_markers_rejected" in p.flags
    assert np.linalg.norm(p.position - t) < 0.002


def test_prior_guards_against_jumps():
    rng = np.random.default_rng(4)
    cams = stereo_rig().cameras
    m = default_box()
    R, t = exp_map([0.1, 0.2, 0.3]), np.array([0.0, 0.0, 0.15])
    prior = estimate_box_pose(cams, _detections(cams, m, R, t, rng), m)
    far = _detections(cams, m, R, t + np.array([0.3, 0.0, 0.0]), rng)
    one = next(iter(far[0]))
    p = estimate_box_pose(cams, [{one: far[0][one]}, {}], m, prior=prior)  # one marker, 30 cm away
    assert not p.valid and "jump_rejected" in p.flags and np.all(np.isnan(p.position))
    # well-constrained by several markers: a real fast move (or a stale prior) is accepted
    p = estimate_box_pose(cams, far, m, prior=prior)
    assert p.valid and np.linalg.norm(p.position - (t + np.array([0.3, 0.0, 0.0]))) < 0.003
    assert isinstance(BoxPose.invalid("x"), BoxPose)


def test_prior_resolves_single_marker_ambiguity():
    rng = np.random.default_rng(7)
    cams = stereo_rig().cameras
    m = default_box()
    cb = marker_corners_box_frame(m)
    face = m.faces[3]  # -y, facing the cameras
    with_prior, without = [], []
    for _ in range(40):
        R = exp_map(rng.normal(0, 0.3, 3))
        t = np.array([0.0, 0.3, 0.1]) + rng.uniform(-0.03, 0.03, 3)  # about 1.25 m away
        px = cams[0].project(cb[face.marker_id] @ R.T + t) + rng.normal(0, 0.5, (4, 2))
        prior = BoxPose(t + rng.normal(0, 0.002, 3), from_matrix(R @ exp_map(rng.normal(0, 0.02, 3))),
                        4, 0.3, True)
        p = estimate_box_pose(cams, [{face.marker_id: px}, {}], m, prior=prior)
        q = estimate_box_pose(cams, [{face.marker_id: px}, {}], m)
        assert p.valid and "single_marker" in p.flags
        with_prior.append(_angle(p.R, R))
        without.append(_angle(q.R, R))
    # one far marker is ambiguous (IPPE's two solutions fit equally well): flips of tens of degrees ...
    assert sum(e > 25 for e in without) >= 2
    # ... which the previous pose resolves; what remains is the single marker's own noise
    assert max(with_prior) < 15 and np.median(with_prior) < 3
