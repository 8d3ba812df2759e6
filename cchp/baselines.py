"""The baselines of Table I under the model contract: motion cloning and a 2-layer LSTM.

(RANP, the third, is CCHP without the y_{t-1} input: :func:`cchp.model.RANP`.)

- :class:`MotionCloning` mirrors the hand's twist to the end effector: the
  wrist velocity and the palm angular velocity (causal moving average over
  ``window`` frames) mapped by a fitted gain and frame,
  ``v = g_v Q_v v_hand``, ``w = g_w Q_w w_hand``, with ``Q`` orthogonal
  (a reflection allowed: users often mirror) fitted by scaled Procrustes on
  the train clips. Pure numpy, context-free.
- :class:`LSTMTwistModel`: features -> 2-layer LSTM (128) -> MLP -> Gaussian
  mean and std per twist dimension; context-free.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from cchp.core.errors import DataError
from cchp.features import N_FEATURES, FeatureStream, check_keypoints, clip_features

_WRIST_VEL = slice(60, 63)
_PALM_OMEGA = slice(132, 135)


def causal_mean(a: np.ndarray, window: int) -> np.ndarray:
    """Mean of the last ``window`` rows (fewer at the start) for each row of a (n, d)."""
    c = np.cumsum(np.concatenate([np.zeros((1, a.shape[1])), a]), axis=0)
    idx = np.arange(1, a.shape[0] + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)[:, None]


def hand_twist(x: np.ndarray, rate_hz: float, window: int) -> np.ndarray:
    """(n, 21, 3) keypoints -> (n, 6) smoothed hand twist (wrist velocity m/s, palm rate rad/s, world)."""
    f = clip_features(x, rate_hz).astype(np.float64)
    return causal_mean(np.concatenate([f[:, _WRIST_VEL], f[:, _PALM_OMEGA]], axis=1), window)


def procrustes(hand: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, float]:
    """Orthogonal Q (3, 3) (reflections allowed) and gain g >= 0 minimising |target - g Q hand|^2.

    hand, target: (n, 3). The least-squares optimum: Q = U V^T from the SVD
    of ``target^T hand``; g = trace(S) / |hand|^2.
    """
    m = target.T @ hand
    u, s, vt = np.linalg.svd(m)
    q = u @ vt
    denom = float((hand**2).sum())
    return q, (float(s.sum()) / denom if denom > 0 else 0.0)


@dataclass(frozen=True)
class MotionCloningParams:
    """Fitted mapping: Q_v, Q_w (3, 3) orthogonal, gains g_v [1], g_w [1], ``window`` frames, ``rate_hz``."""

    q_v: tuple
    g_v: float
    q_w: tuple
    g_w: float
    window: int = 5
    rate_hz: float = 30.0

    def __post_init__(self) -> None:
        for q in (self.q_v, self.q_w):
            m = np.asarray(q, float)
            if m.shape != (3, 3) or not np.allclose(m @ m.T, np.eye(3), atol=1e-6):
                raise DataError("motion cloning frames must be orthogonal 3x3 matrices")
        if self.window < 1 or not self.rate_hz > 0 or self.g_v < 0 or self.g_w < 0:
            raise DataError("motion cloning needs window >= 1, rate_hz > 0 and non-negative gains")

    def to_dict(self) -> dict:
        """Plain Python numbers only (checkpoints load with ``weights_only=True``)."""
        plain = lambda q: [[float(v) for v in row] for row in q]  # noqa: E731
        return {"q_v": plain(self.q_v), "g_v": float(self.g_v), "q_w": plain(self.q_w), "g_w": float(self.g_w),
                "window": int(self.window), "rate_hz": float(self.rate_hz)}


class MotionCloning:
    """Motion cloning (Table I's MC) under the model contract; see the module docstring."""

    name = "mc"
    uses_context = False

    def __init__(self, params: MotionCloningParams | None = None) -> None:
        eye = tuple(map(tuple, np.eye(3)))
        self.params = params or MotionCloningParams(eye, 1.0, eye, 1.0)
        self.meta: dict = {}
        self._qv = np.asarray(self.params.q_v, float)
        self._qw = np.asarray(self.params.q_w, float)

    @classmethod
    def fit(cls, clips: Sequence, window: int = 5, rate_hz: float = 30.0) -> "MotionCloning":
        """Fit gain and frame on train clips (objects with ``x`` (n, 21, 3) and ``y`` (n, 6))."""
        if not clips:
            raise DataError("motion cloning needs at least one train clip to fit")
        hand = np.concatenate([hand_twist(c.x, rate_hz, window) for c in clips])
        y = np.concatenate([np.asarray(c.y, float) for c in clips])
        qv, gv = procrustes(hand[:, :3], y[:, :3])
        qw, gw = procrustes(hand[:, 3:], y[:, 3:])
        tup = lambda m: tuple(map(tuple, m.tolist()))  # noqa: E731
        return cls(MotionCloningParams(tup(qv), gv, tup(qw), gw, window, rate_hz))

    def map(self, hand: np.ndarray) -> np.ndarray:
        """(n, 6) hand twist -> (n, 6) end-effector twist."""
        p = self.params
        return np.concatenate([p.g_v * hand[:, :3] @ self._qv.T, p.g_w * hand[:, 3:] @ self._qw.T], axis=1)

    def predict(self, x: np.ndarray, context=None) -> np.ndarray:
        """(n, 21, 3) keypoints (m, world) -> (n, 6) twist (m/s, rad/s, world); the context is ignored."""
        x = check_keypoints(x, "x")
        return self.map(hand_twist(x, self.params.rate_hz, self.params.window)).astype(np.float32)

    def stepper(self, context=None) -> "MotionCloningStepper":
        return MotionCloningStepper(self)


class MotionCloningStepper:
    """Motion cloning one frame at a time (same output as ``predict`` on the frames so far)."""

    def __init__(self, model: MotionCloning) -> None:
        self.model = model
        self.stream = FeatureStream(model.params.rate_hz)
        self.reset()

    def reset(self) -> None:
        self.stream.reset()
        self.buf: deque[np.ndarray] = deque(maxlen=self.model.params.window)

    def step(self, frame: np.ndarray) -> np.ndarray:
        f = self.stream.push(frame).astype(np.float64)
        self.buf.append(np.concatenate([f[_WRIST_VEL], f[_PALM_OMEGA]]))
        return self.model.map(np.mean(self.buf, axis=0)[None])[0]


@dataclass(frozen=True)
class LSTMConfig:
    """The context-free LSTM baseline: features -> ``layers`` x LSTM(``hidden``) -> MLP ``head`` -> mean, std."""

    n_features: int = N_FEATURES
    d_y: int = 6
    hidden: int = 128
    layers: int = 2
    head: tuple[int, ...] = (64,)
    min_std: float = 0.01

    def __post_init__(self) -> None:
        if min(self.n_features, self.d_y, self.hidden, self.layers, *self.head) < 1:
            raise DataError("LSTM sizes must be positive")
        if not 0 < self.min_std < 1:
            raise DataError("min_std must be in (0, 1)")
        object.__setattr__(self, "head", tuple(self.head))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["head"] = list(self.head)
        return d


def _lstm_net(config: LSTMConfig):
    import torch
    from torch import nn

    from cchp.model import mlp

    class LSTMNet(nn.Module):
        """x features (B, T, F) -> mean, std (B, T, D_y), all normalised."""

        def __init__(self, c: LSTMConfig) -> None:
            super().__init__()
            self.config = c
            self.lstm = nn.LSTM(c.n_features, c.hidden, num_layers=c.layers, batch_first=True)
            self.out = mlp([c.hidden, *c.head, 2 * c.d_y], last_relu=False)

        def forward(self, feat, state=None):
            h, state = self.lstm(feat, state)
            o = self.out(h)
            mu, raw = o[..., : self.config.d_y], o[..., self.config.d_y:]
            return mu, self.config.min_std + nn.functional.softplus(raw), state

        def loss(self, batch, p_tf: float = 0.0, generator=None):
            mu, sd, _ = self(batch["feat"])
            y, m = batch["y"], batch["mask"]
            nll = (0.5 * ((y - mu) / sd) ** 2 + torch.log(sd) + 0.9189385332046727).sum(-1)
            steps = m.sum().clamp_min(1.0)
            total = (nll * m).sum() / steps
            mse = (((y - mu) ** 2).sum(-1) * m).sum() / steps
            return total, {"loss": float(total.detach()), "nll": float(total.detach()), "kl": 0.0, "mse": float(mse.detach())}

    return LSTMNet(config)


class LSTMTwistModel:
    """The 2-layer LSTM baseline behind the model contract (context ignored)."""

    uses_context = False

    def __init__(self, net, norm, rate_hz: float = 30.0, meta: dict | None = None) -> None:
        self.name = "lstm"
        self.net, self.norm, self.rate_hz, self.meta = net, norm, float(rate_hz), dict(meta or {})
        self.net.eval()

    @classmethod
    def fresh(cls, config: LSTMConfig | None = None, norm=None, rate_hz: float = 30.0) -> "LSTMTwistModel":
        from cchp.data import Normaliser

        cfg = config or LSTMConfig()
        return cls(_lstm_net(cfg), norm or Normaliser.identity(cfg.n_features), rate_hz)

    @property
    def config(self) -> LSTMConfig:
        return self.net.config

    def predict(self, x: np.ndarray, context=None) -> np.ndarray:
        """(n, 21, 3) keypoints (m, world) -> (n, 6) mean twist (m/s, rad/s, world)."""
        import torch

        x = check_keypoints(x, "x")
        f = torch.from_numpy(self.norm.feat(clip_features(x, self.rate_hz)))[None]
        with torch.no_grad():
            mu, _, _ = self.net(f)
        return self.norm.y_out(mu[0].numpy())

    def stepper(self, context=None) -> "LSTMStepper":
        return LSTMStepper(self)


class LSTMStepper:
    """The LSTM baseline one frame at a time, carrying (h, c)."""

    def __init__(self, model: LSTMTwistModel) -> None:
        self.model = model
        self.stream = FeatureStream(model.rate_hz)
        self.reset()

    def reset(self) -> None:
        self.stream.reset()
        self.state = None

    def step(self, frame: np.ndarray) -> np.ndarray:
        import torch

        f = torch.from_numpy(self.model.norm.feat(self.stream.push(frame)))[None, None]
        with torch.no_grad():
            mu, _, self.state = self.model.net(f, self.state)
        return self.model.norm.y_out(mu[0, 0].numpy()).astype(np.float64)
