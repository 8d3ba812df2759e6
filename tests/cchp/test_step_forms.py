"""Every form of the CCHP decoder step against the one definition (cchp.model.decoder_step), in one place.

- the step itself is torch's LSTMCell arithmetic, bit for bit (float32), so evaluation kept its numbers;
- the encoder recurrence with its hand-written backward (cchp.model.recurrence) == stepping ``step.cell``
  with autograd: values and every gradient (float64), a gradcheck, the no-grad path, a supplied trace;
- the teacher-forced twists (``step.fed_twists``) == the decoder's own fed-back twists, and the trace they
  keep == the recurrence under those twists (float64);
- the numpy online kernel (cchp.model.NetStepper) == the torch step, frame by frame (float32).
"""

import importlib.util
import pathlib

import numpy as np
import pytest
import torch

from cchp.features.hand import N_FEATURES, FeatureStream
from cchp.model import CCHP, RANP, CCHPConfig, CCHPNet, Encoded, NetStepper
from cchp.model import decoder_step as step, recurrence
from cchp.model.net import shift

SMALL = dict(hidden=16, d_z=4, f_phi=(16,), f_y=(16, 8), key_dim=8)
_spec = importlib.util.spec_from_file_location("forms_toy_clips", pathlib.Path(__file__).with_name("toy_clips.py"))
toy = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(toy)

TINY = toy.TINY_NET


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    torch.set_num_threads(1)


# the step is LSTMCell's arithmetic ------------------------------------------------------------------

def _old_cell(net, proj, y_prev, state):
    """The cell as CCHP stepped it before the step was written once: f_hand, then torch's nn.LSTMCell."""
    e = torch.relu(proj + torch.nn.functional.linear(state[0], net.f_hand[0].weight[:, net.config.n_features:]))
    e = net.f_hand[2:](e)
    inp = torch.cat([e, y_prev], dim=1) if net.config.autoregressive else e
    return net.cell(inp, state)


@pytest.mark.parametrize("autoregressive", [True, False])
def test_the_step_is_torch_lstm_cell_bit_for_bit(autoregressive):
    torch.manual_seed(0)
    net = CCHPNet(CCHPConfig(autoregressive=autoregressive))
    w = net.step_weights()
    proj, y = net.feat_proj(torch.randn(32, N_FEATURES)), torch.randn(32, 6)
    state = (torch.randn(32, 128).tanh(), torch.randn(32, 128))
    with torch.no_grad():
        h, c, layers, gates, tc = step.cell(w, proj, y, state)
        h0, c0 = _old_cell(net, proj, y, state)
    assert torch.equal(h, h0) and torch.equal(c, c0)
    assert len(layers) == 3 and torch.equal(tc, torch.tanh(c)) and torch.equal(h, gates[3] * tc)


# the encoder recurrence (hand-written backward) ---------------------------------------------------

def _stepped(net, feat, y_prev):
    """f_enc as the plain loop of the one cell definition (autograd does the backward)."""
    n, w = feat.shape[0], net.step_weights()
    state = (feat.new_zeros(n, net.config.hidden), feat.new_zeros(n, net.config.hidden))
    hs = []
    for p_t, y_t in zip(net.feat_proj(feat).unbind(1), y_prev.unbind(1)):
        state = step.cell(w, p_t, y_t, state)[:2]
        hs.append(state[0])
    return torch.stack(hs, 1)


def _run(net, fn, feat, y_prev, weight):
    net.zero_grad()
    feat.grad = None
    h = fn(feat, y_prev)
    (h * weight).sum().backward()
    grads = {k: p.grad.clone() for k, p in net.named_parameters() if p.grad is not None}
    return h.detach(), feat.grad.clone(), grads


@pytest.mark.parametrize("f_hand", [(16, 8, 4), (12,), (16, 8, 8, 6)])
@pytest.mark.parametrize("autoregressive", [True, False])
def test_recurrence_values_and_every_gradient_equal_the_stepped_cell(f_hand, autoregressive):
    torch.manual_seed(0)
    net = CCHPNet(CCHPConfig(**SMALL, f_hand=f_hand, autoregressive=autoregressive)).double()
    feat = torch.randn(5, 13, net.config.n_features, dtype=torch.float64, requires_grad=True)
    y_prev = shift(torch.randn(5, 13, 6, dtype=torch.float64))
    weight = torch.randn(5, 13, 16, dtype=torch.float64)
    ref = _run(net, lambda f, y: _stepped(net, f, y), feat, y_prev, weight)
    new = _run(net, net.encode_prev, feat, y_prev, weight)
    torch.testing.assert_close(new[0], ref[0], rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(new[1], ref[1], rtol=1e-10, atol=1e-12)
    assert sorted(new[2]) == sorted(ref[2]) and len(ref[2]) > 5
    for k in ref[2]:
        torch.testing.assert_close(new[2][k], ref[2][k], rtol=1e-10, atol=1e-12, msg=k)


def test_gradcheck_on_the_recurrence_itself():
    torch.manual_seed(1)
    d = dict(dtype=torch.float64, requires_grad=True)
    n, t, h, l1, e = 2, 4, 3, 5, 2
    args = (torch.randn(n, t, l1, **d), torch.randn(n, t, 4 * h, **d), torch.randn(l1 + 4 * h, h, **d),
            torch.randn(4 * h, e, **d))
    hand = [(torch.randn(e, l1, **d), torch.randn(e, **d))]
    assert torch.autograd.gradcheck(lambda *a: recurrence.encoder_recurrence(*a[:4], [(a[4], a[5])]),
                                    (*args, *hand[0]))


def test_no_grad_recurrence_gives_the_same_states_and_float32_stays_close():
    torch.manual_seed(2)
    net = CCHPNet(CCHPConfig(**SMALL, f_hand=(16, 8)))
    feat, y_prev = torch.randn(4, 9, net.config.n_features), shift(torch.randn(4, 9, 6))
    with torch.no_grad():
        a = net.encode_prev(feat, y_prev)
        ref = _stepped(net, feat, y_prev)
    b = net.encode_prev(feat.requires_grad_(), y_prev)
    assert a.shape == (4, 9, 16) and not a.requires_grad and b.requires_grad
    torch.testing.assert_close(a, b.detach(), rtol=0, atol=0)
    torch.testing.assert_close(a, ref, rtol=1e-5, atol=1e-6)


def _recurrence_args(net, feat, y_prev):
    """The arguments CCHPNet.encode_prev hands to the recurrence."""
    cell, e_dim = net.cell, net.config.f_hand[-1]
    gates_in = torch.nn.functional.linear(y_prev, cell.weight_ih[:, e_dim:], cell.bias_ih + cell.bias_hh)
    hand = [(m.weight, m.bias) for m in net.f_hand[2:] if isinstance(m, torch.nn.Linear)]
    w_state = net.f_hand[0].weight[:, net.config.n_features:]
    return net.feat_proj(feat), gates_in, torch.cat([w_state, cell.weight_hh]), cell.weight_ih[:, :e_dim], hand


def test_a_supplied_trace_skips_the_forward_and_gives_the_same_values_and_gradients():
    torch.manual_seed(3)
    net = CCHPNet(CCHPConfig(**SMALL, f_hand=(16, 8, 4))).double()
    feat = torch.randn(4, 10, net.config.n_features, dtype=torch.float64, requires_grad=True)
    y_prev = shift(torch.randn(4, 10, 6, dtype=torch.float64))
    weight = torch.randn(4, 10, 16, dtype=torch.float64)
    ref = _run(net, net.encode_prev, feat, y_prev, weight)
    with torch.no_grad():
        trace = recurrence._forward(*_recurrence_args(net, feat, y_prev))
    calls = []
    real = recurrence._forward
    recurrence._forward = lambda *a: calls.append(1) or real(*a)
    try:
        new = _run(net, lambda f, y: net.encode_prev(f, y, trace), feat, y_prev, weight)
    finally:
        recurrence._forward = real
    assert calls == []  # the loop did not run again
    torch.testing.assert_close(new[0], ref[0], rtol=0, atol=0)
    torch.testing.assert_close(new[1], ref[1], rtol=1e-12, atol=1e-14)
    for k in ref[2]:
        torch.testing.assert_close(new[2][k], ref[2][k], rtol=1e-12, atol=1e-14, msg=k)


# the teacher-forced twists -------------------------------------------------------------------------

def _case(seed, **over):
    torch.set_default_dtype(torch.float64)
    try:
        torch.manual_seed(seed)
        net = CCHPNet(CCHPConfig(**{**TINY, **over}))
        with torch.no_grad():  # move the weights off their init so every term matters
            for p in net.parameters():
                p.add_(0.3 * torch.randn_like(p))
        b, t_len, length = 16, 11, 19
        feat, y = torch.randn(b, t_len, net.config.n_features), torch.randn(b, t_len, 6)
        h_c, y_c, mask = torch.randn(b, length, net.config.hidden), torch.randn(b, length, 6), torch.ones(b, length)
        mask[1, 7:] = 0.0
        ctx = Encoded(h_c, net.keys_of(h_c), y_c, mask)
        if net.ridge is not None:
            ctx.ridge_w = torch.randn(b, net.config.ridge_width + 1, 6)
        return net, feat, y, ctx, torch.randn(b, net.config.d_z)
    finally:
        torch.set_default_dtype(torch.float32)


@pytest.mark.parametrize("p_tf", [0.0, 0.3, 0.9, 1.0])
@pytest.mark.parametrize("over", [{}, {"ridge_dim": None}, {"ridge_residual": False, "ridge_prior": False},
                                  {"key_dim": None}, {"f_y": (16,)}])
def test_fed_twists_equal_the_decoder_loop(p_tf, over):
    net, feat, y, ctx, z = _case(0, **over)
    with torch.no_grad():
        w = net.step_weights()
        ref = step.decoder_loop(w, net.feat_proj(feat), ctx, z, net.ridge_readout(feat, ctx), y, p_tf,
                                torch.Generator().manual_seed(4))["fed"]
        new = step.fed_twists(net, feat, ctx, z, y, p_tf, torch.Generator().manual_seed(4))
    assert new.shape == ref.shape == y.shape and not new.requires_grad
    torch.testing.assert_close(new, ref, rtol=1e-10, atol=1e-12)
    assert torch.equal(new[:, 0], torch.zeros_like(new[:, 0]))
    if p_tf == 1.0:
        assert torch.equal(new[:, 1:], y[:, :-1])
    if p_tf == 0.0:  # the model's own means, fed back
        own = net.decode(feat, ctx, z)[0]
        torch.testing.assert_close(new[:, 1:], own[:, :-1], rtol=1e-10, atol=1e-12)


def test_fed_twists_refuse_ranp():
    net, feat, y, ctx, z = _case(1, autoregressive=False)
    with pytest.raises(ValueError, match="autoregressive"):
        step.fed_twists(net, feat, ctx, z, y, 0.5)


@pytest.mark.parametrize("p_tf", [0.0, 0.6])
def test_the_kept_trace_is_the_recurrence_under_the_fed_twists(p_tf):
    net, feat, y, ctx, z = _case(2, f_hand=(16, 8, 4))
    with torch.no_grad():
        fed, trace = step.fed_twists(net, feat, ctx, z, y, p_tf, torch.Generator().manual_seed(5), keep=True)
        alone = step.fed_twists(net, feat, ctx, z, y, p_tf, torch.Generator().manual_seed(5))
        ref = recurrence._forward(*_recurrence_args(net, feat, fed))
    assert torch.equal(fed, alone)
    assert len(trace.e) == len(ref.e) == 3
    for name in ("hs", "act", "c", "tc"):
        torch.testing.assert_close(getattr(trace, name), getattr(ref, name), rtol=1e-10, atol=1e-12, msg=name)
    for a, b in zip(trace.e, ref.e):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)


# the numpy online kernel ----------------------------------------------------------------------------

def _torch_steps(m, ctx, x, z=None):
    """The one step definition one frame at a time: (n, 6) twists (m/s, rad/s) and (n, L) attention weights."""
    net, norm = m.net, m.norm
    with torch.no_grad():
        enc = m.encode(ctx)
        w = net.step_weights()
        kt, bias = step.attention_parts(enc)
        z = enc.prior[0] if z is None else torch.from_numpy(z)[None]
        state = (torch.zeros(1, net.config.hidden), torch.zeros(1, net.config.hidden))
        y_prev, stream, out, att, seen = torch.zeros(1, 6), FeatureStream(m.rate_hz), [], [], []
        for f in x:
            feat = torch.from_numpy(norm.feat(stream.push(f)))[None]
            seen.append(feat)
            state = step.cell(w, net.feat_proj(feat), y_prev, state)[:2]
            r, weights = step.attend(step.keys(w.key, state[0])[:, None, :], kt, bias, enc.y)
            r = r[:, 0]
            if net.ridge is not None:  # the ridge read-out of all frames so far, the last one's
                r = torch.cat([r, (net.ridge_features(torch.stack(seen, 1)) @ enc.ridge_w)[:, -1]], 1)
            mu, _ = step.heads(w, r, state[0], z)
            y_prev = mu if net.config.autoregressive else y_prev
            out.append(norm.y_out(mu[0].numpy()))
            att.append(weights[0, 0].numpy())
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
    (CCHP, dict(ridge_prior=False, ridge_residual=False)),  # the read-out without prior and residual
    (CCHP, dict(ridge_ref_steps=25.0)),  # the prior worth 25 steps against this 60-step context
    (RANP, dict(autoregressive=False, ridge_taps=4, ridge_stride=2)),
    (RANP, dict(autoregressive=False, ridge_prior=False, ridge_residual=False)),
])
def test_stepper_equals_the_torch_step_frame_by_frame(make, over):
    rng = np.random.default_rng(1)
    m = toy.random_net_model(make, **over)
    ctx, x = toy.random_context(rng), toy.walk(rng, 40)
    x[10:13, 7] = np.nan  # a missing fingertip, held by the feature stream
    st = NetStepper(m, ctx)
    ref, att = _torch_steps(m, ctx, x)
    got = np.stack([st.step(f) for f in x])
    assert got.shape == (40, 6) and got.dtype == np.float64
    _close(got, ref)
    np.testing.assert_allclose(st.last_attention, att[-1], rtol=1e-4, atol=1e-7)
    assert st.last_attention.shape == (60,) and np.isclose(st.last_attention.sum(), 1.0, atol=1e-5)
    # and the step loop is the whole-clip decoder
    _close(m.predict(x, ctx), ref)


def test_sampled_z_matches_the_torch_step_with_that_z_and_changes_at_reset():
    rng = np.random.default_rng(3)
    m = toy.random_net_model(CCHP)
    ctx, x = toy.random_context(rng), toy.walk(rng, 20)
    st = NetStepper(m, ctx, z_mode="sample", seed=7)
    z1 = st.z.copy()
    _close(np.stack([st.step(f) for f in x]), _torch_steps(m, ctx, x, z1)[0])
    st.reset()
    assert not np.allclose(st.z, z1)
    _close(np.stack([st.step(f) for f in x]), _torch_steps(m, ctx, x, st.z.copy())[0])


def test_large_scores_take_the_max_shift_and_stay_exact():
    """Keys and queries scaled up so that scores pass exp's float32 range (88): the max shift must be taken."""
    rng = np.random.default_rng(4)
    m = toy.random_net_model(CCHP)
    with torch.no_grad():
        m.net.key.weight.mul_(200.0)
    ctx, x = toy.random_context(rng), toy.walk(rng, 20)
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
