"""Exact multivariate DTW distance matrices on dtaidistance's C/OpenMP kernels, and vetting features.

The DTW distance between two sequences ``a`` (len_a, d) and ``b`` (len_b, d)
is the square root of the least accumulated squared Euclidean frame distance
over a warping path (dependent multivariate DTW, the meaning of
``dtaidistance.dtw_ndim.distance``).

NaN frames are handled before the kernel sees them (the C code would
propagate NaN through the whole matrix row):

- ``nan_policy="interpolate"`` (default): each feature column is linearly
  interpolated over the frame index between its finite neighbours and held
  constant before the first / after the last finite value;
- ``nan_policy="drop"``: frames with any NaN feature are removed.

A sequence that has a column without a single finite value (or no frame
left after dropping) cannot be compared and raises :class:`DataError`
naming its index.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import cast

import numpy as np

from cchp.core.errors import DataError
from quality.config import (  # noqa: F401 (re-exported)
    DEFAULT_KEYPOINTS as DEFAULT_KEYPOINTS, NAN_POLICIES as NAN_POLICIES, ORIGINS as ORIGINS,
    FeatureConfig as FeatureConfig)

#: dtaidistance logs an INFO line per call; every caller here (vetting, new-user sittings) wants it quiet
logging.getLogger("be.kuleuven.dtai.distance").setLevel(logging.WARNING)


def fill_nan(seq: np.ndarray, policy: str = "interpolate", name: str = "sequence") -> np.ndarray:
    """(len, d) float -> (len', d) float64 without NaN (see the module docstring for the policies).

    Raises DataError when ``seq`` is empty or a column has no finite value.
    """
    arr = np.asarray(seq, dtype=np.float64)
    if arr.ndim != 2:
        raise DataError(f"{name}: expected a (len, d) array, got shape {arr.shape}")
    if arr.shape[0] == 0:
        raise DataError(f"{name}: empty sequence (no frames)")
    if policy not in NAN_POLICIES:
        raise DataError(f"nan_policy must be one of {NAN_POLICIES}, got {policy!r}")
    finite = np.isfinite(arr)
    if finite.all():
        return np.ascontiguousarray(arr)
    if policy == "drop":
        kept = arr[finite.all(axis=1)]
        if kept.shape[0] == 0:
            raise DataError(f"{name}: every frame has a missing (NaN) value; nothing left to compare")
        return np.ascontiguousarray(kept)
    dead = ~finite.any(axis=0)
    if dead.any():
        raise DataError(f"{name}: feature column(s) {np.flatnonzero(dead)[:5].tolist()} are missing (NaN) "
                        f"in every frame; cannot interpolate")
    out = arr.copy()
    idx = np.arange(arr.shape[0])
    for j in np.flatnonzero(~finite.all(axis=0)):
        ok = finite[:, j]
        out[~ok, j] = np.interp(idx[~ok], idx[ok], arr[ok, j])
    return out


def distance_matrix(seqs: Sequence[np.ndarray], window: int | None = None, nan_policy: str = "interpolate",
                    parallel: bool = True) -> np.ndarray:
    """All-pairs DTW distances (n, n) float64: symmetric, zero diagonal.

    seqs: n float arrays (len_i, d), one common ``d`` (a 1-D array is one
    feature). window: optional Sakoe-Chiba band in frames, dtaidistance's
    meaning (cells with ``|i - j| < window + |len_a - len_b|``); None = no
    band. nan_policy: see the module docstring. parallel: OpenMP over pairs.
    """
    if window is not None and (int(window) != window or window < 1):
        raise DataError(f"window must be a positive number of frames or None, got {window!r}")
    prepared = []
    for i, s in enumerate(seqs):
        arr = np.asarray(s, dtype=np.float64)
        arr = arr[:, None] if arr.ndim == 1 else arr
        prepared.append(fill_nan(arr, nan_policy, name=f"sequence {i}"))
    n = len(prepared)
    if n == 0:
        return np.zeros((0, 0))
    dims = {p.shape[1] for p in prepared}
    if len(dims) != 1:
        raise DataError(f"all sequences need the same number of features, got {sorted(dims)}")
    if n == 1:
        return np.zeros((1, 1))
    from dtaidistance import dtw_ndim

    d = dims.pop()
    m = dtw_ndim.distance_matrix_fast(prepared, ndim=d, window=None if window is None else int(window),
                                      parallel=parallel)
    m = np.asarray(m, dtype=np.float64)
    upper = np.triu(m, 1)
    return upper + upper.T





def used_keypoints(cfg: FeatureConfig) -> tuple[int, ...]:
    """Keypoint indices the features read: ``cfg.keypoints`` plus the wrist (0) when it is the origin."""
    extra = (0,) if cfg.origin != "world" and 0 not in cfg.keypoints else ()
    return tuple(sorted(set(cfg.keypoints) | set(extra)))


def clip_features(x: np.ndarray, rate_hz: float, cfg: FeatureConfig = FeatureConfig(),
                  nan_policy: str = "interpolate", name: str = "clip") -> np.ndarray:
    """(n, 21, 3) keypoints [m, world frame, NaN = missing] -> (n', cfg.dim) float64 features, no NaN.

    ``n' = ceil(n / cfg.frame_step)`` (fewer with ``nan_policy="drop"``).

    Only the keypoints the features use (plus the wrist when it is the
    origin) are read: their NaN values are filled (``fill_nan``) before the
    origin is subtracted and velocities are taken, so one missing wrist does
    not blank a whole frame, and a keypoint the features ignore may be
    missing throughout.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 3 or x.shape[1:] != (21, 3):
        raise DataError(f"{name}: keypoints must be (n, 21, 3), got {x.shape}")
    if x.shape[0] == 0:
        raise DataError(f"{name}: empty clip (no frames)")
    used = used_keypoints(cfg)
    flat = fill_nan(x[:, list(used), :].reshape(x.shape[0], 3 * len(used)), nan_policy, name=name)
    kp = np.zeros((flat.shape[0], 21, 3))
    kp[:, list(used), :] = flat.reshape(-1, len(used), 3)
    if cfg.origin == "wrist":
        kp = kp - kp[:, :1, :]
    elif cfg.origin == "clip_start":
        kp = kp - kp[0, 0][None, None, :]
    feats = kp[:, list(cfg.keypoints), :].reshape(kp.shape[0], -1)
    if cfg.velocity:
        one = feats.shape[0] > 1
        vel = cast(np.ndarray, np.gradient(feats, 1.0 / rate_hz, axis=0)) if one else np.zeros_like(feats)
        feats = np.concatenate([feats, vel * cfg.velocity_scale_s], axis=1)
    return np.ascontiguousarray(feats[::int(cfg.frame_step)])
