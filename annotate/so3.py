"""Unit quaternions for rotations, ``(x, y, z, w)`` order (the recording's layout).

A quaternion ``q`` rotates box-frame vectors into the world frame. Angular
velocities here are *spatial* (world frame): ``dq/dt = 1/2 (0, w) * q``, i.e.
``R'(t) = [w]x R(t)``. Rotation vectors are axis * angle in radians.

``q`` and ``-q`` are the same rotation (the double cover);
:func:`continuous_sign` picks, along a sequence, the sign closest to the
previous valid sample so that the components vary smoothly and can be
filtered.
"""

from __future__ import annotations

import numpy as np

from cchp.errors import DataError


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
