"""The study's paired statistics without SciPy: Wilcoxon signed-rank against SciPy, the effort-ratio bootstrap."""

import itertools

import numpy as np
import pytest
import scipy.stats

from cchp.core.errors import DataError
from cchp.sim.paired import bootstrap_ratio, wilcoxon

ALTS = ("two-sided", "less", "greater")


@pytest.mark.parametrize("alt", ALTS)
@pytest.mark.parametrize("n", [1, 2, 3, 8, 13, 24, 50, 51, 120])
def test_wilcoxon_matches_scipy_without_ties(n, alt):
    rng = np.random.default_rng(n)
    a = rng.normal(size=n)
    b = a + rng.normal(0.4, 1.0, size=n)
    stat, p = wilcoxon(a, b, alt)
    ref = scipy.stats.wilcoxon(a, b, alternative=alt)
    assert stat == pytest.approx(ref.statistic, abs=1e-12)
    assert p == pytest.approx(ref.pvalue, rel=1e-9, abs=1e-15)


@pytest.mark.parametrize("alt", ALTS)
@pytest.mark.parametrize("n", [4, 10, 60, 200])
def test_wilcoxon_matches_scipy_with_ties_and_zeros(n, alt):
    """SciPy enumerates sign flips up to 13 pairs (kept to 10 here: its enumeration is slow) and uses the tie-corrected normal law above 50."""
    rng = np.random.default_rng(100 + n)
    a = np.round(rng.normal(size=n) * 2)
    b = a + np.round(rng.normal(0.5, 1.0, size=n) * 2)
    assert np.any(a == b) and len(np.unique(np.abs(a - b))) < n  # zeros and ties present
    stat, p = wilcoxon(a, b, alt)
    ref = scipy.stats.wilcoxon(a, b, alternative=alt)
    assert stat == pytest.approx(ref.statistic, abs=1e-12)
    assert p == pytest.approx(ref.pvalue, rel=1e-9, abs=1e-15)


def test_wilcoxon_with_ties_stays_exact_between_14_and_50_pairs():
    """Where SciPy falls back to the normal law, the p-value is the exact sign-flip probability."""
    rng = np.random.default_rng(7)
    d = np.round(rng.normal(0.4, 1.0, size=15) * 3)
    d = d[d != 0][:14]
    a, b = d, np.zeros_like(d)
    r = scipy.stats.rankdata(np.abs(d))
    w_plus = r[d > 0].sum()
    signs = np.array(list(itertools.product([0.0, 1.0], repeat=d.size)))
    null = signs @ r  # W+ of every sign pattern
    for alt, p_ref in (("greater", np.mean(null >= w_plus - 1e-9)), ("less", np.mean(null <= w_plus + 1e-9))):
        assert wilcoxon(a, b, alt)[1] == pytest.approx(p_ref, rel=1e-12)
    assert wilcoxon(a, b)[1] == pytest.approx(min(1.0, 2 * min(np.mean(null >= w_plus - 1e-9),
                                                             np.mean(null <= w_plus + 1e-9))), rel=1e-12)


def test_wilcoxon_edges():
    assert np.isnan(wilcoxon([1.0, 2.0], [1.0, 2.0])[1])  # no non-zero difference
    assert np.isnan(wilcoxon([1.0, np.nan], [0.0, 0.0])[1])
    with pytest.raises(DataError):
        wilcoxon([1, 2, 3], [1, 2])
    with pytest.raises(DataError):
        wilcoxon([1, 2], [0, 0], "both")
    # eight users all better: the smallest two-sided exact p-value, 2 / 2^8
    assert wilcoxon(np.arange(8.0), np.arange(8.0) + 1 + np.arange(8) * 0.1) == (0.0, pytest.approx(2 / 256))


def test_bootstrap_ratio_of_a_constant_ratio_is_exact():
    b = np.random.default_rng(0).uniform(1.0, 3.0, size=24)
    r = bootstrap_ratio(0.5 * b, b, groups=np.repeat(np.arange(8), 3), n_boot=500)
    assert r["ratio"] == pytest.approx(0.5) and r["geomean"] == pytest.approx(0.5)
    assert r["ci"] == pytest.approx([0.5, 0.5]) and r["geomean_ci"] == pytest.approx([0.5, 0.5])
    assert r["n_pairs"] == 24 and r["n_groups"] == 8


def test_bootstrap_ratio_is_the_ratio_of_means_and_seeded():
    rng = np.random.default_rng(1)
    b = rng.uniform(1.0, 3.0, size=30)
    a = b * rng.uniform(0.3, 0.9, size=30)
    r = bootstrap_ratio(a, b, seed=3)
    assert r["ratio"] == pytest.approx(a.mean() / b.mean())
    assert r["geomean"] == pytest.approx(np.exp(np.mean(np.log(a / b))))
    assert r["ci"][0] < r["ratio"] < r["ci"][1] and r["geomean_ci"][0] < r["geomean"] < r["geomean_ci"][1]
    assert bootstrap_ratio(a, b, seed=3) == r and bootstrap_ratio(a, b, seed=4)["ci"] != r["ci"]


def test_cluster_bootstrap_is_wider_when_a_users_pairs_move_together():
    """Three tasks of one user share that user's ratio: resampling pairs would pretend 24 independent ones."""
    rng = np.random.default_rng(2)
    user_ratio = np.repeat(rng.uniform(0.3, 1.1, size=8), 3)
    b = rng.uniform(1.0, 2.0, size=24)
    a = user_ratio * b
    groups = np.repeat([f"U{i}" for i in range(8)], 3)
    pairs, clusters = bootstrap_ratio(a, b, n_boot=4000), bootstrap_ratio(a, b, groups=groups, n_boot=4000)
    assert pairs["ratio"] == clusters["ratio"]
    width = lambda r: r["ci"][1] - r["ci"][0]  # noqa: E731
    assert width(clusters) > 1.3 * width(pairs)


def test_bootstrap_ratio_without_a_baseline_or_with_zeros():
    r = bootstrap_ratio([1.0, 0.0, 1.0], [0.0, 0.0, 0.0], n_boot=50)
    assert r["ratio"] is None and r["ci"] == [None, None] and r["geomean"] is None
    r = bootstrap_ratio([1.0, 0.0, 1.0, 1.0], [1.0, 1.0, 0.0, 1.0], n_boot=200)
    assert r["ratio"] == pytest.approx(1.0) and r["geomean"] is None  # a zero: no per-pair ratio
    with pytest.raises(DataError):
        bootstrap_ratio([1.0, 2.0], [1.0])
    with pytest.raises(DataError):
        bootstrap_ratio([1.0, np.inf], [1.0, 1.0])
    with pytest.raises(DataError):
        bootstrap_ratio([1.0, 2.0], [1.0, 1.0], groups=[0])
