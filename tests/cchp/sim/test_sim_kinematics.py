"""Gen3 forward kinematics: the joint table vs Kinova's DH table and PyBullet's FK of the generated URDF."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cchp.core.errors import DataError
from cchp.sim import gen3
from cchp.sim.bullet import Gen3Sim
from cchp.core.so3 import log_map
from cchp.sim.urdf import BoxSpec, gen3_urdf

# Kinova Gen3 7-DoF classic DH table (user guide): theta offset, d (m), alpha; a = 0.
_DH = [(0.0, -(0.1564 + 0.1284), np.pi / 2), (np.pi, -(0.0054 + 0.0064), np.pi / 2),
       (np.pi, -(0.2104 + 0.2104), np.pi / 2), (np.pi, -(0.0064 + 0.0064), np.pi / 2),
       (np.pi, -(0.2084 + 0.1059), np.pi / 2), (np.pi, 0.0, np.pi / 2), (np.pi, -(0.1059 + 0.0615), np.pi)]


def _dh_fk(q):
    T = np.diag([1.0, -1.0, -1.0, 1.0])  # base -> DH frame 0
    for (off, d, al), qi in zip(_DH, q):
        th = qi + off
        ct, st_, ca, sa = np.cos(th), np.sin(th), np.cos(al), np.sin(al)
        T = T @ np.array([[ct, -st_ * ca, st_ * sa, 0], [st_, ct * ca, -ct * sa, 0], [0, sa, ca, d], [0, 0, 0, 1]])
    return T


def _random_q(rng, n):
    lo = np.where(np.isfinite(gen3.LOWER), gen3.LOWER, -np.pi)
    hi = np.where(np.isfinite(gen3.UPPER), gen3.UPPER, np.pi)
    return rng.uniform(lo, hi, size=(n, 7))


joint_vectors = st.lists(st.floats(-2.0, 2.0), min_size=7, max_size=7).map(np.array)


@settings(max_examples=100, deadline=None)
@given(joint_vectors)
def test_fk_matches_dh_table_within_1mm_and_0p1deg(q):
    A, B = gen3.forward_kinematics(q), _dh_fk(q)
    assert np.linalg.norm(A[:3, 3] - B[:3, 3]) < 1e-3
    assert np.rad2deg(np.linalg.norm(log_map(A[:3, :3].T @ B[:3, :3]))) < 0.1


def test_fk_matches_pybullet_link_state_to_1e6():
    rng = np.random.default_rng(7)
    with Gen3Sim(BoxSpec()) as sim:
        for q in _random_q(rng, 300):
            sim.set_q(q)
            np.testing.assert_allclose(sim.link_pose(gen3.EE_LINK), gen3.forward_kinematics(q), atol=1e-6, rtol=0)
            T_box = gen3.forward_kinematics(q) @ BoxSpec().tool()
            np.testing.assert_allclose(sim.link_pose("box_link"), T_box, atol=1e-6, rtol=0)


def test_home_pose_is_kinovas_home():
    T = gen3.forward_kinematics(gen3.HOME)
    np.testing.assert_allclose(T[:3, 3], [0.4567, 0.0014, 0.4337], atol=1e-3)
    np.testing.assert_allclose(T[:3, 2], [1.0, 0.0, 0.0], atol=1e-6)  # tool z points forward


def test_fk_zero_pose_points_straight_up():
    T = gen3.forward_kinematics(np.zeros(7))
    assert T[2, 3] == pytest.approx(0.15643 + 0.12838 + 0.21038 + 0.21038 + 0.20843 + 0.10593 + 0.10593
                                    + 0.061525, abs=1e-9)
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-12)


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(3)
    tool = BoxSpec().tool()
    for q in _random_q(rng, 20):
        J, T = gen3.jacobian(q, tool)
        for i in range(7):
            dq = np.zeros(7)
            dq[i] = 1e-6
            T2 = gen3.link_poses(q + dq, tool)[9]
            np.testing.assert_allclose((T2[:3, 3] - T[:3, 3]) / 1e-6, J[:3, i], atol=1e-5)
            np.testing.assert_allclose(log_map(T2[:3, :3] @ T[:3, :3].T) / 1e-6, J[3:, i], atol=1e-5)


def test_manipulability_zero_when_stretched_straight():
    J, _ = gen3.jacobian(np.zeros(7))
    assert gen3.manipulability(J) < 1e-6
    J, _ = gen3.jacobian(gen3.HOME)
    assert gen3.manipulability(J) > 0.01


@pytest.mark.parametrize("q", [np.zeros(6), np.full(7, np.nan), np.zeros((2, 7))])
def test_fk_rejects_bad_joint_vectors(q):
    with pytest.raises(DataError):
        gen3.forward_kinematics(q)


def test_urdf_names_kinova_links_and_limits():
    text = gen3_urdf()
    for name in (*gen3.LINKS, gen3.EE_LINK):
        assert f'<link name="{name}"' in text
    assert text.count('type="continuous"') == 4 and text.count('type="revolute"') == 3
    assert 'lower="-2.24" upper="2.24"' in text and 'velocity="1.2218"' in text
    assert "box_link" not in text and "box_link" in gen3_urdf(BoxSpec())


def test_no_self_collision_at_home_and_zero():
    with Gen3Sim(BoxSpec()) as sim:
        for q in (gen3.HOME, np.zeros(7)):
            sim.set_q(q)
            assert sim.self_collisions() == []


def test_folded_arm_reports_self_collision():
    q = gen3.HOME.copy()
    q[1], q[3] = 2.2, 2.55  # shoulder forward, elbow folded back: the box hits the upper arm
    with Gen3Sim(BoxSpec()) as sim:
        sim.set_q(q)
        assert sim.self_collisions()


def test_box_spec_validates():
    with pytest.raises(DataError):
        BoxSpec(size=(0.2, -0.1, 0.1))
    with pytest.raises(DataError):
        BoxSpec(size=(0.2, 0.2, 0.3), offset=0.1)
