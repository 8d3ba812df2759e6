"""The demo's lab ridge: a linear map recovered, the dual and the primal solve alike, a strength chosen on train."""

import numpy as np
import pytest

from cchp.demo import ridge
from cchp.features import ClipArrays


def test_the_dual_and_the_primal_solve_agree_and_recover_a_linear_map():
    rng = np.random.default_rng(0)
    w = rng.normal(size=(5, 6))
    feats = [rng.normal(size=(4, 5)) for _ in range(3)]
    ys = [f @ w + 0.5 for f in feats]
    few = ridge.fit(feats[:1], ys[:1], [1e-3])[0]  # 4 rows < 5 features: the dual
    many = ridge.fit(feats, ys, [1e-9])[0]  # 12 rows: the primal
    f = rng.normal(size=(7, 5))
    assert ridge.predict(many, f) == pytest.approx(f @ w + 0.5, abs=1e-5)
    mu, d, _, b = few
    z = (np.concatenate(feats[:1]) - mu) * d
    primal = np.linalg.solve(z.T @ z / 4 + 1e-3 * np.eye(5), z.T @ (ys[0] - b) / 4)
    assert few[2] == pytest.approx(primal, rel=1e-6, abs=1e-9)


def test_lagged_features_repeat_the_first_frame_before_the_clip():
    f = np.arange(30, dtype=float)[:, None]
    lag = ridge.lagged(f)
    assert lag.shape == (30, len(ridge.taps())) and ridge.taps()[:2] == (0, 3)
    assert lag[10].tolist() == [10, 7, 4, 1] + [0] * (len(ridge.taps()) - 4)


def test_the_strength_is_one_of_the_grid_and_scores_come_per_target():
    rng = np.random.default_rng(1)

    def clip(i, user):
        x = rng.normal(scale=0.02, size=(40, 21, 3)).astype(np.float32) + np.linspace(0, 0.1, 40)[:, None, None]
        return ClipArrays(f"{user}-{i}", user, "tx+", x, rng.normal(scale=0.05, size=(40, 6)).astype(np.float32))

    train = {"U01": [clip(i, "U01") for i in range(6)]}
    lams = ridge.strengths(train, 2, seed=0)
    assert set(lams) <= set(ridge.LAMBDAS)
    items = [(clip(9, "U01"), None, train["U01"][:2])]
    noisy = [(items[0][0], items[0][0].x + rng.normal(scale=0.005, size=(40, 21, 3)).astype(np.float32), items[0][2])]
    clean, loud = ridge.score([(t, t.x, c) for t, _, c in items], noisy, lams)
    assert len(clean) == len(loud) == 1 and clean[0][2] == loud[0][2] == 40 and clean[0] != loud[0]
