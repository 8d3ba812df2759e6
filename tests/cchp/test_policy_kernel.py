"""NetStepper (the numpy step kernel) against the torch decoder, frame by frame; no context-sized allocation."""

import tracemalloc

import numpy as np
import pytest
import torch

from cchp.data import Normaliser
from cchp.features import N_FEATURES, FeatureStream
from cchp.model import CCHP, RANP, CCHPConfig
from cchp.policy import NetStepper

TINY = dict(hidden=16, d_z=4, f_hand=(16, 8), f_phi=(16,), f_y=(16, 8), key_dim=8)


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    torch.set_num_threads(1)


def _model(make, seed=0, **over):
    torch.manual_seed(seed)
    m = make(CCHPConfig(**{**TINY, **over}))
    if m.net.ridge_w0 is not None:  # a learned prior map (zeros at init would test nothing)
        with torch.no_grad():
            m.net.ridge_w0.normal_(0.0, 0.3)
    rng = np.random.default_rng(seed)
    m.norm = Normaliser(rng.normal(0, 0.1, N_FEATURES).astype(np.float32),
                        rng.uniform(0.05, 2.0, N_FEATURES).astype(np.float32),
                        rng.uniform(0.05, 0.3, 6).astype(np.float32), clip=3.0)
    return m


def _walk(rng, n):
    base = rng.normal([0.3, 0.0, 0.2], 0.05, (1, 21, 3))
    return (base + np.cumsum(rng.normal(0, 0.01, (n, 1, 3)), 0)).astype(np.float32)


def _context(rng, k=3, n=20):
    return [(_walk(rng, n), rng.normal(0, 0.1, (n, 6)).astype(np.float32)) for _ in range(k)]


def _torch_steps(m, ctx, x, z=None):
    """The torch decoder one frame at a time: (n, 6) twists (m/s, rad/s) and (n, L) attention weights."""
    net, norm = m.net, m.norm
    with torch.no_grad():
        enc = m.encode(ctx)
        z = enc.prior[0] if z is None else torch.from_numpy(z)[None]
        state = (torch.zeros(1, net.config.hidden), torch.zeros(1, net.config.hidden))
        y_prev, stream, out, att, seen = torch.zeros(1, 6), FeatureStream(m.rate_hz), [], [], []
        for f in x:
            feat = torch.from_numpy(norm.feat(stream.push(f)))[None]
            seen.append(feat)
            state = net.cell_step(net.feat_proj(feat), y_prev, state)
            r, w = net.attend(net.keys_of(state[0]), enc)
            if net.ridge is not None:  # the ridge read-out of all frames so far, the last one's
                r = torch.cat([r, (net.ridge_features(torch.stack(seen, 1)) @ enc.ridge_w)[:, -1]], 1)
            mu, _ = net.head(r, state[0], z)
            y_prev = mu if net.config.autoregressive else y_prev
            out.append(norm.y_out(mu[0].numpy()))
            att.append(w[0].numpy())
    return np.stack(out), np.stack(att)


def _close(a, b):
    np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-4 * float(np.abs(b).max()))


@pytest.mark.parametrize("make, over", [
    (CCHP, {}),
    (RANP, dict(autoregressive=False)),
    (CCHP, dict(key_dim=None)),
    (CCHP, dict(f_hand=(12,), f_y=(10,))),
    (CCHP, dict(f_hand=(16, 12, 8, 6), f_y=(16, 12, 8))),
    (CCHP, dict(ridge_dim=None)),
    (RANP, dict(autoregressive=False, ridge_dim=None)),
    (CCHP, dict(ridge_dim=3, ridge_taps=4, ridge_stride=5)),  # reach 16 frames
    (CCHP, dict(ridge_dim=3, ridge_taps=1, ridge_stride=1)),
    (CCHP, dict(ridge_prior=False, ridge_residual=False)),  # the round 4 read-out
    (CCHP, dict(ridge_ref_steps=25.0)),  # the prior worth 25 steps against this 60-step context
    (RANP, dict(autoregressive=False, ridge_prior=False, ridge_residual=False)),
])
def test_stepper_equals_the_torch_decoder_frame_by_frame(make, over):
    rng = np.random.default_rng(1)
    m = _model(make, **over)
    ctx, x = _context(rng), _walk(rng, 40)
    x[10:13, 7] = np.nan  # a missing fingertip, held by the feature stream
    st = NetStepper(m, ctx)
    ref, att = _torch_steps(m, ctx, x)
    got = np.stack([st.step(f) for f in x])
    assert got.shape == (40, 6) and got.dtype == np.float64
    _close(got, ref)
    np.testing.assert_allclose(st.last_attention, att[-1], rtol=1e-4, atol=1e-7)
    assert st.last_attention.shape == (60,) and np.isclose(st.last_attention.sum(), 1.0, atol=1e-5)


def test_reset_repeats_the_interaction_exactly():
    rng = np.random.default_rng(2)
    m = _model(CCHP)
    ctx, x = _context(rng), _walk(rng, 25)
    st = NetStepper(m, ctx)
    first = np.stack([st.step(f) for f in x])
    st.reset()
    assert st.last_attention is None
    np.testing.assert_array_equal(np.stack([st.step(f) for f in x]), first)


def test_sampled_z_matches_the_decoder_with_that_z_and_changes_at_reset():
    rng = np.random.default_rng(3)
    m = _model(CCHP)
    ctx, x = _context(rng), _walk(rng, 20)
    st = NetStepper(m, ctx, z_mode="sample", seed=7)
    z1 = st.z.copy()
    _close(np.stack([st.step(f) for f in x]), _torch_steps(m, ctx, x, z1)[0])
    st.reset()
    assert not np.allclose(st.z, z1)
    _close(np.stack([st.step(f) for f in x]), _torch_steps(m, ctx, x, st.z.copy())[0])


def test_large_scores_take_the_max_shift_and_stay_exact():
    """Keys and queries scaled up so that scores pass exp's float32 range (88): the max shift must be taken."""
    rng = np.random.default_rng(4)
    m = _model(CCHP)
    with torch.no_grad():
        m.net.key.weight.mul_(200.0)
    ctx, x = _context(rng), _walk(rng, 20)
    st = NetStepper(m, ctx)
    ref, _ = _torch_steps(m, ctx, x)
    got, top = [], []
    for f in x:
        got.append(st.step(f))
        top.append(np.max(st._q @ st.KT))  # this frame's largest score (the query is the kernel's own buffer)
    assert min(top) > 100.0
    got = np.stack(got)
    assert np.all(np.isfinite(got))
    _close(got, ref)


def test_bad_z_mode_is_a_clear_error():
    from cchp.core.errors import DataError

    with pytest.raises(DataError, match="z_mode"):
        NetStepper(_model(CCHP), _context(np.random.default_rng(0)), z_mode="median")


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
    m = _model(CCHP)
    ctx, x = _context(rng, k=30, n=200), _walk(rng, 30)  # L = 6000 steps: one float32 (L,) array is 24 kB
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
    from cchp.policy import _score_bound

    rng = np.random.default_rng(6)
    w_q = rng.normal(0, scale / 8, (16, 8)).astype(np.float32)
    keys = rng.normal(0, 2.0, (500, 8)).astype(np.float32)
    h = np.sign(rng.normal(size=(4000, 16))).astype(np.float32)
    assert np.abs((h @ w_q) @ keys.T).max() <= _score_bound(w_q, keys)
