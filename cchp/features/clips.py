"""Clips as the models see them: arrays, the normalisation, and a batch of targets with their contexts.

- :class:`ClipArrays`: one clip, x (n, 21, 3) m world, y (n, 6) m/s rad/s world, and its features.
- :class:`Normaliser`: per-dimension statistics of the train clips only; models
  see features and twists divided by them.
- :func:`make_batch`: targets and their contexts as one normalised torch
  batch, each context clip stored once in a pool: ``feat`` (B, T, F), ``y``
  (B, T, 6), ``mask`` (B, T) for the targets, ``pool_*`` and ``ctx_index``
  for the contexts.
- :func:`random_remap`: a signed permutation of the twist axes, or an orthogonal map that mixes them
  (training's remapping, :class:`cchp.training.ContextSampler`).
- :func:`hand_noise`: Table I's Noisy perturbation of a hand (``cchp eval``).

Nothing here reads a data set (that is :mod:`cchp.data`), so a checkpoint loads without it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from cchp.core.errors import DataError
from cchp.core.so3 import exp_map
from cchp.features.hand import N_FEATURES, clip_features

if TYPE_CHECKING:
    from annotate.dataset import Clip


@dataclass(eq=False)
class ClipArrays:
    """One clip for the models: x (n, 21, 3) float32 m world, y (n, 6) float32 m/s rad/s world."""

    id: str
    user: str
    label: str
    x: np.ndarray
    y: np.ndarray
    rate_hz: float = 30.0
    _feat: np.ndarray | None = field(default=None, repr=False)

    @classmethod
    def of(cls, clip: Clip, rate_hz: float) -> "ClipArrays":
        return cls(clip.id, clip.user, clip.label, clip.x, clip.y, rate_hz)

    @property
    def features(self) -> np.ndarray:
        """(n, N_FEATURES) float32 clean features (cached)."""
        if self._feat is None:
            self._feat = clip_features(self.x, self.rate_hz)
        return self._feat


@dataclass(frozen=True)
class Normaliser:
    """Per-dimension statistics from the train clips; features are clipped to +-``clip`` after scaling.

    feat_mean, feat_std: (F,); y_std: (6,) (twists are scaled, not shifted,
    so that zero twist stays zero).
    """

    feat_mean: np.ndarray
    feat_std: np.ndarray
    y_std: np.ndarray
    clip: float = 10.0

    @classmethod
    def identity(cls, n_features: int = N_FEATURES) -> "Normaliser":
        """No scaling: zero means, unit standard deviations (an untrained model's)."""
        return cls(np.zeros(n_features, np.float32), np.ones(n_features, np.float32), np.ones(6, np.float32))

    @classmethod
    def fit(cls, clips: Sequence[ClipArrays]) -> "Normaliser":
        """Statistics of the train clips' features (mean, std per feature) and twists (RMS per dimension)."""
        if not clips:
            raise DataError("no train clips to compute the normalisation from")
        f = np.concatenate([c.features for c in clips]).astype(np.float64)
        y = np.concatenate([c.y for c in clips]).astype(np.float64)
        std = f.std(0)
        return cls(f.mean(0).astype(np.float32), np.where(std > 1e-6, std, 1.0).astype(np.float32),
                   np.maximum(np.sqrt((y**2).mean(0)), 1e-6).astype(np.float32))

    def feat(self, f: np.ndarray) -> np.ndarray:
        """Features (..., F) -> normalised float32, clipped to +-``clip`` standard deviations."""
        return np.clip((f - self.feat_mean) / self.feat_std, -self.clip, self.clip).astype(np.float32)

    def y_in(self, y: np.ndarray) -> np.ndarray:
        """Twists (..., 6) m/s rad/s -> normalised float32 (divided by the train RMS)."""
        return (np.asarray(y) / self.y_std).astype(np.float32)

    def y_out(self, y: np.ndarray) -> np.ndarray:
        """Normalised twists (..., 6) -> m/s rad/s float32."""
        return (np.asarray(y) * self.y_std).astype(np.float32)

    def to_dict(self) -> dict:
        """Plain lists (a checkpoint's ``normaliser``; the checkpoint names the feature set)."""
        return {"feat_mean": self.feat_mean.tolist(), "feat_std": self.feat_std.tolist(),
                "y_std": self.y_std.tolist(), "clip": self.clip}

    @classmethod
    def from_dict(cls, d: dict) -> "Normaliser":
        """The inverse of :meth:`to_dict`."""
        return cls(np.asarray(d["feat_mean"], np.float32), np.asarray(d["feat_std"], np.float32),
                   np.asarray(d["y_std"], np.float32), float(d.get("clip", 10.0)))


def pad_stack(arrays: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Stack (n_i, ...) arrays into (N, max n, ...) zero-padded, with a (N, max n) float32 mask."""
    length = max(a.shape[0] for a in arrays)
    out = np.zeros((len(arrays), length, *arrays[0].shape[1:]), np.float32)
    mask = np.zeros((len(arrays), length), np.float32)
    for i, a in enumerate(arrays):
        out[i, : a.shape[0]] = a
        mask[i, : a.shape[0]] = 1.0
    return out, mask


#: the kinds of training remap (:func:`random_remap`)
REMAP_KINDS = ("axes", "orthogonal")


def random_remap(rng: np.random.Generator, kind: str = "axes") -> np.ndarray:
    """A (6, 6) map of a normalised twist (vx, vy, vz, wx, wy, wz), applied as ``y @ map.T``.

    - ``axes``: block-diagonal, a random signed permutation of (vx, vy, vz), another of (wx, wy, wz);
      improper maps included (a mirroring user);
    - ``orthogonal``: a Haar-random 6 x 6 orthogonal map (QR of a Gaussian matrix, signs fixed by R's
      diagonal), which mixes translation and rotation: a user whose hand turns for the box to move, or
      moves along any axes, as the context families (docs/model.md) do.
    """
    if kind not in REMAP_KINDS:
        raise DataError(f"remap kind must be one of {', '.join(REMAP_KINDS)}, got {kind!r}")
    if kind == "orthogonal":
        q, r = np.linalg.qr(rng.normal(size=(6, 6)))
        return q * np.where(np.diag(r) < 0, -1.0, 1.0)[None, :]
    out = np.zeros((6, 6))
    for b in (0, 3):
        out[b:b + 3, b:b + 3] = np.eye(3)[rng.permutation(3)] * rng.choice([-1.0, 1.0], size=3)[:, None]
    return out


def hand_noise(x: np.ndarray, sigma_t: float, sigma_r: float, rng: np.random.Generator) -> np.ndarray:
    """x (n, 21, 3) m with each frame turned about its wrist (keypoint 0) by a Gaussian axis-angle of
    ``sigma_r`` rad per axis and moved by a Gaussian of ``sigma_t`` m per axis, drawn per frame: Table I's
    Noisy setting at the paper's sigmas (:data:`cchp.model.contract.NOISY_SIGMA_R_RAD`, ``NOISY_SIGMA_T_M``)."""
    x = np.asarray(x, np.float64)
    n = x.shape[0]
    R = exp_map(rng.normal(0.0, sigma_r, (n, 3)))
    wrist = x[:, :1]
    out = np.einsum("nij,nkj->nki", R, x - wrist) + wrist + rng.normal(0.0, sigma_t, (n, 1, 3))
    return out.astype(np.float32)


def make_batch(targets: Sequence[ClipArrays], contexts: Sequence[Sequence[ClipArrays]], norm: Normaliser,
               noise_std: float = 0.0, rng: np.random.Generator | None = None,
               remaps: dict[str, np.ndarray] | None = None) -> dict:
    """Normalised torch batch of targets and their contexts (see the module docstring).

    The context clips are stored once each in a pool (``pool_feat`` (P, Tc, F),
    ``pool_y`` (P, Tc, 6), ``pool_mask`` (P, Tc)); ``ctx_index`` (B, K) int64
    names each target's context clips in the pool (-1 = none), so that a
    clip shared by several targets is encoded once. ``remaps``: user -> (6, 6)
    map applied to that user's normalised twists (targets and pool).
    """
    import torch

    remaps = remaps or {}

    def twists(c: ClipArrays) -> np.ndarray:
        y = norm.y_in(c.y)
        return (y @ remaps[c.user].T).astype(np.float32) if c.user in remaps else y

    def feats(c: ClipArrays) -> np.ndarray:
        if noise_std > 0 and rng is not None:
            noisy = c.x + rng.normal(0.0, noise_std, c.x.shape).astype(np.float32)
            return norm.feat(clip_features(noisy, c.rate_hz))
        return norm.feat(c.features)

    f, m = pad_stack([feats(c) for c in targets])
    y, _ = pad_stack([twists(c) for c in targets])
    pool: dict[str, ClipArrays] = {}
    for ctx in contexts:
        for c in ctx:
            pool.setdefault(c.id, c)
    order = {cid: i for i, cid in enumerate(pool)}
    pf, pm = pad_stack([feats(c) for c in pool.values()])
    py, _ = pad_stack([twists(c) for c in pool.values()])
    k = max(len(ctx) for ctx in contexts)
    index = np.full((len(targets), k), -1, np.int64)
    for j, ctx in enumerate(contexts):
        index[j, : len(ctx)] = [order[c.id] for c in ctx]
    t = torch.from_numpy
    return {"feat": t(f), "y": t(y), "mask": t(m), "pool_feat": t(pf), "pool_y": t(py), "pool_mask": t(pm),
            "ctx_index": t(index)}


def batch_rows(batch: dict, rows: slice) -> dict:
    """The targets ``rows`` of a :func:`make_batch` batch with their contexts: the pool keeps only the clips
    their ``ctx_index`` names (in the pool's order), re-indexed; padded lengths stay the batch's."""
    import torch

    idx = batch["ctx_index"][rows]
    used = torch.unique(idx[idx >= 0])
    new = torch.full((batch["pool_y"].shape[0],), -1, dtype=idx.dtype)
    new[used] = torch.arange(len(used), dtype=idx.dtype)
    out = {k: batch[k][rows] for k in ("feat", "y", "mask")}
    out.update({k: batch[k][used] for k in ("pool_feat", "pool_y", "pool_mask")})
    out["ctx_index"] = torch.where(idx >= 0, new[idx.clamp_min(0)], idx)
    return out
