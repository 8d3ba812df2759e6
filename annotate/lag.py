"""The handler's reaction lag behind the user, per recording.

The box moves when the handler reacts to the user's gesture, so the box
speed is a delayed copy of the hand's activity. :func:`estimate_lag`
cross-correlates the two speed signals on a common uniform time base and
returns the delay (box after hand) that maximises their normalised
correlation, refined below one sample by a parabola through the peak.

Signals (both (n,) on the same uniform grid, ``dt`` seconds apart):

- hand activity: mean over the visible keypoints of the keypoint speed
  [m/s] (:func:`hand_speed`), which sees translations and rotations alike;
- box activity: ``|v| / lin_scale + |w| / ang_scale`` (:func:`box_speed`),
  dimensionless, so that translation and rotation count alike.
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


def hand_speed(x: np.ndarray, dt: float, smooth_s: float = 0.1) -> np.ndarray:
    """(n, 21, 3) keypoints [m] on a grid ``dt`` s apart -> (n,) mean keypoint speed [m/s].

    Central differences, a moving average over ``smooth_s``; frames with no
    visible keypoint get NaN.
    """
    v = np.gradient(np.asarray(x, dtype=float), dt, axis=0)
    speed = np.linalg.norm(v, axis=2)
    ok = np.isfinite(speed)
    count = ok.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(count > 0, np.where(ok, speed, 0.0).sum(axis=1) / count, np.nan)
    return _moving_average(s, max(1, int(round(smooth_s / dt))))


def box_speed(twist: np.ndarray, lin_scale: float = 0.075, ang_scale: float = 0.4) -> np.ndarray:
    """(n, 6) twists [m/s, rad/s] -> (n,) ``|v| / lin_scale + |w| / ang_scale``.

    Default scales are the peak speeds of the default protocol's cues
    (1.875 * 0.2 m / 5 s and 1.875 * 60 deg / 5 s).
    """
    twist = np.asarray(twist, dtype=float)
    return np.linalg.norm(twist[:, :3], axis=1) / lin_scale + np.linalg.norm(twist[:, 3:], axis=1) / ang_scale


def _moving_average(s: np.ndarray, w: int) -> np.ndarray:
    if w <= 1:
        return s
    ok = np.isfinite(s)
    num = np.convolve(np.where(ok, s, 0.0), np.ones(w), mode="same")
    den = np.convolve(ok.astype(float), np.ones(w), mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / den, np.nan)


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
