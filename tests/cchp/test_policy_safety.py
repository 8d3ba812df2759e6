"""OnlinePolicy + safety filter: limits under fuzzed input, stops, clear errors on wrong shapes."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cchp.model import MotionCloning, MotionCloningParams
from cchp.core.errors import DataError, SafetyError
from cchp.model import CCHP, CCHPConfig
from cchp.policy.online import OnlinePolicy
from cchp.policy.safety import SafetyConfig, SafetyFilter

TINY = dict(hidden=16, d_z=4, f_hand=(16, 8), f_phi=(16,), f_y=(16, 8), key_dim=8)
EYE = tuple(map(tuple, np.eye(3)))


def _hand(seed=0):
    return np.random.default_rng(seed).normal([0.3, 0, 0.2], 0.05, (21, 3))


@pytest.fixture(scope="module")
def cchp_policy():
    rng = np.random.default_rng(0)
    ctx = [(rng.normal(0.3, 0.05, (10, 21, 3)).astype(np.float32), rng.normal(0, 0.2, (10, 6)).astype(np.float32))]
    return OnlinePolicy(CCHP(CCHPConfig(**TINY)), ctx)


def _within(tw, cfg):
    return (tw.shape == (6,) and np.all(np.isfinite(tw)) and np.linalg.norm(tw[:3]) <= cfg.max_linear
            and np.linalg.norm(tw[3:]) <= cfg.max_angular)


frames = arrays(np.float64, (21, 3), elements=st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.floats(-1.0, 1.0), st.just(np.nan)))


@settings(max_examples=150, deadline=None)
@given(st.lists(frames, min_size=1, max_size=6))
def test_fuzzed_frames_never_exceed_limits(cchp_policy, seq):
    cchp_policy.reset()
    for f in seq:
        assert _within(cchp_policy.step(f), cchp_policy.config)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-1e6, 1e6), min_size=1, max_size=4), st.floats(1e-3, 0.5))
def test_huge_gain_is_clamped_and_accel_limited(gains, amp):
    mc = MotionCloning(MotionCloningParams(EYE, 1e4, EYE, 1e4))
    pol = OnlinePolicy(mc)
    cfg = pol.config
    prev = np.zeros(6)
    base = _hand()
    for i, g in enumerate(gains):
        tw = pol.step(base + amp * np.sin(g) * (i + 1))
        assert _within(tw, cfg)
        assert np.linalg.norm(tw[:3] - prev[:3]) <= cfg.max_linear_acc / cfg.rate_hz + 1e-9
        assert np.linalg.norm(tw[3:] - prev[3:]) <= cfg.max_angular_acc / cfg.rate_hz + 1e-9
        prev = tw


@pytest.mark.parametrize("bad", [np.zeros((20, 3)), np.zeros(63), np.zeros((21, 3, 1)), [[1, 2], [3]], "hand"])
def test_wrong_shape_raises_and_stops(cchp_policy, bad):
    with pytest.raises(DataError, match=r"\(21, 3\)"):
        cchp_policy.step(bad)
    assert cchp_policy.status == "malformed"
    assert np.all(cchp_policy.safety.last == 0)


def test_inf_or_far_input_stops_at_once():
    pol = OnlinePolicy(MotionCloning(MotionCloningParams(EYE, 50.0, EYE, 50.0)))
    for i in range(5):
        pol.step(_hand() + 0.01 * i)
    bad = _hand()
    bad[3, 1] = np.inf
    assert np.all(pol.step(bad) == 0) and pol.status == "malformed"
    assert np.all(pol.step(_hand() + 100.0) == 0)


def test_hand_lost_past_timeout_stops():
    pol = OnlinePolicy(MotionCloning(MotionCloningParams(EYE, 50.0, EYE, 50.0)), safety=SafetyConfig(hand_timeout_s=0.1))
    for i in range(10):
        moving = pol.step(_hand() + 0.01 * i)
    assert np.linalg.norm(moving) > 0
    lost = np.full((21, 3), np.nan)
    out = [pol.step(lost) for _ in range(5)]
    assert pol.status == "hand-lost" and np.all(out[-1] == 0)
    assert np.linalg.norm(out[0][:3]) <= np.linalg.norm(moving[:3])  # braking, not jumping


def test_stale_timestamps_restart_from_rest():
    pol = OnlinePolicy(MotionCloning(MotionCloningParams(EYE, 50.0, EYE, 50.0)))
    for i in range(5):
        pol.step(_hand() + 0.01 * i, t_s=i / 30)
    assert np.all(pol.step(_hand(), t_s=4 / 30) == 0)  # time went backwards: malformed
    tw = pol.step(_hand() + 0.05, t_s=10.0)  # a long gap: a new interaction from rest
    assert np.linalg.norm(tw[:3]) <= pol.config.max_linear_acc / pol.config.rate_hz + 1e-9


def test_limits_above_kinova_are_refused():
    with pytest.raises(SafetyError, match="Kinova"):
        SafetyConfig(max_linear=0.6)
    with pytest.raises(SafetyError):
        SafetyConfig(max_angular=2.0)


def test_filter_nan_raw_is_stop():
    f = SafetyFilter()
    f.apply(np.full(6, 0.01), 1 / 30)
    assert np.all(f.apply(np.array([np.nan] * 6), 1 / 30) == 0)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 25), min_size=0, max_size=3).filter(lambda s: tuple(s) != (21, 3)))
def test_fuzzed_wrong_shapes_raise_a_clear_error(cchp_policy, shape):
    with pytest.raises(DataError, match=r"\(21, 3\)"):
        cchp_policy.step(np.zeros(shape))
    assert np.all(cchp_policy.safety.last == 0)


def _reference_filter(raws, dts, cfg):
    """The limiter written with numpy vectors (clamp the twist, then its change, then the result again)."""
    def clamp(v, limit):
        n = np.linalg.norm(v)
        return v * (limit * (1.0 - 1e-9) / n) if n > limit else v

    last, outs = np.zeros(6), []
    for raw, dt in zip(raws, dts):
        if not np.all(np.isfinite(raw)):
            last = np.zeros(6)
        else:
            v, w = clamp(raw[:3], cfg.max_linear), clamp(raw[3:], cfg.max_angular)
            out = np.concatenate([last[:3] + clamp(v - last[:3], cfg.max_linear_acc * dt),
                                  last[3:] + clamp(w - last[3:], cfg.max_angular_acc * dt)])
            last = np.concatenate([clamp(out[:3], cfg.max_linear), clamp(out[3:], cfg.max_angular)])
        outs.append(last)
    return np.array(outs)


twists = arrays(np.float64, (6,), elements=st.one_of(st.floats(-3.0, 3.0), st.floats(-1e-3, 1e-3), st.just(np.nan)))


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(twists, st.sampled_from([1 / 30, 1e-3, 0.2])), min_size=1, max_size=12))
def test_filter_equals_the_vector_reference(seq):
    cfg = SafetyConfig()
    f = SafetyFilter(cfg)
    got = np.array([f.apply(raw, dt) for raw, dt in seq])
    ref = _reference_filter([r for r, _ in seq], [d for _, d in seq], cfg)
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-15)
    assert got.dtype == np.float64 and np.array_equal(f.last, got[-1])


def test_filter_output_is_a_fresh_array():
    f = SafetyFilter()
    out = f.apply(np.full(6, 0.01), 1 / 30)
    out[:] = 99.0
    assert np.all(f.last < 1.0)


def test_inf_beside_a_missing_palm_is_malformed_and_a_missing_palm_alone_is_hand_missing():
    pol = OnlinePolicy(MotionCloning(MotionCloningParams(EYE, 50.0, EYE, 50.0)))
    pol.step(_hand())
    f = _hand()
    f[5] = np.nan
    pol.step(f)
    assert pol.status == "hand-missing"
    f[9, 2] = -np.inf
    assert np.all(pol.step(f) == 0) and pol.status == "malformed"
    f[9, 2] = 0.1
    f[12, 0] = 6.0  # beyond max_abs_coord_m = 5 m
    assert np.all(pol.step(f) == 0) and pol.status == "malformed"
