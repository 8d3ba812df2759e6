"""cchp.core.so3 against SciPy's Rotation (the reference), on random rotations."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from cchp.core import so3

rotvecs = arrays(np.float64, (3,), elements=st.floats(-3.0, 3.0))
quats = arrays(np.float64, (4,), elements=st.floats(-1, 1)).filter(lambda q: np.linalg.norm(q) > 0.1)


@settings(max_examples=100, deadline=None)
@given(rotvecs)
def test_exp_map_and_log_map_match_scipy(rv):
    R = so3.exp_map(rv)
    np.testing.assert_allclose(R, Rotation.from_rotvec(rv).as_matrix(), atol=1e-10)
    ref = Rotation.from_matrix(R).as_rotvec()
    np.testing.assert_allclose(so3.log_map(R), ref, atol=1e-8)
    np.testing.assert_allclose(so3.log_map_single(R), ref, atol=1e-7)


@settings(max_examples=100, deadline=None)
@given(quats)
def test_from_matrix_and_to_matrix_match_scipy(q):
    R = Rotation.from_quat(q).as_matrix()
    ref = Rotation.from_matrix(R).as_quat()
    ref = -ref if ref[3] < 0 else ref
    np.testing.assert_allclose(so3.from_matrix(R), ref, atol=1e-9)
    np.testing.assert_allclose(so3.to_matrix(q), R, atol=1e-10)


def test_batched_shapes_and_near_pi():
    rng = np.random.default_rng(0)
    rv = rng.normal(size=(5, 7, 3))
    assert so3.exp_map(rv).shape == (5, 7, 3, 3)
    assert so3.log_map(so3.exp_map(rv)).shape == (5, 7, 3)
    near_pi = np.array([np.pi - 1e-7, 0.0, 0.0])
    np.testing.assert_allclose(np.abs(so3.log_map(so3.exp_map(near_pi))), np.abs(near_pi), atol=1e-6)
    np.testing.assert_allclose(np.abs(so3.log_map_single(so3.exp_map(near_pi))), np.abs(near_pi), atol=1e-6)
    np.testing.assert_allclose(so3.log_map(np.eye(3)), 0.0, atol=1e-15)


def test_integrate_matrix_matches_scipy_composition():
    rng = np.random.default_rng(1)
    w = rng.normal(0, 1.0, (20, 3))
    R0 = Rotation.from_rotvec([0.1, 0.2, 0.3])
    out = so3.integrate_matrix(R0.as_matrix(), w, 0.05)
    assert out.shape == (21, 3, 3)
    ref = R0
    for k in range(20):
        ref = Rotation.from_rotvec(w[k] * 0.05) * ref
    np.testing.assert_allclose(out[-1], ref.as_matrix(), atol=1e-10)


def test_skew_is_cross_product():
    a, b = np.array([0.3, -1.0, 2.0]), np.array([1.5, 0.2, -0.7])
    np.testing.assert_allclose(so3.skew(a) @ b, np.cross(a, b), atol=1e-15)


def test_quaternion_of_zero_norm_is_refused():
    from cchp.core.errors import DataError

    with pytest.raises(DataError, match="zero norm"):
        so3.to_matrix(np.zeros(4))
