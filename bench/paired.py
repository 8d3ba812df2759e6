"""A paired bootstrap of two models' difference on the same targets, for bench_context.py's ``--paired``.

Each target clip gives both models' error sums (squared translation (m/s)^2, rotation error norms (rad/s),
steps; :func:`cchp.evaluation.table.errors`). The difference of the two Table I cells (translational RMSE cm/s,
mean rotational error deg/s) is bootstrapped by resampling target clips with replacement within each user
(every user keeps its number of clips), the same draw for both models, so what the interval shows is the
spread from which clips were scored, not from the training run (one run per model).
"""

from __future__ import annotations

import numpy as np


def _cells(e: np.ndarray) -> np.ndarray:
    """Error sums (..., 3) -> (..., 2): translational RMSE cm/s, mean rotational error deg/s."""
    return np.stack([100 * np.sqrt(e[..., 0] / e[..., 2]), np.rad2deg(e[..., 1] / e[..., 2])], axis=-1)


def paired_difference(a: np.ndarray, b: np.ndarray, users: list, draws: int = 2000, seed: int = 0) -> dict:
    """Per-clip error sums a, b (n, 3) of the same n targets (``users``: each target's user) -> {"trans",
    "rot": {"diff": cell(a) - cell(b), "lo", "hi": its 95 % bootstrap interval}}; a negative diff: a is
    better."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 3 or len(users) != len(a) or not len(a):
        raise ValueError("paired_difference needs two (n, 3) error sums of the same n >= 1 targets")
    rng = np.random.default_rng(seed)
    groups = [np.flatnonzero(np.asarray(users) == u) for u in sorted(set(users))]
    idx = np.concatenate([g[rng.integers(0, len(g), size=(draws, len(g)))] for g in groups], axis=1)
    boot = _cells(a[idx].sum(1)) - _cells(b[idx].sum(1))
    diff = _cells(a.sum(0)) - _cells(b.sum(0))
    lo, hi = np.percentile(boot, [2.5, 97.5], axis=0)
    return {m: {"diff": float(diff[i]), "lo": float(lo[i]), "hi": float(hi[i])} for i, m in enumerate(("trans", "rot"))}
