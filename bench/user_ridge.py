"""The per-user ridge that bench_context.py holds the models against: features, sufficient statistics, fits
and scores, and the two ways its strength is chosen.

Features: the models' own causal features (``cchp.features``, 198 per frame) at the ridge read-out's taps
(t, t - 3, ..., t - 24 frames), standardised on the fitted clips, plus an unpenalised intercept; twists in
m/s and rad/s. Errors are summed as Table I sums them (:func:`cchp.evaluation.table.errors`): squared translation
(m/s)^2, rotation error norms (rad/s), steps.

Two references, both fitted on k of the new user's own clips and scored on the user's others:

- the lab ridge: what a lab could fit with the data the model had. Every clip fitted and scored alike
  (nobody knows which clips a user improvised), and the strength chosen without the new users' scores: per
  context size and metric, the best one over in-sample (training) users' own ridges, fitted and scored the
  same way (:func:`lab_users`, :func:`best_strengths`).
- the hindsight ridge (round 11's reference): the strength chosen on the new users' own scores, and, where
  the generator's truth exists, the improvised clips left out of the fit and scored at zero twist (their
  best answer). Advantages no model has, though not a bound on the lab ridge: with the truth the two fit
  different clips.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cchp.evaluation.table import EvalConfig, errors, noisy_hand
from cchp.features.hand import clip_features
from cchp.model import CCHPConfig

#: the ridge read-out's taps (frames back) of the default CCHP
TAPS = tuple(range(0, CCHPConfig().ridge_reach, CCHPConfig().ridge_stride))


def lagged_features(x: np.ndarray, rate_hz: float) -> np.ndarray:
    """Keypoints (n, 21, 3) m -> (n, 198 * len(TAPS)) causal features at the taps (frames before the
    clip repeat its first frame)."""
    f = clip_features(np.asarray(x, np.float32), rate_hz).astype(np.float64)
    idx = np.arange(f.shape[0])
    return np.concatenate([f[np.clip(idx - k, 0, None)] for k in TAPS], axis=1)


@dataclass(frozen=True)
class Ridge:
    """A fitted ridge: features standardised by ``mu`` (D,) and ``d`` (D,) (1 / std), weights ``w`` (D, 6),
    intercept ``b`` (6,); twists in m/s, rad/s."""

    mu: np.ndarray
    d: np.ndarray
    w: np.ndarray
    b: np.ndarray

    def predict(self, f: np.ndarray) -> np.ndarray:
        """Features (n, D) -> twists (n, 6)."""
        return ((f - self.mu) * self.d) @ self.w + self.b


class ClipSums:
    """One user's clips as sufficient statistics, so that any subset is fitted without revisiting its rows:
    per clip, n, sum f, sum f f^T, sum f y^T, sum y (f the features, y the twist (6) in m/s, rad/s)."""

    def __init__(self, feats: list, ys: list) -> None:
        self.n = np.array([len(f) for f in feats], float)
        self.s = np.stack([f.sum(0) for f in feats])
        self.S = np.stack([f.T @ f for f in feats])
        self.C = np.stack([f.T @ y for f, y in zip(feats, ys)])
        self.sy = np.stack([y.sum(0) for y in ys])

    def __len__(self) -> int:
        return len(self.n)

    def fit(self, idx, lambdas: list, feats: list | None = None, ys: list | None = None) -> list[Ridge]:
        """The ridge of y on the features standardised on the clips ``idx`` (plus an unpenalised intercept)
        for each strength of ``lambdas``: argmin mean |y - b - z w|^2 + lam |w|^2. Given the clips' rows
        (``feats``, ``ys``, as at construction) and fewer fitted rows than features, it solves the same
        problem in its dual form (rows x rows instead of features x features)."""
        n, s, S, C, sy = self.n[idx].sum(), self.s[idx].sum(0), self.S[idx].sum(0), self.C[idx].sum(0), \
            self.sy[idx].sum(0)
        mu = s / n
        d = 1.0 / np.sqrt(np.clip(np.diag(S) / n - mu ** 2, 0, None) + 1e-12)
        b = sy / n
        if feats is not None and ys is not None and n < len(mu):
            z = np.concatenate([(feats[i] - mu) * d for i in idx])
            r = np.concatenate([ys[i] for i in idx]) - b
            k, eye = z @ z.T / n, np.eye(len(z))
            return [Ridge(mu, d, z.T @ np.linalg.solve(k + lam * eye, r / n), b) for lam in lambdas]
        G = d[:, None] * (S - n * np.outer(mu, mu)) * d[None, :] / n
        rhs = d[:, None] * (C - np.outer(mu, sy)) / n
        eye = np.eye(len(G))
        return [Ridge(mu, d, np.linalg.solve(G + lam * eye, rhs), b) for lam in lambdas]


@dataclass
class UserClips:
    """One user's clips for the ridge: ``feats`` (n_i, D) and ``ys`` (n_i, 6) of the clips it fits and
    scores, the summed zero-twist errors of the improvised clips (scored at zero; zeros without truth), and
    optionally ``noisy``: the scored clips' features under the Noisy column's hand noise (aligned with
    ``feats``)."""

    feats: list
    ys: list
    zero: np.ndarray
    noisy: list | None = None


def user_clips(clips: list, own: dict | None, rate_hz: float, noise: EvalConfig | None = None) -> UserClips:
    """One user's clips: the own-mapping ones (all without truth) as features and twists, the rest as the
    zero-twist sums; with ``noise``, each kept clip's features under that config's Noisy hand too."""
    mine = [c for c in clips if own is None or own[c.id]]
    zero = np.sum([errors(np.zeros_like(c.y), c.y) for c in clips if own is not None and not own[c.id]] or
                  [np.zeros(3)], axis=0)
    noisy = None if noise is None else [lagged_features(noisy_hand(c, noise), rate_hz) for c in mine]
    return UserClips([lagged_features(c.x, rate_hz) for c in mine], [np.asarray(c.y, np.float64) for c in mine],
                     np.asarray(zero, float), noisy)


def score(ridges: list[Ridge], feats: list, ys: list) -> np.ndarray:
    """(len(ridges), 3): summed squared translation error, summed rotation error norm, steps, over clips."""
    out = np.zeros((len(ridges), 3))
    for f, y in zip(feats, ys):
        for j, r in enumerate(ridges):
            out[j] += errors(r.predict(f), y)
    return out


def user_ridge(user: UserClips, sizes: list, lambdas: list, repeats: int, folds: int, seed: int = 0
               ) -> tuple[dict, dict, dict]:
    """({size: (len(lambdas), 3) error sums}, {size: clips fitted}, {size: the same sums on the Noisy hands}
    (empty without ``user.noisy``)) of one user: the summed errors (as :func:`score`) with each scored step
    of the user weighed once whatever the repeats, the improvised clips added at zero twist; size None = all
    clips but one of ``folds``. A size of at least the user's clips is fitted on all but one."""
    sums = ClipSums(user.feats, user.ys)
    m = len(sums)
    steps = float(sums.n.sum())
    out, fitted, noisy = {}, {}, {}
    for size in sizes:
        rng = np.random.default_rng([seed, m])
        if size is None:
            splits = [(np.setdiff1d(np.arange(m), f), f) for f in np.array_split(rng.permutation(m), min(folds, m))]
        else:
            k = min(size, m - 1)
            splits = [(p[:k], p[k:]) for p in (rng.permutation(m) for _ in range(repeats))]
        acc, acc_n = np.zeros((len(lambdas), 3)), np.zeros((len(lambdas), 3))
        for fit, test in splits:
            ridges = sums.fit(fit, lambdas, user.feats, user.ys)
            acc += score(ridges, [user.feats[i] for i in test], [user.ys[i] for i in test])
            if user.noisy is not None:
                acc_n += score(ridges, [user.noisy[i] for i in test], [user.ys[i] for i in test])
        out[size] = _per_step(acc, steps) + user.zero
        if user.noisy is not None:
            noisy[size] = _per_step(acc_n, steps)
        fitted[size] = len(splits[0][0])
    return out, fitted, noisy


def _per_step(acc: np.ndarray, steps: float) -> np.ndarray:
    """Error sums over repeats -> the same sums with each of the user's ``steps`` weighed once."""
    acc = acc.copy()
    acc[:, :2] *= steps / acc[:, 2:3]
    acc[:, 2] = steps
    return acc


def cell(e: np.ndarray) -> dict:
    """Summed errors (squared translation, rotation norms, steps) -> a Table I cell (cm/s, deg/s)."""
    return {"trans_rmse_cm_s": float(100 * np.sqrt(e[0] / e[2])), "rot_err_deg_s": float(np.rad2deg(e[1] / e[2])),
            "n_steps": int(e[2])}


def best_strengths(total: np.ndarray) -> tuple[int, int]:
    """Summed errors per strength (len(lambdas), 3) -> the indices of the best strength in translation and in
    rotation."""
    return int(np.argmin(total[:, 0] / total[:, 2])), int(np.argmin(total[:, 1] / total[:, 2]))


def at_strengths(e: np.ndarray, best: tuple[int, int]) -> dict:
    """Summed errors per strength (len(lambdas), 3) -> the cell with each metric at its own strength."""
    bt, br = best
    return cell(np.array([e[bt, 0], e[br, 1], e[0, 2]]))


def lab_users(users: list, family: dict, n: int) -> list:
    """Up to ``n`` of the in-sample ``users``, taken in turn from each family (where the truth names one), so
    that the strength is chosen over every kind of user the model trained on."""
    groups: dict = {}
    for u in sorted(users):
        groups.setdefault(family.get(u, ""), []).append(u)
    order = [g[i] for i in range(max(map(len, groups.values()), default=0)) for g in groups.values() if i < len(g)]
    return sorted(order[:n])
