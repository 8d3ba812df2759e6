"""Two-sample t-tests without SciPy: Student's and Welch's, with the meaning of ``scipy.stats.ttest_ind``.

The Student-t tail is written through the regularised incomplete beta
function: for ``nu`` degrees of freedom and statistic ``t``,
``P(T > |t|) = I_x(nu / 2, 1 / 2) / 2`` with ``x = nu / (nu + t^2)``.
``I_x(a, b)`` is evaluated by its continued fraction (modified Lentz), with
the prefactor ``x^a (1 - x)^b / (a B(a, b))`` kept in log space so that tails
far below 1e-300 do not underflow before the last step, and ``1 - x`` formed
as ``t^2 / (nu + t^2)`` to avoid cancellation when ``t`` is small.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cchp.core.errors import DataError

ALTERNATIVES = ("two-sided", "less", "greater")

_EPS = 1e-16
_TINY = 1e-300
_MAX_ITER = 100_000


def _stirling_tail(z: float) -> float:
    """``lgamma(z) - ((z - 1/2) log z - z + log(2 pi) / 2)`` for z >= 10 (error below 1e-17)."""
    z2 = z * z
    return (1.0 / 12.0 - (1.0 / 360.0 - (1.0 / 1260.0 - 1.0 / (1680.0 * z2)) / z2) / z2) / z


def _log_beta(a: float, b: float) -> float:
    """``log B(a, b)``; for large ``max(a, b)`` the lgamma difference is formed without cancellation."""
    big, small = max(a, b), min(a, b)
    if big < 10.0:
        return math.lgamma(a) + math.lgamma(b) - math.lgamma(a + b)
    # lgamma(big) - lgamma(big + small) by Stirling's series, written with log1p
    diff = (-(big - 0.5) * math.log1p(small / big) - small * math.log(big + small) + small
            + _stirling_tail(big) - _stirling_tail(big + small))
    return math.lgamma(small) + diff


def _beta_cf(a: float, b: float, x: float) -> float:
    """Continued fraction of the incomplete beta (converges fast for x < (a + 1) / (a + b + 2))."""
    qab, qap, qam = a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > _TINY else _TINY)
    h = d
    for m in range(1, _MAX_ITER):
        m2 = 2 * m
        for num in (m * (b - m) * x / ((qam + m2) * (a + m2)),
                    -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))):
            d = 1.0 + num * d
            d = 1.0 / (d if abs(d) > _TINY else _TINY)
            c = 1.0 + num / c
            c = c if abs(c) > _TINY else _TINY
            delta = c * d
            h *= delta
        if abs(delta - 1.0) < _EPS:
            return h
    raise ArithmeticError(f"incomplete beta continued fraction did not converge (a={a}, b={b}, x={x})")


def log_betainc(a: float, b: float, x: float, y: float | None = None, log_x: float | None = None,
                log_y: float | None = None) -> float:
    """``log I_x(a, b)``, the log of the regularised incomplete beta.

    ``a, b > 0``; ``0 <= x <= 1``. ``y = 1 - x``, ``log_x``, ``log_y`` may be
    passed when the caller knows them more accurately than they can be
    recomputed. Returns ``-inf`` at ``x = 0``.
    """
    y = 1.0 - x if y is None else y
    if not (a > 0 and b > 0 and 0.0 <= x <= 1.0):
        raise ValueError(f"log_betainc needs a, b > 0 and 0 <= x <= 1 (a={a}, b={b}, x={x})")
    if x == 0.0:
        return -math.inf
    if y == 0.0:
        return 0.0
    lx = math.log(x) if log_x is None else log_x
    ly = math.log(y) if log_y is None else log_y
    if x < (a + 1.0) / (a + b + 2.0):
        log_front = a * lx + b * ly - _log_beta(a, b) - math.log(a)
        return log_front + math.log(_beta_cf(a, b, x))
    log_front = b * ly + a * lx - _log_beta(a, b) - math.log(b)
    comp = math.exp(log_front) * _beta_cf(b, a, y)
    return math.log1p(-comp) if comp < 1.0 else -math.inf


def t_log_sf(t: float, df: float) -> float:
    """``log P(T > t)`` for Student's t with ``df > 0``: finite far below the smallest double."""
    if math.isnan(t) or math.isnan(df) or df <= 0:
        return math.nan
    if math.isinf(t):
        return -math.inf if t > 0 else 0.0
    if math.isinf(df):
        return math.log(0.5 * math.erfc(t / math.sqrt(2.0))) if t < 30 else \
            -0.5 * t * t - math.log(t * math.sqrt(2.0 * math.pi))
    t2 = t * t
    x, y = df / (df + t2), t2 / (df + t2)
    log_x = -math.log1p(t2 / df)  # exact-ish even when x is within 1e-12 of 1
    log_y = math.log(t2) - math.log(df + t2) if t2 > 0 else -math.inf
    log_half_tail = math.log(0.5) + log_betainc(df / 2.0, 0.5, x, y, log_x, log_y)
    return log_half_tail if t > 0 else math.log1p(-math.exp(log_half_tail))


def t_sf(t: float, df: float) -> float:
    """Survival function ``P(T > t)`` of Student's t with ``df > 0`` degrees of freedom."""
    if not math.isnan(df) and math.isinf(df) and math.isfinite(t):
        return 0.5 * math.erfc(t / math.sqrt(2.0))
    return math.exp(t_log_sf(t, df))


def t_cdf(t: float, df: float) -> float:
    """Cumulative distribution ``P(T <= t)`` of Student's t (``t_sf(-t, df)`` by symmetry)."""
    return t_sf(-t, df)


def _sample(x: object, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 1:
        raise DataError(f"ttest_ind: {name} must be a 1-D sample, got shape {arr.shape}")
    return arr


def _statistic(a: np.ndarray, b: np.ndarray, equal_var: bool) -> tuple[float, float]:
    na, nb = a.size, b.size
    with np.errstate(invalid="ignore", divide="ignore"):
        va = float(np.var(a, ddof=1)) if na > 1 else math.nan
        vb = float(np.var(b, ddof=1)) if nb > 1 else math.nan
        diff = float(np.mean(a)) - float(np.mean(b)) if na and nb else math.nan
    if equal_var:
        df = float(na + nb - 2)
        ssa = va * (na - 1) if na > 1 else 0.0
        ssb = vb * (nb - 1) if nb > 1 else 0.0
        pooled = (ssa + ssb) / df if df > 0 else math.nan
        denom = math.sqrt(pooled * (1.0 / na + 1.0 / nb)) if df > 0 else math.nan
    else:
        sa, sb = va / na if na else math.nan, vb / nb if nb else math.nan
        denom_sq = sa + sb
        denom = math.sqrt(denom_sq) if denom_sq >= 0 else math.nan
        df = denom_sq**2 / (sa**2 / (na - 1) + sb**2 / (nb - 1)) if na > 1 and nb > 1 and denom_sq > 0 \
            else math.nan
    if math.isnan(diff) or math.isnan(denom):
        return math.nan, df
    if denom == 0.0:
        return (math.nan if diff == 0.0 else math.copysign(math.inf, diff)), df
    return diff / denom, df


@dataclass(frozen=True)
class TTestResult:
    """statistic, pvalue, degrees of freedom, and ``log10_pvalue`` (finite where pvalue underflows to 0)."""

    statistic: float
    pvalue: float
    df: float
    log10_pvalue: float


def ttest_ind_result(a: object, b: object, equal_var: bool = True,
                     alternative: str = "two-sided") -> TTestResult:
    """:func:`ttest_ind` with the degrees of freedom and the log10 p-value as well."""
    if alternative not in ALTERNATIVES:
        raise DataError(f"ttest_ind: alternative must be one of {ALTERNATIVES}, got {alternative!r}")
    stat, df = _statistic(_sample(a, "a"), _sample(b, "b"), bool(equal_var))
    if math.isnan(stat) or math.isnan(df):
        return TTestResult(stat, math.nan, df, math.nan)
    if alternative == "less":
        log_p = t_log_sf(-stat, df)
    elif alternative == "greater":
        log_p = t_log_sf(stat, df)
    else:
        log_p = min(0.0, math.log(2.0) + t_log_sf(abs(stat), df))
    return TTestResult(stat, math.exp(log_p), df, log_p / math.log(10.0))


def ttest_ind(a: object, b: object, equal_var: bool = True,
              alternative: str = "two-sided") -> tuple[float, float]:
    """Two independent samples t-test (``scipy.stats.ttest_ind`` semantics, 1-D samples).

    a: (n_a,) and b: (n_b,) float samples. ``equal_var=True``: Student's test
    with pooled variance and ``n_a + n_b - 2`` degrees of freedom; ``False``:
    Welch's test with Welch-Satterthwaite degrees of freedom.
    ``alternative``: "two-sided" (means differ), "less" (mean of a < mean of
    b), "greater". Returns ``(statistic, pvalue)`` as floats; NaN in a sample
    or too few values give NaN (as SciPy's default ``nan_policy``).
    """
    r = ttest_ind_result(a, b, equal_var, alternative)
    return r.statistic, r.pvalue
