"""The encoder recurrence with its hand-written backward == stepping the cell with autograd."""

import pytest
import torch

from cchp.model import CCHPConfig, CCHPNet, _shift

SMALL = dict(hidden=16, d_z=4, f_phi=(16,), f_y=(16, 8), key_dim=8)


def _stepped(net, feat, y_prev):
    """f_enc written as the plain loop of cell_step (autograd does the backward)."""
    n = feat.shape[0]
    state = (feat.new_zeros(n, net.config.hidden), feat.new_zeros(n, net.config.hidden))
    hs = []
    for p_t, y_t in zip(net.feat_proj(feat).unbind(1), y_prev.unbind(1)):
        state = net.cell_step(p_t, y_t, state)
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
def test_values_and_every_gradient_equal_autograd(f_hand, autoregressive):
    torch.manual_seed(0)
    net = CCHPNet(CCHPConfig(**SMALL, f_hand=f_hand, autoregressive=autoregressive)).double()
    feat = torch.randn(5, 13, net.config.n_features, dtype=torch.float64, requires_grad=True)
    y_prev = _shift(torch.randn(5, 13, 6, dtype=torch.float64))
    weight = torch.randn(5, 13, 16, dtype=torch.float64)
    ref = _run(net, lambda f, y: _stepped(net, f, y), feat, y_prev, weight)
    new = _run(net, net.encode_prev, feat, y_prev, weight)
    torch.testing.assert_close(new[0], ref[0], rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(new[1], ref[1], rtol=1e-10, atol=1e-12)
    assert sorted(new[2]) == sorted(ref[2]) and len(ref[2]) > 5
    for k in ref[2]:
        torch.testing.assert_close(new[2][k], ref[2][k], rtol=1e-10, atol=1e-12, msg=k)


def test_gradcheck_on_the_function_itself():
    from cchp.recurrence import encoder_recurrence

    torch.manual_seed(1)
    d = dict(dtype=torch.float64, requires_grad=True)
    n, t, h, l1, e = 2, 4, 3, 5, 2
    args = (torch.randn(n, t, l1, **d), torch.randn(n, t, 4 * h, **d), torch.randn(l1 + 4 * h, h, **d),
            torch.randn(4 * h, e, **d))
    hand = [(torch.randn(e, l1, **d), torch.randn(e, **d))]
    assert torch.autograd.gradcheck(lambda *a: encoder_recurrence(*a[:4], [(a[4], a[5])]), (*args, *hand[0]))


def test_no_grad_path_gives_the_same_states_and_float32_stays_close():
    torch.manual_seed(2)
    net = CCHPNet(CCHPConfig(**SMALL, f_hand=(16, 8)))
    feat, y_prev = torch.randn(4, 9, net.config.n_features), _shift(torch.randn(4, 9, 6))
    with torch.no_grad():
        a = net.encode_prev(feat, y_prev)
        ref = _stepped(net, feat, y_prev)
    b = net.encode_prev(feat.requires_grad_(), y_prev)
    assert a.shape == (4, 9, 16) and not a.requires_grad and b.requires_grad
    torch.testing.assert_close(a, b.detach(), rtol=0, atol=0)
    torch.testing.assert_close(a, ref, rtol=1e-5, atol=1e-6)


def test_a_supplied_trace_skips_the_forward_and_gives_the_same_values_and_gradients():
    from cchp import recurrence

    torch.manual_seed(3)
    net = CCHPNet(CCHPConfig(**SMALL, f_hand=(16, 8, 4))).double()
    feat = torch.randn(4, 10, net.config.n_features, dtype=torch.float64, requires_grad=True)
    y_prev = _shift(torch.randn(4, 10, 6, dtype=torch.float64))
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


def _recurrence_args(net, feat, y_prev):
    """The arguments CCHPNet.encode_prev hands to the recurrence."""
    cell, e_dim = net.cell, net.config.f_hand[-1]
    gates_in = torch.nn.functional.linear(y_prev, cell.weight_ih[:, e_dim:], cell.bias_ih + cell.bias_hh)
    hand = [(m.weight, m.bias) for m in net.f_hand[2:] if isinstance(m, torch.nn.Linear)]
    return (net.feat_proj(feat), gates_in, torch.cat([net.state_weight(), cell.weight_hh]),
            cell.weight_ih[:, :e_dim], hand)
