"""Features: width, causality, stream == batch, NaN handling, palm frame geometry."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cchp.errors import DataError
from cchp.evaluate import rodrigues
from cchp.features import N_FEATURES, FeatureStream, clip_features, palm_frames, rotation_log


def _hand(n=20, seed=0):
    rng = np.random.default_rng(seed)
    base = rng.normal(0, 0.05, (21, 3))
    return (base[None] + np.cumsum(rng.normal(0, 0.003, (n, 1, 3)), axis=0)).astype(np.float32)


def test_width_and_dtype():
    f = clip_features(_hand(), 30.0)
    assert f.shape == (20, N_FEATURES) == (20, 192) and f.dtype == np.float32


def test_stream_equals_batch():
    x = _hand()
    x[5, 3] = np.nan
    s = FeatureStream(30.0)
    np.testing.assert_allclose(np.stack([s.push(fr) for fr in x]), clip_features(x, 30.0), atol=1e-6)


def test_causal():
    x = _hand()
    y = x.copy()
    y[10:] += 0.1
    np.testing.assert_array_equal(clip_features(x, 30.0)[:10], clip_features(y, 30.0)[:10])


def test_nan_held_and_flagged():
    x = _hand()
    x[4:7, 8] = np.nan
    x[0, 2] = np.nan
    f = clip_features(x, 30.0)
    assert np.all(np.isfinite(f))
    miss = f[:, -21:]
    assert miss[4:7, 8].tolist() == [1, 1, 1] and miss[0, 2] == 1 and miss[7, 8] == 0
    vel = f[:, 60:123].reshape(-1, 21, 3)
    assert np.all(vel[5:7, 8] == 0)  # a held keypoint does not move


def test_velocity_units():
    x = _hand(n=5)
    x[:, :, 0] += (np.arange(5) * 0.01)[:, None]  # +0.01 m per frame at 30 Hz = 0.3 m/s
    x2 = _hand(n=5)
    vel = (clip_features(x, 30.0) - clip_features(x2, 30.0))[1:, 60:123].reshape(-1, 21, 3)
    np.testing.assert_allclose(vel[:, :, 0], 0.3, atol=1e-5)


def test_wrong_shape_is_a_clear_error():
    with pytest.raises(DataError, match=r"\(n, 21, 3\)"):
        clip_features(np.zeros((5, 20, 3)), 30.0)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-3, 3), min_size=3, max_size=3))
def test_rotation_log_inverts_rodrigues(w):
    w = np.array([w])
    if np.linalg.norm(w) > 3.1:
        w = w / np.linalg.norm(w) * 3.1
    np.testing.assert_allclose(rotation_log(rodrigues(w)), w, atol=1e-6)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 10_000))
def test_palm_frames_are_rotations(seed):
    R = palm_frames(np.random.default_rng(seed).normal(0, 0.1, (4, 21, 3)))
    np.testing.assert_allclose(R @ np.transpose(R, (0, 2, 1)), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
