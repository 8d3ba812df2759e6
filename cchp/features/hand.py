"""The models' per-frame input features, computed causally from hand keypoints.

Feature set ``"hand-v2"`` (:data:`FEATURE_VERSION`), :data:`N_FEATURES` = 198
values per frame, all in the world frame unless said otherwise. The keypoints
are first held where missing, then smoothed by two causal first-order
low-pass filters (exponential moving averages, :func:`ema`): a fast one
(time constant :data:`TAU_FAST_S` = 0.12 s) that every block below reads, and
a slow one (:data:`TAU_SLOW_S` = 1.5 s) that tracks the resting hand.

====================  =====  ==============================================
block                 width  meaning (units)
====================  =====  ==============================================
``rel_pos``           60     keypoints 1-20 minus the wrist (m)
``vel``               63     keypoint velocities, backward difference (m/s)
``palm_R``            9      palm frame rotation matrix, row-major
``palm_omega``        3      palm angular velocity, world frame (rad/s)
``palm_twist_local``  6      wrist velocity and palm angular velocity in
                             the palm frame (m/s, rad/s)
``tip_pos_local``     15     fingertips minus wrist in the palm frame (m)
``tip_vel_local``     15     fingertip velocities in the palm frame (m/s)
``offset``            6      wrist position minus the slow filter's (m) and
                             the palm rotation relative to the slow
                             filter's palm frame (rotation vector, rad)
``missing``           21     1 where the keypoint was NaN and held, else 0
====================  =====  ==============================================

Why smoothed (``hand-v1`` differenced the raw keypoints): triangulated
keypoints carry about 6 mm of independent noise a frame, which a backward
difference at 30 Hz turns into about 25 cm/s of velocity noise against
gestures of a few cm/s; the fast filter cuts it about fourfold for 0.12 s of
delay, less than the handler's own reaction time. The ``offset`` block gives
the displacement of the hand from where it rested, which rate-control users
(hand offset = commanded velocity) and rotations read directly.

The palm frame: x from the wrist towards the middle of the index and little
finger bases, z the normal of the palm plane (index base x little base,
seen from the wrist), y = z x x; identity when the palm is degenerate.

Causality: frame ``t`` uses only frames ``<= t`` (so the online policy, fed
one frame at a time through :class:`FeatureStream`, sees exactly the
features the model was trained on). Missing keypoints (NaN) are held at
their last seen value and flagged in ``missing``; a keypoint never seen yet
sits on the wrist, and a wrist never seen at the origin. Both filters start
at the first frame of a clip (or of a stream after ``reset``).
"""

from __future__ import annotations

import functools
import math
from typing import cast

import numpy as np

from cchp.core.errors import DataError
from cchp.core.so3 import log_map, log_map_single

FEATURE_VERSION = "hand-v2"
N_FEATURES = 198
#: time constants of the fast and slow keypoint filters [s]
TAU_FAST_S = 0.12
TAU_SLOW_S = 1.5
N_KP = 21
_TIPS = np.array([4, 8, 12, 16, 20])
_INDEX_MCP, _LITTLE_MCP = 5, 17


def check_feature_version(version) -> None:
    """DataError unless a saved model's feature set ``version`` is the one this toolkit computes."""
    if version != FEATURE_VERSION:
        raise DataError(f"checkpoint uses feature set {version!r}; this toolkit computes {FEATURE_VERSION!r}: "
                        f"retrain the model")


def check_keypoints(x: np.ndarray, what: str = "keypoints") -> np.ndarray:
    """``x`` as float64 (n, 21, 3); DataError naming the shape otherwise."""
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (N_KP, 3):
        raise DataError(f"{what} must have shape (n, 21, 3) (metres, world frame), got {arr.shape}")
    return arr


def ema_alpha(tau_s: float, rate_hz: float) -> float:
    """Per-frame gain of a first-order low-pass of time constant ``tau_s`` [s] sampled at ``rate_hz``."""
    return 1.0 - math.exp(-1.0 / (tau_s * rate_hz))


def ema(p: np.ndarray, alpha: float) -> np.ndarray:
    """Causal exponential moving average along axis 0, started at the first row.

    ``s[0] = p[0]``, ``s[t] = s[t-1] + alpha (p[t] - s[t-1])``; p (n, ...) -> s (n, ...).
    Computed a block of frames at a time as one product with the filter's
    lower-triangular impulse response, carrying the state between blocks.
    """
    n = p.shape[0]
    flat = p.reshape(n, -1)
    out = np.empty_like(flat)
    W, carry_w = _ema_weights(float(alpha), _EMA_BLOCK)
    carry = flat[0]
    for s in range(0, n, _EMA_BLOCK):
        m = min(_EMA_BLOCK, n - s)
        np.matmul(W[:m, :m], flat[s:s + m], out=out[s:s + m])
        out[s:s + m] += carry_w[:m, None] * carry
        carry = out[s + m - 1]
    return out.reshape(p.shape)


_EMA_BLOCK = 128


@functools.lru_cache(maxsize=8)
def _ema_weights(alpha: float, block: int) -> tuple[np.ndarray, np.ndarray]:
    """W[i, j] = alpha (1 - alpha)^(i - j) for j <= i (else 0), and the carried state's weights (1 - alpha)^(i + 1)."""
    k = np.arange(block)
    lag = k[:, None] - k[None, :]
    W = np.where(lag >= 0, alpha * (1.0 - alpha) ** np.maximum(lag, 0), 0.0)
    return W, (1.0 - alpha) ** (k + 1)


def hold_missing(x: np.ndarray, last: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hold NaN (or inf) keypoints at their last seen value.

    x: (n, 21, 3) metres; last: (21, 3) the held frame before ``x`` (None at a
    clip start). Returns ``(filled (n, 21, 3), missing (n, 21) bool, last (21, 3))``.
    """
    x = check_keypoints(x)
    missing = ~np.all(np.isfinite(x), axis=2)
    if not missing.any():
        return x.copy(), missing, x[-1].copy()
    filled = x.copy()
    m0 = missing[0]
    if m0.any():  # the first frame: from the held frame, else the wrist, else the origin
        if last is not None:
            filled[0, m0] = np.asarray(last, dtype=np.float64)[m0]
        else:
            filled[0, m0] = filled[0, 0] if not m0[0] else 0.0
    n = x.shape[0]
    src = np.where(missing, 0, np.arange(n)[:, None])
    src = np.maximum.accumulate(src, axis=0)  # (n, 21): index of the last frame that saw each keypoint
    filled = filled[src, np.arange(N_KP)[None, :]]
    return filled, missing, filled[-1].copy()


def palm_frames(p: np.ndarray) -> np.ndarray:
    """(n, 21, 3) filled keypoints -> (n, 3, 3) palm rotations (columns = palm axes in world)."""
    a = p[:, _INDEX_MCP] - p[:, 0]
    b = p[:, _LITTLE_MCP] - p[:, 0]
    ex = a + b
    ez = _cross(a, b)
    nx = np.linalg.norm(ex, axis=1, keepdims=True)
    nz = np.linalg.norm(ez, axis=1, keepdims=True)
    ok = (nx[:, 0] > 1e-9) & (nz[:, 0] > 1e-12)
    ex = ex / np.where(nx > 1e-9, nx, 1.0)
    ez = ez - np.sum(ez * ex, axis=1, keepdims=True) * ex
    nz = np.linalg.norm(ez, axis=1, keepdims=True)
    ok &= nz[:, 0] > 1e-12
    ez = ez / np.where(nz > 1e-12, nz, 1.0)
    R = np.empty(ex.shape[:-1] + (3, 3), ex.dtype)
    R[..., 0], R[..., 2] = ex, ez
    R[..., 1] = _cross(ez, ex)
    R[~ok] = np.eye(3)
    return R


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (n, 3) arrays: the arithmetic of ``np.cross``, without its axis handling
    (which was most of the time of the palm frames)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape), np.result_type(a, b))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out


def frame_features(p: np.ndarray, p_slow: np.ndarray, missing: np.ndarray, rate_hz: float) -> np.ndarray:
    """Features (n, 198) float32 of one clip's smoothed frames (velocities 0 on the first frame).

    p: (n, 21, 3) fast-filtered keypoints, metres, world frame; p_slow: (n, 21, 3)
    slow-filtered keypoints; missing: (n, 21) bool.
    """
    n = p.shape[0]
    rel = p[:, 1:] - p[:, :1]
    vel = np.diff(p, axis=0, prepend=p[:1]) * rate_hz
    R = palm_frames(p)
    omega = log_map(R @ np.transpose(np.concatenate([R[:1], R[:-1]], axis=0), (0, 2, 1))) * rate_hz
    omega[0] = 0.0
    Rt = np.transpose(R, (0, 2, 1))
    v_local = np.einsum("nij,nj->ni", Rt, vel[:, 0])
    w_local = np.einsum("nij,nj->ni", Rt, omega)
    tip_pos = np.einsum("nij,nkj->nki", Rt, p[:, _TIPS] - p[:, :1])
    tip_vel = np.einsum("nij,nkj->nki", Rt, vel[:, _TIPS])
    offset = np.concatenate([p[:, 0] - p_slow[:, 0],
                             log_map(R @ np.transpose(palm_frames(p_slow), (0, 2, 1)))], axis=1)
    out = np.concatenate([rel.reshape(n, -1), vel.reshape(n, -1), R.reshape(n, -1), omega, v_local, w_local,
                          tip_pos.reshape(n, -1), tip_vel.reshape(n, -1), offset, missing.astype(np.float64)],
                         axis=1)
    return out.astype(np.float32)


def clip_features(x: np.ndarray, rate_hz: float) -> np.ndarray:
    """(n, 21, 3) keypoints (m, world, NaN = missing) -> (n, 198) float32 features of one clip."""
    if not rate_hz > 0:
        raise DataError(f"rate_hz must be > 0, got {rate_hz}")
    if check_keypoints(x).shape[0] == 0:
        raise DataError("a clip needs at least one keypoint frame, got 0")
    filled, missing, _ = hold_missing(x)
    fast = ema(filled, ema_alpha(TAU_FAST_S, rate_hz))
    slow = ema(filled, ema_alpha(TAU_SLOW_S, rate_hz))
    return frame_features(fast, slow, missing, rate_hz)


def _palm_rotation(p: np.ndarray) -> np.ndarray:
    """One frame's palm rotation (3, 3) from filled keypoints (21, 3); scalar maths, same as :func:`palm_frames`."""
    w, a, b = p[0].tolist(), p[_INDEX_MCP].tolist(), p[_LITTLE_MCP].tolist()
    ax, ay, az = a[0] - w[0], a[1] - w[1], a[2] - w[2]
    bx, by, bz = b[0] - w[0], b[1] - w[1], b[2] - w[2]
    ex, ey, ez = ax + bx, ay + by, az + bz
    zx, zy, zz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    nx = math.sqrt(ex * ex + ey * ey + ez * ez)
    nz = math.sqrt(zx * zx + zy * zy + zz * zz)
    if nx <= 1e-9 or nz <= 1e-12:
        return np.eye(3)
    ex, ey, ez = ex / nx, ey / nx, ez / nx
    zx, zy, zz = zx / nz, zy / nz, zz / nz
    d = zx * ex + zy * ey + zz * ez
    zx, zy, zz = zx - d * ex, zy - d * ey, zz - d * ez
    nz = math.sqrt(zx * zx + zy * zy + zz * zz)
    if nz <= 1e-12:
        return np.eye(3)
    zx, zy, zz = zx / nz, zy / nz, zz / nz
    yx, yy, yz = zy * ez - zz * ey, zz * ex - zx * ez, zx * ey - zy * ex
    return np.array([[ex, yx, zx], [ey, yy, zy], [ez, yz, zz]])


class FeatureStream:
    """The same features as :func:`clip_features`, one frame at a time (online use).

    A fast single-frame path (the online step budget is a fraction of a
    millisecond); ``reset()`` starts a new clip.
    """

    def __init__(self, rate_hz: float) -> None:
        if not rate_hz > 0:
            raise DataError(f"rate_hz must be > 0, got {rate_hz}")
        self.rate_hz = float(rate_hz)
        self._a_fast = ema_alpha(TAU_FAST_S, self.rate_hz)
        self._a_slow = ema_alpha(TAU_SLOW_S, self.rate_hz)
        self._out = np.zeros(N_FEATURES, np.float64)
        self._rel = self._out[0:60].reshape(20, 3)  # views into the output
        self._vel = self._out[60:123].reshape(N_KP, 3)
        self._local = self._out[135:171].reshape(12, 3)
        self._fast, self._slow, self._d = (np.zeros((N_KP, 3)) for _ in range(3))
        self._loc = np.zeros((12, 3))
        self.reset()

    def reset(self) -> None:
        """Start a new stream: the filters restart at the next frame, nothing is held."""
        self._last: np.ndarray | None = None  # held raw frame
        self._R_last: np.ndarray | None = None

    def push(self, frame: np.ndarray) -> np.ndarray:
        """(21, 3) keypoints (m, world, NaN = missing) -> (198,) float32 features of this frame.

        Works in buffers made once (the online step budget is a fraction of a
        millisecond); equal to :func:`clip_features` row by row.
        """
        cur = np.array(frame, dtype=np.float64)
        if cur.shape != (N_KP, 3):
            raise DataError(f"a keypoint frame must have shape (21, 3) (metres, world frame), got {cur.shape}")
        missing = cast(np.ndarray, ~np.isfinite(cur).all(axis=1))  # (21,) bool
        if missing.any():
            if self._last is not None:
                cur[missing] = self._last[missing]
            else:
                cur[missing] = cur[0] if not missing[0] else 0.0
        fast, slow, vel, loc = self._fast, self._slow, self._vel, self._loc
        if self._last is None:
            fast[:] = cur
            slow[:] = cur
            vel[:] = 0.0
        else:  # vel = rate * (fast_new - fast_old) = rate * alpha * (cur - fast_old)
            np.subtract(cur, fast, out=vel)
            vel *= self._a_fast
            fast += vel
            vel *= self.rate_hz
            np.subtract(cur, slow, out=self._d)
            self._d *= self._a_slow
            slow += self._d
        self._last = cur
        R = _palm_rotation(fast)
        out = self._out
        wrist = fast[0]
        np.subtract(fast[1:], wrist, out=self._rel)
        out[123:132] = R.ravel()
        omega = out[132:135]
        omega[:] = 0.0 if self._R_last is None else log_map_single(R @ self._R_last.T) * self.rate_hz
        # palm-frame blocks, out[135:171] in order: wrist velocity, palm rate, tips minus wrist, tip velocities
        loc[0] = vel[0]
        loc[1] = omega
        np.subtract(fast[_TIPS], wrist, out=loc[2:7])
        loc[7:12] = vel[_TIPS]
        np.dot(loc, R, out=self._local)
        np.subtract(wrist, slow[0], out=out[171:174])
        out[174:177] = log_map_single(R @ _palm_rotation(slow).T)
        out[177:198] = missing
        self._R_last = R
        return out.astype(np.float32)
