"""Table I per target clip, and the paired intervals of the demo's claims.

:func:`clip_sums` scores models on Table I's own cases (:func:`cchp.evaluation.cases`: the same targets,
contexts and noise as ``cchp eval``), one row of error sums per target clip: squared translation error
(m/s)^2, rotation error norms (rad/s), steps. Summed over the targets they are Table I's cells
(:func:`cells`). A difference of two cells gets a 95 % bootstrap interval that resamples the target clips
with replacement within each user (each user keeps its number of targets), the same draw for every
model compared (:func:`resample`), so the interval shows how much the figure depends on which clips
were scored, not the spread of training runs (one model per row).

The noise criterion (issue 32, decision 1): the error the Noisy perturbation adds,
sqrt(Noisy^2 - Matching^2) on the same targets (:func:`noise_added`; negative where noise lowered it).
"""

from __future__ import annotations

import numpy as np

#: bootstrap draws of every interval
DRAWS = 2000


def clip_errors(pred: np.ndarray, y: np.ndarray) -> list[float]:
    """[squared translation error (m/s)^2, rotation error norms (rad/s), steps] summed over one clip's
    (n, 6) prediction and label (m/s, rad/s)."""
    d = np.asarray(pred, np.float64) - np.asarray(y, np.float64)
    return [float((d[:, :3] ** 2).sum()), float(np.linalg.norm(d[:, 3:], axis=1).sum()), float(d.shape[0])]


def cells(e: np.ndarray) -> np.ndarray:
    """Summed errors (..., 3) -> (..., 2) Table I cells: translational RMSE cm/s, mean rotational error deg/s."""
    e = np.asarray(e, np.float64)
    return np.stack([100.0 * np.sqrt(e[..., 0] / e[..., 2]), np.rad2deg(e[..., 1] / e[..., 2])], axis=-1)


def noise_added(matching: np.ndarray, noisy: np.ndarray) -> np.ndarray:
    """Cells (..., 2) of the same targets clean and noisy -> the error the noise adds (..., 2) per metric,
    sign(N^2 - M^2) sqrt(|N^2 - M^2|) (cm/s, deg/s)."""
    d = np.asarray(noisy, np.float64) ** 2 - np.asarray(matching, np.float64) ** 2
    return np.sign(d) * np.sqrt(np.abs(d))


def resample(users: list[str], draws: int = DRAWS, seed: int = 0) -> np.ndarray:
    """(draws, n) target indices: each draw resamples every user's targets with replacement (``users``: the
    user of each of the n targets)."""
    users_a = np.asarray(users)
    rng = np.random.default_rng(seed)
    groups = [np.flatnonzero(users_a == u) for u in sorted(set(users))]
    return np.concatenate([g[rng.integers(0, len(g), size=(draws, len(g)))] for g in groups], axis=1)


def interval(point: np.ndarray, boot: np.ndarray) -> list[dict]:
    """A figure (k,) and its bootstrap draws (draws, k) -> per component {"value", "lo", "hi"} (95 %)."""
    lo, hi = np.percentile(boot, [2.5, 97.5], axis=0)
    return [{"value": float(p), "lo": float(a), "hi": float(b)} for p, a, b in zip(point, lo, hi)]


def difference(a: np.ndarray, b: np.ndarray, idx: np.ndarray) -> list[dict]:
    """Per-target sums a, b (n, 3) of the same targets -> cell(a) - cell(b) per metric with its interval
    over the draws ``idx`` (draws, n) (:func:`resample`); negative: a is lower."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    point = cells(a.sum(0)) - cells(b.sum(0))
    return interval(point, cells(a[idx].sum(1)) - cells(b[idx].sum(1)))


def ratio(a: np.ndarray, b: np.ndarray, idx: np.ndarray) -> dict:
    """Translational cell of a over b's on the same targets (n, 3), with its interval over ``idx``."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    point = cells(a.sum(0))[:1] / cells(b.sum(0))[:1]
    return interval(point, cells(a[idx].sum(1))[:, :1] / cells(b[idx].sum(1))[:, :1])[0]


def added_difference(ma: np.ndarray, na: np.ndarray, mb: np.ndarray, nb: np.ndarray, idx: np.ndarray) -> dict:
    """Matching and Noisy sums (n, 3) of two models on the same targets -> {"a", "b": each one's added error
    per metric with its interval, "diff": a's minus b's with its interval} (cm/s, deg/s)."""
    arrs = [np.asarray(v, np.float64) for v in (ma, na, mb, nb)]
    add = lambda m, n, sel: noise_added(cells(m[sel].sum(-2)), cells(n[sel].sum(-2)))  # noqa: E731
    whole = slice(None)
    pa, pb = add(arrs[0], arrs[1], whole), add(arrs[2], arrs[3], whole)
    ba, bb = add(arrs[0], arrs[1], idx), add(arrs[2], arrs[3], idx)
    return {"a": interval(pa, ba), "b": interval(pb, bb), "diff": interval(pa - pb, ba - bb)}


def top_median(values: np.ndarray, top: float = 0.1) -> float:
    """Median of the largest ``top`` fraction (at least one) of (n,) values (the paper's top-10 % figure)."""
    v = np.sort(np.asarray(values, np.float64))[::-1]
    return float(np.median(v[: max(1, int(np.ceil(top * len(v))))]))


def top_difference(a: np.ndarray, b: np.ndarray, idx: np.ndarray) -> dict:
    """Per-target values a, b (n,) -> {"a", "b": their :func:`top_median`, "diff": a's minus b's with its
    interval over ``idx``}."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    boot = np.array([top_median(a[i]) - top_median(b[i]) for i in idx])[:, None]
    return {"a": top_median(a), "b": top_median(b),
            "diff": interval(np.array([top_median(a) - top_median(b)]), boot)[0]}


def unpaired_difference(a: np.ndarray, a_users: list[str], b: np.ndarray, b_users: list[str],
                        draws: int = DRAWS, seed: int = 0) -> list[dict]:
    """Per-target sums a (n, 3), b (m, 3) of two different target sets (Matching against Mis-motion) ->
    cell(a) - cell(b) per metric with an interval that resamples each set within its users on its own."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    ia, ib = resample(a_users, draws, seed), resample(b_users, draws, seed + 1)
    return interval(cells(a.sum(0)) - cells(b.sum(0)), cells(a[ia].sum(1)) - cells(b[ib].sum(1)))


def cumulative_rotation_deg(pred: np.ndarray, y: np.ndarray, rate_hz: float, horizon_s: float = 5.0) -> float:
    """Angle (deg) between the orientations reached by integrating the predicted and the true angular
    velocity (n, 6)[:, 3:] rad/s over the first ``horizon_s`` (the figure cchp eval's cumulative rotation
    error plot draws, :func:`cchp.evaluation.figures.cumulative_rotation_error`)."""
    from cchp.core.so3 import integrate_matrix

    n = min(pred.shape[0], int(round(horizon_s * rate_hz)))
    ra = integrate_matrix(np.eye(3), pred[:n, 3:], 1.0 / rate_hz)[-1]
    rb = integrate_matrix(np.eye(3), y[:n, 3:], 1.0 / rate_hz)[-1]
    return float(np.rad2deg(np.arccos(np.clip((np.trace(ra.T @ rb) - 1.0) / 2.0, -1.0, 1.0))))


def per_target(case_map: dict, preds: dict, settings: tuple[str, ...], cumulative: bool) -> dict:
    """From :func:`cchp.run_table`'s cases and predictions ({row: {setting: [(n_i, 6)]}}): {setting: {"targets",
    "users", "sums": {row: [[sq, ang, n] per target]}}}, and with ``cumulative`` Matching's "cum_rot_deg":
    {row: [deg per target]} (:func:`cumulative_rotation_deg`)."""
    out: dict = {}
    for setting in settings:
        items = case_map.get(setting) or []
        doc: dict = {"targets": [t.id for t, _, _ in items], "users": [t.user for t, _, _ in items], "sums": {}}
        for row, by_setting in preds.items():
            if setting in by_setting:
                doc["sums"][row] = [clip_errors(p, t.y) for p, (t, _, _) in zip(by_setting[setting], items)]
                if cumulative and setting == "matching":
                    doc.setdefault("cum_rot_deg", {})[row] = [cumulative_rotation_deg(p, t.y, t.rate_hz)
                                                              for p, (t, _, _) in zip(by_setting[setting], items)]
        out[setting] = doc
    return out
