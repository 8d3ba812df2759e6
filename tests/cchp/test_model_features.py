"""Features: width, causality, stream == batch, NaN handling, palm frame geometry."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cchp.core.errors import DataError
from cchp.core.so3 import exp_map
from cchp.features.hand import N_FEATURES, TAU_FAST_S, TAU_SLOW_S, FeatureStream, clip_features, ema, ema_alpha, palm_frames
from cchp.core.so3 import log_map


def _hand(n=20, seed=0):
    rng = np.random.default_rng(seed)
    base = rng.normal(0, 0.05, (21, 3))
    return (base[None] + np.cumsum(rng.normal(0, 0.003, (n, 1, 3)), axis=0)).astype(np.float32)


def test_width_and_dtype():
    f = clip_features(_hand(), 30.0)
    assert f.shape == (20, N_FEATURES) == (20, 198) and f.dtype == np.float32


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
    # a held keypoint stops: its smoothed velocity decays by (1 - alpha) a frame
    decay = 1.0 - ema_alpha(TAU_FAST_S, 30.0)
    np.testing.assert_allclose(vel[5:7, 8], vel[4:6, 8] * decay, rtol=1e-4, atol=1e-7)


def test_velocity_units():
    n = 60
    x = _hand(n=n)
    x[:, :, 0] += (np.arange(n) * 0.01)[:, None]  # +0.01 m per frame at 30 Hz = 0.3 m/s
    x2 = _hand(n=n)
    vel = (clip_features(x, 30.0) - clip_features(x2, 30.0))[1:, 60:123].reshape(-1, 21, 3)
    # the fast filter reaches a steady ramp's slope after a few time constants
    np.testing.assert_allclose(vel[-10:, :, 0], 0.3, atol=1e-3)
    assert np.all(np.diff(vel[:20, 0, 0]) > 0)


def test_ema_equals_scipy_lfilter():
    from scipy.signal import lfilter

    p = np.random.default_rng(1).normal(size=(50, 4))
    a = ema_alpha(0.12, 30.0)
    ref, _ = lfilter([a], [1.0, a - 1.0], p, axis=0, zi=((1.0 - a) * p[:1]))
    np.testing.assert_allclose(ema(p, a), ref, rtol=1e-12, atol=1e-12)
    assert a == pytest.approx(1 - np.exp(-1 / 3.6))


def test_filters_cut_keypoint_noise():
    rng = np.random.default_rng(2)
    still = np.broadcast_to(rng.normal(0, 0.05, (21, 3)), (300, 21, 3)) + rng.normal(0, 0.004, (300, 21, 3))
    vel = clip_features(still, 30.0)[30:, 60:123]
    raw = np.diff(still, axis=0).reshape(299, -1) * 30.0
    assert vel.std() < 0.3 * raw.std()


def test_offset_block_is_the_displacement_from_rest():
    x = np.repeat(_hand(n=1), 200, axis=0)
    x[60:] += np.array([0.05, 0.0, 0.0], np.float32)  # the hand steps 5 cm along x and stays
    off = clip_features(x, 30.0)[:, 171:174]
    assert np.abs(off[:60]).max() < 1e-6
    k = np.arange(1, 141)  # filter updates since the step
    af, as_ = ema_alpha(TAU_FAST_S, 30.0), ema_alpha(TAU_SLOW_S, 30.0)
    np.testing.assert_allclose(off[60:, 0], 0.05 * ((1 - as_) ** k - (1 - af) ** k), atol=2e-6)
    np.testing.assert_allclose(off[:, 1:], 0.0, atol=1e-6)


def test_wrong_shape_is_a_clear_error():
    with pytest.raises(DataError, match=r"\(n, 21, 3\)"):
        clip_features(np.zeros((5, 20, 3)), 30.0)
    with pytest.raises(DataError, match="at least one"):
        clip_features(np.zeros((0, 21, 3)), 30.0)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-3, 3), min_size=3, max_size=3))
def test_rotation_log_inverts_rodrigues(w):
    w = np.array([w])
    if np.linalg.norm(w) > 3.1:
        w = w / np.linalg.norm(w) * 3.1
    np.testing.assert_allclose(log_map(exp_map(w)), w, atol=1e-6)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 10_000))
def test_palm_frames_are_rotations(seed):
    R = palm_frames(np.random.default_rng(seed).normal(0, 0.1, (4, 21, 3)))
    np.testing.assert_allclose(R @ np.transpose(R, (0, 2, 1)), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
