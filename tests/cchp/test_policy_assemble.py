"""The one assembly point of an online policy (cchp.policy.assemble): the same checks on every path."""

from __future__ import annotations

import numpy as np
import pytest

from cchp.checkpoint import load_model
from cchp.core.errors import DataError
from cchp.policy import OnlinePolicy, SafetyConfig
from cchp.policy.assemble import MissingContext, UserContext, build_policy, check_policy_inputs


@pytest.fixture(scope="module")
def cchp_model():
    return load_model("default")


def _clips(n: int = 2, frames: int = 40) -> list:
    rng = np.random.default_rng(0)
    base = np.array([[0.1 * (k % 5), 0.02 * (k // 5), 0.3] for k in range(21)], np.float32)
    return [(base + rng.normal(0, 0.002, (frames, 21, 3)).astype(np.float32),
             rng.normal(0, 0.02, (frames, 6)).astype(np.float32)) for _ in range(n)]


def test_a_context_model_needs_a_context_of_clips_at_its_rate(cchp_model):
    with pytest.raises(MissingContext, match="needs a context"):
        build_policy(cchp_model, None)
    with pytest.raises(DataError, match="has no clips"):
        check_policy_inputs(cchp_model, UserContext([], cchp_model.rate_hz))
    with pytest.raises(DataError, match="15 Hz but the model reads 30 Hz"):
        build_policy(cchp_model, UserContext(_clips(), 15.0))


def test_the_policy_runs_at_the_models_rate_within_the_given_limits(cchp_model):
    policy = build_policy(cchp_model, UserContext(_clips(), 30.0, "U1"), SafetyConfig(max_linear=0.1, rate_hz=60.0))
    assert isinstance(policy, OnlinePolicy)
    assert policy.config.rate_hz == cchp_model.rate_hz == 30.0 and policy.config.max_linear == 0.1
    out = policy.step(_clips(1, 1)[0][0][0])
    assert out.shape == (6,) and np.all(np.isfinite(out)) and np.linalg.norm(out[:3]) <= 0.1


def test_a_context_free_model_ignores_the_context():
    mc = load_model("mc-default")
    assert not mc.uses_context
    check_policy_inputs(mc, None)
    check_policy_inputs(mc, UserContext(_clips(), 15.0))  # not read, so not checked
    assert isinstance(build_policy(mc, None), OnlinePolicy)
