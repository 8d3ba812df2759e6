"""annotate.lag.estimate_lag_per_cue: a hand feature chosen per cue (pointing-like users), on small
synthetic activities with a known delay and on a generated pointing user."""

from __future__ import annotations

import json

import numpy as np
import pytest

from annotate.lag import articulation_offset, estimate_lag_per_cue, shape_offset
from cchp.core.errors import DataError

DT = 1 / 30
SEG_S = 8.0


def _shape(t: np.ndarray) -> np.ndarray:
    """One cue's activity at times ``t`` (s from the cue start): a slow bell over [0, 5] s (the cue)
    and a quick, three times higher bell over [5.2, 6.7] s (the return home)."""
    def bell(s):
        return np.where((s > 0) & (s < 1), 30 * s**2 * (1 - s) ** 2 / 1.875, 0.0)
    return bell(t / 5.0) + 3.0 * bell((t - 5.2) / 1.5)


def _pointing_like(delay_s: float, early_s: float, seed: int = 0, n_seg: int = 12):
    """Box activity ``delay_s`` behind the hand, and two hand features over ``n_seg`` cues: in two
    cues of three ("translations") ``pose`` follows the box and ``speed`` runs ``early_s`` ahead of
    what the box does (a sweeping hand); in the others ("rotations") ``speed`` follows the box and
    ``pose`` drifts, unrelated to it (a displacement, not a speed)."""
    rng = np.random.default_rng(seed)
    m = int(SEG_S / DT)
    t = np.arange(m) * DT
    box, speed, pose, segs, kinds = [], [], [], [], []
    for i in range(n_seg):
        trans = i % 3 != 2
        box.append(_shape(t - delay_s) * rng.uniform(0.8, 1.2))
        good = _shape(t) * rng.uniform(0.8, 1.2)
        if trans:
            pose.append(good)
            speed.append(_shape(t + early_s) * rng.uniform(0.8, 1.2))
        else:
            speed.append(good)
            pose.append(np.cumsum(rng.normal(0, 0.3, m)) * DT + 2.0 * np.clip(t / 5.0, 0, 1))
        segs.append((i * m, (i + 1) * m))
        kinds.append("pose" if trans else "speed")
    noise = lambda: rng.normal(0, 0.02, n_seg * m)  # noqa: E731
    return (np.concatenate(box) + noise(), {"speed": np.concatenate(speed) + noise(),
                                            "pose": np.concatenate(pose) + noise()}, segs, kinds)


def test_per_cue_choice_finds_the_delay_that_one_feature_per_recording_misses():
    box, cands, segs, kinds = _pointing_like(0.25, 0.4)
    whole, names = estimate_lag_per_cue(cands, box, DT, None)  # one feature for the whole recording
    assert len(names) == 1 and abs(whole.lag_s - 0.25) / DT > 3
    fit, chosen = estimate_lag_per_cue(cands, box, DT, segs)
    assert chosen == kinds
    assert abs(fit.lag_s - 0.25) / DT < 0.3 and fit.peak > 0.95 and fit.n_segments == len(segs)
    assert fit.stderr_s < 0.5 * DT


def test_per_cue_choice_leaves_a_one_feature_user_alone():
    box, cands, segs, _ = _pointing_like(0.3, 0.4)
    fit, chosen = estimate_lag_per_cue({"speed": cands["pose"]}, box, DT, segs)
    assert set(chosen) == {"speed"}  # one candidate: every cue takes it, the fit is the plain one
    assert fit.peak < 0.9  # it does not fit the "rotation" cues
    with pytest.raises(DataError):
        estimate_lag_per_cue({}, box, DT, segs)
    with pytest.raises(DataError):
        estimate_lag_per_cue({"speed": np.full(box.size, np.nan)}, box, DT, segs)


def test_shape_and_articulation_offsets_ignore_what_they_should():
    class W:  # a ClipWindow-like cue 1 s .. 3 s
        start_ns, end_ns = int(1e9), int(3e9)
    t = np.arange(150) * DT
    t_ns = (t * 1e9).astype(np.int64)
    rng = np.random.default_rng(1)
    rest = rng.normal(0, 0.05, (21, 3))
    x = np.broadcast_to(rest, (150, 21, 3)).copy()
    moved = t > 1.5
    x[moved] += np.array([0.1, 0.0, 0.0])  # the whole hand translates: only the wrist went somewhere
    so = shape_offset(x, t_ns, [W], DT, smooth_s=DT, tail_s=0.5)
    ar = articulation_offset(x, t_ns, [W], DT, smooth_s=DT, tail_s=0.5)
    inside = np.isfinite(so)
    assert inside.sum() > 60 and np.allclose(so[inside], 0, atol=1e-12) and np.allclose(ar[inside], 0, atol=1e-12)
    c, s = np.cos(0.5), np.sin(0.5)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    x[moved] = x[moved][:, :1] + (x[moved] - x[moved][:, :1]) @ R.T  # the hand turns about the wrist
    so = shape_offset(x, t_ns, [W], DT, smooth_s=DT, tail_s=0.5)
    ar = articulation_offset(x, t_ns, [W], DT, smooth_s=DT, tail_s=0.5)
    late = moved & inside
    assert np.all(so[late] > 0.01) and np.allclose(ar[late], 0, atol=1e-12)  # a turn is no articulation
    x[late, 8] += 0.03 * (x[late, 8] - x[late, 0]) / np.linalg.norm(x[late, 8] - x[late, 0], axis=1)[:, None]
    ar = articulation_offset(x, t_ns, [W], DT, smooth_s=DT, tail_s=0.5)
    assert np.allclose(ar[late], 0.03 / 20)  # the index tip 3 cm further out, over the 20 non-wrist points


def test_a_generated_pointing_user_is_within_one_frame_and_trusted(tmp_path):
    """Pointing users code translation as a held, rate-limited pose and rotation as a turn of the
    hand; one feature for the whole recording put the lag 9-13 frames late, the per-cue choice without
    the wrist's speed 1-4 frames off and not trusted (bench/bench_lag.py). With the wrist's speed
    (annotate.lag.wrist_speed) the acceptance holds: within one frame, and marked reliable."""
    from annotate.derive import derive_recording
    from collect import open_recording
    from collect.synth.generate import generate
    from collect.synth.users import sample_users

    assert sample_users(1, 26, 0)[0].family == "pointing"
    rec = generate(tmp_path, n_users=1, clips_per_user=12, seed=26, n_inconsistent=0, viewer_topics=False,
                   processes=1, progress=False).recordings[0]
    delay = json.loads(open_recording(rec).metadata["synthetic"]["handler"])["delay_s"]
    lag = derive_recording(rec).report["lag"]
    assert abs(lag["lag_s"] - delay) / DT < 1 and lag["reliable"]
    with_wrist = sum(n for name, n in lag["features"].items() if "wrist_speed" in name.split("+"))
    assert lag["n_segments"] == 12 and with_wrist >= 4, lag["features"]
