"""Unit behaviour of the synthesiser's parts: rotations, hand model, users, timeline, sensing, box track."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from cchp.core.errors import DataError
from collect.box import default_box, estimate_box_pose, marker_corners_box_frame
from collect.protocol import default_protocol
from collect.synth import SimulatedUser, UserSpec, default_rig, sample_users
from cchp.core.so3 import exp_map, from_matrix, log_map, to_matrix
from collect.synth.box_track import track_box
from collect.synth.hand_model import HandShape, bone_lengths, hand_keypoints
from collect.synth.motions import session_timeline
from collect.synth.sensing import SensingSpec, sense_hand, sense_markers

rotvecs = st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3).map(np.array)


@settings(max_examples=50, deadline=None)
@given(rotvecs)
def test_so3_matches_scipy(rv):
    R = exp_map(rv)
    assert np.allclose(R, Rotation.from_rotvec(rv).as_matrix(), atol=1e-10)
    q = from_matrix(R)
    ref = Rotation.from_rotvec(rv).as_quat()
    assert np.allclose(q, ref * np.sign(ref[3] or 1), atol=1e-9)
    assert np.allclose(to_matrix(q), R, atol=1e-10)
    assert np.allclose(exp_map(log_map(R)), R, atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(st.floats(0.8, 1.2), st.lists(st.floats(-0.3, 1.6), min_size=20, max_size=20), rotvecs)
def test_bones_are_rigid_whatever_the_pose(scale, angles, rv):
    shape = HandShape.scaled(scale)
    a = np.array(angles).reshape(1, 5, 4)
    kp = hand_keypoints(shape, np.array([[0.1, -0.2, 0.3]]), exp_map(rv)[None], a)
    assert kp.shape == (1, 21, 3)
    assert np.allclose(bone_lengths(kp)[0], shape.bone_lengths, atol=1e-12)


def test_flexion_curls_fingers_towards_the_palm():
    shape = HandShape.scaled(1.0)
    flat, curled = np.zeros((1, 5, 4)), np.zeros((1, 5, 4))
    curled[0, 1:, 1:] = 1.2
    kf = hand_keypoints(shape, np.zeros((1, 3)), np.eye(3)[None], flat)[0]
    kc = hand_keypoints(shape, np.zeros((1, 3)), np.eye(3)[None], curled)[0]
    for tip in (8, 12, 16, 20):
        assert kc[tip, 2] < -0.02 and abs(kf[tip, 2]) < 1e-12  # palm side is -z of the hand frame
        assert np.linalg.norm(kc[tip]) < np.linalg.norm(kf[tip])


def test_hand_shape_rejects_bad_input():
    with pytest.raises(DataError):
        HandShape.scaled(2.0)
    with pytest.raises(DataError):
        hand_keypoints(HandShape.scaled(), np.zeros((1, 3)), np.eye(3)[None], np.zeros((1, 4, 4)))


def test_default_users_have_every_family_and_three_inconsistent():
    users = sample_users(15, seed=0)
    assert [u.id for u in users] == [f"U{i:02d}" for i in range(1, 16)]
    assert {u.family for u in users} == {"mimic", "mirror", "wrist_only", "pointing", "rate"}
    assert sum(not u.consistent for u in users) == 3
    assert sample_users(15, seed=0) == users and sample_users(15, seed=1) != users
    assert UserSpec.from_params(users[4].params()) == users[4]


def test_user_spec_validation():
    with pytest.raises(DataError, match="family"):
        UserSpec("X", "telepathy")
    with pytest.raises(DataError, match="permutation"):
        UserSpec("X", "mimic", wrist_perm=((1, 1, 0), (0, 1, 0), (0, 0, 1)))


def test_offline_gesture_and_online_stream():
    spec = next(u for u in sample_users(15, 0) if u.family == "mimic" and u.consistent)
    p = default_protocol()
    t = np.arange(151) / 30
    intent = p.twist(p.cues[0], t)
    a = SimulatedUser(spec, seed=1).gesture(intent, 1 / 30)
    b = SimulatedUser(spec, seed=1).gesture(intent, 1 / 30)
    assert a.shape == (151, 21, 3) and np.array_equal(a, b)
    stream = SimulatedUser(spec, seed=1).stream(1 / 30)
    out = np.stack([stream.step(u) for u in intent])
    assert out.shape == (151, 21, 3) and np.all(np.isfinite(out))
    # a mimic user's wrist travels along the commanded translation, by about the commanded 0.2 m
    moved = out[-1, 0] - out[0, 0]
    axis = int(np.argmax(np.abs(p.cues[0].motion.direction()[:3])))
    assert 0.1 < abs(moved[axis]) < 0.35
    with pytest.raises(DataError):
        stream.step(np.full(6, np.nan))


def test_timeline_has_every_cue_and_returns_the_box():
    p = default_protocol()
    tl = session_timeline(p)
    assert len(tl.cues) == 72 and tl.intent.shape == (len(tl.t), 6)
    assert sum(w.cue.motion.type == 1 for w in tl.cues) == 24
    assert all(w.b - w.a == 151 for w in tl.cues)
    assert np.allclose(tl.intent.sum(axis=0) / 30, 0, atol=1e-6)  # every cue is undone in its rest


def test_sensing_misses_are_nan_with_zero_confidence():
    rig = default_rig()
    spec = next(u for u in sample_users(15, 0) if u.family == "rate")
    traj = SimulatedUser(spec).perform(np.arange(300) / 30, np.zeros((300, 6)))
    uv, conf = sense_hand(rig.cameras, traj.keypoints, traj.R_hand, SensingSpec(), np.random.default_rng(0))
    assert uv.shape == (2, 300, 21, 2) and conf.shape == (2, 300, 21)
    missing = np.isnan(uv).any(-1)
    assert np.all(conf[missing] == 0) and np.all(conf[~missing] > 0)
    assert 0.01 < missing.mean() < 0.3


def test_batched_box_track_equals_estimate_box_pose():
    rig, model = default_rig(), default_box()
    mc = marker_corners_box_frame(model)
    cb = np.stack([mc[i] for i in model.marker_ids])
    nb = np.stack([f.R[:, 2] for f in model.faces])
    rng = np.random.default_rng(3)
    n = 40
    # a smooth path (the track checks jumps against the last valid pose, as the recorder does)
    pos = np.array([0.17, 0.05, 0.22]) + np.cumsum(rng.normal(0, 0.004, (n, 3)), axis=0)
    R = exp_map(np.cumsum(rng.normal(0, 0.03, (n, 3)), axis=0))
    px, seen = sense_markers(rig.cameras, cb, nb, pos, R, SensingSpec(), rng)
    tr = track_box(rig.cameras, px, seen, model)
    checked = 0
    for k in range(n):
        dets = [{model.marker_ids[m]: px[c, k, m] for m in np.flatnonzero(seen[c, k])} for c in range(2)]
        ref = estimate_box_pose(rig.cameras, dets, model)
        assert ref.valid == tr.valid[k]
        if ref.valid:
            assert np.linalg.norm(ref.position - tr.position[k]) < 1e-4
            assert abs(abs(ref.quat_xyzw @ tr.quat_xyzw[k]) - 1) < 1e-6
            assert np.linalg.norm(tr.position[k] - pos[k]) < 0.01
            checked += 1
    assert checked > 30
