"""Per-user consistency vetting: same-label vs different-label DTW distances and a one-sided Welch t-test.

For one user, every usable clip is turned into vetting features
(:func:`quality.dtw.clip_features`), all pairwise DTW distances are computed,
and the distances of same-label pairs are tested against those of
different-label pairs with Welch's t-test, alternative "less" (same-label
pairs are closer). The user is accepted when ``p < alpha`` (the paper:
1e-4).

Bad input never stops the vetting of other users: an empty clip, a clip with
too many missing keypoints or a clip that cannot be read is excluded with a
message; a user left with a single label, or without two same-label and two
different-label pairs, gets status ``"error"`` with a message saying what to
record.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from cchp.core.errors import DataError
from quality.config import FeatureConfig, VetConfig as VetConfig  # noqa: F401 (VetConfig re-exported)
from quality.dtw import clip_features, distance_matrix, used_keypoints
from quality.stats import ttest_ind_result

STATUSES = ("accepted", "rejected", "error")





@dataclass(frozen=True)
class ClipInput:
    """One clip to vet: ``x`` (n, 21, 3) keypoints [m, world frame, NaN = missing]."""

    id: str
    label: str
    x: np.ndarray


@dataclass
class ClipDiagnostic:
    """Distances of one clip [feature units, m for positions] to the user's other clips.

    same_nearest / same_mean: distance to its nearest / mean distance to all
    same-label clips; diff_median: median distance to different-label clips;
    ratio: same_nearest over the user's median different-label distance.
    """

    id: str
    label: str
    same_nearest: float
    same_mean: float
    diff_median: float
    ratio: float
    nearest_id: str
    nearest_label: str
    redo: bool


@dataclass
class MotionDiagnostic:
    """One label: mean distance of its same-label pairs (``same_mean``), mean distance of its clips to
    other labels (``diff_mean``), and ``ratio``: same_mean over the user's median different-label distance
    (the scale of :attr:`ClipDiagnostic.ratio`)."""

    label: str
    n_clips: int
    same_mean: float
    diff_mean: float
    ratio: float
    redo: list[str]


@dataclass
class UserVerdict:
    """The vetting result of one user (``distances`` and ``ids`` are kept for the report, not the JSON)."""

    user: str
    status: str
    p_value: float = float("nan")
    log10_p: float = float("nan")
    statistic: float = float("nan")
    n_same: int = 0
    n_diff: int = 0
    same_mean: float = float("nan")
    diff_mean: float = float("nan")
    messages: list[str] = field(default_factory=list)
    excluded: dict[str, str] = field(default_factory=dict)
    motions: list[MotionDiagnostic] = field(default_factory=list)
    clips: list[ClipDiagnostic] = field(default_factory=list)
    ids: list[str] = field(default_factory=list)
    labels: list[str] = field(default_factory=list)
    distances: np.ndarray | None = None

    @property
    def redo(self) -> list[str]:
        return [c.id for c in self.clips if c.redo]

    def to_dict(self) -> dict:
        return {"status": self.status, "p_value": self.p_value, "log10_p": self.log10_p, "statistic": self.statistic,
                "n_same_pairs": self.n_same, "n_diff_pairs": self.n_diff, "same_mean": self.same_mean,
                "diff_mean": self.diff_mean, "messages": list(self.messages), "excluded_clips": dict(self.excluded),
                "redo_clips": self.redo,
                "motions": {m.label: {"n_clips": m.n_clips, "same_mean": m.same_mean, "diff_mean": m.diff_mean,
                                      "ratio": m.ratio, "redo": m.redo} for m in self.motions},
                "clips": {c.id: {"label": c.label, "same_nearest": c.same_nearest, "same_mean": c.same_mean,
                                 "diff_median": c.diff_median,
                                 "ratio": c.ratio, "nearest": c.nearest_id, "nearest_label": c.nearest_label,
                                 "redo": c.redo} for c in self.clips}}


def _usable(clip: ClipInput, rate_hz: float, cfg: VetConfig) -> np.ndarray:
    x = np.asarray(clip.x, dtype=np.float64)
    if x.ndim != 3 or x.shape[1:] != (21, 3):
        raise DataError(f"keypoints have shape {x.shape}, expected (n, 21, 3)")
    if x.shape[0] == 0:
        raise DataError("empty clip (no frames); record it again")
    missing = float(np.mean(~np.isfinite(x[:, list(used_keypoints(cfg.features))])))
    if missing > cfg.max_nan_fraction:
        raise DataError(f"{missing:.0%} of the compared keypoints' values are missing (NaN), more than "
                        f"{cfg.max_nan_fraction:.0%}; record it again")
    return clip_features(x, rate_hz, cfg.features, cfg.nan_policy, name=clip.id)


def _prepare(clips: list[ClipInput], rate_hz: float, cfg: VetConfig, verdict: UserVerdict) -> list[np.ndarray]:
    feats, gaps = [], {}
    for c in clips:
        try:
            f = _usable(c, rate_hz, cfg)
        except DataError as e:
            verdict.excluded[c.id] = str(e)
            verdict.messages.append(f"clip {c.id} ({c.label}) excluded: {e}")
            continue
        used = np.asarray(c.x)[:, list(used_keypoints(cfg.features))]
        nan_frames = int(np.sum(~np.isfinite(used).all(axis=(1, 2))))
        if nan_frames:
            gaps[c.id] = nan_frames
        verdict.ids.append(c.id)
        verdict.labels.append(c.label)
        feats.append(f)
    if gaps:
        how = "interpolated" if cfg.nan_policy == "interpolate" else "dropped"
        worst = max(gaps, key=lambda k: gaps[k])
        verdict.messages.append(f"{len(gaps)} clip(s) have frames with compared keypoints missing "
                                f"({sum(gaps.values())} frames {how}; most in {worst}: {gaps[worst]} frame(s))")
    return feats


def _pair_masks(labels: list[str]) -> tuple[np.ndarray, np.ndarray]:
    lab = np.asarray(labels)
    same = lab[:, None] == lab[None, :]
    upper = np.triu(np.ones_like(same), 1)
    return same & upper, ~same & upper


def _check_design(verdict: UserVerdict, recorded: Counter) -> str | None:
    counts = Counter(verdict.labels)
    lost = sorted(lab for lab, k in recorded.items() if k >= 2 and counts.get(lab, 0) < 2)
    if lost:
        verdict.messages.append(f"motion(s) {', '.join(lost)} have fewer than two usable clips after exclusions; "
                                f"their consistency is not checked: record them again")
    once = sorted(lab for lab, k in recorded.items() if k == 1 and lab in counts)
    if once:
        verdict.messages.append(f"{len(once)} motion(s) recorded once enter different-label pairs only "
                                f"(e.g. {', '.join(once[:3])})")
    if len(counts) < 2:
        only = next(iter(counts), "none")
        return (f"only one motion label ({only}) among {len(verdict.labels)} usable clips; vetting compares "
                f"same-label with different-label distances, so record at least two motions")
    n_same = sum(k * (k - 1) // 2 for k in counts.values())
    if n_same < 2:
        return (f"fewer than two same-label pairs ({n_same}); record at least two clips of each motion "
                f"(two motions twice at the least)")
    return None


def _diagnose(verdict: UserVerdict, cfg: VetConfig) -> None:
    d, lab = verdict.distances, np.asarray(verdict.labels)
    assert d is not None  # set by the comparison before the diagnostics
    same = (lab[:, None] == lab[None, :]) & ~np.eye(len(lab), dtype=bool)
    diff = lab[:, None] != lab[None, :]
    scale = float(np.median(d[diff]))
    for i, cid in enumerate(verdict.ids):
        near = float(d[i, same[i]].min()) if same[i].any() else float("nan")
        mean = float(d[i, same[i]].mean()) if same[i].any() else float("nan")
        others = np.where(np.arange(len(lab)) == i, np.inf, d[i])
        j = int(np.argmin(others))
        ratio = near / scale if scale > 0 else float("inf")
        verdict.clips.append(ClipDiagnostic(cid, str(lab[i]), near, mean, float(np.median(d[i, diff[i]])), ratio,
                                            verdict.ids[j], str(lab[j]),
                                            bool(np.isfinite(near) and ratio >= cfg.redo_ratio)))
    for label in sorted(set(verdict.labels), key=verdict.labels.index):
        rows = lab == label
        pair = np.triu(rows[:, None] & rows[None, :], 1)
        s = float(d[pair].mean()) if pair.any() else float("nan")
        o = float(d[np.ix_(rows, ~rows)].mean())
        redo = [c.id for c in verdict.clips if c.label == label and c.redo]
        verdict.motions.append(MotionDiagnostic(label, int(rows.sum()), s, o,
                                                s / scale if scale > 0 else float("inf"), redo))


def vet_user(user: str, clips: list[ClipInput], rate_hz: float, cfg: VetConfig = VetConfig()) -> UserVerdict:
    """Vet one user's clips; never raises for bad clips (they become messages and exclusions)."""
    verdict = UserVerdict(user, "error")
    feats = _prepare(clips, rate_hz, cfg, verdict)
    problem = _check_design(verdict, Counter(c.label for c in clips))
    if problem:
        verdict.messages.append(problem)
        return verdict
    verdict.distances = distance_matrix(feats, window=cfg.window, nan_policy=cfg.nan_policy)
    same_m, diff_m = _pair_masks(verdict.labels)
    same, diff = verdict.distances[same_m], verdict.distances[diff_m]
    verdict.n_same, verdict.n_diff = int(same.size), int(diff.size)
    verdict.same_mean, verdict.diff_mean = float(same.mean()), float(diff.mean())
    test = ttest_ind_result(same, diff, equal_var=False, alternative="less")
    verdict.statistic, verdict.p_value, verdict.log10_p = test.statistic, test.pvalue, test.log10_pvalue
    if not np.isfinite(verdict.p_value):
        verdict.messages.append("the t-test is undefined (all distances equal); check that the clips differ")
        return verdict
    verdict.status = "accepted" if verdict.p_value < cfg.alpha else "rejected"
    _diagnose(verdict, cfg)
    if verdict.status == "rejected":
        verdict.messages.append(f"same-label pairs are not closer than different-label pairs at p < {cfg.alpha:g} "
                                f"(p = {verdict.p_value:.3g}); redo the clips listed per motion")
    return verdict
