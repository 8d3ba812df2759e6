"""Training data for the twist models: a data set + split, the normalisation, the (context, target) sampler.

Following the paper (section V-A, appendix B): a target clip's context comes
from the same user; with probability ``p_match`` (the paper's p_M, default
0.5) the context holds a clip with the target's motion label, otherwise none
with that label. During training the keypoints get Gaussian noise of
variance ``noise_var`` (1e-6 m^2) before the features are computed. The
normalisation statistics come from the train clips only.

Axis remapping (``remap_p``, a departure from the paper, docs/model.md): with
probability ``remap_p`` a user's twists in one batch (targets and context
alike) go through a random signed permutation of the linear axes and another
of the angular axes. Each remap is a plausible other user (one who mirrors,
or turns the wrist about other axes) who gestures like this one, so the
model must read the mapping from the context instead of memorising the
training users' own.

A batch (:meth:`ContextSampler.batch`) is a dict of float32 tensors, all
normalised: ``feat`` (B, T, F), ``y`` (B, T, 6), ``mask`` (B, T) for the
targets and a pool of context clips with ``ctx_index`` (see :func:`make_batch`).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from annotate.dataset import Clip, ClipDataset, Split
from cchp.core.errors import DataError
from cchp.features import FEATURE_VERSION, N_FEATURES, check_feature_version, clip_features


@dataclass(frozen=True)
class SamplerConfig:
    """Context/target sampling: p_M, context clips per target, batch size, input noise (m^2).

    ``match_self``: where the pool holds no other clip of the target's user
    and label, a p_M draw puts the target clip itself in the context (under
    its own input-noise draw) instead of nothing (not in the paper; see
    :meth:`ContextSampler.match_share`).
    """

    p_match: float = 0.5
    context_clips: int = 6
    batch_size: int = 32
    noise_var: float = 1e-6
    remap_p: float = 0.0
    match_self: bool = False

    def __post_init__(self) -> None:
        for name in ("p_match", "remap_p"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise DataError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.context_clips < 1 or self.batch_size < 1:
            raise DataError("context_clips and batch_size must be >= 1")
        if self.noise_var < 0:
            raise DataError("noise_var must be >= 0")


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
        return cls(np.zeros(n_features, np.float32), np.ones(n_features, np.float32), np.ones(6, np.float32))

    @classmethod
    def fit(cls, clips: Sequence[ClipArrays]) -> "Normaliser":
        if not clips:
            raise DataError("no train clips to compute the normalisation from")
        f = np.concatenate([c.features for c in clips]).astype(np.float64)
        y = np.concatenate([c.y for c in clips]).astype(np.float64)
        std = f.std(0)
        return cls(f.mean(0).astype(np.float32), np.where(std > 1e-6, std, 1.0).astype(np.float32),
                   np.maximum(np.sqrt((y**2).mean(0)), 1e-6).astype(np.float32))

    def feat(self, f: np.ndarray) -> np.ndarray:
        return np.clip((f - self.feat_mean) / self.feat_std, -self.clip, self.clip).astype(np.float32)

    def y_in(self, y: np.ndarray) -> np.ndarray:
        return (np.asarray(y) / self.y_std).astype(np.float32)

    def y_out(self, y: np.ndarray) -> np.ndarray:
        return (np.asarray(y) * self.y_std).astype(np.float32)

    def to_dict(self) -> dict:
        return {"feat_mean": self.feat_mean.tolist(), "feat_std": self.feat_std.tolist(),
                "y_std": self.y_std.tolist(), "clip": self.clip, "feature_version": FEATURE_VERSION}

    @classmethod
    def from_dict(cls, d: dict) -> "Normaliser":
        check_feature_version(d.get("feature_version"))
        return cls(np.asarray(d["feat_mean"], np.float32), np.asarray(d["feat_std"], np.float32),
                   np.asarray(d["y_std"], np.float32), float(d.get("clip", 10.0)))


@dataclass
class SplitData:
    """A split's clips as :class:`ClipArrays`; ``matching`` / ``mis_motion`` partition test_in_sample."""

    train: list[ClipArrays]
    test_in: list[ClipArrays]
    test_out: list[ClipArrays]
    matching: set[str]
    hashes: dict[str, str]
    split: Split
    rate_hz: float


def file_hash(path: Path) -> str:
    return "sha256:" + hashlib.sha256(Path(path).read_bytes()).hexdigest()


def load_split_data(root: str | Path, split_name: str) -> SplitData:
    """Load data set ``root`` and its split ``split_name`` (a name under splits/ or a .json path)."""
    ds = ClipDataset(root)
    split = ds.load_split(split_name)
    if not split.train:
        raise DataError(f"split {split.name!r} has no train clips")
    rate = ds.rate_hz

    def arrays(ids: Sequence[str]) -> list[ClipArrays]:
        return [ClipArrays.of(ds.clip(i), rate) for i in ids]

    train, test_in, test_out = arrays(split.train), arrays(split.test_in_sample), arrays(split.test_out_sample)
    matching = matching_ids(split, train, test_in)
    split_path = Path(split_name) if split_name.endswith(".json") else ds.split_path(split_name)
    hashes = {"manifest": file_hash(ds.root / "manifest.json"), "split": file_hash(split_path)}
    return SplitData(train, test_in, test_out, matching, hashes, split, rate)


def matching_ids(split: Split, train: Sequence[ClipArrays], test_in: Sequence[ClipArrays]) -> set[str]:
    """Test-in-sample ids whose motion label appears in the same user's train clips.

    Uses the split's own list when it has one (``extra["matching"]``, written
    by :mod:`quality.splits`), else derives it from the labels.
    """
    marked = split.extra.get("matching")
    if isinstance(marked, list):
        return {str(i) for i in marked}
    seen = {(c.user, c.label) for c in train}
    return {c.id for c in test_in if (c.user, c.label) in seen}


def draw_context(target: ClipArrays, pool: Sequence[ClipArrays], k: int, include_match: bool,
                 rng: np.random.Generator) -> list[ClipArrays]:
    """Up to ``k`` clips of ``target.user`` from ``pool`` (never the target itself).

    ``include_match``: one clip with the target's label is in the context (when
    the pool has one); otherwise no clip with that label is.
    """
    own = [c for c in pool if c.user == target.user and c.id != target.id]
    same = [c for c in own if c.label == target.label]
    other = [c for c in own if c.label != target.label]
    chosen: list[ClipArrays] = []
    if include_match and same:
        chosen.append(same[int(rng.integers(len(same)))])
    need = min(k - len(chosen), len(other))
    if need > 0:
        chosen += [other[i] for i in rng.choice(len(other), size=need, replace=False)]
    if not chosen:
        raise DataError(f"user {target.user} has no other clip to use as context for {target.id}")
    order = rng.permutation(len(chosen))
    return [chosen[i] for i in order]


def pad_stack(arrays: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Stack (n_i, ...) arrays into (N, max n, ...) zero-padded, with a (N, max n) float32 mask."""
    length = max(a.shape[0] for a in arrays)
    out = np.zeros((len(arrays), length, *arrays[0].shape[1:]), np.float32)
    mask = np.zeros((len(arrays), length), np.float32)
    for i, a in enumerate(arrays):
        out[i, : a.shape[0]] = a
        mask[i, : a.shape[0]] = 1.0
    return out, mask


def random_remap(rng: np.random.Generator) -> np.ndarray:
    """(6, 6) block-diagonal map of a twist: a random signed permutation of (vx, vy, vz), another of
    (wx, wy, wz). Improper maps included (a mirroring user)."""
    out = np.zeros((6, 6))
    for b in (0, 3):
        out[b:b + 3, b:b + 3] = np.eye(3)[rng.permutation(3)] * rng.choice([-1.0, 1.0], size=3)[:, None]
    return out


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


class ContextSampler:
    """Draws training batches of (context, target) pairs from a target set and a context pool.

    A batch holds ``users_per_batch`` users with an equal share of targets;
    the targets of one user draw their contexts from one shared random set of
    that user's clips (plus, with probability p_M, a clip with the target's
    label), so each context clip is encoded once per batch. With
    ``config.remap_p`` > 0 some users' twists are remapped (module docstring).
    """

    def __init__(self, targets: Sequence[ClipArrays], pool: Sequence[ClipArrays], norm: Normaliser,
                 config: SamplerConfig, seed: int = 0, users_per_batch: int = 4) -> None:
        if not targets:
            raise DataError("no target clips to sample from")
        self.targets, self.pool, self.norm, self.config = list(targets), list(pool), norm, config
        self.rng = np.random.default_rng(seed)
        self.by_user: dict[str, list[ClipArrays]] = {}
        for c in self.targets:
            self.by_user.setdefault(c.user, []).append(c)
        self.pool_by_user: dict[str, list[ClipArrays]] = {}
        for c in self.pool:
            self.pool_by_user.setdefault(c.user, []).append(c)
        self.users_per_batch = max(1, min(users_per_batch, len(self.by_user)))

    def _contexts(self, targets: list[ClipArrays], user: str) -> list[list[ClipArrays]]:
        c, rng = self.config, self.rng
        own = self.pool_by_user.get(user, [])
        shared_n = min(len(own), c.context_clips + 2)
        shared = [own[i] for i in rng.choice(len(own), size=shared_n, replace=False)] if shared_n else []
        out = []
        for t in targets:
            ctx: list[ClipArrays] = []
            if rng.random() < c.p_match:
                same = [o for o in own if o.label == t.label and o.id != t.id] or ([t] if c.match_self else [])
                if same:
                    ctx.append(same[int(rng.integers(len(same)))])
            ctx += [o for o in shared if o.label != t.label and o.id != t.id][: c.context_clips - len(ctx)]
            if not ctx:
                ctx = draw_context(t, own, c.context_clips, False, rng) if len(own) > 1 else []
            if not ctx:
                raise DataError(f"user {user} has no other clip to use as context for {t.id}")
            out.append(ctx)
        return out

    def match_share(self) -> float:
        """Share of the targets for which the pool holds another clip of the same user and label: p_M can
        put the target's motion in the context only for these (0: p_M has no effect on training)."""
        def has_twin(t: ClipArrays) -> bool:
            return any(o.label == t.label and o.id != t.id for o in self.pool_by_user.get(t.user, []))

        return sum(map(has_twin, self.targets)) / len(self.targets)

    def batch(self, size: int | None = None, noise: bool = True) -> dict:
        c = self.config
        size = size or c.batch_size
        users = list(self.by_user)
        chosen = [users[i] for i in self.rng.choice(len(users), size=self.users_per_batch, replace=False)]
        targets, contexts, remaps = [], [], {}
        for j, u in enumerate(chosen):
            n = size // len(chosen) + (1 if j < size % len(chosen) else 0)
            own = self.by_user[u]
            tg = [own[i] for i in self.rng.choice(len(own), size=n, replace=len(own) < n)]
            targets += tg
            contexts += self._contexts(tg, u)
        if c.remap_p > 0:  # drawn after the clips: the same seed draws the same clips whatever remap_p is
            remaps = {u: random_remap(self.rng) for u in chosen if self.rng.random() < c.remap_p}
        std = float(np.sqrt(c.noise_var)) if noise else 0.0
        return make_batch(targets, contexts, self.norm, std, self.rng, remaps)


def validation_split(train: Sequence[ClipArrays], fraction: float, seed: int) -> tuple[list, list]:
    """Seeded split of train clips into (fit, validation) by clip, per user (at least one fit clip each)."""
    if not 0.0 <= fraction < 1.0:
        raise DataError(f"validation fraction must be in [0, 1), got {fraction}")
    rng = np.random.default_rng(seed + 7919)
    fit, val = [], []
    users = dict.fromkeys(c.user for c in train)
    for u in users:
        own = [c for c in train if c.user == u]
        n_val = int(round(fraction * len(own))) if len(own) > 2 else 0
        pick = set(rng.choice(len(own), size=n_val, replace=False).tolist()) if n_val else set()
        for i, c in enumerate(own):
            (val if i in pick else fit).append(c)
    return fit, val
