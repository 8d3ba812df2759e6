"""The CCHP decoder step, written once (paper section IV-C).

One step t of the decoder: the encoder cell ``f_enc`` on the frame's
features and the twist fed back (:func:`cell`: ``f_hand([feat_t, h_{t-1}])``
then an LSTM cell on ``[e_t, y_{t-1}]``), attention of the new state's query
over the context's keys with the context's twists as values (:func:`attend`),
and the six twist heads ``f_y`` on ``[r, r_ridge, h_t, z]`` (:func:`heads`).
:func:`decoder_loop` runs it over a target's frames. Every torch path that
steps the decoder goes through these functions:

- prediction and evaluation (:meth:`cchp.model.CCHPNet.decode`);
- the teacher-forced twists of a training step (:func:`fed_twists`, no grad:
  it also keeps the cell's activations, a :class:`cchp.model.recurrence.Trace`,
  so that the training step's recurrence need not run its forward again);
- attention and heads of all steps at once where nothing is fed back (RANP,
  and the training loss once the fed twists are known):
  :meth:`cchp.model.CCHPNet.heads_parallel` calls :func:`attend` and :func:`heads`.

Two faster forms of the same function are kept because the benches show
they are needed (docs/model.md): the encoder recurrence with its hand-written
backward (:mod:`cchp.model.recurrence`, training) and the numpy kernel of the
online policy (:class:`cchp.model.online_stepper.NetStepper`, built from
:class:`StepWeights`); ``tests/cchp/test_step_forms.py`` checks both against
these functions.

Shapes: B rows (targets), T steps, L context steps, F features, H hidden,
L1 f_hand's first width, Dk key width, D_y = 6 twist dimensions, G = D_y
heads, D_z latent. Everything is normalised (features and twists divided by
the train statistics, :class:`cchp.data.Normaliser`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn
from torch.nn import functional as F

from cchp.model.layers import GroupedMLP
from cchp.model.recurrence import Trace
from cchp.model.threads import one_thread


@dataclass(frozen=True)
class StepWeights:
    """The decoder's weights as one step takes them, gathered once per sequence from a
    :class:`cchp.model.CCHPNet` (views of its parameters: gradients reach them).

    ``w_feat`` (L1, F) and ``b_feat`` (L1,): f_hand's first layer on the features (the product
    :meth:`cchp.model.CCHPNet.feat_proj` takes for all frames at once);
    ``w_state`` (L1, H): its columns on h; ``hand``: f_hand's later layers as
    (weight (out, in), bias (out,)), each followed by a ReLU; ``w_ih`` (4H, E [+ D_y]),
    ``w_hh`` (4H, H), ``b_ih``, ``b_hh`` (4H,): the LSTM, gates in torch's order i, f, g, o;
    ``key`` (Dk, H) the shared key/query map (None: keys are h); ``heads``:
    :meth:`GroupedMLP.prepared` of f_y (input ``[r, r_ridge, h, z]``, the read-outs ``n_read`` wide).
    """

    w_feat: torch.Tensor
    b_feat: torch.Tensor
    w_state: torch.Tensor
    hand: tuple[tuple[torch.Tensor, torch.Tensor], ...]
    w_ih: torch.Tensor
    b_ih: torch.Tensor
    w_hh: torch.Tensor
    b_hh: torch.Tensor
    key: torch.Tensor | None
    heads: tuple
    hidden: int
    d_y: int
    n_read: int
    autoregressive: bool
    residual: bool
    min_std: float

    @classmethod
    def of(cls, net) -> "StepWeights":
        """The step's weights of a :class:`cchp.model.CCHPNet`."""
        c = net.config
        first = net.f_hand[0]
        hand = tuple((m.weight, m.bias) for m in net.f_hand[2:] if isinstance(m, nn.Linear))
        cell = net.cell
        return cls(first.weight[:, : c.n_features], first.bias, first.weight[:, c.n_features:], hand,
                   cell.weight_ih, cell.bias_ih, cell.weight_hh, cell.bias_hh,
                   None if net.key is None else net.key.weight, net.f_y.prepared(), c.hidden, c.d_y,
                   c.n_read, c.autoregressive, bool(net.ridge_residual), c.min_std)


def cell(w: StepWeights, proj_t: torch.Tensor, y_prev: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor]):
    """One ``f_enc`` step: proj_t (B, L1) = :meth:`cchp.model.CCHPNet.feat_proj` of the frame, y_prev (B, D_y) the twist fed
    back (ignored by RANP), state (h, c) each (B, H).

    Returns (h, c, layers, gates, tanh c): ``layers`` f_hand's outputs after each ReLU, ``gates``
    the activations (sigmoid i, sigmoid f, tanh g, sigmoid o), each (B, H). The arithmetic is
    torch's ``LSTMCell`` (the same values, bit for bit).
    """
    h_prev, c_prev = state
    a = torch.relu(proj_t + F.linear(h_prev, w.w_state))
    layers = [a]
    for weight, bias in w.hand:
        a = torch.relu(F.linear(a, weight, bias))
        layers.append(a)
    inp = torch.cat([a, y_prev], dim=1) if w.autoregressive else a
    pre = F.linear(h_prev, w.w_hh, w.b_hh) + F.linear(inp, w.w_ih, w.b_ih)
    hid = w.hidden
    i, f = torch.sigmoid(pre[:, :hid]), torch.sigmoid(pre[:, hid: 2 * hid])
    g, o = torch.tanh(pre[:, 2 * hid: 3 * hid]), torch.sigmoid(pre[:, 3 * hid:])
    c = f * c_prev + i * g
    tc = torch.tanh(c)
    return o * tc, c, layers, (i, f, g, o), tc


def keys(key: torch.Tensor | None, h: torch.Tensor) -> torch.Tensor:
    """Attention keys (and queries) of states h (..., H) -> (..., Dk) (``key`` None: h itself)."""
    return h if key is None else F.linear(h, key)


def attention_parts(ctx) -> tuple[torch.Tensor, torch.Tensor]:
    """A context's keys transposed (B, Dk, L) and additive mask (B, 1, L) (0 on valid steps, -inf on padding)."""
    bias = torch.zeros_like(ctx.mask).masked_fill(ctx.mask <= 0, float("-inf"))
    return ctx.keys.transpose(1, 2), bias[:, None, :]


def attend(q: torch.Tensor, kt: torch.Tensor, bias: torch.Tensor, values: torch.Tensor
           ) -> tuple[torch.Tensor, torch.Tensor]:
    """Scaled dot-product attention: queries q (B, T, Dk) over :func:`attention_parts` with values
    (B, L, D_y) -> read-out r (B, T, D_y), weights (B, T, L)."""
    weights = torch.softmax(torch.baddbmm(bias, q / math.sqrt(q.shape[-1]), kt), dim=2)
    return torch.bmm(weights, values), weights


def heads(w: StepWeights, r: torch.Tensor, h: torch.Tensor, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The six heads f_y: read-outs r (N, n_read) (attention's, then the ridge's when on), h (N, H),
    z (N, D_z) -> mean, std (N, D_y) (std = min_std + softplus; with ``ridge_residual`` the mean is the
    ridge read-out plus the heads' correction)."""
    out = GroupedMLP.apply_prepared(w.heads, torch.cat([r, h, z], dim=1))
    mean = out[..., 0] + r[:, -w.d_y:] if w.residual else out[..., 0]
    return mean, w.min_std + F.softplus(out[..., 1])


def decoder_loop(w: StepWeights, proj: torch.Tensor, ctx, z: torch.Tensor, ridge: torch.Tensor | None,
                 y_true: torch.Tensor | None = None, p_tf: float = 0.0, generator: torch.Generator | None = None,
                 *, attention: bool = False, outputs: bool = True, keep: bool = False,
                 forcing: torch.Tensor | None = None) -> dict:
    """The autoregressive decoder over T steps: proj (B, T, L1) = :meth:`cchp.model.CCHPNet.feat_proj`
    of the target's features, ctx a :class:`cchp.model.Encoded` (keys, values y, mask), z (B, D_z), ridge (B, T, D_y)
    the ridge read-out of every frame (None: off).

    The twist fed back to step t + 1 is the true ``y_true[:, t]`` with probability ``p_tf`` (one
    ``torch.rand(B, 1)`` draw per step when ``y_true`` is given and p_tf > 0; ``forcing`` (T, B, 1): those
    draws made beforehand, :func:`forcing_draws`), else the model's own (detached) mean; zeros at t = 0.

    Returns {"fed" (B, T, D_y)} plus, with ``outputs``, "mean" and "std" (B, T, D_y) and, with
    ``attention``, "attention" (B, T, L); with ``keep``, "trace" (the cell's activations). Without
    ``outputs`` the heads run only at the steps where some row feeds back its own mean.
    """
    b, t_len, _ = proj.shape
    kt, bias = attention_parts(ctx)
    state = (proj.new_zeros(b, w.hidden), proj.new_zeros(b, w.hidden))
    y_prev = proj.new_zeros(b, w.d_y)
    fed, means, stds, atts = [], [], [], []
    rec = _Recorder() if keep else None
    with one_thread():  # many small operations a step: a second thread only costs (bench/bench_step.py)
        for t in range(t_len):
            fed.append(y_prev)
            h, c, layers, gates, tc = cell(w, proj[:, t], y_prev, state)
            state = (h, c)
            if rec is not None:
                rec.add(h, c, layers, gates, tc)
            use = None
            if y_true is not None and p_tf > 0:
                use = (torch.rand(b, 1, generator=generator) if forcing is None else forcing[t]) < p_tf
            if not outputs and use is not None and bool(use.all()):
                assert y_true is not None  # use is drawn only when forcing
                y_prev = y_true[:, t]
                continue
            r, att = attend(keys(w.key, h)[:, None, :], kt, bias, ctx.y)
            read = r[:, 0] if ridge is None else torch.cat([r[:, 0], ridge[:, t]], dim=1)
            mu, sd = heads(w, read, h, z)
            if outputs:
                means.append(mu)
                stds.append(sd)
                if attention:
                    atts.append(att[:, 0])
            if use is None:
                y_prev = mu.detach()
            else:
                assert y_true is not None  # use is drawn only when forcing
                y_prev = torch.where(use, y_true[:, t], mu.detach())
    out: dict[str, Any] = {"fed": torch.stack(fed, 1)}
    if outputs:
        out["mean"], out["std"] = torch.stack(means, 1), torch.stack(stds, 1)
        out["attention"] = torch.stack(atts, 1) if attention else None
    if rec is not None:
        out["trace"] = rec.trace()
    return out


def forcing_draws(t_len: int, b: int, p_tf: float, generator: torch.Generator | None) -> torch.Tensor | None:
    """The uniforms :func:`decoder_loop` draws for teacher forcing, all at once (T, B, 1): the same numbers
    as its one (B, 1) draw a step (None when p_tf is 0: it draws none)."""
    return torch.rand(t_len, b, 1, generator=generator) if p_tf > 0 else None


@torch.no_grad()
def fed_twists(net, feat: torch.Tensor, ctx, z: torch.Tensor, y_true: torch.Tensor, p_tf: float,
               generator: torch.Generator | None = None, keep: bool = False, forcing: torch.Tensor | None = None):
    """The twists the decoder feeds back at each step of a training target (B, T, D_y), without grad:
    :func:`decoder_loop` with teacher forcing (the same draws as :meth:`CCHPNet.decode` with ``y_true``).

    feat (B, T, F), ctx a :class:`cchp.model.Encoded`, z (B, D_z), y_true (B, T, D_y); all normalised;
    ``forcing`` the forcing draws made beforehand (:func:`forcing_draws`). With ``keep``, returns ``(twists, trace)``: the :class:`cchp.model.recurrence.Trace` of the
    encoder cell under these twists, for :meth:`cchp.model.CCHPNet.encode_prev` to reuse.
    """
    if not net.config.autoregressive:
        raise ValueError("fed_twists is for the autoregressive decoder (CCHP); RANP feeds nothing back")
    w = StepWeights.of(net)
    out = decoder_loop(w, net.feat_proj(feat), ctx, z, net.ridge_readout(feat, ctx), y_true, p_tf, generator,
                       outputs=False, keep=keep, forcing=forcing)
    return (out["fed"], out["trace"]) if keep else out["fed"]


class _Recorder:
    """Collects the cell's activations step by step; :meth:`trace` stacks them time first."""

    def __init__(self) -> None:
        self.hs: list[torch.Tensor] = []
        self.cs: list[torch.Tensor] = []
        self.tcs: list[torch.Tensor] = []
        self.layers: list[list[torch.Tensor]] = []
        self.gates: list[list[torch.Tensor]] = []

    def add(self, h, c, layers, gates, tc) -> None:
        self.hs.append(h)
        self.cs.append(c)
        self.tcs.append(tc)
        self.layers.append(layers)
        self.gates.append(gates)

    def trace(self) -> Trace:
        e = [torch.stack([step[k] for step in self.layers]) for k in range(len(self.layers[0]))]
        act = torch.cat([torch.stack([step[k] for step in self.gates]) for k in range(4)], dim=2)
        return Trace(torch.stack(self.hs), e, act, torch.stack(self.cs), torch.stack(self.tcs))
