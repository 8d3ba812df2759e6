"""A clip data set and one of its splits as the models' arrays, and the draws of contexts from them.

- :func:`load_split_data`: a clip data set and one of its splits -> :class:`SplitData`
  (clips as :class:`cchp.features.ClipArrays`: x (n, 21, 3) m world, y (n, 6) m/s rad/s world).
- :func:`draw_context`: a target's context from the same user (with or
  without a clip of the target's motion; the paper's section V-A).
- :func:`validation_split`: training's held-back validation clips.

The training sampler itself is :class:`cchp.training.ContextSampler`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from annotate.dataset import ClipDataset, Split
from cchp.core.errors import DataError
from cchp.core.files import file_sha256
from cchp.features.clips import ClipArrays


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


def load_split_data(root: str | Path, split_name: str, need_train: bool = True) -> SplitData:
    """Load data set ``root`` and its split ``split_name`` (a name under splits/ or a .json path).

    ``need_train`` (training): DataError when the split has no train clips. Evaluation passes False: a
    model trained elsewhere brings its own normalisation, and a split whose users are all out-sample has
    no train clips.
    """
    ds = ClipDataset(root)
    split = ds.load_split(split_name)
    if need_train and not split.train:
        raise DataError(f"split {split.name!r} has no train clips")
    rate = ds.rate_hz

    def arrays(ids: Sequence[str]) -> list[ClipArrays]:
        return [ClipArrays.of(ds.clip(i), rate) for i in ids]

    train, test_in, test_out = arrays(split.train), arrays(split.test_in_sample), arrays(split.test_out_sample)
    matching = matching_ids(split, train, test_in)
    split_path = Path(split_name) if split_name.endswith(".json") else ds.split_path(split_name)
    hashes = {"manifest": file_sha256(ds.root / "manifest.json"), "split": file_sha256(split_path)}
    return SplitData(train, test_in, test_out, matching, hashes, split, rate)


def matching_ids(split: Split, train: Sequence[ClipArrays], test_in: Sequence[ClipArrays]) -> set[str]:
    """Test-in-sample ids whose motion label appears in the same user's train clips.

    Uses the split's own list when it has one (``extra["matching"]``, written
    by :mod:`quality.splits` and made again from the reviewed labels by the
    loader, ``ClipDataset.load_split``), else derives it from the labels.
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


def validation_split(train: Sequence[ClipArrays], fraction: float, seed: int) -> tuple[list, list]:
    """Seeded split of train clips into (fit, validation) by clip, per user (at least one fit clip each)."""
    if not 0.0 <= fraction < 1.0:
        raise DataError(f"validation fraction must be in [0, 1), got {fraction}")
    rng = np.random.default_rng(seed + 7919)
    fit: list[ClipArrays] = []
    val: list[ClipArrays] = []
    users = dict.fromkeys(c.user for c in train)
    for u in users:
        own = [c for c in train if c.user == u]
        n_val = int(round(fraction * len(own))) if len(own) > 2 else 0
        pick = set(rng.choice(len(own), size=n_val, replace=False).tolist()) if n_val else set()
        for i, c in enumerate(own):
            (val if i in pick else fit).append(c)
    return fit, val
