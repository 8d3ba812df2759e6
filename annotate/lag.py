"""The handler's reaction lag behind the user, per recording.

The box moves when the handler reacts to the user's gesture, so the box
speed is a delayed copy of the hand's activity. :func:`estimate_lag`
cross-correlates the two speed signals on a common uniform time base and
returns the delay (box after hand) that maximises their normalised
correlation, refined below one sample by a parabola through the peak.

Signals (both (n,) on the same uniform grid, ``dt`` seconds apart):

- hand activity: mean over the visible keypoints of the keypoint speed
  [m/s] (:func:`hand_speed`), which sees translations and rotations alike;
  this suits users whose hand moves as the box should (mimic, mirror,
  wrist-only); for users who encode velocity in a held pose (pointing, rate
  control) the correlation is weak, which the reported ``peak`` shows;
- box activity: ``|v| / lin_scale + |w| / ang_scale`` (:func:`box_speed`),
  dimensionless, so that translation and rotation count alike;
- the cues' commanded speed profile (:func:`cue_speed`), exact, against which
  the box's total reaction (user and handler together) is measured.

Only samples inside the cue windows (plus a tail) count: in the rests the
handler brings the box home on their own, which is no reaction to the user.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cchp.errors import DataError


@dataclass(frozen=True)
class LagEstimate:
    """``lag_s``: box delay behind the hand [s] (positive = box later);
    ``peak``: correlation at the peak in [-1, 1]; ``dt_s``: grid step used."""

    lag_s: float
    peak: float
    dt_s: float

    def to_dict(self) -> dict:
        return {"lag_s": self.lag_s, "peak": self.peak, "dt_s": self.dt_s}


def hand_speed(x: np.ndarray, dt: float, smooth_s: float = 0.3) -> np.ndarray:
    """(n, 21, 3) keypoints [m] on a grid ``dt`` s apart -> (n,) mean keypoint speed [m/s].

    Positions are first averaged over a centred window of ``smooth_s`` (keypoint
    noise would otherwise dominate the speed), then differentiated by central
    differences; frames with no visible keypoint get NaN.
    """
    x = np.asarray(x, dtype=float)
    w = max(1, int(round(smooth_s / dt)))
    n = x.shape[0]
    flat = _moving_average(x.reshape(n, -1), w)
    v = np.gradient(flat.reshape(x.shape), dt, axis=0) if n > 1 else np.zeros_like(x)
    speed = np.linalg.norm(v, axis=2)
    ok = np.isfinite(speed)
    count = ok.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, np.where(ok, speed, 0.0).sum(axis=1) / count, np.nan)


def pose_offset(x: np.ndarray, t_ns: np.ndarray, windows, dt: float, smooth_s: float = 0.3,
                base_s: tuple[float, float] = (-0.7, -0.2), tail_s: float = 1.5) -> np.ndarray:
    """(n,) mean keypoint distance [m] from the hand's pose just before each cue.

    For users who hold a pose to ask for a velocity (rate control, pointing)
    this, not the hand speed, follows the box speed. ``x`` (n, 21, 3) m on the
    grid ``t_ns`` (n,) ns, ``dt`` s apart; the reference pose is the median over
    ``base_s`` around each cue start; NaN outside ``[start, end + tail_s]``.
    """
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    xs = _moving_average(x.reshape(n, -1), max(1, int(round(smooth_s / dt)))).reshape(x.shape)
    out = np.full(n, np.nan)
    for w in windows:
        sel = (t_ns >= w.start_ns) & (t_ns <= w.end_ns + int(tail_s * 1e9))
        pre = (t_ns >= w.start_ns + int(base_s[0] * 1e9)) & (t_ns <= w.start_ns + int(base_s[1] * 1e9))
        ref = xs[pre][np.all(np.isfinite(xs[pre]), axis=(1, 2))]
        if not sel.any() or ref.shape[0] == 0:
            continue
        d = np.linalg.norm(xs[sel] - np.median(ref, axis=0), axis=2)
        ok = np.isfinite(d)
        with np.errstate(invalid="ignore", divide="ignore"):
            out[sel] = np.where(ok.any(axis=1), np.where(ok, d, 0.0).sum(axis=1) / ok.sum(axis=1), np.nan)
    return out


def cue_speed(t_ns: np.ndarray, windows) -> np.ndarray:
    """(n,) normalised commanded speed of the cues at ``t_ns``: the min-jerk profile
    ``30 s^2 (1 - s)^2`` of each cue (``ClipWindow``-like: ``start_ns``, ``end_ns``)."""
    out = np.zeros(np.shape(t_ns))
    for w in windows:
        s = (np.asarray(t_ns) - w.start_ns) / max(w.end_ns - w.start_ns, 1)
        out += np.where((s >= 0) & (s <= 1), 30.0 * s**2 * (1 - s) ** 2, 0.0)
    return out


def box_speed(twist: np.ndarray, lin_scale: float = 0.075, ang_scale: float = 0.4) -> np.ndarray:
    """(n, 6) twists [m/s, rad/s] -> (n,) ``|v| / lin_scale + |w| / ang_scale``.

    Default scales are the peak speeds of the default protocol's cues
    (1.875 * 0.2 m / 5 s and 1.875 * 60 deg / 5 s).
    """
    twist = np.asarray(twist, dtype=float)
    return np.linalg.norm(twist[:, :3], axis=1) / lin_scale + np.linalg.norm(twist[:, 3:], axis=1) / ang_scale


def _moving_average(s: np.ndarray, w: int) -> np.ndarray:
    """Centred moving average over ``w`` samples along axis 0 of (n,) or (n, d), NaN-aware."""
    if w <= 1:
        return s
    s2 = s.reshape(s.shape[0], -1)
    ok = np.isfinite(s2)
    c_num = np.cumsum(np.vstack([np.zeros((1, s2.shape[1])), np.where(ok, s2, 0.0)]), axis=0)
    c_den = np.cumsum(np.vstack([np.zeros((1, s2.shape[1])), ok.astype(float)]), axis=0)
    n = s2.shape[0]
    lo = np.clip(np.arange(n) - w // 2, 0, n)
    hi = np.clip(np.arange(n) - w // 2 + w, 0, n)
    num, den = c_num[hi] - c_num[lo], c_den[hi] - c_den[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(den > 0.5 * (hi - lo)[:, None], num / den, np.nan)
    return out.reshape(s.shape)


def estimate_lag(hand: np.ndarray, box: np.ndarray, dt: float, min_lag_s: float = -0.5,
                 max_lag_s: float = 2.0, min_overlap: int = 60) -> LagEstimate:
    """Delay of ``box`` (n,) behind ``hand`` (n,) sampled every ``dt`` s.

    NaN samples are left out of each lag's correlation. Raises DataError when
    the signals are too short, constant or do not overlap.
    """
    hand, box = np.asarray(hand, dtype=float), np.asarray(box, dtype=float)
    if hand.shape != box.shape or hand.ndim != 1:
        raise DataError(f"hand and box speeds must be (n,) arrays of one length, got {hand.shape}, {box.shape}")
    lags = np.arange(int(np.floor(min_lag_s / dt)), int(np.ceil(max_lag_s / dt)) + 1)
    corr = np.array([_corr_at(hand, box, int(k), min_overlap) for k in lags])
    if not np.any(np.isfinite(corr)):
        raise DataError("cannot estimate the handler's lag: hand and box speeds do not overlap or do not vary "
                        "(too few tracked frames)")
    i = int(np.nanargmax(corr))
    frac = 0.0
    if 0 < i < len(lags) - 1 and np.all(np.isfinite(corr[i - 1:i + 2])):
        a, b, c = corr[i - 1], corr[i], corr[i + 1]
        den = a - 2 * b + c
        frac = 0.5 * (a - c) / den if den < 0 else 0.0
    return LagEstimate(float((lags[i] + frac) * dt), float(corr[i]), float(dt))


def _corr_at(hand: np.ndarray, box: np.ndarray, k: int, min_overlap: int) -> float:
    """Pearson correlation of hand[t] and box[t + k]."""
    n = hand.size
    if k >= 0:
        a, b = hand[:n - k], box[k:]
    else:
        a, b = hand[-k:], box[:n + k]
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < min_overlap:
        return np.nan
    a, b = a[ok] - a[ok].mean(), b[ok] - b[ok].mean()
    den = np.sqrt(np.sum(a * a) * np.sum(b * b))
    return float(np.sum(a * b) / den) if den > 0 else np.nan
