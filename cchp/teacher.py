"""The twists the decoder feeds back during training (teacher forcing), without grad.

A training step (:meth:`cchp.model.CCHPNet.loss`) first needs, for each
target step t, the twist fed back to step t + 1: the true one with
probability p_TF, else the model's own mean prediction. That is a
sequential no-grad pass of the whole decoder, and at p_TF = 0 it was the
largest part of a step; here it is written for speed, with the same values
as :meth:`CCHPNet.decode` (``tests/cchp/test_teacher.py``):

- the new h meets all its weights in one product (this step's attention
  query and its share of the first head layer, the next step's f_hand
  state part and LSTM recurrence), as in the online stepper;
- the parts of the first head layer that do not change within a step
  sequence (z's share and the bias) and that do not depend on h (the ridge
  read-out's share) are taken once for all steps;
- the heads run only at the steps where some row feeds back its own
  prediction, and give only their mean output (running them for just those
  rows was slower: gathering the rows' contexts costs more than it saves).

Shapes: B targets, T steps, L context steps, H hidden, Dk key size, G heads.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from cchp.recurrence import Trace


@torch.no_grad()
def fed_twists(net, feat: torch.Tensor, ctx, z: torch.Tensor, y_true: torch.Tensor, p_tf: float,
               generator: torch.Generator | None = None, keep: bool = False):
    """Twists fed back at each step (B, T, D_y): zeros at t = 0, then the true y_{t-1} with probability
    ``p_tf`` (one ``torch.rand(B, 1)`` draw per step when p_tf > 0), else the model's own mean at t - 1.

    feat (B, T, F), ctx a :class:`cchp.model.Encoded`, z (B, D_z), y_true (B, T, D_y); all normalised.
    With ``keep``, returns ``(twists, trace)``: the :class:`cchp.recurrence.Trace` of the encoder
    recurrence under these twists, for :meth:`cchp.model.CCHPNet.encode_prev` to reuse.
    """
    c = net.config
    if not c.autoregressive:
        raise ValueError("fed_twists is for the autoregressive decoder (CCHP); RANP feeds nothing back")
    b, t_len, _ = feat.shape
    hid, l1, gates = c.hidden, c.f_hand[0], 4 * c.hidden
    w = _weights(net)
    proj = net.feat_proj(feat)
    fixed = z @ w["head_z"] + w["head_b"]  # (B, G * O0)
    rl = net.ridge_readout(feat, ctx)  # (B, T, D_y) or None
    if rl is not None:
        fixed = fixed[:, None, :] + rl @ w["head_rl"]  # (B, T, G * O0)
    from cchp.model import attention_parts

    kt, bias = attention_parts(ctx)
    yt = ctx.y.transpose(1, 2).contiguous()  # (B, D_y, L)
    tr = Trace.empty(feat, t_len, b, hid, [l1] + [w_t.shape[1] for w_t, _ in w["hand"]])
    state_c = feat.new_zeros(b, hid)
    rec = feat.new_zeros(b, l1 + gates)
    y_prev = feat.new_zeros(b, c.d_y)
    out = feat.new_zeros(b, t_len, c.d_y)
    forcing = p_tf > 0
    for t in range(t_len):
        out[:, t] = y_prev
        e = tr.hand(t, rec[:, :l1], proj[:, t], w["hand"])
        g = torch.addmm(rec[:, l1:], e, w["ih_e"]).addmm_(y_prev, w["ih_y"]).add_(w["gate_b"])
        state_c, h = tr.cell(t, g, state_c)
        hw = h @ w["h_all"]  # (B, Dk + G * O0 + L1 + 4H): query, head share, next step's recurrence
        rec = hw[:, w["n_qh"]:]
        own = None
        if forcing:
            use = torch.rand(b, 1, generator=generator) < p_tf
            y_prev = y_true[:, t].clone()
            own = torch.nonzero(~use[:, 0])[:, 0]
            if own.numel() == 0:
                continue
        fix_t = fixed[:, t] if fixed.dim() == 3 else fixed
        mean = _head_mean(w, hw, fix_t, kt, bias, yt, None if rl is None else rl[:, t])
        if own is None:
            y_prev = mean
        else:
            y_prev[own] = mean[own]
    return (out, tr) if keep else out


def _head_mean(w: dict, hw, fixed, kt, bias, yt, rl_t):
    """Attention and the heads' mean for one step: (B, D_y)."""
    q = hw[:, : w["dk"]]
    scores = torch.baddbmm(bias, q[:, None, :] / w["sqrt_dk"], kt)  # (N, 1, L)
    att = torch.softmax(scores, dim=2)
    r = torch.bmm(yt, att.transpose(1, 2))[:, :, 0]  # (N, D_y)
    x = torch.relu_(torch.addmm(hw[:, w["dk"]: w["n_qh"]] + fixed, r, w["head_r"]))  # (N, G * O0)
    g, o0 = w["groups"], w["o0"]
    x = x.reshape(-1, g, o0).transpose(0, 1)  # (G, N, O0)
    for k, (wk, bk) in enumerate(w["mid"]):
        x = torch.baddbmm(bk, x, wk)
        if k < len(w["mid"]) - 1:
            x = torch.relu_(x)
    mean = x[:, :, 0].t()  # (N, G)
    return mean + rl_t if w["residual"] else mean


def _weights(net) -> dict:
    """The decoder's weights regrouped for :func:`fed_twists` (views and small concatenations)."""
    c = net.config
    l1, e_dim, n_read, hid = c.f_hand[0], c.f_hand[-1], c.n_read, c.hidden
    cell, heads = net.cell, net.f_y
    w0 = heads.weights[0]  # (G, in, O0), in = [r (D_y), ridge read-out (D_y, when on), h (H), z (D_z)]
    g, _, o0 = w0.shape
    w0 = w0.permute(1, 0, 2).reshape(-1, g * o0)
    key = net.key.weight.t() if net.key is not None else torch.eye(hid, dtype=w0.dtype)
    mid = [(wk, bk[:, None, :]) for wk, bk in zip(heads.weights[1:], heads.biases[1:])]
    mid[-1] = (mid[-1][0][:, :, :1], mid[-1][1][:, :, :1])  # the mean output only
    h_all = torch.cat([key, w0[n_read: n_read + hid], net.state_weight().t(), cell.weight_hh.t()], dim=1)
    lin = [m for m in net.f_hand[2:] if isinstance(m, nn.Linear)]
    return {
        "dk": key.shape[1], "n_qh": key.shape[1] + g * o0, "sqrt_dk": math.sqrt(key.shape[1]),
        "h_all": h_all, "hand": [(m.weight.t(), m.bias) for m in lin],
        "ih_e": cell.weight_ih[:, :e_dim].t(), "ih_y": cell.weight_ih[:, e_dim:].t(),
        "gate_b": cell.bias_ih + cell.bias_hh,
        "head_r": w0[: c.d_y], "head_rl": w0[c.d_y: n_read], "head_z": w0[n_read + hid:],
        "head_b": heads.biases[0].reshape(-1), "groups": g, "o0": o0, "mid": mid,
        "residual": bool(net.ridge_residual),
    }
