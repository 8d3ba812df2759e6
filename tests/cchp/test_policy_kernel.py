"""NetStepper (the numpy step kernel): reset repeats an interaction, bad z modes, no context-sized allocation, the
score bound. (Its values against the torch step: tests/cchp/test_step_forms.py.)"""

import importlib.util
import pathlib
import tracemalloc

import numpy as np
import pytest
import torch

from cchp.features.hand import FeatureStream
from cchp.model import CCHP, NetStepper

_spec = importlib.util.spec_from_file_location("kernel_toy_clips", pathlib.Path(__file__).with_name("toy_clips.py"))
toy = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(toy)

@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    torch.set_num_threads(1)


def test_reset_repeats_the_interaction_exactly():
    rng = np.random.default_rng(2)
    m = toy.random_net_model(CCHP)
    ctx, x = toy.random_context(rng), toy.walk(rng, 25)
    st = NetStepper(m, ctx)
    first = np.stack([st.step(f) for f in x])
    st.reset()
    assert st.last_attention is None
    np.testing.assert_array_equal(np.stack([st.step(f) for f in x]), first)


def test_bad_z_mode_is_a_clear_error():
    from cchp.core.errors import DataError

    with pytest.raises(DataError, match="z_mode"):
        NetStepper(toy.random_net_model(CCHP), toy.random_context(np.random.default_rng(0)), z_mode="median")


class _FixedFeatures:
    """Stands in for FeatureStream (whose own temporaries are not the kernel's): the same features every frame."""

    def __init__(self, feat):
        self.feat = feat

    def push(self, frame):
        return self.feat

    def reset(self):
        pass


def test_a_step_allocates_nothing_of_the_context_size():
    """Scores, weights and read-out live in buffers: a kernel step's peak allocation is far below one (L,) array."""
    rng = np.random.default_rng(5)
    m = toy.random_net_model(CCHP)
    ctx, x = toy.random_context(rng, k=30, n=200), toy.walk(rng, 30)  # L = 6000 steps: one float32 (L,) array is 24 kB
    st = NetStepper(m, ctx)
    st.stream = _FixedFeatures(FeatureStream(m.rate_hz).push(x[0]))
    for f in x[:5]:
        st.step(f)
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        for f in x[5:]:
            st.step(f)
        peak = tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()
    assert st.KT.shape == (8, 6000)
    assert peak < 6000 * 4 / 2  # numpy's own small iterator buffers (~1 kB) only


@pytest.mark.parametrize("scale", [1.0, 30.0])
def test_score_bound_holds_for_every_hidden_state(scale):
    """|q . k| <= _score_bound for any h in (-1, 1)^H (the corners are the worst case of a linear form)."""
    from cchp.model.online_stepper import _score_bound

    rng = np.random.default_rng(6)
    w_q = rng.normal(0, scale / 8, (16, 8)).astype(np.float32)
    keys = rng.normal(0, 2.0, (500, 8)).astype(np.float32)
    h = np.sign(rng.normal(size=(4000, 16))).astype(np.float32)
    assert np.abs((h @ w_q) @ keys.T).max() <= _score_bound(w_q, keys)
