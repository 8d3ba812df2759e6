"""The training sampler: batches of (context, target) pairs as :func:`cchp.data.make_batch` lays them out.

Following the paper (section V-A, appendix B): a target clip's context comes
from the same user; with probability ``p_match`` (the paper's p_M) the
context holds a clip with the target's motion label, otherwise none with
that label. The keypoints get Gaussian noise of variance ``noise_var`` (m^2)
before the features are computed. Axis remapping and ``match_self`` (not in
the paper) are described in :class:`cchp.training.SamplerConfig`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from cchp.core.errors import DataError
from cchp.features.clips import ClipArrays, Normaliser, make_batch, random_remap
from cchp.data.split import draw_context
from cchp.training.config import SamplerConfig


class ContextSampler:
    """Draws training batches of (context, target) pairs from a target set and a context pool.

    A batch holds ``users_per_batch`` users with an equal share of targets;
    the targets of one user draw their contexts from one shared random set of
    that user's clips (plus, with probability p_M, a clip with the target's
    label), so each context clip is encoded once per batch. With
    ``config.remap_p`` > 0 some users' twists are remapped (:class:`SamplerConfig`).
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

    def warn_if_no_match(self) -> None:
        """A warning on stderr when p_M asks for the target's motion in the context and no target can have it."""
        c = self.config
        if c.p_match > 0 and not c.match_self and self.match_share() == 0:
            from cchp.core.console import log

            log(f"warning: no train clip shares its label with another train clip of its user, so p_M "
                f"({c.p_match:g}) cannot put the target's motion in a training context and has no effect "
                f"(--set sampler.match_self=true lets the target clip itself be the matching clip)")

    def batch(self, size: int | None = None, noise: bool = True) -> dict:
        """One batch of ``size`` targets (default the config's batch size), with keypoint noise unless
        ``noise`` is False: the dict of :func:`cchp.data.make_batch` (normalised float32 tensors)."""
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
            remaps = {u: random_remap(self.rng, c.remap_kind) for u in chosen if self.rng.random() < c.remap_p}
        std = float(np.sqrt(c.noise_var)) if noise else 0.0
        return make_batch(targets, contexts, self.norm, std, self.rng, remaps)
