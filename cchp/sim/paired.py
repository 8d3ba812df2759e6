"""Paired comparison of two policies: mean with a Student-t confidence interval, and the paired t-test.

The paired t-test is the one-sample t-test of the differences ``a - b``
(the meaning of ``scipy.stats.ttest_rel``); its tail probabilities come from
:mod:`quality.stats` (no SciPy at run time).
"""

from __future__ import annotations

import math

import numpy as np

from cchp.core.errors import DataError
from quality.stats import t_cdf, t_sf

ALTERNATIVES = ("two-sided", "less", "greater")


def _finite_1d(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 1:
        raise DataError(f"{name} must be a 1-D sample, got shape {a.shape}")
    return a


def ttest_rel(a, b, alternative: str = "two-sided") -> tuple[float, float, float]:
    """Paired t-test of (n,) samples ``a`` and ``b``; returns ``(statistic, pvalue, df)``.

    ``alternative``: "two-sided", "less" (mean of a - b < 0), "greater".
    NaN anywhere or n < 2 gives NaN (SciPy's default ``nan_policy``).
    """
    if alternative not in ALTERNATIVES:
        raise DataError(f"ttest_rel: alternative must be one of {ALTERNATIVES}, got {alternative!r}")
    a, b = _finite_1d(a, "a"), _finite_1d(b, "b")
    if a.shape != b.shape:
        raise DataError(f"ttest_rel: paired samples need equal lengths, got {a.size} and {b.size}")
    d = a - b
    n = d.size
    df = float(n - 1)
    if n < 2 or not np.all(np.isfinite(d)):
        return math.nan, math.nan, df
    mean, sd = float(d.mean()), float(d.std(ddof=1))
    if sd == 0.0:
        stat = math.nan if mean == 0.0 else math.copysign(math.inf, mean)
    else:
        stat = mean / (sd / math.sqrt(n))
    if math.isnan(stat):
        return stat, math.nan, df
    if alternative == "less":
        p = t_cdf(stat, df)
    elif alternative == "greater":
        p = t_sf(stat, df)
    else:
        p = min(1.0, 2.0 * t_sf(abs(stat), df))
    return float(stat), float(p), df


def t_ppf(q: float, df: float) -> float:
    """Quantile of Student's t with ``df`` degrees of freedom (bisection on :func:`quality.stats.t_cdf`)."""
    if not (0.0 < q < 1.0 and df > 0):
        raise DataError(f"t_ppf needs 0 < q < 1 and df > 0, got q={q}, df={df}")
    lo, hi = -1.0, 1.0
    while t_cdf(lo, df) > q:
        lo *= 2.0
    while t_cdf(hi, df) < q:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if t_cdf(mid, df) < q:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-12 * max(1.0, abs(mid)):
            break
    return 0.5 * (lo + hi)


def mean_ci(x, level: float = 0.95) -> dict:
    """Mean of an (n,) sample with its two-sided Student-t confidence interval: ``{mean, lo, hi, sd, n}``."""
    a = _finite_1d(x, "x")
    a = a[np.isfinite(a)]
    n = a.size
    if n == 0:
        return {"mean": None, "lo": None, "hi": None, "sd": None, "n": 0}
    m = float(a.mean())
    if n < 2:
        return {"mean": m, "lo": None, "hi": None, "sd": None, "n": 1}
    sd = float(a.std(ddof=1))
    h = t_ppf(0.5 + level / 2.0, n - 1) * sd / math.sqrt(n)
    return {"mean": m, "lo": m - h, "hi": m + h, "sd": sd, "n": n}


#: above this many pairs the signed-rank p-value uses the normal approximation (SciPy's switch too)
EXACT_MAX_N = 50


def _signed_rank_null(ranks2: np.ndarray) -> np.ndarray:
    """Null distribution of the doubled positive-rank sum for doubled ranks ``ranks2`` (m,) ints:
    ``out[k] = P(2 W+ = k)`` when each rank's sign is + or - with probability 1/2 (counting DP)."""
    counts = np.zeros(int(ranks2.sum()) + 1)
    counts[0] = 1.0
    top = 0
    for r in ranks2:
        counts[r:top + r + 1] += counts[:top + 1].copy()
        top += r
    return counts / counts.sum()


def _average_ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 1..n of (n,) ``x``, ties sharing their average rank."""
    order = np.argsort(x, kind="mergesort")
    xs = x[order]
    starts = np.flatnonzero(np.r_[True, xs[1:] != xs[:-1]])
    ends = np.r_[starts[1:], xs.size]
    ranks = np.empty(x.size)
    for s, e in zip(starts, ends):
        ranks[order[s:e]] = 0.5 * (s + 1 + e)
    return ranks


def wilcoxon(a, b, alternative: str = "two-sided") -> tuple[float, float]:
    """Wilcoxon signed-rank test of paired (n,) samples ``a``, ``b``; returns ``(statistic, pvalue)``.

    The meaning of ``scipy.stats.wilcoxon(a, b)`` with its defaults: zero
    differences are dropped (Wilcoxon's method), tied ``|a - b|`` share their
    average rank; the statistic is ``min(W+, W-)`` for "two-sided", else
    ``W+`` (the rank sum of the positive differences ``a - b``). For
    ``n <= 50`` the p-value is exact: the null distribution of ``W+`` given
    the observed ranks, every sign pattern equally likely (SciPy computes the
    same by its exact table without ties and by enumerating sign flips for
    ``n <= 13`` with ties; with ties and ``13 < n <= 50`` SciPy falls back to
    the normal approximation, this function stays exact). Above 50 pairs: the
    normal approximation with the tie correction, no continuity correction.
    NaN anywhere gives NaN; no non-zero difference gives a NaN p-value.
    """
    if alternative not in ALTERNATIVES:
        raise DataError(f"wilcoxon: alternative must be one of {ALTERNATIVES}, got {alternative!r}")
    a, b = _finite_1d(a, "a"), _finite_1d(b, "b")
    if a.shape != b.shape:
        raise DataError(f"wilcoxon: paired samples need equal lengths, got {a.size} and {b.size}")
    d = a - b
    if d.size == 0 or not np.all(np.isfinite(d)):
        return math.nan, math.nan
    n_all = d.size
    d = d[d != 0]
    r = _average_ranks(np.abs(d))
    w_plus, w_minus = float(r[d > 0].sum()), float(r[d < 0].sum())
    stat = min(w_plus, w_minus) if alternative == "two-sided" else w_plus
    n = d.size
    if n == 0:
        return stat, math.nan
    if n_all <= EXACT_MAX_N:
        null = _signed_rank_null(np.rint(2 * r).astype(np.int64))
        k = int(round(2 * w_plus))
        p_le, p_ge = float(null[:k + 1].sum()), float(null[k:].sum())
    else:
        _, counts = np.unique(np.abs(d), return_counts=True)
        var = (n * (n + 1) * (2 * n + 1) - 0.5 * float(np.sum(counts ** 3 - counts))) / 24.0
        z = (w_plus - n * (n + 1) / 4.0) / math.sqrt(var)
        p_le, p_ge = 0.5 * math.erfc(-z / math.sqrt(2)), 0.5 * math.erfc(z / math.sqrt(2))
    p = {"less": p_le, "greater": p_ge}.get(alternative, min(1.0, 2.0 * min(p_le, p_ge)))
    return stat, float(p)


def _percentile_ci(draws: np.ndarray, level: float) -> list:
    """Two-sided percentile interval of bootstrap draws; an unbounded end (a zero denominator) is None."""
    draws = draws[~np.isnan(draws)]
    if draws.size == 0:
        return [None, None]
    with np.errstate(invalid="ignore"):  # inf - inf between two unbounded draws: an unbounded end
        lo, hi = np.quantile(draws, [0.5 - level / 2.0, 0.5 + level / 2.0])
    return [float(v) if np.isfinite(v) else None for v in (lo, hi)]


def bootstrap_ratio(a, b, groups=None, n_boot: int = 10_000, level: float = 0.95, seed: int = 0) -> dict:
    """Effort ratio of paired (n,) samples ``a`` (policy under test) and ``b`` (baseline), with bootstrap CIs.

    ``ratio``: ``mean(a) / mean(b)``; ``geomean``: the geometric mean of the
    per-pair ratios ``a_i / b_i`` (None unless every value is > 0). The
    bootstrap resamples pairs, a and b together; with ``groups`` (n,) labels
    (the users) it resamples whole groups with replacement, every pair of a
    drawn group along (a cluster bootstrap: pairs of one user are not
    independent). ``ci`` / ``geomean_ci``: the two-sided percentile intervals
    at ``level`` of ``n_boot`` draws from ``numpy.random.default_rng(seed)``;
    an end is None where draws divide by zero. The ratio is None where
    ``sum(b) == 0``.
    """
    a, b = _finite_1d(a, "a"), _finite_1d(b, "b")
    if a.shape != b.shape or a.size == 0:
        raise DataError(f"bootstrap_ratio: needs paired non-empty samples, got {a.size} and {b.size}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise DataError("bootstrap_ratio: samples must be finite")
    if not 0.0 < level < 1.0 or n_boot < 1:
        raise DataError("bootstrap_ratio: needs 0 < level < 1 and n_boot >= 1")
    labels = np.arange(a.size) if groups is None else np.asarray(groups)
    if labels.shape != a.shape:
        raise DataError(f"bootstrap_ratio: groups must label every pair, got {labels.shape} for {a.shape}")
    _, g = np.unique(labels, return_inverse=True)
    n_groups = int(g.max()) + 1
    positive = bool(np.all(a > 0) and np.all(b > 0))
    logs = np.log(a / b) if positive else np.zeros_like(a)
    # per-group sums: a resample's ratio of means is sum(a) / sum(b) over the pairs drawn
    sa, sb, sl, sn = (np.bincount(g, weights=w, minlength=n_groups) for w in (a, b, logs, np.ones_like(a)))
    idx = np.random.default_rng(seed).integers(n_groups, size=(n_boot, n_groups))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio_draws = sa[idx].sum(axis=1) / sb[idx].sum(axis=1)
    out = {"ratio": float(a.sum() / b.sum()) if b.sum() != 0 else None, "ci": _percentile_ci(ratio_draws, level),
           "geomean": None, "geomean_ci": [None, None], "level": level, "n_boot": int(n_boot), "seed": int(seed),
           "n_pairs": int(a.size), "n_groups": n_groups}
    if positive:
        out["geomean"] = float(np.exp(logs.mean()))
        out["geomean_ci"] = _percentile_ci(np.exp(sl[idx].sum(axis=1) / sn[idx].sum(axis=1)), level)
    return out
