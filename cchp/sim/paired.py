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
