"""Generate the synthetic benchmark: one MCAP recording per simulated user, and optionally its truth clips.

``generate(out_dir, n_users=15, clips_per_user=72, seed=0)`` follows the
paper's layout by default (72 clips a user, 24 of type 1 and 48 of type 2,
:func:`collect.protocol.default_protocol`; 15 users, 3 of them
inconsistent). Each user is simulated from seeds derived from ``(seed,
user index)`` only, so the files do not depend on the number of worker
processes; the same seed gives byte-identical files.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cchp.core.errors import DataError
from cchp.core.files import file_sha256
from collect.protocol import Protocol, default_protocol
from collect.synth.handler import sample_handler
from collect.synth.rig import default_rig
from collect.synth.sensing import SensingSpec
from collect.synth.users import sample_users

GENERATOR_VERSION = "2"
#: session start of user index i: 2026-01-01T00:00:00Z plus i hours (ns)
_EPOCH_NS = 1_767_225_600 * 1_000_000_000


@dataclass(frozen=True)
class GeneratorConfig:
    """What :func:`generate` makes: users, clips per user (a prefix of the default protocol when < 72),
    seed, sensing model, inconsistent users (None: n_users / 5), viewer topics on or off, and the style
    families the users cycle over (None: the default five, :data:`collect.synth.styles.FAMILIES`)."""

    n_users: int = 15
    clips_per_user: int = 72
    seed: int = 0
    sensing: SensingSpec = field(default_factory=SensingSpec)
    n_inconsistent: int | None = None
    viewer_topics: bool = True
    families: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        if not 1 <= self.n_users <= 999:
            raise DataError(f"the generator makes 1 to 999 users, got {self.n_users}")
        if not 1 <= self.clips_per_user <= 72:
            raise DataError(f"the generator makes 1 to 72 clips per user (the default protocol has 72 cues), "
                            f"got {self.clips_per_user}")
        if self.seed < 0:
            raise DataError(f"the generator's seed must be >= 0, got {self.seed}")

    def protocol(self) -> Protocol:
        p = default_protocol(seed=self.seed)
        if self.clips_per_user == len(p.cues):
            return p
        return Protocol(name=f"{p.name}-first{self.clips_per_user}", cues=p.cues[: self.clips_per_user],
                        lin_amplitude_m=p.lin_amplitude_m, ang_amplitude_rad=p.ang_amplitude_rad, seed=p.seed,
                        countdown_s=p.countdown_s)

    def params(self) -> dict[str, str]:
        """The ``synthetic`` metadata record (strings)."""
        return {"generator_version": GENERATOR_VERSION, "seed": str(self.seed), "n_users": str(self.n_users),
                "clips_per_user": str(self.clips_per_user), "viewer_topics": str(self.viewer_topics).lower(),
                "sensing": json.dumps(self.sensing.params(), sort_keys=True),
                **({} if self.families is None else {"families": ",".join(self.families)})}


@dataclass(frozen=True)
class GenerateResult:
    """Paths written, the wall time (s), the users' facts and (with ``keep_truth``) the truth clips.

    ``truth`` holds the :class:`~collect.synth.clips.TruthClip` of every user in
    user then cue order; ``annotate.truth.write_truth_dataset`` writes them as a
    clip data set (collect does not write data sets: annotate owns that format).
    """

    recordings: tuple[Path, ...]
    seconds: float
    users: tuple[dict, ...]
    config: GeneratorConfig
    truth: tuple = ()

    def to_dict(self) -> dict:
        return {"recordings": [str(p) for p in self.recordings],
                "seconds": round(self.seconds, 3), "users": list(self.users)}


def _user_job(args: tuple) -> tuple[str, dict, list]:
    """Simulate and write one user (runs in a worker process); returns (path, facts, clips)."""
    from collect.synth.clips import session_clips, user_facts
    from collect.synth.session import simulate_session
    from collect.synth.writer import write_session

    cfg, index, spec, handler, out_dir, keep_truth, overwrite = args
    s = simulate_session(spec, handler, cfg.protocol(), default_rig(), cfg.sensing, seed=cfg.seed,
                         t0_ns=_EPOCH_NS + index * 3600 * 1_000_000_000)
    path = Path(out_dir) / f"{spec.id}.mcap"
    write_session(path, s, recording_id=f"synth-s{cfg.seed}-{spec.id}", generator=cfg.params(),
                  viewer_topics=cfg.viewer_topics, overwrite=overwrite)
    digest = file_sha256(path)
    clips = session_clips(s, digest) if keep_truth else []
    return str(path), user_facts(s), clips


def generate(out_dir: str | Path, n_users: int = 15, clips_per_user: int = 72, seed: int = 0, *,
             keep_truth: bool = False, processes: int | None = None, viewer_topics: bool = True,
             n_inconsistent: int | None = None, sensing: SensingSpec | None = None, overwrite: bool = False,
             progress: bool = True, families: tuple[str, ...] | None = None) -> GenerateResult:
    """Write ``<out_dir>/<user>.mcap`` for ``n_users`` simulated users; with ``keep_truth``, also return
    each cue's truth clip (``GenerateResult.truth``); ``families``: the style families the users cycle
    over (None: the default five)."""
    from cchp.core.console import progress as bar

    cfg = GeneratorConfig(n_users, clips_per_user, seed, sensing or SensingSpec(), n_inconsistent, viewer_topics,
                          None if families is None else tuple(families))
    users = sample_users(n_users, seed, n_inconsistent, cfg.families)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    existing = [u.id for u in users if (out / f"{u.id}.mcap").exists()]
    if existing and not overwrite:
        raise DataError(f"{out} already holds {existing[0]}.mcap (and {len(existing) - 1} more); "
                        "choose an empty folder or pass --overwrite")
    handlers = [sample_handler(np.random.default_rng([seed, 29, i])) for i in range(n_users)]
    jobs = [(cfg, i, u, handlers[i], str(out), keep_truth, overwrite) for i, u in enumerate(users)]
    procs = max(1, min(processes or os.cpu_count() or 1, n_users))
    t0 = time.perf_counter()
    results = []
    if procs == 1:
        it: Iterable[tuple[str, dict, list]] = map(_user_job, jobs)
        results = list(bar(it, "users", total=len(jobs), unit="user") if progress else it)
    else:
        import multiprocessing as mp

        from cchp.core.workers import die_with_parent

        with mp.get_context("spawn").Pool(procs, initializer=die_with_parent, initargs=(os.getpid(),)) as pool:
            it = pool.imap(_user_job, jobs)
            results = list(bar(it, "users", total=len(jobs), unit="user") if progress else it)
    return GenerateResult(tuple(Path(p) for p, _, _ in results), time.perf_counter() - t0,
                          tuple({"user": u.id, **f} for u, (_, f, _) in zip(users, results)), cfg,
                          tuple(c for _, _, cl in results for c in cl))
