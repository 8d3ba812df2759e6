"""Style families really differ (motion cloning) and consistency shows in DTW distances."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from scipy import stats

from collect.protocol import default_protocol
from collect.synth.handler import HandlerSpec, box_motion
from collect.synth.hand_model import hand_axes
from collect.synth.motions import session_timeline
from collect.synth.users import SimulatedUser, UserSpec, sample_users


@functools.lru_cache(maxsize=None)
def _session(spec: UserSpec, seed: int = 0):
    tl = session_timeline(default_protocol(seed=0))
    cut = [int(round(w.countdown_s * tl.rate_hz)) for w in tl.cues] + [len(tl.t)]
    hand = SimulatedUser(spec, seed=seed).perform(tl.t, tl.intent, list(zip(cut[:-1], cut[1:])))
    box = box_motion(tl, HandlerSpec(), spec.lag_s, np.random.default_rng(seed))
    return tl, hand, box


def _hand_twist(kp: np.ndarray, dt: float) -> np.ndarray:
    """(n, 21, 3) keypoints -> (n, 6) twist of the hand: palm-centre velocity and angular velocity (world)."""
    centre = kp[:, [0, 5, 9, 13, 17]].mean(axis=1)
    v = np.gradient(centre, dt, axis=0)
    R = hand_axes(kp)
    dR = np.gradient(R, dt, axis=0)
    W = dR @ R.transpose(0, 2, 1)  # skew(w)
    w = 0.5 * np.stack([W[:, 2, 1] - W[:, 1, 2], W[:, 0, 2] - W[:, 2, 0], W[:, 1, 0] - W[:, 0, 1]], axis=1)
    tw = np.concatenate([v, w], axis=1)
    kernel = np.ones(7) / 7  # a motion-cloning baseline smooths away the 8-12 Hz tremor
    return np.stack([np.convolve(tw[:, k], kernel, mode="same") for k in range(6)], axis=1)


def _cloning_r2(spec: UserSpec) -> np.ndarray:
    """Per-axis R^2 of the best non-negative per-axis gain mapping hand twist -> box twist, over all clips."""
    tl, hand, box = _session(spec)
    h = _hand_twist(hand.keypoints, 1 / tl.rate_hz)
    idx = np.concatenate([np.arange(w.a, w.b) for w in tl.cues])
    h, y = h[idx], box.twist[idx]
    gain = np.maximum((h * y).sum(0) / (h * h).sum(0), 0.0)
    resid = y - gain * h
    return 1.0 - (resid**2).sum(0) / (y**2).sum(0)


def _user(family: str) -> UserSpec:
    return next(u for u in sample_users(15, seed=0) if u.family == family and u.consistent)


def test_motion_cloning_explains_mimic_users_well():
    r2 = _cloning_r2(_user("mimic"))
    assert r2.min() > 0.65 and r2.mean() > 0.8, r2


@pytest.mark.parametrize("family", ["mirror", "wrist_only", "pointing"])
def test_motion_cloning_explains_other_styles_badly(family):
    r2 = _cloning_r2(_user(family))
    assert r2.mean() < 0.5, (family, r2)


def _dtw_pvalue(spec: UserSpec) -> float:
    """One-sided Welch p-value that same-label DTW distances are smaller than different-label ones."""
    from dtaidistance import dtw_ndim

    tl, hand, _ = _session(spec)
    seqs, labels = [], []
    for w in tl.cues:
        kp = hand.keypoints[w.a:w.b:3][:, [0, 4, 8, 12, 16, 20]]  # wrist and fingertips at 10 Hz
        seqs.append(np.ascontiguousarray((kp - kp[:1]).reshape(len(kp), -1), dtype=np.double))
        labels.append(w.cue.label)
    D = dtw_ndim.distance_matrix_fast(seqs)
    i, j = np.triu_indices(len(seqs), k=1)
    same = np.array([labels[a] == labels[b] for a, b in zip(i, j)])
    d = D[i, j]
    return float(stats.ttest_ind(d[same], d[~same], equal_var=False, alternative="less").pvalue)


def test_consistent_users_same_motion_gestures_are_closer():
    users = [u for u in sample_users(15, seed=0) if u.consistent]
    picked = [next(u for u in users if u.family == f) for f in ("mimic", "pointing")]
    for u in picked:
        assert _dtw_pvalue(u) < 1e-4, u.id


@pytest.mark.slow
def test_every_consistent_default_user_passes_the_filter():
    for u in sample_users(15, seed=0):
        if u.consistent:
            assert _dtw_pvalue(u) < 1e-4, u.id


def test_inconsistent_users_are_not_closer_on_same_motions():
    users = [u for u in sample_users(15, seed=0) if not u.consistent]
    assert len(users) == 3
    for u in users:
        assert _dtw_pvalue(u) > 1e-4, u.id
