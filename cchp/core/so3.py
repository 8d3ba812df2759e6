"""The toolkit's one SO(3) module: rotation vectors, matrices and unit quaternions.

Quaternions are ``(x, y, z, w)`` (the recording's layout); rotation vectors
are axis * angle in radians; matrices are (..., 3, 3). Every function takes
any leading shape.

A quaternion ``q`` rotates box-frame vectors into the world frame. Angular
velocities here are *spatial* (world frame): ``dq/dt = 1/2 (0, w) * q``, i.e.
``R'(t) = [w]x R(t)``. Rotation vectors are axis * angle in radians.

``q`` and ``-q`` are the same rotation (the double cover);
:func:`continuous_sign` picks, along a sequence, the sign closest to the
previous valid sample so that the components vary smoothly and can be
filtered.
"""

from __future__ import annotations

import math

import numpy as np

from cchp.core.errors import DataError

__all__ = ["angle_between", "conjugate", "continuous_sign", "exp_map", "from_matrix", "from_rotvec", "integrate",
           "integrate_matrix", "log_map", "log_map_single", "multiply", "normalize", "skew", "to_matrix", "to_rotvec"]


def normalize(q: np.ndarray) -> np.ndarray:
    """(..., 4) -> unit quaternions (NaN rows stay NaN); raises DataError on zero-norm rows."""
    q = np.asarray(q, dtype=float)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(norm[np.isfinite(norm)] < 1e-9):
        raise DataError("a quaternion has zero norm: the orientation data is corrupt")
    return q / norm


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of (..., 4) xyzw quaternions (rotation ``b`` then ``a``)."""
    ax, ay, az, aw = np.moveaxis(np.asarray(a, dtype=float), -1, 0)
    bx, by, bz, bw = np.moveaxis(np.asarray(b, dtype=float), -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz], axis=-1)


def conjugate(q: np.ndarray) -> np.ndarray:
    """(..., 4) conjugate (the inverse of a unit quaternion)."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def from_rotvec(r: np.ndarray) -> np.ndarray:
    """(..., 3) rotation vectors [rad] -> (..., 4) unit quaternions (exponential map)."""
    r = np.asarray(r, dtype=float)
    angle = np.linalg.norm(r, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(a/2)/a with its series near 0
    k = np.where(angle > 1e-8, np.sin(half) / np.where(angle > 1e-8, angle, 1.0), 0.5 - angle**2 / 48.0)
    return np.concatenate([r * k, np.cos(half)], axis=-1)


def to_rotvec(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions -> (..., 3) rotation vectors with angle in [0, pi] (logarithm)."""
    q = np.asarray(q, dtype=float)
    q = np.where(q[..., 3:] < 0, -q, q)
    v = q[..., :3]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., 3:])
    k = np.where(s > 1e-8, angle / np.where(s > 1e-8, s, 1.0), 2.0 / np.maximum(q[..., 3:], 1e-12))
    return v * k


def to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions -> (..., 3, 3) rotation matrices (box -> world)."""
    x, y, z, w = np.moveaxis(normalize(q), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], -2)


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(...,) rotation angle [rad] of ``a^-1 b`` for (..., 4) unit quaternions."""
    d = np.abs(np.sum(normalize(a) * normalize(b), axis=-1))
    return 2.0 * np.arccos(np.clip(d, 0.0, 1.0))


def continuous_sign(q: np.ndarray) -> np.ndarray:
    """(n, 4) quaternions with signs flipped so each valid row has a non-negative dot
    product with the previous valid row (NaN rows are skipped and kept NaN)."""
    q = np.array(q, dtype=float)
    valid = np.flatnonzero(np.all(np.isfinite(q), axis=1))
    if valid.size < 2:
        return q
    qv = q[valid]
    flips = np.sum(qv[1:] * qv[:-1], axis=1) < 0
    sign = np.concatenate([[1.0], np.where(np.cumsum(flips) % 2 == 1, -1.0, 1.0)])
    q[valid] = qv * sign[:, None]
    return q


def integrate(q0: np.ndarray, omega: np.ndarray, dt: np.ndarray | float) -> np.ndarray:
    """Orientations (n, 4) from ``q0`` (4,) and world-frame angular velocities (n, 3) [rad/s].

    Step ``k`` applies the mean of ``omega[k-1]`` and ``omega[k]`` over ``dt[k-1]``
    seconds (trapezoid rule): ``q[k] = exp(w dt) * q[k-1]``.
    """
    omega = np.asarray(omega, dtype=float)
    n = omega.shape[0]
    dt = np.broadcast_to(np.asarray(dt, dtype=float), (max(n - 1, 0),))
    steps = from_rotvec(0.5 * (omega[1:] + omega[:-1]) * dt[:, None])
    out = np.empty((n, 4))
    out[0] = normalize(q0)
    for k in range(1, n):
        out[k] = multiply(steps[k - 1], out[k - 1])
    return out


def from_matrix(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions (x, y, z, w) with w >= 0.

    Shepperd's method, batched: each row uses the largest of the four
    candidate pivots, so it is stable for every rotation.
    """
    R = np.asarray(R, dtype=float)
    tr = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    cand = np.stack([
        np.stack([1 + 2 * R[..., 0, 0] - tr, R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0],
                  R[..., 2, 1] - R[..., 1, 2]], -1),
        np.stack([R[..., 0, 1] + R[..., 1, 0], 1 + 2 * R[..., 1, 1] - tr, R[..., 1, 2] + R[..., 2, 1],
                  R[..., 0, 2] - R[..., 2, 0]], -1),
        np.stack([R[..., 0, 2] + R[..., 2, 0], R[..., 1, 2] + R[..., 2, 1], 1 + 2 * R[..., 2, 2] - tr,
                  R[..., 1, 0] - R[..., 0, 1]], -1),
        np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1],
                  1 + tr], -1)], -2)  # (..., 4, 4): row i is 4 q_i q
    diag = np.stack([R[..., 0, 0], R[..., 1, 1], R[..., 2, 2], tr], -1)
    best = np.argmax(diag, axis=-1)
    q = np.take_along_axis(cand, best[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0, -q, q)


def skew(v: np.ndarray) -> np.ndarray:
    """(..., 3) -> (..., 3, 3) cross-product matrices: ``skew(a) @ b == cross(a, b)``."""
    v = np.asarray(v, dtype=float)
    z = np.zeros(v.shape[:-1])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1),
                     np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def exp_map(rotvec: np.ndarray) -> np.ndarray:
    """(..., 3) rotation vectors [rad] -> (..., 3, 3) rotation matrices (Rodrigues, series near 0)."""
    rv = np.asarray(rotvec, dtype=float)
    theta = np.linalg.norm(rv, axis=-1)[..., None, None]
    K = skew(rv)
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    return np.eye(3) + a * K + b * (K @ K)


def log_map(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 3) rotation vectors [rad], angle in [0, pi].

    Through the quaternion, so it is accurate near 0 and near pi alike.
    """
    return to_rotvec(from_matrix(R))


def log_map_single(R: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) [rad] of one rotation matrix (3, 3): the scalar fast path of the online features.

    Plain-float arithmetic (a few microseconds, where the batched
    :func:`log_map` costs tens); within float rounding of :func:`log_map`
    (near pi it falls back to it).
    """
    r = R.tolist()
    tr = min(1.0, max(-1.0, (r[0][0] + r[1][1] + r[2][2] - 1.0) / 2.0))
    angle = math.acos(tr)
    s = math.sin(angle)
    if s < 1e-6 and angle > 3.0:
        return log_map(R[None])[0]
    k = 0.5 if s < 1e-6 else 0.5 * angle / s
    return np.array([(r[2][1] - r[1][2]) * k, (r[0][2] - r[2][0]) * k, (r[1][0] - r[0][1]) * k])


def integrate_matrix(R0: np.ndarray, omega: np.ndarray, dt: np.ndarray | float) -> np.ndarray:
    """Orientations (n + 1, 3, 3) from ``R0`` (3, 3) under world-frame angular velocities (n, 3) [rad/s].

    ``R[k+1] = exp(omega[k] dt[k]) R[k]``: ``omega[k]`` held over step ``k``
    of ``dt`` seconds (scalar or (n,)).
    """
    omega = np.asarray(omega, dtype=float)
    n = omega.shape[0]
    dt = np.broadcast_to(np.asarray(dt, dtype=float), (n,))
    steps = exp_map(omega * dt[:, None])
    out = np.empty((n + 1, 3, 3))
    out[0] = R0
    for k in range(n):
        out[k + 1] = steps[k] @ out[k]
    return out
