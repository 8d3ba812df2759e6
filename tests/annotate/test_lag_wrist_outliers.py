"""annotate.lag: the wrist's speed as a hand activity, and cues with their own delay left out of the
per-cue estimate (estimate_lag_per_cue) but not out of its standard error."""

from __future__ import annotations

import numpy as np

from annotate.lag import OUTLIER_MIN_S, estimate_lag_per_cue, hand_speed, wrist_speed

DT = 1 / 30
SEG_S = 8.0


def test_wrist_speed_sees_the_translation_and_not_a_turn_about_the_wrist():
    t = np.arange(240) * DT
    rng = np.random.default_rng(0)
    rest = rng.normal(0, 0.05, (21, 3))
    rest[0] = 0.0  # the wrist at the origin
    ang = 0.8 * np.sin(t)  # the hand turns about the wrist (z axis), 0.8 rad/s at most
    c, s = np.cos(ang), np.sin(ang)
    R = np.zeros((t.size, 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    turned = np.einsum("nij,kj->nki", R, rest)
    w = wrist_speed(turned, DT)
    assert np.all(np.isfinite(w)) and np.max(w) < 1e-12
    assert np.nanmean(hand_speed(turned, DT)) > 0.01  # the other keypoints move
    moved = turned + (0.02 * t)[:, None, None] * np.array([0.6, 0.0, 0.8])  # plus 2 cm/s translation
    inner = slice(30, -30)  # away from the ends of the smoothing window
    np.testing.assert_allclose(wrist_speed(moved, DT)[inner], 0.02, rtol=1e-9)
    missing = moved.copy()
    missing[100:140, 0] = np.nan  # the wrist lost for 1.3 s: longer than half the 0.8 s window
    assert np.isnan(wrist_speed(missing, DT)[120])


def _bell(s):
    return np.where((s > 0) & (s < 1), 30 * s**2 * (1 - s) ** 2 / 1.875, 0.0)


def _cues(delay_s: float, odd: dict[int, float], n_seg: int = 16, seed: int = 0):
    """Box activity ``delay_s`` behind a hand activity over ``n_seg`` cues (a slow bell and a quick
    return each), except the cues in ``odd`` (index -> extra delay [s]): they run that much later."""
    rng = np.random.default_rng(seed)
    m = int(SEG_S / DT)
    t = np.arange(m) * DT
    hand, box, segs = [], [], []
    for i in range(n_seg):
        shape = lambda u: _bell(u / 5.0) + 3.0 * _bell((u - 5.2) / 1.5)  # noqa: E731
        g = rng.uniform(0.8, 1.2)
        hand.append(shape(t) * g)
        box.append(shape(t - delay_s - odd.get(i, 0.0)) * g)
        segs.append((i * m, (i + 1) * m))
    noise = lambda: rng.normal(0, 0.02, n_seg * m)  # noqa: E731
    return np.concatenate(hand) + noise(), np.concatenate(box) + noise(), segs


def test_a_cue_performed_another_way_does_not_pull_the_delay():
    odd = {3: 0.5, 11: 0.6}  # two of 16 cues, 15 and 18 frames later
    hand, box, segs = _cues(0.25, odd)
    fit, _ = estimate_lag_per_cue({"speed": hand}, box, DT, segs)
    assert fit.n_outliers == 2 and fit.n_segments == 16
    assert abs(fit.lag_s - 0.25) / DT < 0.2
    # the same as a recording without those two cues (their samples unseen) ...
    h, b = hand.copy(), box.copy()
    for i in odd:
        h[segs[i][0]:segs[i][1]] = np.nan
        b[segs[i][0]:segs[i][1]] = np.nan
    clean, _ = estimate_lag_per_cue({"speed": h}, b, DT, segs)
    assert clean.n_outliers == 0 and clean.n_segments == 14
    assert fit.lag_s == clean.lag_s and fit.peak == clean.peak
    # ... except for the spread, which still counts them
    assert fit.stderr_s >= clean.stderr_s


def test_small_spread_is_no_outlier_and_many_outliers_are_not_dropped():
    near = {i: OUTLIER_MIN_S * 0.6 for i in (2, 9)}  # two cues 2 frames late: within OUTLIER_MIN_S
    hand, box, segs = _cues(0.3, near)
    assert estimate_lag_per_cue({"speed": hand}, box, DT, segs)[0].n_outliers == 0
    many = {i: 0.6 for i in range(0, 16, 3)}  # 6 of 16 cues disagree: more than MAX_OUTLIER_FRAC
    hand, box, segs = _cues(0.3, many)
    fit, _ = estimate_lag_per_cue({"speed": hand}, box, DT, segs)
    assert fit.n_outliers == 0  # every cue counts, and the disagreement shows in the fit
    assert fit.lag_s - 0.3 > 3 * DT and fit.peak < 0.9


def test_the_smoothing_window_is_centred_whatever_its_length():
    """A speed bell centred on a sample stays centred there after smoothing, for window lengths that
    are an even number of samples too (0.8 s at 30 Hz is 24 samples): an off-centre window would shift
    every delay by half a frame."""
    t = np.arange(301) * DT
    s = np.clip((t - 3.0) / 4.0, 0, 1)  # a minimum-jerk move over [3, 7] s: speed bell centred at 5 s
    pos = (10 * s**3 - 15 * s**4 + 6 * s**5) * 0.1
    x = np.zeros((t.size, 21, 3))
    x[:, :, 0] = pos[:, None]
    c = 150  # t = 5 s
    for smooth_s in (0.3, 0.8, 2 / 30):
        for speed in (wrist_speed(x, DT, smooth_s), hand_speed(x, DT, smooth_s)):
            assert int(np.nanargmax(speed)) == c
            np.testing.assert_allclose(speed[c - 40:c], speed[c + 40:c:-1], rtol=1e-9, atol=1e-12)


def test_a_spasmodic_jerk_of_the_wrist_is_no_motion():
    """An out-and-back jerk (3 cm over 0.18 s, as collect.synth.noise makes them) of a still wrist would
    read as a quick move after plain smoothing; the running median takes it out."""
    t = np.arange(300) * DT
    u = (t - 5.0) / 0.18
    bump = np.where((u > 0) & (u < 1), np.sin(np.pi * u) ** 2, 0.0) * 0.03
    x = np.zeros((t.size, 21, 3))
    x[:, :, 1] = bump[:, None]
    assert np.nanmax(wrist_speed(x, DT, median_s=DT)) > 0.005  # no median: a 5 mm/s blip or more
    assert np.nanmax(wrist_speed(x, DT)) < 1e-12


def test_a_cue_that_translates_and_turns_takes_a_pair_of_features():
    """The box activity adds a translation part and a rotation part; one hand feature sees each (the
    wrist's speed, the hand's turn). Where a cue has both, the pair's positive combination fits the
    box far better than either feature, and is chosen; where a cue has one, that feature alone."""
    rng = np.random.default_rng(3)
    m = int(SEG_S / DT)
    t = np.arange(m) * DT
    part = lambda u: _bell(u / 5.0) + 3.0 * _bell((u - 5.2) / 1.5)  # noqa: E731
    kinds, box, trans, turn, segs = [], [], [], [], []
    for i in range(12):
        kind = ("t", "r", "tr")[i % 3]
        g_t, g_r = rng.uniform(0.8, 1.2, 2) * np.array(["t" in kind, "r" in kind])
        jitter = rng.uniform(-0.6, 0.6)  # the rotation part starts at its own time within the cue
        lin = lambda u: g_t * part(u)  # noqa: E731
        ang = lambda u: g_r * part(u - jitter)  # noqa: E731
        box.append(lin(t - 0.2) + ang(t - 0.2))
        trans.append(lin(t) + rng.normal(0, 0.02, m))
        turn.append(ang(t) + rng.normal(0, 0.02, m))
        segs.append((i * m, (i + 1) * m))
        kinds.append({"t": "trans", "r": "turn", "tr": "trans+turn"}[kind])
    box = np.concatenate(box) + rng.normal(0, 0.02, 12 * m)
    fit, chosen = estimate_lag_per_cue({"trans": np.concatenate(trans), "turn": np.concatenate(turn)}, box, DT, segs)
    assert chosen == kinds
    assert abs(fit.lag_s - 0.2) / DT < 0.2 and fit.peak > 0.95
