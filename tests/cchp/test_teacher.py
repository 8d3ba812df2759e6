"""The fast no-grad teacher-forcing pass == the decoder's own fed-back twists (float64)."""

import pytest
import torch

from cchp.model import CCHPConfig, CCHPNet, Encoded
from cchp.teacher import fed_twists

SMALL = dict(hidden=16, d_z=4, f_hand=(16, 8), f_phi=(16,), f_y=(16, 8), key_dim=8)


def _case(seed, **over):
    torch.set_default_dtype(torch.float64)
    try:
        return _make(seed, **over)
    finally:
        torch.set_default_dtype(torch.float32)


def _make(seed, **over):
    torch.manual_seed(seed)
    net = CCHPNet(CCHPConfig(**{**SMALL, **over}))
    with torch.no_grad():  # move the weights off their init so every term matters
        for p in net.parameters():
            p.add_(0.3 * torch.randn_like(p))
    b, t_len, length = 16, 11, 19
    feat, y = torch.randn(b, t_len, net.config.n_features), torch.randn(b, t_len, 6)
    h_c, y_c, mask = torch.randn(b, length, net.config.hidden), torch.randn(b, length, 6), torch.ones(b, length)
    mask[1, 7:] = 0.0
    ctx = Encoded(h_c, net.keys_of(h_c), y_c, mask)
    if net.ridge is not None:
        ctx.ridge_w = torch.randn(b, net.config.ridge_dim + 1, 6)
    return net, feat, y, ctx, torch.randn(b, net.config.d_z)


@pytest.mark.parametrize("p_tf", [0.0, 0.3, 0.9, 1.0])
@pytest.mark.parametrize("over", [{}, {"ridge_dim": None}, {"ridge_residual": False, "ridge_prior": False},
                                  {"key_dim": None}, {"f_y": (16,)}])
def test_fed_twists_equal_the_decoder_loop(p_tf, over):
    net, feat, y, ctx, z = _case(0, **over)
    with torch.no_grad():
        ref = net._decode_loop(feat, ctx, z, y, p_tf, torch.Generator().manual_seed(4), False)[3]
        new = fed_twists(net, feat, ctx, z, y, p_tf, torch.Generator().manual_seed(4))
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
        fed_twists(net, feat, ctx, z, y, 0.5)


@pytest.mark.parametrize("p_tf", [0.0, 0.6])
def test_the_kept_trace_is_the_recurrence_under_the_fed_twists(p_tf):
    from cchp import recurrence

    net, feat, y, ctx, z = _case(2, f_hand=(16, 8, 4))
    with torch.no_grad():
        fed, trace = fed_twists(net, feat, ctx, z, y, p_tf, torch.Generator().manual_seed(5), keep=True)
        alone = fed_twists(net, feat, ctx, z, y, p_tf, torch.Generator().manual_seed(5))
        cell, e_dim = net.cell, net.config.f_hand[-1]
        gates_in = torch.nn.functional.linear(fed, cell.weight_ih[:, e_dim:], cell.bias_ih + cell.bias_hh)
        hand = [(m.weight, m.bias) for m in net.f_hand[2:] if isinstance(m, torch.nn.Linear)]
        ref = recurrence._forward(net.feat_proj(feat), gates_in, torch.cat([net.state_weight(), cell.weight_hh]),
                                  cell.weight_ih[:, :e_dim], hand)
    assert torch.equal(fed, alone)
    assert len(trace.e) == len(ref.e) == 3
    for name in ("hs", "act", "c", "tc"):
        torch.testing.assert_close(getattr(trace, name), getattr(ref, name), rtol=1e-10, atol=1e-12, msg=name)
    for a, b in zip(trace.e, ref.e):
        torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)
