"""The study in worker processes and with one stepper a user: the same episodes as one process, fresh steppers."""

import numpy as np
import pytest

from cchp.core.errors import DataError
from cchp.core.so3 import log_map
from cchp.model import MotionCloning
from cchp.sim.study import (PerUserMotionCloning, StudyConfig, context_clips, hand_effort, hand_frame, population_clips,
                            run_episode, run_study, sample_tasks, user_episodes)
from collect.synth.users import SimulatedUser, sample_users

CFG = StudyConfig(n_users=3, n_tasks=2, timeout_s=1.5, n_context=4, seed=3)


def _policies():
    mc = MotionCloning.fit(population_clips(CFG, n_users=2, n_clips=8), rate_hz=CFG.rate_hz)
    return {"mc-context (context)": (PerUserMotionCloning(CFG.rate_hz), True), "mc": (mc, False)}


def test_two_workers_give_the_same_study_as_one():
    policies = _policies()
    one = run_study(policies, CFG, workers=1)
    two = run_study(policies, CFG, workers=2)
    assert two == one
    assert [(e["user"], e["task"]) for e in one["episodes"]["mc"]] == [
        (s.id, t) for s in sample_users(CFG.n_users, seed=CFG.seed, n_inconsistent=0) for t in range(CFG.n_tasks)]
    with pytest.raises(DataError, match="workers"):
        run_study(policies, CFG, workers=0)


def test_one_stepper_a_user_gives_the_episodes_of_fresh_steppers():
    spec = sample_users(1, seed=CFG.seed, n_inconsistent=0)[0]
    tasks = sample_tasks(CFG)
    model = PerUserMotionCloning(CFG.rate_hz)
    ctx = [(c.x, c.y) for c in context_clips(SimulatedUser(spec, seed=CFG.seed + 1000), CFG)]
    fresh = [run_episode(SimulatedUser(spec, seed=CFG.seed * 100 + ti), model, ctx, t, CFG)
             for ti, t in enumerate(tasks)]
    reused = user_episodes(spec, model, True, tasks, CFG)
    assert [{k: v for k, v in r.items() if k not in ("user", "family", "task")} for r in reused] == fresh


def test_hand_effort_is_the_sum_of_the_frame_by_frame_turns():
    kp = np.random.default_rng(0).normal(scale=0.05, size=(40, 21, 3))
    R = [hand_frame(k) for k in kp]
    rot = float(np.rad2deg(sum(np.linalg.norm(log_map(b @ a.T)) for a, b in zip(R[:-1], R[1:]))))
    trans, got = hand_effort(kp)
    assert got == pytest.approx(rot, rel=1e-12)
    assert trans == pytest.approx(float(np.sum(np.linalg.norm(np.diff(kp[:, 0], axis=0), axis=1))), rel=1e-12)
