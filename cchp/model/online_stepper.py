"""The real-time numpy kernel of CCHP / RANP: one camera frame in, one raw twist out.

:class:`NetStepper` runs the decoder step of :mod:`cchp.model.decoder_step` (the one
definition) one frame at a time in numpy: its weights are derived once from
:class:`cchp.model.decoder_step.StepWeights` into float32 arrays laid out for a
single frame, so a step costs a few matrix-vector products and one pass over
the context keys (about 0.3 ms against the torch step's ~1.5 ms; the
benchmark is ``bench/bench_policy.py``). ``tests/cchp/test_step_forms.py``
checks it frame by frame against the torch step. The safety filter and the
hand-loss handling sit above it, in :class:`cchp.policy.OnlinePolicy`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cchp.core.errors import DataError
from cchp.features.hand import FeatureStream
from cchp.model.decoder_step import StepWeights


@dataclass(frozen=True)
class _Weights:
    """CCHP / RANP weights laid out for one frame (float32, C-contiguous; F features, H hidden, G = D_y heads).

    w_feat (F, L1): the feature part of f_hand's first layer; hand: f_hand's
    other layers, (in + 1, out) with the bias as the last row; w_in
    (E [+ D_y], 4H): LSTM input weights on ``[e, y_prev]``, gates ordered
    o, i, f, g with the o, i, f columns halved (one tanh then gives
    tanh(x / 2) = 2 sigmoid(x) - 1 for them and tanh(x) for g); w_h
    (H + 1, G*O0 + Dk + L1 + 4H): all that the new h multiplies, columns
    [head layer 0 | key projection / sqrt(Dk) | next f_hand layer 0 | next
    LSTM recurrence], the last row their biases (b0, 0, f_hand's, both LSTM
    biases); w_r (n_read, G*O0) (the read-outs: attention's, then the
    ridge's when on), w_z (D_z, G*O0): the rest of head layer 0;
    mid: the heads' hidden layers, (G, in, out) and (G, 1, out); w_last
    (G*O, G) block-diagonal, b_last (G,): the mean column of the heads' last
    layer, as one product on the flat (G*O,) activations of all heads.
    """

    w_feat: np.ndarray
    hand: tuple[np.ndarray, ...]
    w_in: np.ndarray
    w_h: np.ndarray
    w_r: np.ndarray
    w_z: np.ndarray
    mid: tuple[tuple[np.ndarray, np.ndarray], ...]
    w_last: np.ndarray
    b_last: np.ndarray

    @classmethod
    def of(cls, w: StepWeights, key_dim: int) -> "_Weights":
        """Lay out the step's weights (``key_dim``: width of the attention keys)."""
        hs, n_r = w.hidden, w.n_read
        w0flat, b0, later = w.heads  # layer 0 (n_read + H + D_z, G * O0) on [r, r_ridge, h, z]
        order = np.r_[3 * hs:4 * hs, 0:3 * hs]  # torch's i, f, g, o -> o, i, f, g
        half = np.r_[np.full(3 * hs, 0.5), np.ones(hs)].astype(np.float32)
        w_ih = _f32(w.w_ih)[order].T * half
        w_hh = _f32(w.w_hh)[order].T * half
        b_gates = (_f32(w.b_ih) + _f32(w.b_hh))[order] * half
        g = b0.shape[0]
        wy0 = _f32(w0flat)
        w_key = _f32(w.key).T if w.key is not None else np.eye(hs, dtype=np.float32)
        w_key = w_key * np.float32(1.0 / np.sqrt(key_dim))
        bias = np.concatenate([_f32(b0).ravel(), np.zeros(key_dim, np.float32), _f32(w.b_feat), b_gates])
        w_h = np.vstack([np.hstack([wy0[n_r:n_r + hs], w_key, _f32(w.w_state).T, w_hh]), bias])
        hand = tuple(np.vstack([_f32(wt).T, _f32(b)]) for wt, b in w.hand)
        mid = tuple((_f32(wk), _f32(bk)) for wk, bk in later[:-1])
        w_mean = _f32(later[-1][0])[:, :, 0]  # (G, O)
        last = np.zeros((g, w_mean.shape[1], g), np.float32)
        last[np.arange(g), :, np.arange(g)] = w_mean
        c_ = np.ascontiguousarray
        return cls(c_(_f32(w.w_feat).T), tuple(map(c_, hand)), c_(w_ih), c_(w_h), c_(wy0[:n_r]),
                   c_(wy0[n_r + hs:]), mid, c_(last.reshape(-1, g)), c_(_f32(later[-1][1])[:, 0, 0]))


def _f32(t) -> np.ndarray:
    return np.ascontiguousarray(t.detach().numpy(), dtype=np.float32)


_EXP_SAFE = 30.0  # scores within +-30: exp without the max shift neither overflows nor underflows in float32


def _score_bound(w_q: np.ndarray, keys: np.ndarray) -> float:
    """A bound on every attention score |q . k|: |h_i| < 1 (h = sigmoid * tanh), so |q| <= sqrt(H) ||w_q||_2.

    w_q: (H, Dk) query projection (scale included); keys: (L, Dk).
    """
    k_max = float(np.sqrt(np.max(np.einsum("ld,ld->l", keys, keys))))
    return float(np.sqrt(w_q.shape[0]) * np.linalg.norm(w_q.astype(np.float64), 2)) * k_max


class NetStepper:
    """CCHP / RANP one frame at a time (raw twist, no safety filter).

    ``z_mode``: ``"mean"`` uses the mean of q(z | C); ``"sample"`` draws z
    from q(z | C) once per interaction (at construction and each ``reset``),
    from a generator seeded with ``seed``.

    A step allocates nothing of the context's size: every product writes
    into a buffer (or a view of one) made here. The new h, with a trailing 1
    for the biases, meets all its weights in one matrix-vector product (this
    frame's query and head input, the next frame's f_hand and LSTM
    recurrence); z's share of the head input is folded into that product's
    bias row at each ``reset``. The keys are stored transposed (Dk, L), the
    values with a row of ones (D_y + 1, L), so that the softmax normaliser
    comes out of the read-out product; the softmax's max shift is skipped
    when Cauchy-Schwarz bounds every score by :data:`_EXP_SAFE` (for any h
    when the weights allow it, else frame by frame).
    """

    def __init__(self, model, context, z_mode: str = "mean", seed: int = 0) -> None:
        if z_mode not in ("mean", "sample"):
            raise DataError(f"z_mode must be 'mean' or 'sample', got {z_mode!r}")
        self.cfg = model.config
        ctx = model.encode(context)
        valid = ctx.mask[0].numpy() > 0
        keys = ctx.keys[0].numpy()[valid].astype(np.float32)
        self.KT = np.ascontiguousarray(keys.T)  # (Dk, L)
        vals = ctx.y[0].numpy()[valid].T
        self.VT1 = np.ascontiguousarray(np.vstack([vals, np.ones((1, vals.shape[1]))]), dtype=np.float32)
        assert ctx.prior is not None
        self.z_mu, self.z_std = (p[0].numpy().astype(np.float32) for p in ctx.prior)
        self.norm, self.z_mode = model.norm, z_mode
        self.rng = np.random.default_rng(seed)
        step = model.net.step_weights()
        self.w = _Weights.of(step, self.KT.shape[0])
        self._wh = self.w.w_h.copy()  # its bias row also carries z's share of head layer 0 (set at reset)
        n0, dk = self.w.w_r.shape[1], keys.shape[1]
        self._kmax2 = float(np.max(np.einsum("ld,ld->l", keys, keys)))
        self._shift_never = _score_bound(self.w.w_h[:-1, n0:n0 + dk], keys) <= _EXP_SAFE
        self.stream = FeatureStream(model.rate_hz)
        self.ridge = _RidgeStepper.of(model.net, ctx) if model.config.ridge_dim else None
        self._residual = step.residual
        self._alloc()
        self.reset()

    def _alloc(self) -> None:
        """Per-frame buffers (float32) and fixed views into them, so that a step slices nothing."""
        c, w, z, f4 = self.cfg, self.w, np.zeros, np.float32
        hs, n_e, d_y = c.hidden, c.f_hand[-1], c.d_y
        self._zero, self._half = z((), f4), np.full((), 0.5, f4)
        self._lo, self._hi = np.full((), -self.norm.clip, f4), np.full((), self.norm.clip, f4)
        self._f = z(c.n_features, f4)
        self._x_in = z(w.w_in.shape[0], f4)  # [e, y_prev]
        sizes = [w.w_feat.shape[1]] + [m.shape[1] for m in w.hand]
        full = [np.ones(n + 1, f4) for n in sizes[:-1]]  # layer outputs with a trailing 1 for the next bias
        self._hand_in, self._hand_out = full, [b[:-1] for b in full] + [self._x_in[:n_e]]
        self._b = z(5 * hs, f4)  # o, i, f, g gates, then c
        self._gates, self._sig, self._o = self._b[:4 * hs], self._b[:3 * hs], self._b[:hs]
        self._ig, self._fc, self._c = self._b[hs:3 * hs], self._b[3 * hs:], self._b[4 * hs:]
        self._t = z(2 * hs, f4)
        self._t_ig, self._t_fc = self._t[:hs], self._t[hs:]
        self._hx = np.ones(hs + 1, f4)  # [h, 1]
        self._h = self._hx[:hs]
        ph = self._ph = z(self._wh.shape[1], f4)
        n0, dk = w.w_r.shape[1], self.KT.shape[0]
        self._ph_head, self._q = ph[:n0], ph[n0:n0 + dk]
        self._ph_hand, self._ph_rec = ph[n0 + dk:n0 + dk + sizes[0]], ph[n0 + dk + sizes[0]:]
        self._head_bias, self._b0 = self._wh[-1, :n0], w.w_h[-1, :n0]
        self._s = z(self.KT.shape[1], f4)
        self._r1, self._rr = z(d_y + 1, f4), z(c.n_read, f4)
        self._r, self._rl = self._rr[:d_y], self._rr[d_y:]  # attention's read-out, then the ridge's
        self._r_num, self._r_den = self._r1[:-1], self._r1[-1:]
        g = w.b_last.shape[0]
        self._l0 = z(n0, f4)
        self._l0g = self._l0.reshape(g, 1, -1)
        self._mid = [z((g, 1, b.shape[2]), f4) for _, b in w.mid]
        self._last_in = (self._mid[-1] if self._mid else self._l0g).reshape(-1)  # (G*O,) the last layer's input
        self._mean = self._x_in[-d_y:] if c.autoregressive else z(d_y, f4)  # fed back as y_prev
        self._y = z(d_y, f4)

    def reset(self) -> None:
        """Start a new interaction: zero state, new feature stream, z drawn again (``"sample"``)."""
        self._h.fill(0.0)
        self._c.fill(0.0)
        self._x_in.fill(0.0)
        self.stream.reset()
        if self.ridge is not None:
            self.ridge.reset()
        if self.z_mode == "sample":
            eps = self.rng.standard_normal(self.z_mu.shape).astype(np.float32)
            self.z = self.z_mu + self.z_std * eps
        else:
            self.z = self.z_mu.copy()
        np.dot(self.z, self.w.w_z, out=self._head_bias)
        self._head_bias += self._b0
        self._ph[:] = self._wh[-1]  # the product of h = 0: the bias row
        self._stepped = False

    @property
    def last_attention(self) -> np.ndarray | None:
        """(L,) attention weights over the valid context steps at the last step (None before the first)."""
        return self._s / self._r1[-1] if self._stepped else None

    def step(self, frame: np.ndarray) -> np.ndarray:
        """(21, 3) keypoints (m, world; NaN = missing) -> (6,) raw twist (m/s, rad/s, world)."""
        nm, f = self.norm, self._f
        np.subtract(self.stream.push(frame), nm.feat_mean, out=f)  # = Normaliser.feat, into a buffer
        np.divide(f, nm.feat_std, out=f)
        np.minimum(f, self._hi, out=f)
        np.maximum(f, self._lo, out=f)
        self._hand()
        self._lstm()
        np.dot(self._hx, self._wh, out=self._ph)
        self._attend()
        if self.ridge is not None:
            self.ridge.step(f, self._rl)
        mean = self._heads()
        self._stepped = True
        np.multiply(mean, nm.y_std, out=self._y)  # = Normaliser.y_out
        return self._y.astype(np.float64)

    def _hand(self) -> None:
        """f_hand on ``[features, h]`` (h's share is in ``_ph``) -> e, written into the front of ``_x_in``."""
        outs, zero = self._hand_out, self._zero
        a = outs[0]
        np.dot(self._f, self.w.w_feat, out=a)
        a += self._ph_hand
        np.maximum(a, zero, out=a)
        for w, a_in, out in zip(self.w.hand, self._hand_in, outs[1:]):
            np.dot(a_in, w, out=out)
            np.maximum(out, zero, out=out)

    def _lstm(self) -> None:
        """LSTM cell on ``[e, y_prev]`` and the previous h (its share is in ``_ph``): updates c and h."""
        g, sig, t = self._gates, self._sig, self._t
        np.dot(self._x_in, self.w.w_in, out=g)
        g += self._ph_rec
        np.tanh(g, out=g)
        np.multiply(sig, self._half, out=sig)  # tanh(x / 2) -> sigmoid(x) for o, i, f
        np.add(sig, self._half, out=sig)
        np.multiply(self._ig, self._fc, out=t)  # [i * g, f * c]
        np.add(self._t_ig, self._t_fc, out=self._c)
        np.tanh(self._c, out=self._t_ig)
        np.multiply(self._o, self._t_ig, out=self._h)

    def _attend(self) -> None:
        """Scaled dot-product attention of this frame's query over the context -> ``_r`` (D_y,) read-out."""
        s, q = self._s, self._q
        np.dot(q, self.KT, out=s)
        if not self._shift_never and float(np.dot(q, q)) * self._kmax2 > _EXP_SAFE * _EXP_SAFE:
            np.subtract(s, s.max(), out=s)
        np.exp(s, out=s)
        np.dot(self.VT1, s, out=self._r1)
        np.divide(self._r_num, self._r_den, out=self._r)

    def _heads(self) -> np.ndarray:
        """The six f_y heads on ``[r, h, z]`` -> (D_y,) normalised mean (a buffer; y_prev of the next frame)."""
        w, zero = self.w, self._zero
        x: np.ndarray = self._l0
        np.dot(self._rr, w.w_r, out=x)
        x += self._ph_head
        np.maximum(x, zero, out=x)
        x = self._l0g
        for (wk, bk), out in zip(w.mid, self._mid):
            np.matmul(x, wk, out=out)
            out += bk
            np.maximum(out, zero, out=out)
            x = out
        np.dot(self._last_in, w.w_last, out=self._mean)
        self._mean += w.b_last
        if self._residual:  # the heads correct the ridge read-out (CCHPConfig.ridge_residual)
            self._mean += self._rl
        return self._mean


class _RidgeStepper:
    """The ridge read-out (:meth:`cchp.model.CCHPNet.ridge_features` times the context's weights) one
    frame at a time.

    The read-out is linear in the last ``reach`` normalised frames, so the
    context's weights are folded into the features' taps once:
    ``G`` (taps * D_y, F) gives each new frame's share of the read-outs of the
    frames it will reach, which wait in a ring of ``reach`` partial sums.
    """

    def __init__(self, g: np.ndarray, c0: np.ndarray, offsets: np.ndarray, reach: int) -> None:
        self.g, self.c0, self.offsets, self.reach = g, c0, offsets, reach
        self._u = np.zeros(g.shape[0], np.float32)
        self._u2 = self._u.reshape(len(offsets), -1)
        self._ring = np.zeros((reach, c0.shape[0]), np.float32)
        self.reset()

    @classmethod
    def of(cls, net, ctx) -> "_RidgeStepper":
        c = net.config
        w_ctx = ctx.ridge_w[0].detach().numpy().astype(np.float64)  # (R + 1, D_y)
        proj = net.ridge_proj.weight.detach().numpy().astype(np.float64)  # (R_in, F)
        conv_w = np.einsum("rjk,jf->rfk", net.ridge.weight.detach().numpy().astype(np.float64), proj)  # (R, F, taps)
        bias = net.ridge.bias.detach().numpy().astype(np.float64)
        g = np.einsum("rfk,ry->kyf", conv_w, w_ctx[:-1]).reshape(-1, conv_w.shape[1])
        c0 = bias @ w_ctx[:-1] + w_ctx[-1]
        # frame s feeds the read-out of frame s + (reach - 1) - k * stride through tap k
        offsets = (c.ridge_reach - 1) - np.arange(c.ridge_taps) * c.ridge_stride
        return cls(np.ascontiguousarray(g, np.float32), c0.astype(np.float32), offsets, c.ridge_reach)

    def reset(self) -> None:
        """Frames before the first count as zero (the train mean), as in training."""
        self._ring.fill(0.0)
        self._k = 0

    def step(self, f: np.ndarray, out: np.ndarray) -> None:
        """Normalised features f (F,) of this frame -> this frame's read-out, written into out (D_y,)."""
        np.dot(self.g, f, out=self._u)
        slots = (self._k + self.offsets) % self.reach
        self._ring[slots] += self._u2
        now = self._k % self.reach
        np.add(self._ring[now], self.c0, out=out)
        self._ring[now] = 0.0
        self._k += 1
