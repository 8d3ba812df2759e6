"""The handler's reaction delay behind the user, per recording.

The box moves when the handler reacts to the user's gesture. Model: the box
activity is a scaled copy of the hand's activity, passed through the
handler's first-order lag (time constant ``tau``) and delayed by their pure
reaction delay ``d``::

    box(t) ~ gain * FO_tau[hand](t - d)

:func:`estimate_lag` returns ``d`` (box after hand). For each candidate
``tau`` in ``taus_s`` (:func:`first_order_lag`, exact for an input that is
linear between samples; 0 = no lag) it correlates the lagged hand activity
with the box activity over a range of delays (or, with ``on_rates``, their
rates of change, :func:`rate_of_change`, which weight the quick parts of a
motion), refines the best delay below one sample with a least-squares
parabola through the peak, and keeps the ``tau`` with the highest peak.
On slow, smooth motion a first-order lag cannot be told from extra delay:
it shifts a smooth bell by about ``tau``. On the synthetic users'
minimum-jerk cues the ``tau`` grid does not pin ``tau`` down (fits trade
``d`` for ``tau``, with or without rates), so :mod:`annotate.derive` uses
``tau = 0`` and lets the box's quick returns home, which the synthetic
handler does not low-pass, set the delay; ``taus_s`` fits ``tau`` where the
hand activity is broadband enough (tests/annotate/test_lag_model.py).

What is measured is the delay of the box's *motion* behind the hand's
motion, which is what a label shift must undo. In synthetic data of
generator version 2 that is exactly the handler's ``delay_s``; version 1
integrated the box half a sample late and displacement-coded hands half a
sample early, and started the box's return on the frame after the intended
time, so its motion delay was ``delay_s`` plus 0.5 to 2 frames
(bench/bench_lag.py prints both).

Reliability: ``peak`` is the best correlation of the activities themselves
(does the box follow this hand feature at all?), and, given ``segments``
(one index range per cue), ``stderr_s`` is the standard error of the median
of the per-cue delays (do the cues agree?). A user whose hand does not
follow the box (an improvised style in most clips) shows a wide spread; with
a feature or a pair chosen per cue their peak stays high (0.8-0.96 for the
inconsistent users of seeds 3-9), so the spread is what tells them.

Signals (all (n,) on the same uniform grid, ``dt`` seconds apart):

- hand activity, one of these per cue, or a positive combination of two
  for a cue that translates and turns at once (:func:`estimate_lag_per_cue`:
  the candidate or pair that follows the box best at the delay common to all
  cues; the chosen ones, standardised per cue, make one activity):

  - the mean over the visible keypoints of the keypoint speed [m/s]
    (:func:`hand_speed`), which sees translations and rotations alike and
    suits hands that move as the box should (mimic, mirror, wrist-only, and
    pointing users' rotations, which turn the hand by the commanded angle);
  - the wrist keypoint's speed [m/s] (:func:`wrist_speed`), the hand's
    translation without its turn about the wrist: pointing users'
    translations, whose wrist drifts along the commanded velocity;
  - the mean keypoint distance from the pose held just before each cue [m]
    (:func:`pose_offset`), for users who encode velocity in a held pose
    (rate control);
  - the same for the keypoints relative to the wrist (:func:`shape_offset`:
    the hand's turn about the wrist and the fingers, not the wrist's
    translation) and the change of the keypoints' distances from the wrist
    (:func:`articulation_offset`: the fingers alone), for pointing users'
    translations (the index finger points along the commanded velocity and
    extends with its speed, the wrist moves only a little);

- box activity: ``|v| / lin_scale + |w| / ang_scale`` (:func:`box_speed`),
  dimensionless, so that translation and rotation count alike;
- the cues' commanded speed profile (:func:`cue_speed`), exact, against which
  the box's total reaction (user and handler together) is measured.

Only samples inside the cue windows (plus a tail that holds the box's
return home) count; NaN samples are left out of every correlation.

Pointing users were the hard case (one feature per recording had them 9-13
frames late; the per-cue choice without the wrist's speed 0.1-4 frames off,
peak 0.67-0.77). Their pose is not a memoryless function of the commanded
speed: the pointing turn and the finger's extension are rate-limited and the
extension saturates. On the return home after a translation the finger
swings round to point back (0.5-1 s at the turn's rate limit), stays
extended while the box returns, and swings back after the box has stopped,
so the hand speed puts the delay about 0.4 s late, and the finger's
extension (a plateau against the box's bell) and the hand's shape put it
2-5 frames early on the returns (per-cue delays of each feature, seeds 3-7).
The wrist alone, which such a hand translates by a fraction of the commanded
displacement, has the box's timing (median per-cue error -0.1 frames on
translations) but little motion, which keypoint noise and spasmodic jerks
drown, so :func:`wrist_speed` takes a running median and a 0.8 s average of
its position first; with it the pointing users of seeds 3-9 are within one
frame (bench/bench_lag.py).

Cues a user performed another way (an improvised clip) or with a jerk have
their own delay, several frames off; :func:`estimate_lag_per_cue` leaves
those out of the delay (``OUTLIER_*``) but not out of ``stderr_s``.

Wrist-only users are now the least exact (mostly early, up to 0.7 frames on
seeds 3-9): their wrist's range saturates (``tanh``), so on a return home
from a large turn the hand starts slowly and the hand speed's bell comes
late against the box's; their rotation-only cues read about 3 frames early.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace
from typing import cast

import numpy as np

from cchp.core.errors import DataError


def hand_speed(x: np.ndarray, dt: float, smooth_s: float = 0.3) -> np.ndarray:
    """(n, 21, 3) keypoints [m] on a grid ``dt`` s apart -> (n,) mean keypoint speed [m/s].

    Positions are first averaged over a centred window of ``smooth_s`` (keypoint
    noise would otherwise dominate the speed), then differentiated by central
    differences; frames with no visible keypoint get NaN.
    """
    xs = _smoothed(x, dt, smooth_s)
    v = np.gradient(xs, dt, axis=0) if xs.shape[0] > 1 else np.zeros_like(xs)
    speed = np.linalg.norm(v, axis=2)
    ok = np.isfinite(speed)
    count = ok.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, np.where(ok, speed, 0.0).sum(axis=1) / count, np.nan)


def wrist_speed(x: np.ndarray, dt: float, smooth_s: float = 0.8, median_s: float = 0.6) -> np.ndarray:
    """(n, 21, 3) keypoints [m] on a grid ``dt`` s apart -> (n,) speed of the wrist keypoint [m/s].

    The wrist is the one keypoint that a turn of the hand about the wrist does not move, so its speed
    is the hand's translation speed alone: for pointing users, whose wrist drifts along the
    commanded translation (a few cm) while the finger turns and extends, a speed proxy with the
    box's timing. It moves little, so a spasmodic jerk (out and back by centimetres in 0.2 s) or
    keypoint noise would drown it: the position first goes through a centred running median over
    ``median_s`` (which removes an out-and-back bump shorter than half of it and leaves a monotone
    move, such as a cue's or a return's, as it is, without delay), then a centred average over
    ``smooth_s``, longer than :func:`hand_speed`'s. NaN where the wrist is missing.
    """
    p = _running_median(np.asarray(x, dtype=float)[:, 0], 2 * int(round(median_s / dt / 2)) + 1)
    xs = _smoothed(p[:, None], dt, smooth_s)[:, 0]
    v = np.gradient(xs, dt, axis=0) if xs.shape[0] > 1 else np.zeros_like(xs)
    return np.linalg.norm(v, axis=1)


def _running_median(s: np.ndarray, w: int) -> np.ndarray:
    """Centred running median over ``w`` (odd) samples along axis 0 of (n, d), NaN-aware (NaN where
    no more than half of a window is finite)."""
    h = w // 2
    if h == 0 or s.shape[0] == 0:
        return s.copy()
    pad = np.full((h,) + s.shape[1:], np.nan)
    win = np.lib.stride_tricks.sliding_window_view(np.concatenate([pad, s, pad]), w, axis=0)  # (n, d, w)
    ok = np.isfinite(win).sum(axis=-1) > h
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN windows: NaN, as intended
        med = np.nanmedian(win, axis=-1)
    return np.where(ok, med, np.nan)


def pose_offset(x: np.ndarray, t_ns: np.ndarray, windows, dt: float, smooth_s: float = 0.3,
                base_s: tuple[float, float] = (-0.7, -0.2), tail_s: float = 1.5) -> np.ndarray:
    """(n,) mean keypoint distance [m] from the hand's pose just before each cue.

    For users who hold a pose to ask for a velocity (rate control) this, not
    the hand speed, follows the box speed. ``x`` (n, 21, 3) m on the grid
    ``t_ns`` (n,) ns, ``dt`` s apart; the reference pose is the median over
    ``base_s`` around each cue start; NaN outside ``[start, end + tail_s]``.
    """
    xs = _smoothed(x, dt, smooth_s)
    return _offset_from_pre_cue(xs, t_ns, windows, base_s, tail_s)


def shape_offset(x: np.ndarray, t_ns: np.ndarray, windows, dt: float, smooth_s: float = 0.3,
                 base_s: tuple[float, float] = (-0.7, -0.2), tail_s: float = 1.5) -> np.ndarray:
    """(n,) mean distance [m] of the wrist-relative keypoints (``x[:, k] - x[:, 0]``, k >= 1) from
    their pre-cue pose: :func:`pose_offset` without the wrist's translation. It sees the hand's
    turn about the wrist and the fingers' articulation (a pointing turn, an extended finger), not
    where the wrist went. Arguments as :func:`pose_offset`."""
    xs = _smoothed(x, dt, smooth_s)
    return _offset_from_pre_cue(xs[:, 1:] - xs[:, :1], t_ns, windows, base_s, tail_s)


def articulation_offset(x: np.ndarray, t_ns: np.ndarray, windows, dt: float, smooth_s: float = 0.3,
                        base_s: tuple[float, float] = (-0.7, -0.2), tail_s: float = 1.5) -> np.ndarray:
    """(n,) mean change [m] of the keypoints' distances from the wrist (``|x[:, k] - x[:, 0]|``,
    k >= 1) since the pre-cue pose: the fingers' articulation alone (a finger extending or
    curling), blind to where the hand is and how it is turned. Arguments as :func:`pose_offset`."""
    xs = _smoothed(x, dt, smooth_s)
    r = np.linalg.norm(xs[:, 1:] - xs[:, :1], axis=2)
    return _offset_from_pre_cue(r[:, :, None], t_ns, windows, base_s, tail_s)


def _offset_from_pre_cue(xs: np.ndarray, t_ns: np.ndarray, windows, base_s: tuple[float, float],
                         tail_s: float) -> np.ndarray:
    """(n,) mean over points of the distance of ``xs`` (n, k, d) from its median over ``base_s``
    around each cue start, inside ``[start, end + tail_s]`` of each cue, NaN elsewhere."""
    n = xs.shape[0]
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


def _smoothed(x: np.ndarray, dt: float, smooth_s: float) -> np.ndarray:
    """Keypoints (n, k, 3) averaged over a centred window of about ``smooth_s`` seconds (float64): an
    odd number of samples, ``2 * round(smooth_s / dt / 2) + 1``, since an even one is centred half a
    sample early (which shifts the delay by half a frame)."""
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    return _moving_average(x.reshape(n, -1), 2 * int(round(smooth_s / dt / 2)) + 1).reshape(x.shape)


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


@dataclass(frozen=True)
class LagEstimate:
    """``lag_s``: the handler's pure delay behind the hand [s] (positive = box later);
    ``peak``: best correlation of the two activities in [-1, 1] (the model's fit);
    ``dt_s``: grid step used [s]; ``tau_s``: the first-order lag time constant of the
    best fit [s]; ``fit_peak``: correlation of the compared signals (the activities, or
    their rates with ``on_rates``) at ``lag_s``;
    ``stderr_s``: standard error of the median per-segment delay [s] (NaN without
    at least :data:`MIN_SEGMENTS` segment estimates); ``n_segments``: segments
    that gave an estimate; ``n_outliers``: segments left out of the delay as outliers
    (:func:`estimate_lag_per_cue`; ``stderr_s`` still counts them)."""

    lag_s: float
    peak: float
    dt_s: float
    tau_s: float = 0.0
    fit_peak: float = float("nan")
    stderr_s: float = float("nan")
    n_segments: int = 0
    n_outliers: int = 0

    def to_dict(self) -> dict:
        """JSON-ready: NaN becomes None."""
        def num(v: float) -> float | None:
            return float(v) if np.isfinite(v) else None
        return {"lag_s": self.lag_s, "peak": self.peak, "dt_s": self.dt_s, "tau_s": self.tau_s,
                "fit_peak": num(self.fit_peak), "stderr_s": num(self.stderr_s), "n_segments": self.n_segments,
                "n_outliers": self.n_outliers}


#: fewest per-segment delays for a standard error
MIN_SEGMENTS = 3
#: a segment whose own delay is further than this [s] and than OUTLIER_SDS robust standard deviations
#: from the segments' median delay is left out of :func:`estimate_lag_per_cue`'s delay (a clip the
#: user performed their own way, or with a disturbance)
OUTLIER_MIN_S = 0.1
OUTLIER_SDS = 3.0
#: more outliers than this share of the segments: the cues disagree, none is left out
MAX_OUTLIER_FRAC = 0.25


def first_order_lag(u: np.ndarray, tau_s: float, dt: float) -> np.ndarray:
    """(n,) signal on a grid ``dt`` s apart -> (n,) its response through ``1 / (1 + tau s)``.

    Exact for an input that is linear between samples (so ``tau_s = 0`` returns
    ``u`` and the low-frequency delay is exactly ``tau_s``). Each run of finite
    samples starts at rest on its first value; NaN samples stay NaN.
    """
    u = np.asarray(u, dtype=float)
    if not dt > 0 or not tau_s >= 0:
        raise DataError(f"first_order_lag: need dt > 0 and tau_s >= 0 s, got dt={dt}, tau_s={tau_s}")
    if tau_s == 0:
        return u.copy()
    a = float(np.exp(-dt / tau_s))
    b0 = 1.0 - tau_s / dt * (1.0 - a)
    b1 = tau_s / dt * (1.0 - a) - a
    y = np.full_like(u, np.nan)
    acc, prev = np.nan, np.nan
    for k, uk in enumerate(u.tolist()):
        if uk != uk:  # NaN: the next finite sample starts a new run
            acc = np.nan
            continue
        if acc != acc:
            acc, prev = uk, uk
        acc = a * acc + b0 * uk + b1 * prev
        prev = uk
        y[k] = acc
    return y


def rate_of_change(s: np.ndarray, dt: float) -> np.ndarray:
    """(n,) -> (n,) central difference ``(s[k+1] - s[k-1]) / (2 dt)`` [units of s per second];
    NaN at the ends and wherever ``s[k]`` or a neighbour is NaN."""
    s = np.asarray(s, dtype=float)
    out = np.full_like(s, np.nan)
    if s.size >= 3:
        out[1:-1] = (s[2:] - s[:-2]) / (2.0 * dt)
    out[np.isnan(s)] = np.nan
    return out


def estimate_lag(hand: np.ndarray, box: np.ndarray, dt: float, min_lag_s: float = -0.5,
                 max_lag_s: float = 2.0, min_overlap: int = 60, segments=None,
                 taus_s=(0.0,), on_rates: bool = False) -> LagEstimate:
    """Pure delay of ``box`` (n,) behind ``hand`` (n,), both sampled every ``dt`` s.

    Fits the module's delay + first-order-lag model for each ``tau`` in
    ``taus_s`` [s] and keeps the best; ``on_rates``: correlate the signals' rates of
    change instead of the signals. ``segments``: ``(start, stop)`` index
    ranges (one per cue) for the per-segment spread (``stderr_s``). Raises
    DataError when the signals are too short, constant, NaN or do not overlap.
    """
    hand, box = np.asarray(hand, dtype=float), np.asarray(box, dtype=float)
    if hand.shape != box.shape or hand.ndim != 1:
        raise DataError(f"hand and box activities must be (n,) arrays of one length, got {hand.shape}, {box.shape}")
    taus = np.atleast_1d(np.asarray(taus_s, dtype=float))
    if not dt > 0 or taus.size == 0 or np.any(~np.isfinite(taus) | (taus < 0)) or not min_lag_s < max_lag_s:
        raise DataError("estimate_lag: need dt > 0, taus_s >= 0 s (at least one) and min_lag_s < max_lag_s")
    lags = np.arange(int(np.floor(min_lag_s / dt)), int(np.ceil(max_lag_s / dt)) + 1)
    box_c = rate_of_change(box, dt) if on_rates else box
    best = None
    for tau in taus:
        h = first_order_lag(hand, float(tau), dt)
        h_c = rate_of_change(h, dt) if on_rates else h
        fit = _best_delay(h_c, box_c, lags, min_overlap)
        if fit is not None and (best is None or fit[1] > best[1]):
            best = (*fit, float(tau), h, h_c)
    if best is None:
        raise DataError("cannot estimate the handler's lag: hand and box activities do not overlap or do not "
                        "vary (too few tracked frames)")
    k, fit_peak, tau, h, h_c = best
    peak = np.nanmax([_corr_at(h, box, int(j), min_overlap) for j in lags]) if on_rates else fit_peak
    se, n_seg = _segment_spread(h_c, box_c, lags, segments)
    return LagEstimate(float(k * dt), float(peak), float(dt), tau, float(fit_peak), float(se * dt), n_seg)


def estimate_lag_per_cue(candidates: dict[str, np.ndarray], box: np.ndarray, dt: float, segments,
                         min_lag_s: float = -0.5, max_lag_s: float = 2.0,
                         min_overlap: int = 60) -> tuple[LagEstimate, list[str | None]]:
    """Pure delay of ``box`` (n,) behind a hand activity chosen per cue among ``candidates``
    (name -> (n,) activity) and their pairs, and the name chosen for each of ``segments``
    (``"a+b"`` for a pair; None: no data).

    A user may code one kind of cue by moving and another by holding a pose
    (pointing users: translation as a held pointing pose, rotation as a turn
    of the hand), so no single feature fits a whole recording, and a cue that
    asks for a translation and a rotation at once may show in two features
    (the wrist's speed and the hand's turn), while the box activity adds both.
    Per segment each candidate is standardised over the segment and
    correlated with the box activity at every delay in ``[min_lag_s,
    max_lag_s]`` (the box may run past the segment by the largest delay, as
    for ``stderr_s``), and so is each pair's least-squares combination with
    positive weights (:func:`_pair_curve`, its multiple correlation); the
    delay is the one at which the mean over segments of the best
    combination's correlation is highest, and each segment takes the
    combination that is best at that common delay. Choosing per segment at each
    segment's own best delay would let a wrong feature win at a wrong delay. The
    chosen combinations, standardised per segment and scaled to the box activity's
    spread there, and the box activity less its mean per segment, are then
    joined into one pair of activities for :func:`estimate_lag` (sub-sample
    delay, ``peak``, ``stderr_s``): cues weigh as the box's activity does, as
    with a single feature (the quick returns home most). When every segment
    takes the same candidate, that candidate is fitted as it is. Without
    segments the candidate with the highest :func:`estimate_lag` peak over the
    whole recording is taken (the same name for every segment).
    """
    box = np.asarray(box, dtype=float)
    if not candidates:
        raise DataError("estimate_lag_per_cue: no candidate hand activities")
    if not segments:
        fits = {}
        for name, h in candidates.items():
            try:
                fits[name] = estimate_lag(h, box, dt, min_lag_s, max_lag_s, min_overlap)
            except DataError:
                continue
        if not fits:
            raise DataError("cannot estimate the handler's lag: no hand activity overlaps the box activity")
        name = max(fits, key=lambda k: fits[k].peak)
        return fits[name], [name]
    if not dt > 0 or not min_lag_s < max_lag_s:
        raise DataError("estimate_lag_per_cue: need dt > 0 and min_lag_s < max_lag_s")
    names = list(candidates)
    hands = [np.asarray(candidates[k], dtype=float) for k in names]
    if any(h.shape != box.shape or h.ndim != 1 for h in hands):
        raise DataError("hand and box activities must be (n,) arrays of one length")
    n = box.size
    lags = np.arange(int(np.floor(min_lag_s / dt)), int(np.ceil(max_lag_s / dt)) + 1)
    segs = [(max(0, int(lo)), min(n, int(hi))) for lo, hi in segments]
    combos, curves, weights = _combination_curves(hands, box, segs, lags)
    best = curves.max(axis=1)  # (segments, lags): the best combination's correlation
    seen = np.isfinite(best)
    if not seen.any():
        raise DataError("cannot estimate the handler's lag: hand and box activities do not overlap or do not "
                        "vary (too few tracked frames)")
    with np.errstate(invalid="ignore", divide="ignore"):
        score = np.where(seen, best, 0.0).sum(axis=0) / seen.sum(axis=0)
    score[seen.sum(axis=0) == 0] = -np.inf
    k = int(np.argmax(score))
    chosen, hand_c, box_c = _joined(names, hands, box, segs, combos, curves[:, :, k], weights[..., k])
    used = {c for c in chosen if c is not None}
    if len(used) == 1 and "+" not in next(iter(used)):  # one feature for every cue: the plain fit, unscaled
        hand_c, box_c = np.asarray(candidates[used.pop()], dtype=float), box
    return _fit_without_outliers(hand_c, box_c, dt, lags, segs, min_lag_s, max_lag_s, min_overlap), chosen


def _joined(names: list[str], hands: list[np.ndarray], box: np.ndarray, segs, combos, at_k: np.ndarray,
            weights: np.ndarray) -> tuple[list[str | None], np.ndarray, np.ndarray]:
    """Per segment the best combination at the common delay (``at_k`` (segments, combos) correlations,
    ``weights`` (segments, combos, 2) of the pairs) and the joined activities (n,) each: the chosen
    combination standardised per segment and scaled to the box activity's spread there, and the box
    activity less its mean per segment (NaN outside the segments)."""
    n = box.size
    chosen: list[str | None] = []
    hand_c, box_c = np.full(n, np.nan), np.full(n, np.nan)
    for i, (lo, hi) in enumerate(segs):
        if not np.isfinite(at_k[i]).any():
            chosen.append(None)
            continue
        c = int(np.argmax(at_k[i]))
        chosen.append("+".join(names[j] for j in combos[c]))
        w = weights[i, c] if len(combos[c]) == 2 else np.ones(1)
        mix = cast(np.ndarray, sum(wj * _standardised(hands[j][lo:hi]) for wj, j in zip(w, combos[c])))
        ok = np.isfinite(box[lo:hi])
        scale = float(box[lo:hi][ok].std()) if ok.sum() >= 3 else np.nan
        hand_c[lo:hi] = _standardised(mix) * scale
        box_c[lo:hi] = box[lo:hi] - (box[lo:hi][ok].mean() if ok.any() else np.nan)
    return chosen, hand_c, box_c


#: a pair of candidates more correlated than this over a segment is one feature twice: not combined
MAX_PAIR_CORR = 0.95
#: a pair counts only where the smaller weight is at least this share of the larger: both features carry
#: part of the box's activity (a cue's translation and its rotation), rather than one feature and a
#: little of another fitted to its noise
PAIR_MIN_SHARE = 0.25


def _combination_curves(hands: list[np.ndarray], box: np.ndarray, segs, lags: np.ndarray):
    """Per segment the correlation with ``box`` (n,) at each delay in ``lags`` of each candidate in
    ``hands`` ((n,) each) and of each pair's positive combination. Returns ``combos`` (index tuples),
    ``curves`` (segments, combos, lags) (-inf where none) and ``weights`` (segments, combos, 2, lags),
    the pairs' weights on their standardised candidates (NaN for single candidates)."""
    m = len(hands)
    combos = [(j,) for j in range(m)] + [(i, j) for i in range(m) for j in range(i + 1, m)]
    reach = int(max(lags.max(), 0))
    curves = np.full((len(segs), len(combos), lags.size), -np.inf)
    weights = np.full((len(segs), len(combos), 2, lags.size), np.nan)
    for s, (lo, hi) in enumerate(segs):
        if hi - lo < 3:
            continue
        a = [_standardised(h[lo:hi]) for h in hands]
        r = [_segment_curve(x, box, lo, hi, lags, reach, max(10, (hi - lo) // 3)) for x in a]
        for c, combo in enumerate(combos):
            if len(combo) == 1:
                v = r[combo[0]]
            else:
                v, weights[s, c] = _pair_curve(a[combo[0]], a[combo[1]], r[combo[0]], r[combo[1]])
            curves[s, c] = np.where(np.isfinite(v), v, -np.inf)
    return combos, curves, weights


def _pair_curve(a1: np.ndarray, a2: np.ndarray, r1: np.ndarray, r2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Multiple correlation (lags,) of the least-squares fit ``w1 a1 + w2 a2`` to the box activity, from
    the standardised candidates ``a1``, ``a2`` (m,) of one segment and their correlations ``r1``, ``r2``
    (lags,) with it: ``R^2 = (r1^2 + r2^2 - 2 r1 r2 r12) / (1 - r12^2)``, ``w1 ~ r1 - r2 r12``,
    ``w2 ~ r2 - r1 r12``; NaN where a weight is not positive (a hand activity that counts against the
    box's is no model of it) or below ``PAIR_MIN_SHARE`` of the other, or where ``|r12| >
    MAX_PAIR_CORR``. Also the weights (2, lags)."""
    ok = np.isfinite(a1) & np.isfinite(a2)
    nan = np.full((2, r1.size), np.nan)
    if ok.sum() < 3:
        return nan[0], nan
    r12 = float(np.corrcoef(a1[ok], a2[ok])[0, 1])
    if not abs(r12) <= MAX_PAIR_CORR:
        return nan[0], nan
    w = np.stack([r1 - r2 * r12, r2 - r1 * r12])
    with np.errstate(invalid="ignore"):
        r2_multi = (r1 * r1 + r2 * r2 - 2.0 * r1 * r2 * r12) / (1.0 - r12 * r12)
        good = (np.all(w > 0, axis=0) & np.isfinite(r2_multi)
                & (w.min(axis=0) >= PAIR_MIN_SHARE * w.max(axis=0)))
    return np.where(good, np.sqrt(np.clip(r2_multi, 0.0, 1.0)), np.nan), np.where(good, w, np.nan)


def _fit_without_outliers(hand: np.ndarray, box: np.ndarray, dt: float, lags: np.ndarray, segs,
                          min_lag_s: float, max_lag_s: float, min_overlap: int) -> LagEstimate:
    """:func:`estimate_lag` of ``box`` (n,) behind ``hand`` (n,) without the outlier segments (own
    delay off the median by more than ``OUTLIER_MIN_S`` and ``OUTLIER_SDS`` robust standard
    deviations); ``stderr_s`` and ``n_segments`` from all of ``segs``, so that a user whose cues
    disagree is still seen as such. Every segment counts when more than ``MAX_OUTLIER_FRAC`` of
    them would be left out (then the cues disagree, and ``peak`` should show it)."""
    d = _segment_delays(hand, box, lags, segs)
    ok = np.isfinite(d)
    keep = np.ones(len(segs), bool)
    if ok.sum() >= MIN_SEGMENTS:
        med = float(np.median(d[ok]))
        sd = 1.4826 * float(np.median(np.abs(d[ok] - med)))
        keep = ~ok | (np.abs(d - med) <= max(OUTLIER_MIN_S / dt, OUTLIER_SDS * sd))
    if (~keep).sum() > MAX_OUTLIER_FRAC * ok.sum():
        keep[:] = True
    h, b = hand.copy(), box.copy()
    for (lo, hi), k in zip(segs, keep):
        if not k:
            h[lo:hi] = np.nan
            b[lo:hi] = np.nan
    fit = estimate_lag(h, b, dt, min_lag_s, max_lag_s, min_overlap)
    se, n_seg = _spread(d)
    return replace(fit, stderr_s=float(se * dt), n_segments=n_seg, n_outliers=int((~keep).sum()))


def _standardised(s: np.ndarray) -> np.ndarray:
    """``s`` minus its mean over the finite samples, divided by their standard deviation (all NaN when
    fewer than 3 are finite or they do not vary)."""
    ok = np.isfinite(s)
    if ok.sum() < 3:
        return np.full(s.shape, np.nan)
    sd = float(s[ok].std())
    return (s - s[ok].mean()) / sd if sd > 1e-12 else np.full(s.shape, np.nan)


def _segment_curve(a: np.ndarray, b: np.ndarray, lo: int, hi: int, lags: np.ndarray, reach: int,
                   min_overlap: int) -> np.ndarray:
    """(lags,) Pearson correlation of ``a`` (the segment's ``hi - lo`` samples) with ``b[t + k]``
    for each delay ``k`` in ``lags``, ``b`` restricted to ``[lo, hi + reach)`` (NaN where fewer than
    ``min_overlap`` samples are finite in both)."""
    n = b.size
    idx = lo + np.arange(hi - lo)[None, :] + lags[:, None]
    valid = (idx >= lo) & (idx < min(n, hi + reach))
    B = np.where(valid, b[np.clip(idx, 0, n - 1)], np.nan)
    ok = np.isfinite(B) & np.isfinite(a)[None, :]
    cnt = ok.sum(axis=1)
    A = np.where(ok, a[None, :], 0.0)
    B = np.where(ok, B, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        da = np.where(ok, A - (A.sum(axis=1) / cnt)[:, None], 0.0)
        db = np.where(ok, B - (B.sum(axis=1) / cnt)[:, None], 0.0)
        den = np.sqrt((da * da).sum(axis=1) * (db * db).sum(axis=1))
        return np.where((cnt >= min_overlap) & (den > 1e-300), (da * db).sum(axis=1) / den, np.nan)


def _best_delay(a: np.ndarray, b: np.ndarray, lags: np.ndarray, min_overlap: int) -> tuple[float, float] | None:
    """(delay [samples, sub-sample], correlation there) maximising corr(a[t], b[t + k]), or None."""
    corr = np.array([_corr_at(a, b, int(k), min_overlap) for k in lags])
    if not np.any(np.isfinite(corr)):
        return None
    i = int(np.nanargmax(corr))
    return float(lags[i] + _vertex(corr, i)), float(corr[i])


#: the sub-sample peak is the vertex of a least-squares parabola through this many samples each side
PEAK_HALF_WIDTH = 3


def _vertex(corr: np.ndarray, i: int) -> float:
    """Sub-sample offset in [-1, 1] of the peak of ``corr`` near its maximum ``i``: the vertex of the
    least-squares parabola through ``i +- PEAK_HALF_WIDTH`` (fewer samples near the ends or NaN; 0 when
    no parabola opens downwards). A wider fit than three points is not pulled towards whole samples
    by the sample-to-sample jitter of masked correlations."""
    for h in (PEAK_HALF_WIDTH, 1):
        if i - h < 0 or i + h >= corr.size or not np.all(np.isfinite(corr[i - h:i + h + 1])):
            continue
        x = np.arange(-h, h + 1, dtype=float)
        c2, c1, _ = np.polyfit(x, corr[i - h:i + h + 1], 2)
        if c2 < 0:
            return float(np.clip(-c1 / (2 * c2), -1.0, 1.0))
    return 0.0


def _segment_spread(a: np.ndarray, b: np.ndarray, lags: np.ndarray, segments) -> tuple[float, int]:
    """Standard error [samples] of the median of the per-segment delays (:func:`_segment_delays`),
    and their count (:func:`_spread`)."""
    if not segments:
        return float("nan"), 0
    return _spread(_segment_delays(a, b, lags, segments))


def _segment_delays(a: np.ndarray, b: np.ndarray, lags: np.ndarray, segments) -> np.ndarray:
    """(segments,) best delay [samples, sub-sample] of ``b`` (n,) behind ``a`` (n,) per ``(lo, hi)``
    segment, NaN where none. Each segment's delay uses only its own samples of ``a``; ``b`` may run
    past the segment by the largest lag."""
    n, reach = a.size, int(max(lags.max(), 0))
    found = np.full(len(segments), np.nan)
    for i, (lo, hi) in enumerate(segments):
        lo, hi = max(0, int(lo)), min(n, int(hi))
        sa = np.full(n, np.nan)
        sa[lo:hi] = a[lo:hi]
        sb = np.full(n, np.nan)
        sb[lo:min(n, hi + reach)] = b[lo:min(n, hi + reach)]
        fit = _best_delay(sa, sb, lags, max(10, (hi - lo) // 3))
        if fit is not None:
            found[i] = fit[0]
    return found


def _spread(delays: np.ndarray) -> tuple[float, int]:
    """Standard error of the median of the finite ``delays`` (m,), ``1.2533 * 1.4826 * MAD / sqrt(m)``
    (normal errors; NaN for fewer than :data:`MIN_SEGMENTS`), and m."""
    d = delays[np.isfinite(delays)]
    if d.size < MIN_SEGMENTS:
        return float("nan"), int(d.size)
    mad = float(np.median(np.abs(d - np.median(d))))
    return 1.2533 * 1.4826 * mad / np.sqrt(d.size), int(d.size)


def _corr_at(hand: np.ndarray, box: np.ndarray, k: int, min_overlap: int) -> float:
    """Pearson correlation of hand[t] and box[t + k] over the samples where both are finite."""
    n = hand.size
    if abs(k) >= n:
        return np.nan
    if k >= 0:
        a, b = hand[:n - k], box[k:]
    else:
        a, b = hand[-k:], box[:n + k]
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < min_overlap:
        return np.nan
    a, b = a[ok] - a[ok].mean(), b[ok] - b[ok].mean()
    den = np.sqrt(np.sum(a * a) * np.sum(b * b))
    return float(np.sum(a * b) / den) if den > 1e-300 else np.nan
