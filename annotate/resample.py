"""Gap-aware linear resampling of sampled signals onto another time base.

Used twice: box poses onto the smoother's uniform grid (long gaps become NaN
rows, which the smoother treats as missed measurements), and the hand
keypoints onto a clip's time base (:func:`resample_keypoints`). A target time
is interpolated from the two valid source samples around it when they are at
most ``max_gap_s`` apart; otherwise it is NaN and flagged as a long gap.
Target times outside the valid samples' span by more than half a gap are NaN
too (no extrapolation beyond that; within it the nearest sample is held).

This module produces the clip's ``x`` (n, 21, 3) and ``conf`` (n, 21). The
model's input features (wrist-relative positions, velocities, ...) are *not*
computed here: they belong to the model, in ``cchp/features/hand.py``, versioned
in its checkpoint, so that any clip data set serves every model.
"""

from __future__ import annotations

import numpy as np

from cchp.core.errors import DataError


def check_times(t_ns: np.ndarray, what: str) -> np.ndarray:
    """``t_ns`` (n,) int64 ns as an array; DataError if empty or not strictly increasing."""
    t_ns = np.asarray(t_ns)
    if t_ns.ndim != 1 or t_ns.size == 0:
        raise DataError(f"{what}: no samples")
    d = np.diff(t_ns)
    if np.any(d <= 0):
        k = int(np.flatnonzero(d <= 0)[0])
        kind = "go backwards" if d[k] < 0 else "repeat"
        raise DataError(f"{what}: timestamps {kind} at sample {k + 1} ({t_ns[k]} -> {t_ns[k + 1]} ns); "
                        "the recording is damaged: re-record it or repair its clock before deriving")
    return t_ns


def interp_gaps(t_src: np.ndarray, values: np.ndarray, t_dst: np.ndarray,
                max_gap_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Linear interpolation of ``values`` (n, d) at ``t_dst`` (m,), column by column.

    t_src, t_dst: seconds (float64), ``t_src`` strictly increasing. NaN entries
    of ``values`` are missing. Returns ``(out (m, d), gap (m, d) bool)`` where
    ``gap`` marks targets that fall in a gap longer than ``max_gap_s`` or
    outside the valid samples (``out`` is NaN there).
    """
    t_src = np.asarray(t_src, dtype=float)
    t_dst = np.asarray(t_dst, dtype=float)
    values = np.asarray(values, dtype=float)
    if values.ndim != 2 or values.shape[0] != t_src.shape[0]:
        raise DataError(f"values must be (n, d) with n = {t_src.shape[0]}, got {values.shape}")
    valid = np.isfinite(values)
    out = np.full((t_dst.size, values.shape[1]), np.nan)
    if valid.all():  # one shared set of neighbours for every column
        groups = [(np.arange(values.shape[1]), valid[:, 0])]
    else:
        patterns, inverse = np.unique(valid.T, axis=0, return_inverse=True)
        groups = [(np.flatnonzero(inverse.ravel() == g), patterns[g]) for g in range(len(patterns))]
    for cols, mask in groups:
        ts, vs = t_src[mask], values[mask][:, cols]
        if ts.size == 0:
            continue
        out[:, cols] = _interp_columns(ts, vs, t_dst, max_gap_s)
    return out, np.isnan(out)


def _interp_columns(ts: np.ndarray, vs: np.ndarray, t: np.ndarray, max_gap_s: float) -> np.ndarray:
    """Interpolate (k, c) samples ``vs`` at times ``ts`` to ``t``; NaN in long gaps."""
    if ts.size == 1:
        near = np.abs(t - ts[0]) <= 0.5 * max_gap_s
        return np.where(near[:, None], vs[0], np.nan)
    j = np.clip(np.searchsorted(ts, t, side="right"), 1, ts.size - 1)
    t0, t1 = ts[j - 1], ts[j]
    w = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)
    res = vs[j - 1] * (1.0 - w)[:, None] + vs[j] * w[:, None]
    inside = (t >= ts[0] - 0.5 * max_gap_s) & (t <= ts[-1] + 0.5 * max_gap_s)
    interior = (t > ts[0]) & (t < ts[-1])
    ok = inside & (~interior | (t1 - t0 <= max_gap_s))
    res[~ok] = np.nan
    return res


def resample_keypoints(t_ns: np.ndarray, xyz: np.ndarray, conf: np.ndarray, t_dst_ns: np.ndarray,
                       max_gap_s: float = 0.2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hand keypoints onto a clip time base.

    t_ns: (n,) int64 capture times [ns]; xyz: (n, 21, 3) metres, world frame,
    NaN = missing; conf: (n, 21) in [0, 1]; t_dst_ns: (m,) int64 target times
    [ns] on the same clock. Gaps up to ``max_gap_s`` are bridged linearly.
    Returns ``x`` (m, 21, 3) (NaN in long gaps), ``conf`` (m, 21) (interpolated,
    0 where ``x`` is NaN) and ``gap`` (m, 21) bool, True where a long gap left
    the keypoint missing.
    """
    xyz = np.asarray(xyz, dtype=float)
    n = xyz.shape[0]
    if xyz.shape[1:] != (21, 3) or np.shape(conf) != (n, 21):
        raise DataError(f"keypoints must be (n, 21, 3) with conf (n, 21), got {xyz.shape}, {np.shape(conf)}")
    t_ns = np.asarray(t_ns, dtype=np.int64)
    t_dst_ns = np.asarray(t_dst_ns, dtype=np.int64)
    if t_dst_ns.size and t_ns.size:  # only the samples that can matter (one beyond each end)
        pad = int(max_gap_s * 1e9) + 1
        lo = max(int(np.searchsorted(t_ns, t_dst_ns[0] - pad)) - 1, 0)
        hi = int(np.searchsorted(t_ns, t_dst_ns[-1] + pad, side="right")) + 1
        t_ns, xyz, conf = t_ns[lo:hi], xyz[lo:hi], np.asarray(conf)[lo:hi]
        n = t_ns.size
    origin = int(t_dst_ns[0]) if t_dst_ns.size else 0
    t_s = (np.asarray(t_ns, dtype=np.int64) - origin) * 1e-9
    t_dst_s = (np.asarray(t_dst_ns, dtype=np.int64) - origin) * 1e-9
    conf = np.where(np.all(np.isfinite(xyz), axis=2), np.asarray(conf, dtype=float), np.nan)
    stacked = np.concatenate([xyz.reshape(n, 63), conf], axis=1)
    # a keypoint's coordinates and confidence share one mask
    stacked[:, :63] = np.where(np.repeat(np.isnan(conf), 3, axis=1), np.nan, stacked[:, :63])
    out, _ = interp_gaps(t_s, stacked, t_dst_s, max_gap_s)
    x = out[:, :63].reshape(-1, 21, 3)
    gap = np.isnan(out[:, 63:])
    c = np.where(gap, 0.0, out[:, 63:])
    return x, np.clip(c, 0.0, 1.0), gap
