"""The encoder recurrence ``f_enc`` over whole sequences, with a hand-written backward.

The same function as stepping the one cell definition, :func:`cchp.model.decoder_step.cell`,
over the time steps (f_hand on ``[feat_t, h_{t-1}]``, then an LSTM cell on
``[e_t, y_{t-1}]``; ``tests/cchp/test_step_forms.py`` checks values and every
gradient against it), but as one :class:`torch.autograd.Function`, because
autograd's version was the bulk of a training step on a 2-core CPU:

- autograd records ~20 nodes per time step and, in the backward, computes
  every weight's gradient once per step from a handful of rows; here the
  backward loop computes only what must be sequential (the gradients of the
  pre-activations and of h_{t-1}), and each weight's gradient is one product
  over all N x T rows afterwards;
- h_{t-1} meets its two weights (f_hand's state part and the LSTM's W_hh)
  in one product, forwards and backwards;
- the parts that do not depend on h (the features' share of f_hand's first
  layer, the fed-back twists' share of the LSTM gates, the biases) are
  taken for all steps at once by the caller, outside the recurrence, so
  autograd handles their gradients as ordinary batched products;
- the time loops run on one thread (:func:`cchp.model.threads.one_thread`),
  the batched products after them on all of torch's threads;
- a caller that has already stepped the same cell with the same inputs
  (the teacher-forcing pass, :func:`cchp.model.decoder_step.fed_twists`) hands over
  its :class:`Trace` and the forward loop is not run again.

The forward's arithmetic (h meets its two weights in one product, the biases
summed first) is its own: the same function as :func:`cchp.model.decoder_step.cell`
to float rounding, not bit for bit; the encoder states of every evaluation
come from it, so it stays as it is (docs/model.md, Table I).

Shapes: N sequences, T steps, H hidden, L1 f_hand's first width, E its last,
G = 4H gates in PyTorch's LSTMCell order (i, f, g, o).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from cchp.model.threads import one_thread


@dataclass
class Trace:
    """Every activation of one run of the encoder cell, time first (what the backward needs).

    ``hs`` (T, N, H) states; ``e`` f_hand's layer outputs after their ReLU,
    one (T, N, width) per layer; ``act`` (T, N, G) the gate activations
    (sigmoid i, f, tanh g, sigmoid o); ``c`` (T, N, H) the cell states and
    ``tc`` (T, N, H) their tanh.
    """

    hs: torch.Tensor
    e: list[torch.Tensor]
    act: torch.Tensor
    c: torch.Tensor
    tc: torch.Tensor

    @classmethod
    def empty(cls, like: torch.Tensor, t_len: int, n: int, hid: int, widths: list[int]) -> "Trace":
        def new(w: int) -> torch.Tensor:
            return like.new_empty(t_len, n, w)

        return cls(new(hid), [new(w) for w in widths], new(4 * hid), new(hid), new(hid))

    def hand(self, t: int, rec_a1: torch.Tensor, proj_t: torch.Tensor, hand_t: list) -> torch.Tensor:
        """f_hand at step t, stored: ``rec_a1`` (N, L1) h_{t-1}'s share of layer 1, ``proj_t`` (N, L1)
        the features' share, ``hand_t`` the later layers as (weight (in, out), bias); returns e (N, E)."""
        e = torch.relu_(torch.add(rec_a1, proj_t, out=self.e[0][t]))
        for k, (w_t, b) in enumerate(hand_t):
            e = torch.relu_(torch.addmm(b, e, w_t, out=self.e[k + 1][t]))
        return e

    def cell(self, t: int, gates: torch.Tensor, c_prev: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The LSTM update at step t from its pre-activations ``gates`` (N, G), stored; returns (c, h)."""
        hid = c_prev.shape[1]
        act = self.act[t]
        torch.sigmoid(gates[:, : 2 * hid], out=act[:, : 2 * hid])
        torch.tanh(gates[:, 2 * hid: 3 * hid], out=act[:, 2 * hid: 3 * hid])
        torch.sigmoid(gates[:, 3 * hid:], out=act[:, 3 * hid:])
        i, f, g, o = act.split(hid, dim=1)
        c = torch.addcmul(i * g, f, c_prev, out=self.c[t])
        return c, torch.mul(o, torch.tanh(c, out=self.tc[t]), out=self.hs[t])


def encoder_recurrence(proj: torch.Tensor, gates_in: torch.Tensor, w_rec: torch.Tensor, w_e: torch.Tensor,
                       hand: list[tuple[torch.Tensor, torch.Tensor]], trace: Trace | None = None) -> torch.Tensor:
    """States h (N, T, H) of the encoder recurrence.

    - ``proj`` (N, T, L1): f_hand's first layer on the features, bias included;
    - ``gates_in`` (N, T, G): the gates' part that does not depend on h or e
      (the fed-back twist's product with W_ih and both LSTM biases);
    - ``w_rec`` (L1 + G, H): f_hand's state weight stacked on W_hh;
    - ``w_e`` (G, E): W_ih's columns that take e;
    - ``hand``: f_hand's later layers as (weight (out, in), bias (out,)), each followed by a ReLU;
    - ``trace``: the activations of this very run, already computed (by
      :func:`cchp.model.decoder_step.fed_twists`, which steps the same cell with the
      same inputs): the forward loop is then skipped and only the backward
      runs. The caller vouches that they belong to these inputs.

    The state starts at zero. Differentiable in every argument.
    """
    flat = [t for wb in hand for t in wb]
    if torch.is_grad_enabled() and any(t.requires_grad for t in (proj, gates_in, w_rec, w_e, *flat)):
        return _Recurrence.apply(proj, gates_in, w_rec, w_e, trace, len(hand), *flat)
    if trace is None:
        trace = _forward(proj, gates_in, w_rec, w_e, hand)
    return trace.hs.transpose(0, 1).contiguous()


def _forward(proj, gates_in, w_rec, w_e, hand) -> Trace:
    """Step the recurrence over T (on one thread: the steps are many small operations)."""
    n, t_len, l1 = proj.shape
    hid = w_rec.shape[1]
    tr = Trace.empty(proj, t_len, n, hid, [l1] + [w.shape[0] for w, _ in hand])
    h = proj.new_zeros(n, hid)
    c = proj.new_zeros(n, hid)
    w_rec_t, w_e_t = w_rec.t(), w_e.t()
    hand_t = [(w.t(), b) for w, b in hand]
    with one_thread():
        for t in range(t_len):
            rec = h @ w_rec_t  # (N, L1 + G)
            e = tr.hand(t, rec[:, :l1], proj[:, t], hand_t)
            c, h = tr.cell(t, torch.addmm(rec[:, l1:], e, w_e_t).add_(gates_in[:, t]), c)
    return tr


class _Recurrence(torch.autograd.Function):
    @staticmethod
    def forward(ctx, proj, gates_in, w_rec, w_e, trace, n_hand, *flat):
        hand = [(flat[2 * k], flat[2 * k + 1]) for k in range(n_hand)]
        tr = _forward(proj, gates_in, w_rec, w_e, hand) if trace is None else trace
        ctx.n_hand = n_hand
        ctx.save_for_backward(proj, tr.hs, w_rec, w_e, *flat, *tr.e, tr.act, tr.c, tr.tc)
        return tr.hs.transpose(0, 1).contiguous()

    @staticmethod
    def backward(ctx, grad_h):
        n_hand = ctx.n_hand
        proj, hs, w_rec, w_e, *rest = ctx.saved_tensors
        flat, rest = rest[: 2 * n_hand], rest[2 * n_hand:]
        es, (acts, cs, tcs) = rest[: n_hand + 1], rest[n_hand + 1:]
        hand_w = flat[0::2]
        t_len, n, hid = hs.shape
        l1 = proj.shape[2]
        grad_h = grad_h.transpose(0, 1)  # (T, N, H)
        d_rec = proj.new_empty(t_len, n, l1 + 4 * hid)  # [d a1, d gates] per step
        d_layers = [proj.new_empty(t_len, n, w.shape[0]) for w in hand_w]  # d of each later layer's pre-ReLU
        dh = proj.new_zeros(n, hid)
        dc = proj.new_zeros(n, hid)
        with one_thread():  # the sequential part; the weight products below use every thread
            for t in range(t_len - 1, -1, -1):
                dh = dh + grad_h[t]
                i, f, g, o = acts[t].split(hid, dim=1)
                tc = tcs[t]
                dc = dc + dh * o * (1 - tc * tc)
                c_prev = cs[t - 1] if t > 0 else None
                dg = d_rec[t, :, l1:]
                di, df, dgg, do = dg.split(hid, dim=1)
                torch.mul(dc * g, i * (1 - i), out=di)
                if c_prev is None:
                    df.zero_()
                else:
                    torch.mul(dc * c_prev, f * (1 - f), out=df)
                torch.mul(dc * i, 1 - g * g, out=dgg)
                torch.mul(dh * tc, o * (1 - o), out=do)
                dc = dc * f
                de = dg @ w_e
                for k in range(n_hand - 1, -1, -1):
                    torch.mul(de, es[k + 1][t] > 0, out=d_layers[k][t])
                    de = d_layers[k][t] @ hand_w[k]
                torch.mul(de, es[0][t] > 0, out=d_rec[t, :, :l1])
                dh = d_rec[t] @ w_rec
        rows = t_len * n
        h_prev = torch.cat([hs.new_zeros(1, n, hid), hs[:-1]]).reshape(rows, hid)
        d_rec2 = d_rec.reshape(rows, -1)
        grads = [d_rec[:, :, :l1].transpose(0, 1), d_rec[:, :, l1:].transpose(0, 1),
                 d_rec2.t() @ h_prev, d_rec2[:, l1:].t() @ es[-1].reshape(rows, -1), None, None]
        for k in range(n_hand):
            d = d_layers[k].reshape(rows, -1)
            grads += [d.t() @ es[k].reshape(rows, -1), d.sum(0)]
        return tuple(grads)
