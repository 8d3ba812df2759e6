"""The online policy: one camera frame in, one safe twist out.

:class:`OnlinePolicy` wraps any model of the contract (:mod:`cchp.contract`):
the context is encoded once (in ``model.stepper``), each ``step`` carries the
recurrent state, and the safety filter (:mod:`cchp.safety`) sits inside
``step``. :class:`NetStepper` is the real-time numpy kernel of CCHP / RANP:
the torch weights are copied once into float32 arrays, so a step costs a
few matrix-vector products and one pass over the context keys.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cchp.errors import DataError
from cchp.features import FeatureStream
from cchp.safety import SafetyConfig, SafetyFilter

# wrist, index base, little base (flat indices of their x, y, z): without them there is no hand frame
_PALM_FLAT = np.array([3 * k + i for k in (0, 5, 17) for i in range(3)])


@dataclass(frozen=True)
class _Weights:
    """CCHP / RANP weights laid out for one frame (float32, C-contiguous; F features, H hidden, G = D_y heads).

    hand: f_hand layers after the first, (in, out) weights and (out,) biases;
    w_feat (F, L1), b_feat (L1,): the feature part of f_hand's first layer;
    w_in (E [+ D_y], 4H), b_gates (4H,): LSTM input weights on ``[e, y_prev]``
    and both biases, gates ordered i, f, o, g with the i, f, o columns halved
    (so one tanh gives tanh(x / 2) = 2 sigmoid(x) - 1 for them and tanh(x)
    for g); w_h (H, G*O0 + Dk + L1 + 4H): everything the new h multiplies,
    [head layer 0 | key projection / sqrt(Dk) | next f_hand layer 0 | next
    LSTM recurrence]; w_r (D_y, G*O0), w_z (D_z, G*O0), b0 (G*O0,): the rest of
    head layer 0; mid: the heads' hidden layers, (G, in, out) and (G, 1, out);
    w_last (G, 1, O, 1), b_last (G,): the mean column of the heads' last layer.
    """

    w_feat: np.ndarray
    b_feat: np.ndarray
    hand: tuple[tuple[np.ndarray, np.ndarray], ...]
    w_in: np.ndarray
    b_gates: np.ndarray
    w_h: np.ndarray
    w_r: np.ndarray
    w_z: np.ndarray
    b0: np.ndarray
    mid: tuple[tuple[np.ndarray, np.ndarray], ...]
    w_last: np.ndarray
    b_last: np.ndarray

    @classmethod
    def of(cls, net, key_dim: int) -> "_Weights":
        """Copy a :class:`cchp.model.CCHPNet`'s weights (``key_dim``: width of the attention keys)."""
        c = net.config
        f32 = lambda t: np.ascontiguousarray(t.detach().numpy(), dtype=np.float32)  # noqa: E731
        lin = [m for m in net.f_hand if hasattr(m, "weight")]
        w0 = f32(lin[0].weight).T
        hs, nf = c.hidden, c.n_features
        order = np.r_[0:2 * hs, 3 * hs:4 * hs, 2 * hs:3 * hs]  # torch's i, f, g, o -> i, f, o, g
        half = np.r_[np.full(3 * hs, 0.5), np.ones(hs)].astype(np.float32)
        w_ih = f32(net.cell.weight_ih)[order].T * half
        w_hh = f32(net.cell.weight_hh)[order].T * half
        b_g = (f32(net.cell.bias_ih) + f32(net.cell.bias_hh))[order] * half
        g, n_in, o0 = net.f_y.weights[0].shape
        wy0 = f32(net.f_y.weights[0]).transpose(1, 0, 2).reshape(n_in, g * o0)
        d_y = c.d_y
        w_key = f32(net.key.weight).T if net.key is not None else np.eye(hs, dtype=np.float32)
        w_key = w_key * np.float32(1.0 / np.sqrt(key_dim))
        w_h = np.concatenate([wy0[d_y:d_y + hs], w_key, w0[nf:], w_hh], axis=1)
        mid = tuple((f32(w), f32(b)[:, None, :]) for w, b in zip(net.f_y.weights[1:-1], net.f_y.biases[1:-1]))
        last = f32(net.f_y.weights[-1])[:, :, 0]
        c_ = np.ascontiguousarray
        return cls(c_(w0[:nf]), f32(lin[0].bias), tuple((c_(f32(m.weight).T), f32(m.bias)) for m in lin[1:]),
                   c_(w_ih), c_(b_g), c_(w_h), c_(wy0[:d_y]), c_(wy0[d_y + hs:]), f32(net.f_y.biases[0]).ravel(),
                   mid, c_(last[:, None, :, None]), c_(f32(net.f_y.biases[-1])[:, 0]))


class NetStepper:
    """CCHP / RANP one frame at a time (raw twist, no safety filter).

    ``z_mode``: ``"mean"`` uses the mean of q(z | C); ``"sample"`` draws z
    from q(z | C) once per interaction (at construction and each ``reset``),
    from a generator seeded with ``seed``.

    The step allocates nothing of the context's size: every product writes
    into a buffer made here. The new h meets all its weights in one
    matrix-vector product (this frame's query and head input, the next
    frame's f_hand and LSTM recurrence), the context keys are stored
    transposed (Dk, L) and the values with a row of ones (D_y + 1, L), so the
    softmax normaliser comes out of the same product as the read-out.
    """

    def __init__(self, model, context, z_mode: str = "mean", seed: int = 0) -> None:
        if z_mode not in ("mean", "sample"):
            raise DataError(f"z_mode must be 'mean' or 'sample', got {z_mode!r}")
        cfg = self.cfg = model.config
        ctx = model.encode(context)
        valid = ctx.mask[0].numpy() > 0
        self.KT = np.ascontiguousarray(ctx.keys[0].numpy()[valid].T, dtype=np.float32)  # (Dk, L)
        vals = ctx.y[0].numpy()[valid].T
        self.VT1 = np.ascontiguousarray(np.vstack([vals, np.ones((1, vals.shape[1]))]), dtype=np.float32)
        self.z_mu, self.z_std = (p[0].numpy().astype(np.float32) for p in ctx.prior)
        self.norm, self.z_mode = model.norm, z_mode
        self.rng = np.random.default_rng(seed)
        self.w = _Weights.of(model.net, self.KT.shape[0])
        self.stream = FeatureStream(model.rate_hz)
        self._alloc()
        self.reset()

    def _alloc(self) -> None:
        """The per-frame buffers (float32); ``_x_in`` is ``[e, y_prev]``, the last f_hand layer writes its front."""
        c, w, z = self.cfg, self.w, np.zeros
        hs, n_e = c.hidden, c.f_hand[-1]
        self._f = z(c.n_features, np.float32)
        self._x_in = z(w.w_in.shape[0], np.float32)
        sizes = [w.b_feat.shape[0]] + [b.shape[0] for _, b in w.hand]
        self._hand = [z(n, np.float32) for n in sizes[:-1]] + [self._x_in[:n_e]]
        self._gates = z(4 * hs, np.float32)
        self._c, self._h, self._tmp = z(hs, np.float32), z(hs, np.float32), z(hs, np.float32)
        self._ph = z(w.w_h.shape[1], np.float32)
        n0, dk = w.b0.shape[0], self.KT.shape[0]
        self._sl_head, self._sl_q = slice(0, n0), slice(n0, n0 + dk)
        self._sl_hand = slice(n0 + dk, n0 + dk + sizes[0])
        self._sl_rec = slice(n0 + dk + sizes[0], None)
        self._s = z(self.KT.shape[1], np.float32)
        self._r1, self._r = z(c.d_y + 1, np.float32), z(c.d_y, np.float32)
        g = w.w_last.shape[0]
        self._l0, self._zc = z(n0, np.float32), z(n0, np.float32)
        self._mid = [z((g, 1, b.shape[2]), np.float32) for _, b in w.mid]
        self._mean4 = z((g, 1, 1, 1), np.float32)
        self._mean, self._y = self._mean4.reshape(g), z(c.d_y, np.float32)

    def reset(self) -> None:
        """Start a new interaction: zero state, new feature stream, z drawn again (``"sample"``)."""
        for buf in (self._h, self._c, self._ph, self._x_in):
            buf.fill(0.0)  # h = 0, so its products are 0 too
        self.stream.reset()
        if self.z_mode == "sample":
            eps = self.rng.standard_normal(self.z_mu.shape).astype(np.float32)
            self.z = self.z_mu + self.z_std * eps
        else:
            self.z = self.z_mu.copy()
        np.dot(self.z, self.w.w_z, out=self._zc)
        self._zc += self.w.b0
        self._stepped = False

    @property
    def last_attention(self) -> np.ndarray | None:
        """(L,) attention weights over the valid context steps at the last step (None before the first)."""
        return self._s / self._r1[-1] if self._stepped else None

    def step(self, frame: np.ndarray) -> np.ndarray:
        """(21, 3) keypoints (m, world; NaN = missing) -> (6,) raw twist (m/s, rad/s, world)."""
        w, nm = self.w, self.norm
        f = self._f
        np.subtract(self.stream.push(frame), nm.feat_mean, out=f)  # = Normaliser.feat, into a buffer
        np.divide(f, nm.feat_std, out=f)
        np.clip(f, -nm.clip, nm.clip, out=f)
        a = self._hand[0]
        np.dot(f, w.w_feat, out=a)
        a += w.b_feat
        a += self._ph[self._sl_hand]
        np.maximum(a, 0.0, out=a)
        for (wk, bk), out in zip(w.hand, self._hand[1:]):
            np.dot(a, wk, out=out)
            out += bk
            np.maximum(out, 0.0, out=out)
            a = out
        self._lstm()
        np.dot(self._h, w.w_h, out=self._ph)
        self._attend()
        mean = self._heads()
        if self.cfg.autoregressive:
            self._x_in[-self.cfg.d_y:] = mean
        self._stepped = True
        np.multiply(mean, nm.y_std, out=self._y)  # = Normaliser.y_out
        return self._y.astype(np.float64)

    def _lstm(self) -> None:
        """LSTM cell on ``[e, y_prev]`` and the previous h (its product is in ``_ph``): updates ``_c``, ``_h``."""
        g, hs = self._gates, self.cfg.hidden
        np.dot(self._x_in, self.w.w_in, out=g)
        g += self.w.b_gates
        g += self._ph[self._sl_rec]
        np.tanh(g, out=g)
        sig = g[:3 * hs]  # tanh(x / 2) -> sigmoid(x)
        np.multiply(sig, 0.5, out=sig)
        np.add(sig, 0.5, out=sig)
        c, tmp = self._c, self._tmp
        np.multiply(g[hs:2 * hs], c, out=c)
        np.multiply(g[:hs], g[3 * hs:], out=tmp)
        c += tmp
        np.tanh(c, out=tmp)
        np.multiply(g[2 * hs:3 * hs], tmp, out=self._h)

    def _attend(self) -> None:
        """Scaled dot-product attention of this frame's query over the context: ``_r`` (D_y,) = read-out."""
        s, r1 = self._s, self._r1
        np.dot(self._ph[self._sl_q], self.KT, out=s)
        np.subtract(s, s.max(), out=s)
        np.exp(s, out=s)
        np.dot(self.VT1, s, out=r1)
        np.divide(r1[:-1], r1[-1], out=self._r)

    def _heads(self) -> np.ndarray:
        """The six f_y heads on ``[r, h, z]`` -> (D_y,) normalised mean (a view of a buffer)."""
        w, x = self.w, self._l0
        g = w.w_last.shape[0]
        np.dot(self._r, w.w_r, out=x)
        x += self._zc
        x += self._ph[self._sl_head]
        np.maximum(x, 0.0, out=x)
        x = x.reshape(g, 1, -1)
        for (wk, bk), out in zip(w.mid, self._mid):
            np.matmul(x, wk, out=out)
            out += bk
            np.maximum(out, 0.0, out=out)
            x = out
        np.matmul(x[:, None], w.w_last, out=self._mean4)  # (G, 1, 1, O) @ (G, 1, O, 1)
        self._mean += w.b_last
        return self._mean


class OnlinePolicy:
    """A model plus the safety filter, one frame at a time (DESIGN.md).

    model: any :class:`cchp.contract.TwistModel`; context: list of ``(x, y)``
    clips of the user (None for context-free models); ``z_mode`` as in
    :class:`NetStepper` (context models only).
    """

    def __init__(self, model, context=None, safety: SafetyConfig | None = None, z_mode: str = "mean",
                 seed: int = 0) -> None:
        self.model = model
        self.safety = SafetyFilter(safety)
        if getattr(model, "uses_context", False) and z_mode != "mean":
            self._stepper = model.stepper(context, z_mode=z_mode, seed=seed)
        else:
            self._stepper = model.stepper(context)
        self.reset()

    @property
    def config(self) -> SafetyConfig:
        return self.safety.config

    def reset(self) -> None:
        """Forget the interaction: recurrent state, safety state, hand-loss timer."""
        self._stepper.reset()
        self.safety.reset()
        self._lost_s = 0.0
        self._ended = False
        self._last_t: float | None = None
        self.status = "ready"

    def step(self, keypoints: np.ndarray, t_s: float | None = None) -> np.ndarray:
        """(21, 3) keypoints (m, world frame, NaN = missing) -> (6,) safe twist (m/s, rad/s, world).

        ``t_s``: capture time in seconds (optional; default frames at the
        safety config's rate). Wrong shapes raise DataError (after stopping);
        inf, huge or out-of-order input stops (zero twist); a hand lost past
        ``hand_timeout_s`` stops and ends the interaction.
        """
        try:
            arr = np.asarray(keypoints, dtype=np.float64)
        except (TypeError, ValueError) as e:
            self._fault("malformed")
            raise DataError("keypoints must be a (21, 3) numeric array (metres, world frame)") from e
        if arr.shape != (21, 3):
            self._fault("malformed")
            raise DataError(f"keypoints must have shape (21, 3) (metres, world frame), got {arr.shape}")
        dt = self._dt(t_s)
        if dt is None or (np.abs(arr) > self.config.max_abs_coord_m).any():  # inf or far (NaN compares False)
            return self._fault("malformed")
        if math.isnan(arr.take(_PALM_FLAT).sum()):  # the values are NaN or bounded here, so the sum is NaN iff one is
            return self._lost(dt)
        self._lost_s = 0.0
        if self._ended:
            self._stepper.reset()
            self._ended = False
        try:
            raw = self._stepper.step(arr)
        except (ValueError, FloatingPointError, DataError):
            return self._fault("model-error")
        self.status = "ok"
        return self.safety.apply(raw, dt)

    def _dt(self, t_s: float | None) -> float | None:
        if t_s is None:
            return 1.0 / self.config.rate_hz
        t = float(t_s)
        if not math.isfinite(t) or (self._last_t is not None and t <= self._last_t):
            return None
        dt = 1.0 / self.config.rate_hz if self._last_t is None else t - self._last_t
        self._last_t = t
        if dt > self.config.hand_timeout_s:  # stale stream: start a new interaction from rest
            self.safety.stop()
            self._ended = True
            dt = 1.0 / self.config.rate_hz
        return dt

    def _lost(self, dt: float) -> np.ndarray:
        self._lost_s += dt
        if self._lost_s > self.config.hand_timeout_s:
            self._ended = True
            self.status = "hand-lost"
            return self.safety.stop()
        self.status = "hand-missing"
        return self.safety.decay(dt)

    def _fault(self, why: str) -> np.ndarray:
        self.status = why
        self._ended = True
        return self.safety.stop()
