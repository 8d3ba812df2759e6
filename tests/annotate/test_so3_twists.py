"""cchp.core.so3 and annotate.twists on inline ground truth."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from cchp.core import so3
from annotate.twists import TwistConfig, box_twists
from cchp.core.errors import DataError
from collect.protocol import Motion, cue_twist

rotvecs = st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3).map(np.array)


@settings(max_examples=40, deadline=None)
@given(rotvecs, rotvecs)
def test_quaternion_algebra_matches_scipy(a, b):
    qa, qb = so3.from_rotvec(a), so3.from_rotvec(b)
    ra, rb = Rotation.from_rotvec(a), Rotation.from_rotvec(b)
    np.testing.assert_allclose(so3.to_matrix(qa), ra.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(so3.to_matrix(so3.multiply(qa, qb)), (ra * rb).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(so3.to_rotvec(-qa), Rotation.from_quat(qa).as_rotvec(), atol=1e-9)
    assert so3.angle_between(qa, -qa) < 1e-6


def test_continuous_sign_removes_flips_and_keeps_nan_rows():
    q = so3.from_rotvec(np.linspace(0, 1, 50)[:, None] * [0.0, 0.0, 3.0])
    flipped = q * np.where(np.arange(50) % 3 == 0, -1.0, 1.0)[:, None]
    flipped[10] = np.nan
    out = so3.continuous_sign(flipped)
    assert np.isnan(out[10]).all()
    ok = np.isfinite(out[:, 0])
    assert np.all(np.sum(out[ok][1:] * out[ok][:-1], axis=1) > 0)
    np.testing.assert_allclose(np.abs(np.sum(out[ok] * q[ok], axis=1)), 1.0, atol=1e-12)


def test_integrate_constant_rate_is_exact():
    w = np.tile([0.2, -0.5, 0.3], (31, 1))
    q = so3.integrate(np.array([0, 0, 0, 1.0]), w, 0.1)
    np.testing.assert_allclose(so3.to_rotvec(q[-1]), [0.6, -1.5, 0.9], atol=1e-12)


def _truth(n=1800, dt=1 / 30, seed=0):
    """Cued min-jerk twists (n, 6), poses integrated from them, noisy jittered observations."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    tw = np.zeros((n, 6))
    for k, start in enumerate(np.arange(1.0, n * dt - 6, 7.0)):
        sel = (t >= start) & (t <= start + 5)
        tw[sel] = cue_twist(Motion.parse(["tx+ry-", "rz-", "ty-rx+", "tz+"][k % 4]), t[sel] - start, 5.0, 0.2,
                            np.deg2rad(60))
    pos = np.cumsum(tw[:, :3], axis=0) * dt
    q = so3.integrate(np.array([0.1, 0.2, 0.0, 0.97]), tw[:, 3:], dt)
    pm = pos + rng.normal(0, 0.0015, (n, 3))
    qm = so3.multiply(so3.from_rotvec(rng.normal(0, np.deg2rad(0.4), (n, 3))), q)
    qm[rng.random(n) < 0.5] *= -1  # the double cover as a tracker reports it
    valid = rng.random(n) > 0.05
    pm[~valid] = np.nan
    return (t * 1e9).astype(np.int64) + 1_700_000_000_000_000_000, pm, qm, valid, tw, q


def test_box_twists_match_truth_within_acceptance():
    t_ns, pm, qm, valid, tw, q = _truth()
    bt = box_twists(t_ns, pm, qm, valid)
    ref = np.stack([np.interp(bt.t_ns, t_ns, tw[:, i]) for i in range(6)], axis=1)
    err = bt.twist - ref
    assert bt.twist.shape == (bt.t_ns.size, 6)
    assert np.sqrt(np.mean(err[:, :3] ** 2)) < 0.005  # m/s (acceptance: 1 cm/s)
    assert np.rad2deg(np.sqrt(np.mean(err[:, 3:] ** 2))) < 1.0  # deg/s (acceptance: 2 deg/s)
    assert not bt.lost.any()


def test_integrating_the_twist_reproduces_the_poses():
    t_ns, pm, qm, valid, tw, q = _truth(seed=1)
    bt = box_twists(t_ns, pm, qm, valid)
    dt = np.diff(bt.t_ns) * 1e-9
    q_int = so3.integrate(bt.quat_xyzw[0], bt.twist[:, 3:], dt)
    assert np.rad2deg(so3.angle_between(q_int, bt.quat_xyzw).max()) < 0.5
    steps = 0.5 * (bt.twist[1:, :3] + bt.twist[:-1, :3]) * dt[:, None]
    p_int = bt.position[0] + np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])
    assert np.abs(p_int - bt.position).max() < 0.003
    # and the smoothed orientation is the true one
    q_true = so3.normalize(np.stack([np.interp(bt.t_ns, t_ns, q[:, i]) for i in range(4)], axis=1))
    assert np.rad2deg(so3.angle_between(q_true, bt.quat_xyzw)).max() < 0.5


def test_long_loss_is_flagged_not_hidden():
    t_ns, pm, qm, valid, tw, q = _truth(n=600, seed=2)
    valid[200:300] = False
    bt = box_twists(t_ns, pm, qm, valid)
    lost_t = bt.t_ns[bt.lost]
    assert lost_t.min() >= t_ns[195] and lost_t.max() <= t_ns[305]
    assert bt.lost.sum() > 60
    _, lost = bt.at(t_ns[[100, 250]])
    assert list(lost) == [False, True]


def test_bad_box_input_raises():
    t_ns, pm, qm, valid, tw, q = _truth(n=100)
    with pytest.raises(DataError, match="backwards"):
        box_twists(t_ns[::-1].copy(), pm, qm, valid)
    with pytest.raises(DataError, match="valid poses"):
        box_twists(t_ns, pm, qm, np.zeros(100, bool))
    with pytest.raises(DataError):
        TwistConfig(q_lin=-1)


def test_pose_flips_are_dropped_as_outliers():
    t_ns, pm, qm, valid, tw, q = _truth(n=900, seed=5)
    bad = np.arange(100, 900, 97)
    qm[bad] = so3.multiply(so3.from_rotvec(np.tile([0.0, 0.6, 0.0], (bad.size, 1))), qm[bad])  # 34 deg flips
    pm[bad[::2]] += [0.05, 0.0, 0.0]
    bt = box_twists(t_ns, pm, qm, valid)
    ref = np.stack([np.interp(bt.t_ns, t_ns, tw[:, i]) for i in range(6)], axis=1)
    assert bt.noise["outliers"] >= bad.size - 1
    assert np.rad2deg(np.sqrt(np.mean((bt.twist[:, 3:] - ref[:, 3:]) ** 2))) < 1.0
    assert np.sqrt(np.mean((bt.twist[:, :3] - ref[:, :3]) ** 2)) < 0.005
