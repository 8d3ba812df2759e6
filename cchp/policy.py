"""The online policy: one camera frame in, one safe twist out.

:class:`OnlinePolicy` wraps any model of the contract (:mod:`cchp.contract`):
the context is encoded once (in ``model.stepper``), each ``step`` carries the
recurrent state, and the safety filter (:mod:`cchp.safety`) sits inside
``step``. :class:`NetStepper` is the real-time numpy kernel of CCHP / RANP:
the torch weights are copied once into float32 arrays, so a step costs a
few matrix-vector products and one pass over the context keys.
"""

from __future__ import annotations

import numpy as np

from cchp.errors import DataError
from cchp.features import FeatureStream
from cchp.safety import SafetyConfig, SafetyFilter

_PALM = (0, 5, 17)  # wrist, index base, little base: without them there is no hand frame


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


class NetStepper:
    """CCHP / RANP one frame at a time (raw twist, no safety filter).

    ``z_mode``: ``"mean"`` uses the mean of q(z | C); ``"sample"`` draws z
    from q(z | C) once per interaction (at construction and each ``reset``),
    from a generator seeded with ``seed``.
    """

    def __init__(self, model, context, z_mode: str = "mean", seed: int = 0) -> None:
        if z_mode not in ("mean", "sample"):
            raise DataError(f"z_mode must be 'mean' or 'sample', got {z_mode!r}")
        net, cfg = model.net, model.config
        ctx = model.encode(context)
        valid = ctx.mask[0].numpy() > 0
        scale = np.float32(1.0 / np.sqrt(ctx.keys.shape[-1]))
        self.K = np.ascontiguousarray(ctx.keys[0].numpy()[valid] * scale, dtype=np.float32)
        self.VT = np.ascontiguousarray(ctx.y[0].numpy()[valid].T, dtype=np.float32)
        self.z_mu, self.z_std = (p[0].numpy().astype(np.float32) for p in ctx.prior)
        self.norm, self.cfg, self.z_mode = model.norm, cfg, z_mode
        self.rng = np.random.default_rng(seed)
        sd = {k: v.detach().numpy().astype(np.float32) for k, v in net.state_dict().items()}
        lin = [(m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy())
               for m in net.f_hand if hasattr(m, "weight")]
        nf = cfg.n_features
        self.hand = [(lin[0][0][:nf].copy(), lin[0][0][nf:].copy(), lin[0][1])] + lin[1:]
        w_ih = sd["cell.weight_ih"].T
        ne = cfg.f_hand[-1]
        self.W_e, self.W_y = w_ih[:ne].copy(), w_ih[ne:].copy()
        self.W_hh = sd["cell.weight_hh"].T.copy()
        self.b_lstm = sd["cell.bias_ih"] + sd["cell.bias_hh"]
        self.W_key = sd["key.weight"].T.copy() if net.key is not None else None
        self.heads = [(w.detach().numpy(), b.detach().numpy()) for w, b in zip(net.f_y.weights, net.f_y.biases)]
        self.stream = FeatureStream(model.rate_hz)
        self.reset()

    def reset(self) -> None:
        """Start a new interaction: zero state, new feature stream, z drawn again (``"sample"``)."""
        hsz = self.cfg.hidden
        self.h = np.zeros(hsz, np.float32)
        self.c = np.zeros(hsz, np.float32)
        self.y_prev = np.zeros(self.cfg.d_y, np.float32)
        self.stream.reset()
        if self.z_mode == "sample":
            eps = self.rng.standard_normal(self.z_mu.shape).astype(np.float32)
            self.z = self.z_mu + self.z_std * eps
        else:
            self.z = self.z_mu.copy()
        self.last_attention: np.ndarray | None = None

    def step(self, frame: np.ndarray) -> np.ndarray:
        """(21, 3) keypoints (m, world; NaN = missing) -> (6,) raw twist (m/s, rad/s, world)."""
        f = self.norm.feat(self.stream.push(frame))
        (w_f, w_h, b), *more = self.hand
        a = np.maximum(f @ w_f + self.h @ w_h + b, 0.0)
        for w, b in more:
            a = np.maximum(a @ w + b, 0.0)
        g = a @ self.W_e + self.h @ self.W_hh + self.b_lstm
        if self.cfg.autoregressive:
            g += self.y_prev @ self.W_y
        hs = self.cfg.hidden
        sg = _sigmoid(g)
        self.c = sg[hs:2 * hs] * self.c + sg[:hs] * np.tanh(g[2 * hs:3 * hs])
        self.h = sg[3 * hs:] * np.tanh(self.c)
        q = self.h @ self.W_key if self.W_key is not None else self.h
        s = self.K @ q
        e = np.exp(s - s.max())
        w = e / e.sum()
        self.last_attention = w
        r = self.VT @ w
        x = np.concatenate([r, self.h, self.z])
        (w0, b0), *rest = self.heads
        hh = (x @ w0 + b0)[:, None, :]  # (G, 1, out): one matrix-vector product per twist dimension
        for wk, bk in rest:
            hh = np.matmul(np.maximum(hh, 0.0), wk) + bk[:, None, :]
        hh = hh[:, 0]
        mean = hh[:, 0].astype(np.float32)
        self.y_prev = mean
        return self.norm.y_out(mean).astype(np.float64)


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
        if dt is None or np.isinf(arr).any() or (np.abs(np.nan_to_num(arr)) > self.config.max_abs_coord_m).any():
            return self._fault("malformed")
        if np.isnan(arr[list(_PALM)]).any():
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
        if not np.isfinite(t) or (self._last_t is not None and t <= self._last_t):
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
