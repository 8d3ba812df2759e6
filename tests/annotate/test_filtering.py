"""annotate.filtering against filterpy's KalmanFilter.batch_filter + rts_smoother."""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import KalmanFilter

from annotate.filtering import LinearModel, constant_acceleration, constant_velocity, rts_smooth
from cchp.core.errors import DataError


def _filterpy(zs, F, H, Q, R, x0, P0, Fs=None, Qs=None):
    kf = KalmanFilter(dim_x=F.shape[-1], dim_z=H.shape[0])
    kf.F, kf.H, kf.Q, kf.R = F, H, Q, R
    kf.x, kf.P = x0.copy(), P0.copy()
    zl = [None if np.any(np.isnan(z)) else z for z in zs]
    mu, cov, _, _ = kf.batch_filter(zl, Fs=Fs, Qs=Qs)
    xs, Ps, _, _ = kf.rts_smoother(mu, cov, Fs=Fs, Qs=Qs)
    return xs, Ps


@pytest.mark.parametrize("builder", [constant_velocity, constant_acceleration])
def test_matches_filterpy_batched_with_gaps(builder):
    rng = np.random.default_rng(0)
    m = builder(1 / 30, q=0.5, r=0.01**2, p0=10.0)
    b, n = 4, 120
    zs = np.cumsum(rng.normal(0, 0.02, (b, n, 1)), axis=1) + rng.normal(0, 0.01, (b, n, 1))
    zs[0, 10:30] = np.nan
    zs[2, 0:5] = np.nan
    zs[3, -7:] = np.nan
    xs, Ps = m.smooth(zs)
    assert xs.shape == (b, n, m.F.shape[0]) and Ps.shape == (b, n, m.F.shape[0], m.F.shape[0])
    for i in range(b):
        rx, rP = _filterpy(zs[i], m.F, m.H, m.Q, m.R, m.x0, m.P0)
        np.testing.assert_allclose(xs[i], rx, rtol=0, atol=1e-9)
        np.testing.assert_allclose(Ps[i], rP, rtol=0, atol=1e-9)


def test_matches_filterpy_multidim_and_per_step_transitions():
    rng = np.random.default_rng(1)
    n = 60
    dts = rng.uniform(0.02, 0.05, n)
    Fs = np.array([np.kron(np.eye(2), [[1, dt], [0, 1]]) for dt in dts])
    Qs = np.array([np.kron(np.eye(2), Q_continuous_white_noise(2, dt, 0.3)) for dt in dts])
    H = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
    R = np.array([[1e-3, 2e-4], [2e-4, 2e-3]])
    x0, P0 = np.array([0.1, 0, -0.2, 0]), np.eye(4) * 3.0
    zs = rng.normal(0, 0.05, (n, 2))
    zs[20] = [np.nan, 0.1]  # one NaN makes the whole row a missed measurement
    xs, Ps = rts_smooth(zs, Fs, H, Qs, R, x0, P0)
    rx, rP = _filterpy(zs, Fs[0], H, Qs[0], R, x0, P0, Fs=list(Fs), Qs=list(Qs))
    np.testing.assert_allclose(xs, rx, rtol=0, atol=1e-9)
    np.testing.assert_allclose(Ps, rP, rtol=0, atol=1e-9)


def test_process_noise_equals_filterpy_continuous_white_noise():
    dt = 0.04
    np.testing.assert_allclose(constant_velocity(dt, 2.0, 1.0).Q, Q_continuous_white_noise(2, dt, 2.0))
    np.testing.assert_allclose(constant_acceleration(dt, 2.0, 1.0).Q, Q_continuous_white_noise(3, dt, 2.0))
    np.testing.assert_allclose(constant_acceleration(dt, 1, 1).F, [[1, dt, dt**2 / 2], [0, 1, dt], [0, 0, 1]])


def test_smoother_recovers_velocity_of_a_ramp():
    dt, n = 1 / 30, 300
    t = np.arange(n) * dt
    rng = np.random.default_rng(2)
    z = (0.05 * t + rng.normal(0, 0.002, n))[:, None]
    xs, _ = constant_velocity(dt, q=1e-4, r=0.002**2).smooth(z)
    assert abs(np.mean(xs[20:-20, 1]) - 0.05) < 2e-3


def test_bad_shapes_raise_data_error():
    m = constant_velocity(0.1, 1.0, 1.0)
    with pytest.raises(DataError):
        rts_smooth(np.zeros((5, 2)), m.F, m.H, m.Q, m.R, m.x0, m.P0)
    with pytest.raises(DataError):
        rts_smooth(np.zeros((5, 1)), np.eye(3), m.H, m.Q, m.R, m.x0, m.P0)
    with pytest.raises(DataError):
        constant_velocity(0.0, 1.0, 1.0)
    with pytest.raises(DataError):
        LinearModel(np.eye(2), np.eye(1), np.eye(2), np.eye(1), np.zeros(2), np.eye(2))


def test_steady_state_shortcut_still_matches_filterpy():
    rng = np.random.default_rng(3)
    m = constant_acceleration(1 / 30, q=5.0, r=1e-2, p0=1.0)
    zs = rng.normal(0, 0.1, (2, 600, 1))
    zs[0, 300:320] = np.nan
    xs, Ps = m.smooth(zs)
    for i in range(2):
        rx, rP = _filterpy(zs[i], m.F, m.H, m.Q, m.R, m.x0, m.P0)
        np.testing.assert_allclose(xs[i], rx, rtol=0, atol=1e-9)
        np.testing.assert_allclose(Ps[i], rP, rtol=0, atol=1e-9)


def test_each_series_own_noise_equals_separate_calls():
    from annotate.filtering import rts_smooth_each

    rng = np.random.default_rng(4)
    ms = [constant_acceleration(1 / 30, q=q, r=r, p0=1.0) for q, r in ((0.1, 1e-4), (2.0, 1e-2), (0.1, 1e-4))]
    zs = rng.normal(0, 0.05, (3, 200, 1))
    zs[1, 50:60] = np.nan
    xs, Ps = rts_smooth_each(zs, ms[0].F, ms[0].H, np.stack([m.Q for m in ms]), np.stack([m.R for m in ms]),
                             np.zeros((3, 3)), ms[0].P0)
    for i, m in enumerate(ms):
        rx, rP = m.smooth(zs[i])
        np.testing.assert_allclose(xs[i], rx, rtol=0, atol=1e-12)
        np.testing.assert_allclose(Ps[i], rP, rtol=0, atol=1e-12)
    with pytest.raises(DataError):
        rts_smooth_each(zs, ms[0].F, ms[0].H, ms[0].Q, ms[0].R, np.zeros(3), ms[0].P0)
