"""The bulk encoders give, message by message, the bytes of the per-message builders they replace."""

from __future__ import annotations

import numpy as np
import pytest

from cchp.core.errors import DataError
from collect import foxglove_messages as fox, frame_messages, messages
from collect.mcap_writer import encode_message
from collect.synth import encode as enc

N = 21
rng = np.random.default_rng(11)


def _ts(n: int) -> np.ndarray:
    return 1_767_225_600 * 10**9 + np.sort(rng.integers(0, 10**11, n))


def _awkward(shape: tuple[int, ...], decimals: int) -> np.ndarray:
    """Rounded floats across every formatting regime: tiny (repr's 5e-05), zero, -0.0, large, NaN, inf."""
    a = np.round(rng.normal(0, 1, shape) * 10.0 ** rng.integers(-7, 5, shape), decimals)
    flat = a.reshape(-1)
    flat[::17] = 0.0
    flat[5::23] = -0.0
    flat[7::29] = np.nan
    flat[9::211] = np.inf
    flat[11::97] = 3e-5
    flat[13::101] = 2.5e16
    return a


def test_repr_tokens_are_repr_in_every_regime():
    a = np.concatenate([_awkward((4000,), 6), 10.0 ** rng.uniform(-12, 20, 4000), [1e-4, 9.99e-5, 1e16, 0.0]])
    want = [repr(float(v)).encode() if np.isfinite(v) else b"null" for v in a]
    assert enc._repr_tokens(a) == want


def test_hand2d_and_truth_hand_match_their_builders():
    n = 60
    uv, conf = _awkward((n, N, 2), 3), np.round(rng.uniform(0, 1, (n, N)), 4)
    uv[3, 4, 0] = np.nan  # one coordinate missing: the whole keypoint is null
    conf[2, 5] = np.nan
    t = _ts(n)
    got = enc.hand2d_json(t, "cam1", uv, conf, "det")
    assert got == [encode_message(messages.hand2d_message(int(t[k]), "cam1", uv[k], conf[k], "det")) for k in range(n)]
    xyz = _awkward((n, N, 3), 6)
    assert enc.truth_hand_json(t, xyz) == [encode_message(messages.truth_hand_message(int(t[k]), xyz[k]))
                                           for k in range(n)]


def test_hand3d_and_its_scene_match_the_recorders_fast_paths():
    n = 80
    xyz, conf, rep = _awkward((n, N, 3), 6), _awkward((n, N), 4), _awkward((n, N), 3)
    xyz[10] = np.nan  # a frame with no keypoint: no spheres, no lines
    xyz[11, 1:] = np.nan  # one keypoint: a sphere, no line
    t = _ts(n)
    hand, scene = enc.hand3d_json(t, xyz, conf, rep, scene=True)
    for k in range(n):
        assert hand[k] == messages.hand3d_message_json(int(t[k]), xyz[k], conf[k], rep[k])
        assert scene[k] == fox.hand_scene_update_json(int(t[k]), xyz[k])
        assert [m[2] for m in frame_messages.hand_messages(int(t[k]), xyz[k], conf[k], rep[k])] == [hand[k], scene[k]]
    assert enc.hand3d_json(t, xyz, conf, rep, scene=False) == (hand, [None] * n)


def test_aruco_matches_its_builder_and_refuses_a_missing_corner_of_a_seen_marker():
    n, ids = 40, np.array([3, 7, 11, 20])
    corners, seen = np.round(rng.uniform(0, 1280, (n, 4, 4, 2)), 3), rng.uniform(size=(n, 4)) < 0.6
    seen[0], seen[1, 0] = False, True
    corners[~seen] = np.nan
    t = _ts(n)
    got = enc.aruco_json(t, "cam0", ids, corners, seen)
    want = [encode_message(messages.aruco_message(int(t[k]), "cam0", ids[seen[k]].tolist(), corners[k, seen[k]]))
            for k in range(n)]
    assert got == want
    corners[1, 0, 2, 1] = np.nan
    with pytest.raises(DataError):
        enc.aruco_json(t, "cam0", ids, corners, seen)


def test_box_messages_match_the_frame_messages():
    n = 50
    pos = rng.normal(0, 0.3, (n, 3))
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[4] *= 1.05  # slightly off unit: normalised in the message
    valid = rng.uniform(size=n) < 0.8
    pos[~valid], q[~valid] = np.nan, np.nan
    valid[7], pos[7] = True, [np.nan, 0.0, 0.0]  # marked valid but not finite: written invalid
    nm, rp = rng.integers(0, 9, n), rng.uniform(0, 3, n)
    rp[::6] = np.nan
    flags = [("single_camera",) if k % 3 else () for k in range(n)]
    t = _ts(n)
    for viewer in (True, False):
        track, pose, tf = enc.box_json(t, pos, q, valid, nm, rp, flags, viewer)
        for k in range(n):
            ok = bool(valid[k])
            rpk = None if not np.isfinite(rp[k]) else round(float(rp[k]), 4)
            m = messages.box_track_message(int(t[k]), pos[k] if ok else None, q[k] if ok else None, int(nm[k]),
                                           rpk, flags[k])
            assert track[k] == encode_message(m)
            if viewer and m["valid"]:
                assert pose[k] == encode_message(fox.box_pose_in_frame(int(t[k]), pos[k], q[k]))
                assert tf[k] == encode_message(fox.box_frame_transform(int(t[k]), pos[k], q[k]))
            else:
                assert pose[k] is None and tf[k] is None
            one = frame_messages.box_messages(int(t[k]), pos[k] if ok else None, q[k] if ok else None, int(nm[k]),
                                              rpk, flags[k], viz_topics=viewer)
            assert [m[2] for m in one] == [b for b in (track[k], pose[k], tf[k]) if b is not None]


def test_truth_twist_matches_its_builder_and_refuses_nan():
    n = 30
    tw, p = np.round(rng.normal(0, 0.2, (n, 6)), 7), rng.normal(0, 0.3, (n, 3))
    q = rng.normal(size=(n, 4))
    t = _ts(n)
    assert enc.truth_twist_json(t, tw, p, q) == [
        encode_message(messages.truth_twist_message(int(t[k]), tw[k], p[k], q[k])) for k in range(n)]
    tw[3, 2] = np.nan
    with pytest.raises(DataError):
        enc.truth_twist_json(t, tw, p, q)


def test_negative_times_are_refused():
    with pytest.raises(DataError):
        enc.truth_hand_json(np.array([-1]), np.zeros((1, N, 3)))
