"""quality.stats.ttest_ind against scipy.stats.ttest_ind (scipy only here, in tests)."""

import math

import numpy as np
import pytest
import scipy.special as sp
import scipy.stats as ss
from hypothesis import given, settings
from hypothesis import strategies as st

from cchp.core.errors import DataError
from quality.stats import log_betainc, t_cdf, t_sf, ttest_ind, ttest_ind_result


def _close(p: float, ref: float) -> bool:
    if ref == 0.0:  # SciPy underflowed; ours must be at least as small as the smallest normal double
        return p < 1e-300
    if ref >= 1e-12:
        return abs(p - ref) <= 1e-10
    return abs(p - ref) <= 1e-6 * ref


samples = st.builds(
    lambda seed, na, nb, shift, sa, sb: (np.random.default_rng(seed).normal(shift, sa, na),
                                         np.random.default_rng(seed + 1).normal(0.0, sb, nb)),
    st.integers(0, 2**31), st.integers(2, 3000), st.integers(2, 3000),
    st.floats(-5, 5), st.floats(0.05, 10), st.floats(0.05, 10))


@settings(max_examples=150, deadline=None)
@given(samples, st.booleans(), st.sampled_from(["two-sided", "less", "greater"]))
def test_matches_scipy(ab, equal_var, alternative):
    a, b = ab
    stat, p = ttest_ind(a, b, equal_var=equal_var, alternative=alternative)
    ref = ss.ttest_ind(a, b, equal_var=equal_var, alternative=alternative)
    assert stat == pytest.approx(ref.statistic, rel=1e-12, abs=1e-12)
    assert _close(p, ref.pvalue), (p, ref.pvalue)


@settings(max_examples=100, deadline=None)
@given(st.integers(2, 40), st.integers(2, 40), st.floats(0.5, 60), st.booleans(),
       st.sampled_from(["two-sided", "less", "greater"]), st.integers(0, 2**31))
def test_matches_scipy_in_far_tails(na, nb, shift, equal_var, alternative, seed):
    rng = np.random.default_rng(seed)
    a, b = rng.normal(shift, 1.0, na), rng.normal(0.0, 1.3, nb)
    _, p = ttest_ind(a, b, equal_var=equal_var, alternative=alternative)
    ref = ss.ttest_ind(a, b, equal_var=equal_var, alternative=alternative).pvalue
    assert _close(p, ref), (p, ref)


def test_smallest_samples_student_and_welch():
    a, b = [1.0, 2.0], [3.0, 5.0]
    for ev in (True, False):
        for alt in ("two-sided", "less", "greater"):
            stat, p = ttest_ind(a, b, ev, alt)
            ref = ss.ttest_ind(a, b, equal_var=ev, alternative=alt)
            assert stat == pytest.approx(ref.statistic, rel=1e-13)
            assert p == pytest.approx(ref.pvalue, abs=1e-12)


def test_one_sided_p_values_are_complementary():
    rng = np.random.default_rng(3)
    a, b = rng.normal(0, 1, 30), rng.normal(0.4, 1, 25)
    _, less = ttest_ind(a, b, alternative="less")
    _, greater = ttest_ind(a, b, alternative="greater")
    _, two = ttest_ind(a, b)
    assert less + greater == pytest.approx(1.0, abs=1e-14)
    assert two == pytest.approx(2 * min(less, greater), rel=1e-12)


@pytest.mark.parametrize("df", [1.0, 2.5, 7.0, 30.0, 1000.0, 1e6])
@pytest.mark.parametrize("t", [-40.0, -3.0, -0.1, 0.0, 0.7, 5.0, 80.0])
def test_t_distribution_matches_scipy(t, df):
    assert _close(t_sf(t, df), ss.t.sf(t, df))
    assert _close(t_cdf(t, df), ss.t.cdf(t, df))


@pytest.mark.parametrize("a,b,x", [(0.5, 0.5, 0.3), (3.0, 0.5, 1e-9), (1500.0, 0.5, 0.999), (2.0, 7.0, 0.95)])
def test_log_betainc_matches_scipy(a, b, x):
    assert log_betainc(a, b, x) == pytest.approx(math.log(sp.betainc(a, b, x)), rel=1e-11, abs=1e-13)


def test_constant_samples_give_nan_like_scipy():
    stat, p = ttest_ind([1.0, 1.0, 1.0], [1.0, 1.0])
    assert math.isnan(stat) and math.isnan(p)


def test_nan_in_sample_propagates():
    stat, p = ttest_ind([1.0, np.nan, 2.0], [0.0, 1.0, 3.0], equal_var=False)
    assert math.isnan(p)


def test_bad_alternative_and_shape_raise():
    with pytest.raises(DataError, match="alternative"):
        ttest_ind([1.0, 2.0], [3.0, 4.0], alternative="smaller")
    with pytest.raises(DataError, match="1-D"):
        ttest_ind(np.ones((2, 2)), [3.0, 4.0])


def test_log10_pvalue_is_finite_where_pvalue_underflows():
    rng = np.random.default_rng(9)
    a, b = rng.normal(0, 1, 2000), rng.normal(3, 1, 2000)
    r = ttest_ind_result(a, b, alternative="less")
    ref = ss.ttest_ind(a, b, alternative="less")
    assert ref.pvalue == 0.0 and r.pvalue == 0.0
    assert -2000 < r.log10_pvalue < -320
    small = ttest_ind_result(a[:20], b[:20] - 2.5, equal_var=False)
    ref_small = ss.ttest_ind(a[:20], b[:20] - 2.5, equal_var=False)
    assert small.log10_pvalue == pytest.approx(math.log10(ref_small.pvalue), rel=1e-9)
    assert small.df == pytest.approx(ref_small.df, rel=1e-12)
