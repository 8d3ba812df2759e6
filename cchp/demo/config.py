"""Sizes of the end-to-end demo (full and ``--quick``), one frozen config each."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from cchp.core.errors import DataError


@dataclass(frozen=True)
class DemoConfig:
    """What the demo generates and how long it trains.

    ``users`` simulated users with ``clips_per_user`` cued clips each (the
    paper's protocol order, first N); ``in_sample`` / ``out_sample`` users in
    the split; ``train_steps`` optimiser steps per network (CCHP, RANP, LSTM
    and the ablations: enough for five validations to show each network learning, measured 24 December 2026:
    CCHP 6.10 after one step, 4.94 after 50, 4.59 after 200; the claims read the released models);
    ``study_users`` x ``study_tasks`` closed-loop
    episodes on the simulated Gen3 (8 x 3 of up to 60 s: the size the paper's effort claim needs; the
    episodes of motion cloning mostly end at the timeout, so its effort is a lower bound). ``seed``
    differs from the release's data set (seed 21; the first release's: 0), so the released models meet
    new users; ``release_*`` size their Table I (6 context clips, the paper's
    protocol), the Gen3 replay and the live replay; the study gives CCHP the five-minute context
    (``study_context_clips``).
    """

    seed: int = 5
    users: int = 6
    clips_per_user: int = 72
    inconsistent: int = 1
    in_sample: int = 3
    out_sample: int = 2
    train_steps: int = 50
    ablation_steps: int = 20
    ablations: tuple[str, ...] = ()
    batch_size: int = 16
    context_clips: int = 3
    val_every: int = 10
    eval_max_targets: int | None = 16
    validate_clips: int = 8
    study_users: int = 8
    study_tasks: int = 3
    study_timeout_s: float = 60.0
    study_context_clips: int = 32
    release_context_clips: int = 6
    release_max_targets: int | None = 48
    threads: int = 1  # torch threads of every stage's process (``cchp demo --workers`` sets how many processes)

    def __post_init__(self) -> None:
        if self.users < self.in_sample + self.out_sample + self.inconsistent:
            raise DataError(f"the demo needs users >= in_sample + out_sample + inconsistent "
                            f"({self.in_sample}+{self.out_sample}+{self.inconsistent})")
        if min(self.users, self.clips_per_user, self.train_steps, self.in_sample, self.out_sample) < 1:
            raise DataError("demo sizes must be positive")

    def to_dict(self) -> dict:
        return asdict(self)


QUICK = DemoConfig(seed=2, users=3, clips_per_user=24, inconsistent=1, in_sample=1, out_sample=1, train_steps=6,
                   ablation_steps=2, batch_size=4, context_clips=2, val_every=3, eval_max_targets=4,
                   validate_clips=2, study_users=2, study_tasks=1, study_timeout_s=4.0, study_context_clips=4,
                   release_context_clips=2, release_max_targets=4)
