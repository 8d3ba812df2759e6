"""Confidence-weighted multi-view triangulation of 2D hand keypoints.

Vectorised over frames and keypoints: one call triangulates a whole clip.
Pixels are undistorted first (OpenCV distortion model), each view adds two
rows ``w * (x P3 - P1)``, ``w * (y P3 - P2)`` to a direct linear transform
(DLT) system written in normalised camera coordinates, solved by linear
least squares with the point's fourth homogeneous coordinate fixed to 1
(batched 3x3 normal equations; noise-free it equals the SVD solution of
``cv2.triangulatePoints``). The weight ``w`` of a
view is the detector confidence of that keypoint in that view.

A keypoint is NaN when fewer than two views see it (NaN pixel or confidence
``<= min_conf``), when it lands behind a camera, or when its reprojection
error stays above ``max_reproj_px`` (with three or more views the worst view
is dropped once and the point triangulated again before giving up).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from cchp.core.errors import DataError
from collect.geometry import CameraModel


@dataclass(frozen=True)
class TriangulationConfig:
    """``max_reproj_px``: largest accepted mean reprojection error (pixels);
    ``min_conf``: a view counts only with confidence strictly above this."""

    max_reproj_px: float = 10.0
    min_conf: float = 0.0

    def __post_init__(self) -> None:
        if not self.max_reproj_px > 0:
            raise DataError("max_reproj_px must be positive")
        if not 0 <= self.min_conf < 1:
            raise DataError("min_conf must be in [0, 1)")


@dataclass(frozen=True, eq=False)
class Triangulated:
    """``xyz`` (T, K, 3) metres, world frame, NaN = missing; ``conf`` (T, K) in [0, 1], 0 where missing;
    ``reproj_px`` (T, K) mean reprojection error over the views used, pixels, NaN where missing;
    ``n_views`` (T, K) int, views used."""

    xyz: np.ndarray
    conf: np.ndarray
    reproj_px: np.ndarray
    n_views: np.ndarray


def undistort_pixels(camera: CameraModel, uv: np.ndarray) -> np.ndarray:
    """(..., 2) distorted pixels -> (..., 2) normalised image coordinates (x/z, y/z); NaN stays NaN."""
    import cv2

    uv = np.asarray(uv, dtype=np.float64)
    flat = uv.reshape(-1, 2)
    out = np.full_like(flat, np.nan)
    ok = np.all(np.isfinite(flat), axis=1)
    if ok.any():
        pts = cv2.undistortPoints(flat[ok].reshape(-1, 1, 2), camera.K, camera.dist)
        out[ok] = pts.reshape(-1, 2)
    return out.reshape(uv.shape)


def _check_inputs(cameras: Sequence[CameraModel], uv: np.ndarray, conf: np.ndarray) -> None:
    if uv.ndim != 4 or uv.shape[-1] != 2:
        raise DataError(f"uv must be (n_cams, T, K, 2) pixels, got shape {uv.shape}")
    if conf.shape != uv.shape[:-1]:
        raise DataError(f"conf must be (n_cams, T, K) = {uv.shape[:-1]}, got {conf.shape}")
    if len(cameras) != uv.shape[0]:
        raise DataError(f"{len(cameras)} cameras but uv has {uv.shape[0]} views")
    if len(cameras) < 2:
        raise DataError("triangulation needs at least two cameras")


def _solve_dlt(Rt: np.ndarray, xn: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Rt (C, 3, 4), xn (C, N, 2) normalised coords (finite), w (C, N) -> (N, 3) points."""
    P1, P2, P3 = Rt[:, None, 0, :], Rt[:, None, 1, :], Rt[:, None, 2, :]  # (C, 1, 4)
    rows_x = (xn[..., 0:1] * P3 - P1) * w[..., None]  # (C, N, 4)
    rows_y = (xn[..., 1:2] * P3 - P2) * w[..., None]
    A = np.concatenate([rows_x, rows_y], axis=0).transpose(1, 0, 2)  # (N, 2C, 4)
    # linear least squares with X = (x, y, z, 1): normal equations (A3^T A3) x = -A3^T a4, batched;
    # a tiny ridge keeps degenerate (parallel-ray) points solvable, they fail the checks downstream
    M = A.transpose(0, 2, 1) @ A
    ridge = 1e-12 * np.eye(3)
    return np.linalg.solve(M[:, :3, :3] + ridge, -M[:, :3, 3:])[..., 0]


def _reprojection(cameras: Sequence[CameraModel], X: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """X (N, 3), uv (C, N, 2) -> (C, N) pixel distance (NaN behind a camera or no observation)."""
    return np.stack([np.linalg.norm(cam.project(X) - uv[c], axis=-1) for c, cam in enumerate(cameras)])


def triangulate(cameras: Sequence[CameraModel], uv: np.ndarray, conf: np.ndarray,
                config: TriangulationConfig | None = None) -> Triangulated:
    """Triangulate keypoints seen by several calibrated cameras.

    ``uv`` (n_cams, T, K, 2) distorted pixels, NaN for missing; ``conf`` (n_cams, T, K) detector
    confidences in [0, 1] (0 counts as unseen). Returns :class:`Triangulated` with ``xyz`` (T, K, 3)
    metres in the world frame. The output confidence is the mean confidence of the views used.
    """
    cfg = config or TriangulationConfig()
    uv = np.asarray(uv, dtype=np.float64)
    conf = np.asarray(conf, dtype=np.float64)
    _check_inputs(cameras, uv, conf)
    C, T, K = conf.shape
    N = T * K
    uvf = uv.reshape(C, N, 2)
    seen = np.all(np.isfinite(uvf), axis=-1) & np.isfinite(conf.reshape(C, N)) & (conf.reshape(C, N) > cfg.min_conf)
    w = np.where(seen, np.clip(conf.reshape(C, N), 0.0, 1.0), 0.0)
    xn = np.stack([undistort_pixels(cam, uvf[c]) for c, cam in enumerate(cameras)])
    xn = np.where(seen[..., None], xn, 0.0)
    Rt = np.stack([np.hstack([cam.R, cam.t[:, None]]) for cam in cameras])
    obs = np.where(seen[..., None], uvf, np.nan)

    X = np.full((N, 3), np.nan)
    err = np.full((C, N), np.nan)
    enough = seen.sum(axis=0) >= 2
    if enough.any():
        X[enough] = _solve_dlt(Rt, xn[:, enough], w[:, enough])
        err[:, enough] = _reprojection(cameras, X[enough], obs[:, enough])
        X, err, w = _retry_without_worst(cameras, Rt, xn, obs, X, err, w, cfg)
    used = w > 0
    n_views = used.sum(axis=0)
    with np.errstate(invalid="ignore"):
        mean_err = np.nansum(np.where(used, err, 0.0), axis=0) / np.maximum(n_views, 1)
        behind = np.any(used & ~np.isfinite(err), axis=0)
    bad = (n_views < 2) | behind | ~(mean_err <= cfg.max_reproj_px) | ~np.all(np.isfinite(X), axis=1)
    X[bad] = np.nan
    mean_err[bad] = np.nan
    out_conf = np.where(bad, 0.0, np.sum(w, axis=0) / np.maximum(n_views, 1))
    return Triangulated(xyz=X.reshape(T, K, 3), conf=out_conf.reshape(T, K),
                        reproj_px=mean_err.reshape(T, K), n_views=np.where(bad, 0, n_views).reshape(T, K))


def _retry_without_worst(cameras, Rt, xn, obs, X, err, w, cfg):
    """Points over the error threshold with >= 3 views: drop the worst view and solve again."""
    used = w > 0
    n_views = used.sum(axis=0)
    with np.errstate(invalid="ignore"):
        mean_err = np.nansum(np.where(used, err, 0.0), axis=0) / np.maximum(n_views, 1)
    retry = (n_views >= 3) & ~(mean_err <= cfg.max_reproj_px)
    if not retry.any():
        return X, err, w
    e = np.where(used[:, retry], np.nan_to_num(err[:, retry], nan=np.inf), -np.inf)
    worst = np.argmax(e, axis=0)
    w = w.copy()
    cols = np.flatnonzero(retry)
    w[worst, cols] = 0.0
    X = X.copy()
    err = err.copy()
    X[retry] = _solve_dlt(Rt, xn[:, retry], w[:, retry])
    err[:, retry] = _reprojection(cameras, X[retry], obs[:, retry])
    return X, err, w
