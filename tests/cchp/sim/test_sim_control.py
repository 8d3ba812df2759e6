"""Resolved-rate control: clipping is reported, limits hold, singularities stay bounded."""

import numpy as np
import pytest

from cchp.core.errors import DataError
from cchp.sim import gen3
from cchp.sim.control import ControllerConfig, ResolvedRateController, clip_twist, integrate, solve_ik
from cchp.core.so3 import exp_map, log_map
from cchp.sim.urdf import BoxSpec

DT = 1.0 / 30.0


def _run(ctl, q, twist, n):
    reports = []
    for _ in range(n):
        r = ctl.step(q, twist)
        q = integrate(q, r.qd, DT)
        reports.append(r)
    return q, reports


def test_twist_beyond_kinova_limits_is_clipped_and_reported():
    out, lin, ang, bad = clip_twist(np.array([0.6, 0.8, 0, 0, 0, 3.0]), 0.5, 1.74)
    assert lin and ang and not bad
    assert np.linalg.norm(out[:3]) == pytest.approx(0.5)
    assert np.linalg.norm(out[3:]) == pytest.approx(1.74)
    np.testing.assert_allclose(out[:3] / np.linalg.norm(out[:3]), [0.6, 0.8, 0.0])  # direction kept


def test_controller_never_executes_an_over_limit_twist():
    cfg = ControllerConfig(max_linear=0.25, max_angular=1.0)
    ctl = ResolvedRateController(cfg, tool=BoxSpec().tool())
    q, reports = _run(ctl, gen3.HOME.copy(), np.array([1.0, 0, 0, 0, 0, 5.0]), 10)
    for r in reports:
        assert r.linear_clipped and r.angular_clipped
        assert np.linalg.norm(r.executed[:3]) <= 0.25 + 1e-12 and np.linalg.norm(r.executed[3:]) <= 1.0 + 1e-12
        assert np.linalg.norm(r.achieved[:3]) <= 0.25 + 1e-6 and np.linalg.norm(r.achieved[3:]) <= 1.0 + 1e-6
        np.testing.assert_allclose(r.commanded, [1.0, 0, 0, 0, 0, 5.0])


def test_nonfinite_twist_is_zero_and_reported():
    ctl = ResolvedRateController(ControllerConfig(posture_gain=0.0))
    r = ctl.step(gen3.HOME, np.array([np.nan, 0, 0, 0, 0, 0]))
    assert r.nonfinite
    np.testing.assert_allclose(r.qd, 0.0, atol=1e-12)


def test_tracks_a_feasible_twist_exactly():
    tool = BoxSpec().tool()
    ctl = ResolvedRateController(tool=tool)
    twist = np.array([0.03, -0.02, 0.01, 0.0, 0.1, 0.0])
    q0 = gen3.HOME.copy()
    q, reports = _run(ctl, q0, twist, 60)
    for r in reports[5:]:  # after the acceleration ramp
        np.testing.assert_allclose(r.achieved, twist, atol=1e-6)
    T0, T1 = gen3.link_poses(q0, tool)[9], gen3.link_poses(q, tool)[9]
    moved = T1[:3, 3] - T0[:3, 3]
    assert np.linalg.norm(moved - twist[:3] * 2.0) < 0.01


@pytest.mark.parametrize("q0", [np.zeros(7), np.array([0.0, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0])])
def test_joint_rates_stay_within_limits_near_singularity(q0):
    ctl = ResolvedRateController(ControllerConfig(velocity_scale=0.5))
    limits = ctl.config.joint_velocity_limits
    for twist in ([0, 0, 0.5, 0, 0, 0], [0.5, 0, 0, 0, 0, 1.74], [0, 0.3, 0, 1.74, 0, 0]):
        ctl.reset()
        q, reports = _run(ctl, q0.copy(), np.array(twist, dtype=float), 60)
        assert min(r.manipulability for r in reports) < 0.01
        for r in reports:
            assert np.all(np.abs(r.qd) <= limits + 1e-12)
            assert np.all(np.isfinite(r.qd))


def test_joint_position_limits_hold():
    ctl = ResolvedRateController()
    q = gen3.HOME.copy()
    for _ in range(300):  # push the elbow (joint 4) into its limit through the posture
        r = ctl.step(q, np.array([0.0, 0.0, -0.3, 0.0, 0.0, 0.0]))
        q = integrate(q, r.qd, DT)
        assert np.all(q >= gen3.LOWER) and np.all(q <= gen3.UPPER)


def test_acceleration_limit_ramps_from_rest():
    cfg = ControllerConfig(max_joint_acceleration=2.0)
    ctl = ResolvedRateController(cfg)
    prev = np.zeros(7)
    q = gen3.HOME.copy()
    for _ in range(20):
        r = ctl.step(q, np.array([0.3, 0, 0, 0, 0, 0]))
        assert np.max(np.abs(r.qd - prev)) <= 2.0 * cfg.dt + 1e-9
        prev = r.qd
        q = integrate(q, r.qd, cfg.dt)
    assert ctl.step(gen3.HOME, np.zeros(6)).acceleration_limited


def test_posture_term_stays_in_null_space():
    tool = BoxSpec().tool()
    q = gen3.HOME + np.array([0.3, 0.1, -0.4, 0.2, 0.3, -0.2, 0.1])
    ctl = ResolvedRateController(ControllerConfig(posture_gain=2.0, max_joint_acceleration=100.0), tool=tool)
    r = ctl.step(q, np.zeros(6))
    assert np.linalg.norm(r.qd) > 0.05  # it moves the joints
    np.testing.assert_allclose(r.achieved, 0.0, atol=1e-9)  # without moving the box


def test_ik_reaches_a_pose_in_front():
    tool = BoxSpec().tool()
    T = gen3.link_poses(gen3.HOME, tool)[9].copy()
    T[:3, 3] += [0.05, 0.15, -0.1]
    T[:3, :3] = exp_map(np.array([0.0, 0.0, 0.4])) @ T[:3, :3]
    q = solve_ik(T, tool=tool)
    T2 = gen3.link_poses(q, tool)[9]
    assert np.linalg.norm(T2[:3, 3] - T[:3, 3]) < 1e-4
    assert np.linalg.norm(log_map(T2[:3, :3] @ T[:3, :3].T)) < 1e-3


def test_ik_unreachable_raises():
    T = np.eye(4)
    T[:3, 3] = [2.0, 0.0, 0.5]
    with pytest.raises(DataError, match="reach"):
        solve_ik(T, iterations=100)


@pytest.mark.parametrize("kw", [{"max_linear": 0.6}, {"max_angular": 2.0}, {"dt": 0.0},
                                {"velocity_scale": 1.5}, {"posture": (0.0,) * 6}])
def test_config_rejects_bad_values(kw):
    with pytest.raises(DataError):
        ControllerConfig(**kw)


def test_rotvec_exp_roundtrip():
    rng = np.random.default_rng(0)
    for _ in range(50):
        w = rng.normal(size=3)
        w *= rng.uniform(0, np.pi - 1e-3) / np.linalg.norm(w)
        np.testing.assert_allclose(log_map(exp_map(w)), w, atol=1e-7)


def test_a_joint_at_its_limit_is_clamped_and_the_others_keep_tracking():
    tool = BoxSpec().tool()
    q = gen3.HOME + np.array([0.3, 0.2, -0.3, 0.4, 0.5, -0.2, 0.1])
    q[5] = gen3.LOWER[5] + 0.021  # the wrist (joint 6) right at its limit (margin 0.02 rad)
    rng = np.random.default_rng(5)
    hits = 0
    cfg = ControllerConfig(posture_gain=0.0, max_joint_acceleration=1e3, manipulability_threshold=1e-3)
    for _ in range(40):
        twist = np.concatenate([rng.normal(0, 0.03, 3), rng.normal(0, 0.1, 3)])
        r = ResolvedRateController(cfg, tool=tool).step(q, twist)
        assert q[5] + r.qd[5] * cfg.dt >= gen3.LOWER[5] + 0.02 - 1e-12
        if r.position_limited and not r.velocity_limited:
            hits += 1
            np.testing.assert_allclose(r.achieved, r.executed, atol=1e-6)  # six joints still do the task
    assert hits >= 5
