"""The LSTM baseline of Table I under the model contract: features -> 2-layer LSTM (128) -> MLP -> mean, std.

Context-free; trained with the Gaussian NLL of each twist dimension. Inside,
features and twists are normalised (:class:`cchp.data.Normaliser`); at the
contract's boundary keypoints are (n, 21, 3) m and twists (n, 6) m/s rad/s,
world frame.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from cchp.features.clips import Normaliser
from cchp.features.hand import FeatureStream, check_keypoints, clip_features
from cchp.model.configs import LSTMConfig
from cchp.model.layers import mlp


class LSTMNet(nn.Module):
    """x features (B, T, F) -> mean, std (B, T, D_y), all normalised."""

    def __init__(self, config: LSTMConfig) -> None:
        super().__init__()
        c = self.config = config
        self.lstm = nn.LSTM(c.n_features, c.hidden, num_layers=c.layers, batch_first=True)
        self.out = mlp([c.hidden, *c.head, 2 * c.d_y], last_relu=False)

    def forward(self, feat: torch.Tensor, state=None):
        """feat (B, T, F), state the LSTM's (h, c) or None -> mean (B, T, D_y), std (B, T, D_y), state."""
        h, state = self.lstm(feat, state)
        o = self.out(h)
        mu, raw = o[..., : self.config.d_y], o[..., self.config.d_y:]
        return mu, self.config.min_std + nn.functional.softplus(raw), state

    def predict_batch(self, batch: dict) -> torch.Tensor:
        """Means (B, T, D_y) of a batch's targets (:func:`cchp.data.make_batch`; the contexts are ignored)."""
        return self(batch["feat"])[0]

    def loss(self, batch: dict, p_tf: float = 0.0, generator: torch.Generator | None = None):
        """Gaussian NLL per target step of a training batch (and its terms); ``p_tf`` and ``generator`` are
        unused (nothing is fed back)."""
        mu, sd, _ = self(batch["feat"])
        y, m = batch["y"], batch["mask"]
        nll = (0.5 * ((y - mu) / sd) ** 2 + torch.log(sd) + 0.9189385332046727).sum(-1)
        steps = m.sum().clamp_min(1.0)
        total = (nll * m).sum() / steps
        mse = (((y - mu) ** 2).sum(-1) * m).sum() / steps
        return total, {"loss": float(total.detach()), "nll": float(total.detach()), "kl": 0.0,
                       "mse": float(mse.detach())}


class LSTMTwistModel:
    """The 2-layer LSTM baseline behind the model contract (context ignored)."""

    name = "lstm"
    uses_context = False

    def __init__(self, net: LSTMNet, norm: Normaliser, rate_hz: float = 30.0, meta: dict | None = None) -> None:
        self.net, self.norm, self.rate_hz, self.meta = net, norm, float(rate_hz), dict(meta or {})
        self.net.eval()

    @classmethod
    def fresh(cls, config: LSTMConfig | None = None, norm: Normaliser | None = None,
              rate_hz: float = 30.0) -> "LSTMTwistModel":
        """An untrained model (random weights; identity normalisation unless ``norm``), frames at ``rate_hz``."""
        cfg = config or LSTMConfig()
        return cls(LSTMNet(cfg), norm or Normaliser.identity(cfg.n_features), rate_hz)

    @property
    def config(self) -> LSTMConfig:
        """The network's sizes."""
        return self.net.config

    def predict(self, x: np.ndarray, context=None) -> np.ndarray:
        """(n, 21, 3) keypoints (m, world) -> (n, 6) mean twist (m/s, rad/s, world); the context is ignored."""
        x = check_keypoints(x, "x")
        f = torch.from_numpy(self.norm.feat(clip_features(x, self.rate_hz)))[None]
        with torch.no_grad():
            mu, _, _ = self.net(f)
        return self.norm.y_out(mu[0].numpy())

    def predict_many(self, xs, contexts=None) -> list[np.ndarray]:
        """:meth:`predict` of each (n_i, 21, 3) keypoint clip (m, world) -> list of (n_i, 6) (m/s, rad/s, world)."""
        return [self.predict(x) for x in xs]

    def stepper(self, context=None) -> "LSTMStepper":
        """The LSTM one (21, 3) frame at a time (the context is ignored)."""
        return LSTMStepper(self)


class LSTMStepper:
    """The LSTM baseline one frame at a time, carrying (h, c)."""

    def __init__(self, model: LSTMTwistModel) -> None:
        self.model = model
        self.stream = FeatureStream(model.rate_hz)
        self.reset()

    def reset(self) -> None:
        """Start a new interaction (zero state, new feature stream)."""
        self.stream.reset()
        self.state = None

    def step(self, frame: np.ndarray) -> np.ndarray:
        """(21, 3) keypoints (m, world; NaN = missing) -> (6,) twist (m/s, rad/s, world)."""
        f = torch.from_numpy(self.model.norm.feat(self.stream.push(frame)))[None, None]
        with torch.no_grad():
            mu, _, self.state = self.model.net(f, self.state)
        return self.model.norm.y_out(mu[0, 0].numpy()).astype(np.float64)
