"""The lab ridge on Table I's targets: the no-network reference of the noise criterion (issue 32, decision 1).

What a lab fits from a user's own clips without any model, as bench/user_ridge.py's lab ridge: the
models' causal clip features (198 a frame, :func:`cchp.features.clip_features`) at the CCHP ridge
read-out's taps (t, t - 3, ..., t - 24 frames; frames before a clip repeat its first), standardised on
the fitted clips, plus an unpenalised intercept; twists in m/s and rad/s. Here a ridge is fitted on each
Matching target's own context (the clips Table I gives the models, so the same targets and contexts) and
scores the target clean (Matching) and under the Noisy column's hand noise. Its strength, one per metric,
is the one of :data:`LAMBDAS` that did best on the in-sample users' train clips (fitted on k of them,
scored on k others, :data:`REPEATS` seeded draws a user), so the targets do not choose it.
"""

from __future__ import annotations

import numpy as np

from cchp.demo.paired import clip_errors

#: ridge strengths tried (bench_context.py's default grid)
LAMBDAS = (0.3, 1.0, 3.0, 10.0, 30.0, 100.0)
#: draws of k fitted and k scored train clips per in-sample user, to choose the strength
REPEATS = 3


def taps() -> tuple[int, ...]:
    """Frames back of the default CCHP's ridge read-out (0, 3, ..., 24)."""
    from cchp.model import CCHPConfig

    c = CCHPConfig()
    return tuple(range(0, c.ridge_reach, c.ridge_stride))


def lagged(f: np.ndarray) -> np.ndarray:
    """Clip features (n, F) -> (n, F * len(taps())) float64: each frame's features at every tap."""
    f = np.asarray(f, np.float64)
    idx = np.arange(f.shape[0])
    return np.concatenate([f[np.clip(idx - k, 0, None)] for k in taps()], axis=1)


def fit(feats: list[np.ndarray], ys: list[np.ndarray], lambdas) -> list[tuple]:
    """Ridges of the twists ys (n_i, 6) on the lagged features (n_i, D) of some clips, one per strength:
    argmin mean |y - b - z w|^2 + lam |w|^2 with z the standardised features; each (mu (D,), d (D,) = 1 / std,
    w (D, 6), b (6,)). Solved in the dual (rows x rows) when there are fewer rows than features."""
    f, y = np.concatenate(feats), np.concatenate(ys).astype(np.float64)
    n = len(f)
    mu = f.mean(0)
    d = 1.0 / np.sqrt(f.var(0) + 1e-12)
    z, b = (f - mu) * d, y.mean(0)
    r = y - b
    if n < z.shape[1]:
        k = z @ z.T / n
        return [(mu, d, z.T @ np.linalg.solve(k + lam * np.eye(n), r / n), b) for lam in lambdas]
    g, rhs = z.T @ z / n, z.T @ r / n
    return [(mu, d, np.linalg.solve(g + lam * np.eye(len(g)), rhs), b) for lam in lambdas]


def predict(ridge: tuple, f: np.ndarray) -> np.ndarray:
    """Lagged features (n, D) -> twists (n, 6) m/s, rad/s."""
    mu, d, w, b = ridge
    return ((f - mu) * d) @ w + b


def strengths(train_by_user: dict[str, list], k: int, seed: int) -> tuple[float, float]:
    """The strengths (translation, rotation) of :data:`LAMBDAS` with the lowest summed error over the
    in-sample users' train clips (``{user: [ClipArrays]}``): per user and draw, fitted on k clips, scored on
    k others."""
    total = np.zeros((len(LAMBDAS), 3))
    for user, clips in sorted(train_by_user.items()):
        if len(clips) < 2:
            continue
        feats = [lagged(c.features) for c in clips]
        m = min(k, len(clips) // 2)
        rng = np.random.default_rng([seed, len(clips), REPEATS])
        for _ in range(REPEATS):
            p = rng.permutation(len(clips))
            ridges = fit([feats[i] for i in p[:m]], [clips[i].y for i in p[:m]], LAMBDAS)
            for j, r in enumerate(ridges):
                total[j] += np.sum([clip_errors(predict(r, feats[i]), clips[i].y) for i in p[m:2 * m]], axis=0)
    if not total[:, 2].any():
        return LAMBDAS[0], LAMBDAS[0]
    return LAMBDAS[int(np.argmin(total[:, 0] / total[:, 2]))], LAMBDAS[int(np.argmin(total[:, 1] / total[:, 2]))]


def score(matching: list[tuple], noisy: list[tuple], lams: tuple[float, float]) -> tuple[list, list]:
    """Per-target error sums [[sq, ang, n], ...] of the lab ridge on Table I's Matching items and their
    Noisy twins ((target ClipArrays, hand (n, 21, 3) m, context clips), the same order), the translation
    from the ridge of strength ``lams[0]``, the rotation from that of ``lams[1]``."""
    from cchp.features import clip_features

    clean, loud = [], []
    for (target, _, ctx), (_, x_noisy, _) in zip(matching, noisy):
        rt, rr = fit([lagged(c.features) for c in ctx], [c.y for c in ctx], lams)
        sums = []
        for f in (lagged(target.features), lagged(clip_features(x_noisy, target.rate_hz))):
            st, sr = clip_errors(predict(rt, f), target.y), clip_errors(predict(rr, f), target.y)
            sums.append([st[0], sr[1], st[2]])
        clean.append(sums[0])
        loud.append(sums[1])
    return clean, loud
