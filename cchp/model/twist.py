"""CCHP and RANP behind the model contract (:mod:`cchp.model.contract`): raw keypoints in, twists out.

Units at this boundary: keypoints x (n, 21, 3) in metres, world frame, NaN
where missing; twists (n, 6) as (vx, vy, vz) m/s and (wx, wy, wz) rad/s,
world frame. A context is a sequence of ``(x, y)`` clips of one user. Inside,
everything is normalised by the model's :class:`cchp.data.Normaliser`.
"""

from __future__ import annotations

import numpy as np
import torch

from cchp.core.errors import DataError
from cchp.features.clips import ClipArrays, Normaliser, make_batch, pad_stack
from cchp.features.hand import check_keypoints, clip_features
from cchp.model.configs import CCHPConfig
from cchp.model.net import CCHPNet, Encoded
from cchp.model.online_stepper import NetStepper


def check_context(context) -> list[tuple[np.ndarray, np.ndarray]]:
    """Validate a context: a non-empty sequence of (x (n, 21, 3) m, y (n, 6) m/s rad/s, finite) pairs;
    returns them as float32 arrays (DataError naming the clip otherwise)."""
    if context is None or len(context) == 0:
        raise DataError("this model needs a context: a list of (x, y) clips of the user")
    out = []
    for i, item in enumerate(context):
        try:
            x, y = item
        except (TypeError, ValueError) as e:
            raise DataError(f"context item {i} must be an (x, y) pair") from e
        x = np.asarray(x, np.float32)
        y = np.asarray(y, np.float32)
        if x.ndim != 3 or x.shape[1:] != (21, 3) or y.shape != (x.shape[0], 6) or x.shape[0] < 1:
            raise DataError(f"context clip {i}: x must be (n, 21, 3) and y (n, 6), got {x.shape} and {y.shape}")
        if not np.all(np.isfinite(y)):
            raise DataError(f"context clip {i}: y must be finite")
        out.append((x, y))
    return out


def context_batch(context, norm: Normaliser, rate_hz: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A context (list of (x (n, 21, 3) m, y (n, 6) m/s rad/s) clips) -> normalised features (1, K, Tc, F),
    twists (1, K, Tc, 6) and mask (1, K, Tc), zero-padded to the longest clip."""
    clips = check_context(context)
    f, m = pad_stack([norm.feat(clip_features(x, rate_hz)) for x, _ in clips])
    y, _ = pad_stack([norm.y_in(y) for _, y in clips])
    return torch.from_numpy(f)[None], torch.from_numpy(y)[None], torch.from_numpy(m)[None]


class NetTwistModel:
    """CCHP or RANP behind the model contract (:mod:`cchp.model.contract`), with its normalisation.

    ``name``: the registry name (``"cchp"`` or ``"ranp"``); ``meta``: what its
    checkpoint says of its data and training. ``predict`` is deterministic: z
    is the mean of q(z | C) and the decoder feeds back its own mean
    prediction. ``stepper(context, z_mode)`` gives the real-time numpy stepper
    (:class:`cchp.model.NetStepper`).
    """

    uses_context = True

    def __init__(self, name: str, net: CCHPNet, norm: Normaliser, rate_hz: float = 30.0,
                 meta: dict | None = None) -> None:
        self.name, self.net, self.norm, self.rate_hz = name, net, norm, float(rate_hz)
        self.meta = dict(meta or {})
        self.net.eval()

    @classmethod
    def fresh(cls, name: str, config: CCHPConfig, norm: Normaliser | None = None,
              rate_hz: float = 30.0) -> "NetTwistModel":
        """An untrained model (random weights; identity normalisation unless ``norm``), frames at ``rate_hz``."""
        return cls(name, CCHPNet(config), norm or Normaliser.identity(config.n_features), rate_hz)

    @property
    def config(self) -> CCHPConfig:
        """The network's sizes and wiring."""
        return self.net.config

    @torch.no_grad()
    def encode(self, context) -> Encoded:
        """Encode a context (list of (x (n, 21, 3) m, y (n, 6) m/s rad/s)) once: keys and values (1, L, .)
        over its L steps, the prior q(z | C) and the ridge weights (normalised)."""
        f, y, m = context_batch(context, self.norm, self.rate_hz)
        return self.net.encode_context(f, y, m)

    @torch.no_grad()
    def predict_full(self, x, context, z: torch.Tensor | None = None) -> dict:
        """x (n, 21, 3) m, world -> {"mean", "std" (n, 6) m/s rad/s world, "attention" (n, L) over the
        context's steps, "z" (D_z,)}; z the mean of q(z | C) unless given (D_z,)."""
        x = check_keypoints(x, "x").astype(np.float32)
        ctx = self.encode(context)
        assert ctx.prior is not None
        z = ctx.prior[0] if z is None else z.reshape(1, -1)
        f = torch.from_numpy(self.norm.feat(clip_features(x, self.rate_hz)))[None]
        mu, sd, att = self.net.decode(f, ctx, z, return_attention=True)
        assert att is not None
        return {"mean": self.norm.y_out(mu[0].numpy()), "std": self.norm.y_out(sd[0].numpy()),
                "attention": att[0].numpy(), "z": z[0].numpy()}

    def predict(self, x, context=None) -> np.ndarray:
        """Whole clip: (n, 21, 3) keypoints (m, world) -> (n, 6) mean twist (m/s, rad/s, world)."""
        return self.predict_full(x, context)["mean"]

    def predict_many(self, xs, contexts, batch_size: int = 32) -> list[np.ndarray]:
        """Batched :meth:`predict`: xs a list of (n_i, 21, 3) keypoints (m, world), contexts a list of lists of
        clips (objects with ``id``, ``x``, ``y``, ``features``, e.g. :class:`cchp.data.ClipArrays`) ->
        list of (n_i, 6) twists (m/s, rad/s, world)."""
        out = []
        for s in range(0, len(xs), batch_size):
            chunk = [check_keypoints(x, "x").astype(np.float32) for x in xs[s:s + batch_size]]
            targets = [ClipArrays(f"target{s + i}", "", "", x, np.zeros((x.shape[0], 6), np.float32), self.rate_hz)
                       for i, x in enumerate(chunk)]
            batch = make_batch(targets, contexts[s:s + batch_size], self.norm)
            with torch.no_grad():
                mu = self.net.predict_batch(batch).numpy()
            out += [self.norm.y_out(mu[i, : x.shape[0]]) for i, x in enumerate(chunk)]
        return out

    def stepper(self, context=None, z_mode: str = "mean", seed: int = 0) -> NetStepper:
        """The online numpy stepper with ``context`` encoded once (z: ``"mean"`` of q(z | C) or ``"sample"``
        one draw per interaction, seeded)."""
        return NetStepper(self, context, z_mode=z_mode, seed=seed)


def CCHP(config: CCHPConfig | None = None) -> NetTwistModel:  # noqa: N802 (the paper's name)
    """The paper-sized CCHP with its default config, untrained, behind the model contract.

    Train it with :func:`cchp.training.train` (``cchp train``); until then its
    normalisation is the identity. Frames at 30 Hz.
    """
    cfg = config or CCHPConfig()
    if not cfg.autoregressive:
        raise DataError("CCHP has autoregressive=True (autoregressive=False is RANP)")
    return NetTwistModel.fresh("cchp", cfg)


def RANP(config: CCHPConfig | None = None) -> NetTwistModel:  # noqa: N802
    """RANP: CCHP without the y_{t-1} input (no temporal dependence between the outputs), untrained."""
    cfg = config or CCHPConfig(autoregressive=False)
    if cfg.autoregressive:
        raise DataError("RANP has autoregressive=False")
    return NetTwistModel.fresh("ranp", cfg)
