"""bench/bench_context.py: the ridge from sufficient statistics equals the ridge fitted on the rows."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import bench_context  # noqa: E402 (a script folder, not a package)


def _direct(fit_f, fit_y, test_f, test_y, lam):
    a = np.concatenate(fit_f)
    mu, sd = a.mean(0), a.std(0)
    z = (a - mu) / sd
    y = np.concatenate(fit_y)
    b = y.mean(0)
    w = np.linalg.solve(z.T @ z / len(z) + lam * np.eye(z.shape[1]), z.T @ (y - b) / len(z))
    zt = (np.concatenate(test_f) - mu) / sd
    return float(((zt @ w + b - np.concatenate(test_y)) ** 2).sum())


@pytest.mark.parametrize("lam", [0.01, 1.0, 30.0])
def test_sums_give_the_rows_ridge(lam):
    rng = np.random.default_rng(3)
    feats = [rng.normal(2.0, 3.0, (n, 5)) for n in (20, 31, 17, 25, 40)]
    w_true = rng.normal(size=(5, 3))
    ys = [f @ w_true + 0.5 + rng.normal(0, 0.3, (len(f), 3)) for f in feats]
    sums = bench_context.ClipSums(feats, ys)
    fit, test = np.array([0, 2, 3]), np.array([1, 4])
    sq, n = sums.sq_error(fit, test, lam)
    assert n == 31 + 40
    ref = _direct([feats[i] for i in fit], [ys[i] for i in fit], [feats[i] for i in test], [ys[i] for i in test], lam)
    assert sq == pytest.approx(ref, rel=1e-9)


def test_bad_sizes_are_one_line_errors():
    from cchp.core.errors import DataError

    with pytest.raises(DataError, match="--sizes"):
        bench_context._sizes("6,x")
    with pytest.raises(DataError, match=">= 1"):
        bench_context._sizes("0,all")
    assert bench_context._sizes("6,all") == [6, None]


def test_a_wrong_generator_seed_is_refused():
    from bench_floor import check_generator

    from cchp.core.errors import DataError
    from collect.synth.handler import sample_handler

    facts = {f"U{i + 1:02d}": {"handler_delay_s": round(sample_handler(np.random.default_rng([0, 29, i])).delay_s, 4)}
             for i in range(15)}
    check_generator(facts, 0, 15)  # the seed that made them
    estimated = {u: {"lag_s": f["handler_delay_s"] + 0.004} for u, f in facts.items()}  # a derived set's estimates
    check_generator(estimated, 0, 15)
    for seed in (1, 2, 3, 4):
        with pytest.raises(DataError, match=f"seed {seed}"):
            check_generator(facts, seed, 15)
