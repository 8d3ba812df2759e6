"""annotate.lag: the delay + first-order-lag model on small synthetic activities with a known truth."""

from __future__ import annotations

import numpy as np
import pytest

from annotate.lag import estimate_lag, first_order_lag, rate_of_change
from cchp.core.errors import DataError

DT = 1 / 30


def _bumps(t: np.ndarray, seed: int = 0, n: int = 40, span_s: float = 60.0) -> np.ndarray:
    """A broadband activity at times ``t`` (m,) s: ``n`` Gaussian bumps of 0.08-0.4 s width at random
    times in ``[0, span_s]``, >= 0."""
    rng = np.random.default_rng(seed)
    centres, widths, heights = rng.uniform(0, span_s, n), rng.uniform(0.08, 0.4, n), rng.uniform(0.3, 1.0, n)
    return np.sum(heights * np.exp(-0.5 * ((t[:, None] - centres) / widths) ** 2), axis=1)


def _reference_lag(t: np.ndarray, delay_s: float, tau_s: float, seed: int, fine: int = 40) -> np.ndarray:
    """The bumps delayed by ``delay_s`` through a continuous first-order lag, solved independently of
    annotate.lag: exact exponential steps on a grid ``fine`` times denser, then subsampled."""
    tf = t[0] + np.arange((t.size - 1) * fine + 1) * (DT / fine)
    u = _bumps(tf - delay_s, seed)
    a = np.exp(-(DT / fine) / tau_s)
    y = np.empty_like(u)
    y[0] = u[0]
    for k in range(1, u.size):
        y[k] = a * y[k - 1] + (1 - a) * 0.5 * (u[k] + u[k - 1])
    return y[::fine]


@pytest.mark.parametrize("on_rates", [False, True])
def test_model_recovers_a_known_delay_and_tau(on_rates):
    t = np.arange(1800) * DT
    hand = _bumps(t, seed=1)
    box = 1.7 * _reference_lag(t, 0.27, 0.12, seed=1) + np.random.default_rng(2).normal(0, 0.005, t.size)
    fit = estimate_lag(hand, box, DT, taus_s=np.arange(0.0, 0.301, 0.01), on_rates=on_rates)
    assert abs(fit.lag_s - 0.27) / DT < 0.2
    assert abs(fit.tau_s - 0.12) <= 0.021 and fit.fit_peak > 0.98 and fit.peak > 0.98
    # without the lag in the model the delay reads late (the first-order lag's smear)
    plain = estimate_lag(hand, box, DT, on_rates=on_rates)
    assert plain.tau_s == 0 and plain.lag_s - 0.27 > 0.5 * DT


def test_pure_delay_with_tau_zero():
    t = np.arange(900) * DT
    hand = _bumps(t, seed=3, span_s=30.0)
    box = np.interp(t - 0.4, t, hand)
    fit = estimate_lag(hand, box, DT, taus_s=(0.0, 0.05, 0.1))
    assert abs(fit.lag_s - 0.4) / DT < 0.2 and fit.tau_s == 0.0 and fit.peak > 0.99


def test_first_order_lag_matches_its_definition():
    t = np.arange(300) * DT
    u = np.where(t >= 1.0, 1.0, 0.0)
    u[30] = 0.0  # the step ramps up over one sample (the input is linear between samples)
    y = first_order_lag(u, 0.2, DT)
    late = t > 1.2
    expect = 1 - 0.2 / DT * (1 - np.exp(-DT / 0.2)) * np.exp(-(t[late] - 1.0 - DT) / 0.2)
    np.testing.assert_allclose(y[late], expect, atol=1e-9)
    assert y[-1] == pytest.approx(1.0, abs=1e-6) and np.all(y[:30] == 0)
    np.testing.assert_array_equal(first_order_lag(u, 0.0, DT), u)
    gap = u.copy()
    gap[100:110] = np.nan
    yg = first_order_lag(gap, 0.2, DT)
    assert np.isnan(yg[100:110]).all() and yg[110] == gap[110]  # a new run starts at rest on its value


def test_rate_of_change_is_a_central_difference():
    s = np.array([0.0, 1.0, 4.0, 9.0, np.nan, 25.0, 36.0])
    r = rate_of_change(s, 0.5)
    np.testing.assert_allclose(r[1:3], [4.0, 8.0])
    assert np.isnan(r[[0, 3, 4, 5, 6]]).all()  # ends, next to the gap, the gap itself


def test_segment_spread_tells_agreeing_cues_from_disagreeing_ones():
    t = np.arange(2400) * DT
    hand = _bumps(t, seed=4, n=80, span_s=80.0)
    segments = [(k, k + 240) for k in range(0, 2160, 240)]
    same = np.interp(t - 0.3, t, hand)
    rng = np.random.default_rng(5)
    mixed = np.concatenate([np.interp(t[a:b] - rng.uniform(0.0, 0.8), t, hand) for a, b in segments + [(2160, 2400)]])
    good = estimate_lag(hand, same, DT, segments=segments)
    bad = estimate_lag(hand, mixed, DT, segments=segments)
    assert good.n_segments == len(segments) and good.stderr_s < 0.1 * DT
    assert bad.stderr_s > 1.5 * DT
    assert estimate_lag(hand, same, DT).stderr_s != estimate_lag(hand, same, DT).stderr_s  # NaN without segments


@pytest.mark.parametrize("hand, box", [(np.ones(600), np.ones(600)), (np.full(600, np.nan), np.full(600, np.nan)),
                                       (np.arange(600.0), np.full(600, 2.0)), (np.ones(50), np.ones(50))])
def test_junk_is_refused(hand, box):
    with pytest.raises(DataError, match="cannot estimate"):
        estimate_lag(hand, box, DT)


def test_bad_arguments_are_refused():
    h = np.random.default_rng(0).random(600)
    with pytest.raises(DataError, match="one length"):
        estimate_lag(h, h[:-1], DT)
    with pytest.raises(DataError, match="taus_s"):
        estimate_lag(h, h, DT, taus_s=(-0.1,))
    with pytest.raises(DataError, match="dt"):
        first_order_lag(h, 0.1, 0.0)
