"""The paper's user study (section VI), in closed loop with simulated users.

An episode: a simulated user (:class:`collect.synth.users.SimulatedUser`)
wants the held box at a target pose. Every frame (``dt``) the user looks at
the box and gestures an intended twist toward the target (a proportional
law, bounded by the user's comfortable speeds, zero inside the tolerance);
the user's style turns the intent into hand keypoints; the policy under test
turns the keypoints into a twist; the simulated Gen3 executes it through the
resolved-rate controller. The episode ends when the box is within tolerance
of the target or at the timeout.

Effort, as the paper measures it: total hand translation (path length of
the wrist, m), total hand rotation (sum of the hand frame's rotation
increments, deg) and time (s). Both policies meet the same users and tasks;
the comparison is paired: per metric the CCHP/MC effort ratio with a
cluster-bootstrap CI over the (user, task) pairs and paired tests over the
users' means (:func:`effort_ratios`, docs/study.md).

Frames: the world frame of the users is ``base_link`` turned by the replay
config's ``world_yaw_deg`` (0: the same axes).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from annotate.dataset import Clip
from cchp.core.errors import DataError
from cchp.model.contract import Context, TwistModel
from cchp.policy.assemble import UserContext, check_policy_inputs
from cchp.sim import gen3
from cchp.sim.control import ResolvedRateController, integrate, rotation_error
from cchp.core.so3 import exp_map, log_map
from cchp.sim.paired import bootstrap_ratio, mean_ci, ttest_rel, wilcoxon
from cchp.sim.replay import ReplayConfig

METRICS = ("hand_translation_m", "hand_rotation_deg", "time_s")
#: the metrics :func:`effort_ratios` compares: the efforts and the success rate (1 / 0 per episode)
RATIO_METRICS = METRICS + ("success",)
#: bootstrap draws of the effort-ratio CIs
N_BOOT = 10_000


@dataclass(frozen=True)
class StudyConfig:
    """Study settings (SI units).

    ``n_users`` simulated users x ``n_tasks`` target poses each; a task moves
    the box by ``task_translation_m`` (min, max) along a random direction and
    turns it by ``task_rotation_deg`` (min, max) about a random axis. The
    user's intent speed saturates at ``user_speed`` m/s and ``user_rate``
    rad/s, proportional with gain ``user_gain`` (1/s) below; success within
    ``tol_m`` and ``tol_deg``; ``timeout_s`` ends an episode. ``n_context``
    cued clips (of ``context_duration_s``) form each user's context.
    """

    n_users: int = 10
    n_tasks: int = 4
    seed: int = 0
    task_translation_m: tuple[float, float] = (0.08, 0.20)
    task_rotation_deg: tuple[float, float] = (15.0, 45.0)
    user_speed: float = 0.08
    user_rate: float = 0.40
    user_gain: float = 1.0
    tol_m: float = 0.02
    tol_deg: float = 5.0
    timeout_s: float = 40.0
    rate_hz: float = 30.0
    n_context: int = 24
    context_duration_s: float = 5.0
    replay: ReplayConfig = field(default_factory=lambda: ReplayConfig(check_collisions=False))

    def __post_init__(self) -> None:
        if self.n_users < 2 or self.n_tasks < 1:
            raise DataError("the study needs n_users >= 2 (a paired test) and n_tasks >= 1")
        for name in ("task_translation_m", "task_rotation_deg"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise DataError(f"{name} must be (min, max) with 0 <= min <= max")
        for name in ("user_speed", "user_rate", "user_gain", "tol_m", "tol_deg", "timeout_s", "rate_hz",
                     "context_duration_s"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise DataError(f"{name} must be > 0")
        if self.n_context < 1:
            raise DataError("n_context must be >= 1")

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz


def _xyz(v: np.ndarray) -> tuple[float, float, float]:
    x, y, z = map(float, v)
    return (x, y, z)


@dataclass(frozen=True)
class Task:
    """A target pose relative to the start: translation (3,) m and rotation vector (3,) rad, base frame."""

    translation: tuple[float, float, float]
    rotvec: tuple[float, float, float]


def sample_tasks(cfg: StudyConfig) -> list[Task]:
    """``n_tasks`` seeded tasks (the same for every user and policy)."""
    rng = np.random.default_rng([cfg.seed, 31])
    out = []
    for _ in range(cfg.n_tasks):
        d, a = rng.normal(size=3), rng.normal(size=3)
        d *= rng.uniform(*cfg.task_translation_m) / np.linalg.norm(d)
        a *= np.deg2rad(rng.uniform(*cfg.task_rotation_deg)) / np.linalg.norm(a)
        out.append(Task(_xyz(d), _xyz(a)))
    return out


def user_intent(T: np.ndarray, T_goal: np.ndarray, cfg: StudyConfig) -> np.ndarray:
    """The user's intended box twist (6,) toward ``T_goal`` from box pose ``T`` (both (4, 4), same frame).

    Proportional to the pose error, each part's norm saturated at the user's
    speeds; zero once the box is within tolerance.
    """
    e_p = T_goal[:3, 3] - T[:3, 3]
    e_r = rotation_error(T[:3, :3], T_goal[:3, :3])
    if np.linalg.norm(e_p) < cfg.tol_m and np.rad2deg(np.linalg.norm(e_r)) < cfg.tol_deg:
        return np.zeros(6)
    out = np.zeros(6)
    for sl, e, lim in ((slice(0, 3), e_p, cfg.user_speed), (slice(3, 6), e_r, cfg.user_rate)):
        v = cfg.user_gain * e
        n = np.linalg.norm(v)
        out[sl] = v * (lim / n) if n > lim else v
    return out


def hand_frame(kp: np.ndarray) -> np.ndarray:
    """(3, 3) hand orientation from (21, 3) keypoints: x index->little knuckle, y wrist->middle knuckle."""
    x = kp[5] - kp[17]
    y = kp[9] - kp[0]
    x = x / np.linalg.norm(x)
    y = y - x * (x @ y)
    y = y / np.linalg.norm(y)
    return np.stack([x, y, np.cross(x, y)], axis=1)


def hand_frames(kp: np.ndarray) -> np.ndarray:
    """(n, 3, 3) hand orientations from (n, 21, 3) keypoints: :func:`hand_frame` of each frame at once."""
    x = kp[:, 5] - kp[:, 17]
    y = kp[:, 9] - kp[:, 0]
    x = x / np.linalg.norm(x, axis=-1, keepdims=True)
    y = y - x * np.einsum("ni,ni->n", x, y)[:, None]
    y = y / np.linalg.norm(y, axis=-1, keepdims=True)
    return np.stack([x, y, np.cross(x, y)], axis=2)


def hand_effort(keypoints: np.ndarray) -> tuple[float, float]:
    """Path length of the wrist (m) and summed rotation increments of the hand frame (deg) over (n, 21, 3)."""
    kp = np.asarray(keypoints, dtype=np.float64)
    if kp.shape[0] < 2:
        return 0.0, 0.0
    trans = float(np.sum(np.linalg.norm(np.diff(kp[:, 0], axis=0), axis=1)))
    R = hand_frames(kp)
    steps = np.linalg.norm(log_map(R[1:] @ np.swapaxes(R[:-1], 1, 2)), axis=-1)
    return trans, float(np.rad2deg(sum(steps.tolist())))  # summed in frame order


def run_episode(user, policy: TwistModel, context: Context | None, task: Task, cfg: StudyConfig,
                stepper=None) -> dict:
    """One closed-loop episode; returns effort, success and the final pose error.

    ``stepper``: ``policy``'s stepper for ``context``, made earlier (reset here: a new interaction), so that
    one user's episodes encode the context once; None makes one."""
    rc = cfg.replay
    tool = rc.box.tool()
    ctl = ResolvedRateController(rc.controller, tool=tool)
    R_wb = rc.world_to_base
    q = rc.start_q()
    T = gen3.link_poses(q, tool)[9]
    goal = T.copy()
    goal[:3, 3] += task.translation
    goal[:3, :3] = exp_map(np.asarray(task.rotvec)) @ T[:3, :3]
    stream = user.stream(cfg.dt)
    if stepper is None:
        stepper = policy_stepper(policy, context, cfg)
    stepper.reset()
    frames, n_max, success, k = [], int(round(cfg.timeout_s / cfg.dt)), False, 0
    for k in range(n_max):
        intent_b = user_intent(T, goal, cfg)
        if not intent_b.any():
            success = True
            break
        intent_w = np.concatenate([R_wb.T @ intent_b[:3], R_wb.T @ intent_b[3:]])
        kp = stream.step(intent_w)
        frames.append(kp)
        tw = np.asarray(stepper.step(kp), dtype=np.float64).reshape(6)
        r = ctl.step(q, np.concatenate([R_wb @ tw[:3], R_wb @ tw[3:]]))
        q = integrate(q, r.qd, cfg.dt)
        T = gen3.link_poses(q, tool)[9]
    trans, rot = hand_effort(np.array(frames)) if frames else (0.0, 0.0)
    e_r = np.rad2deg(np.linalg.norm(rotation_error(T[:3, :3], goal[:3, :3])))
    return {"success": success, "time_s": (k if success else n_max) * cfg.dt, "hand_translation_m": trans,
            "hand_rotation_deg": rot, "final_err_cm": float(np.linalg.norm(goal[:3, 3] - T[:3, 3]) * 100),
            "final_err_deg": float(e_r)}


def policy_stepper(policy: TwistModel, context: Context | None, cfg: StudyConfig):
    """``policy``'s stepper with ``context`` encoded, after the policy's inputs are checked (the study steps
    the model itself, frame by frame)."""
    check_policy_inputs(policy, None if context is None else UserContext(list(context), cfg.rate_hz))
    return policy.stepper(context)


def context_clips(user, cfg: StudyConfig, n_clips: int | None = None) -> list[Clip]:
    """The user's cued clips (``n_clips``, default ``cfg.n_context``, of the paper's 72-cue protocol),
    labelled by the cue's commanded twist (the five-minute new-user flow without a handler)."""
    from collect.protocol import default_protocol

    proto = default_protocol(seed=cfg.seed, duration_s=cfg.context_duration_s)
    n = int(round(cfg.context_duration_s * cfg.rate_hz))
    t = np.arange(n) * cfg.dt
    out = []
    for i, cue in enumerate(list(proto.cues)[: cfg.n_context if n_clips is None else n_clips]):
        y = proto.twist(cue, t)
        x = user.gesture(y, cfg.dt)
        out.append(Clip(f"{user.spec.id}-{i:03d}", user.spec.id, cue.label, cue.motion.type, x,
                        np.ones((n, 21), np.float32), y, t))
    return out


def _per_user(episodes: list[dict], metrics: Sequence[str]) -> dict[str, dict[str, float]]:
    """``{user: {metric: mean over the user's tasks}}`` (success counts 1 / 0)."""
    by_user: dict[str, list[dict]] = {}
    for e in episodes:
        by_user.setdefault(e["user"], []).append(e)
    return {u: {m: float(np.mean([float(e[m]) for e in es])) for m in metrics} for u, es in by_user.items()}


def effort_ratios(episodes: dict[str, list[dict]], names: Sequence[str], seed: int = 0,
                  n_boot: int = N_BOOT) -> dict:
    """Per metric of :data:`RATIO_METRICS`, policy ``names[0]`` against ``names[1]`` on the same episodes.

    ``ratio``: mean over all (user, task) pairs of the first over that of the
    second (< 1: the first needs less); ``geomean``: the geometric mean of the
    per-pair ratios (None if a value is 0, e.g. success); ``ci``/``geomean_ci``:
    95 % percentile intervals of a seeded cluster bootstrap that draws users
    with replacement, each with all its tasks (:func:`cchp.sim.paired.bootstrap_ratio`);
    ``ttest`` and ``wilcoxon``: paired tests, two-sided, over the users' means
    (the paper's unit, t(n_users - 1)). Pairs are matched by (user, task).
    """
    a, b = names
    key = {n: {(e["user"], e["task"]): e for e in episodes[n]} for n in names}
    pairs = sorted(k for k in key[a] if k in key[b])
    if not pairs:
        raise DataError("the two policies share no (user, task) episode")
    users = [u for u, _ in pairs]
    ua, ub = _per_user([key[a][k] for k in pairs], RATIO_METRICS), _per_user([key[b][k] for k in pairs], RATIO_METRICS)
    out = {}
    for m in RATIO_METRICS:
        xa = np.array([float(key[a][k][m]) for k in pairs])
        xb = np.array([float(key[b][k][m]) for k in pairs])
        pa, pb = [ua[u][m] for u in ua], [ub[u][m] for u in ua]
        t, p_t, df = ttest_rel(pa, pb)
        w, p_w = wilcoxon(pa, pb)
        out[m] = {**bootstrap_ratio(xa, xb, groups=users, n_boot=n_boot, seed=seed),
                  "mean_a": float(xa.mean()), "mean_b": float(xb.mean()),
                  "ttest": {"statistic": t, "pvalue": p_t, "df": df},
                  "wilcoxon": {"statistic": w, "pvalue": p_w, "n": len(pa)}, "a": a, "b": b}
    return out


def _summaries(episodes: dict[str, list[dict]], names: Sequence[str], cfg: StudyConfig) -> dict:
    a, b = names
    per_user = {name: _per_user(episodes[name], METRICS) for name in names}
    users = list(per_user[a])
    out: dict[str, Any] = {"policies": {}, "paired_tests": {}, "unit": "per user, mean over tasks"}
    for name in names:
        out["policies"][name] = {m: mean_ci([per_user[name][u][m] for u in users]) for m in METRICS}
        out["policies"][name]["success_rate"] = float(np.mean([e["success"] for e in episodes[name]]))
        for m in ("final_err_cm", "final_err_deg"):  # over episodes: how close each policy got
            out["policies"][name][m] = mean_ci([e[m] for e in episodes[name]])
    for m in METRICS:
        stat, p, df = ttest_rel([per_user[a][u][m] for u in users], [per_user[b][u][m] for u in users])
        out["paired_tests"][m] = {"statistic": stat, "pvalue": p, "df": df, "a": a, "b": b}
    out["effort_ratios"] = effort_ratios(episodes, names, seed=cfg.seed)
    both = [x["success"] and y["success"] for x, y in zip(episodes[a], episodes[b])]
    out["pairs_both_succeeded"] = int(sum(both))
    out["pairs"] = len(both)
    return out


def run_study(policies: dict[str, tuple[TwistModel, bool]], cfg: StudyConfig,
              progress: Callable | None = None, workers: int = 1) -> dict:
    """Run every policy on the same users x tasks; ``policies`` maps a name to ``(model, with_context)``.

    Exactly two policies; the paired tests compare the first against the
    second (statistic < 0: the first needs less effort). Returns a
    JSON-ready dict: config, per-episode rows, per-policy means with 95 %
    CIs over users, paired t-tests (df = n_users - 1) and the effort ratios
    of the first policy to the second (:func:`effort_ratios`). ``workers`` > 1
    runs the (user, policy) jobs in that many spawned processes: every episode
    is seeded by its user and task alone, so the result is the same.
    """
    from collect.synth.users import sample_users

    if len(policies) != 2:
        raise DataError("the study compares exactly two policies")
    if workers < 1:
        raise DataError("the study needs workers >= 1")
    specs = sample_users(cfg.n_users, seed=cfg.seed, n_inconsistent=0)
    tasks = sample_tasks(cfg)
    names = list(policies)
    jobs = [(spec, name) for spec in specs for name in names]
    rows = _run_jobs(jobs, policies, tasks, cfg, workers)
    it = progress(rows, "study", len(jobs)) if progress else rows
    episodes: dict[str, list[dict]] = {n: [] for n in names}
    for (spec, name), user_rows in zip(jobs, it):
        episodes[name] += user_rows
    return {"format": "cchp.study", "version": 1, "config": asdict(cfg), "tasks": [asdict(t) for t in tasks],
            "episodes": episodes, "summary": _summaries(episodes, names, cfg)}


def user_episodes(spec, policy: TwistModel, with_context: bool, tasks: list[Task], cfg: StudyConfig) -> list[dict]:
    """One simulated user's episodes with one policy, task by task: the user's context (its own seed) encoded
    once, each episode's user state seeded by the task (the same for every policy)."""
    from collect.synth.users import SimulatedUser

    context = None
    if with_context:
        context = [(c.x, c.y) for c in context_clips(SimulatedUser(spec, seed=cfg.seed + 1000), cfg)]
    stepper = policy_stepper(policy, context, cfg)
    out = []
    for ti, task in enumerate(tasks):
        user = SimulatedUser(spec, seed=cfg.seed * 100 + ti)  # same user state for both policies
        row = run_episode(user, policy, context, task, cfg, stepper)
        out.append({"user": spec.id, "family": spec.family, "task": ti, **row})
    return out


#: a study worker's policies, tasks and config (set once by :func:`_init_worker`)
_WORKER: dict = {}


def _init_worker(policies: dict, tasks: list, cfg: StudyConfig, torch_threads: int | None) -> None:
    if torch_threads is not None:  # the parent's count: the same arithmetic as in one process
        import torch

        torch.set_num_threads(torch_threads)
    _WORKER.update(policies=policies, tasks=tasks, cfg=cfg)


def _worker_job(job: tuple) -> list[dict]:
    spec, name = job
    model, with_ctx = _WORKER["policies"][name]
    return user_episodes(spec, model, with_ctx, _WORKER["tasks"], _WORKER["cfg"])


def _run_jobs(jobs: list[tuple], policies: dict, tasks: list[Task], cfg: StudyConfig, workers: int):
    """Each (user spec, policy name) job's episodes, in job order: lazily here, or from ``workers`` processes."""
    if workers == 1 or len(jobs) < 2:
        for spec, name in jobs:
            model, with_ctx = policies[name]
            yield user_episodes(spec, model, with_ctx, tasks, cfg)
        return
    import sys

    from cchp.core.workers import spawn_pool

    threads = sys.modules["torch"].get_num_threads() if "torch" in sys.modules else None
    with spawn_pool(min(workers, len(jobs)), _init_worker, (policies, tasks, cfg, threads)) as pool:
        yield from pool.imap(_worker_job, jobs)


POPULATION_SEED_OFFSET = 7777


def population_clips(cfg: StudyConfig, n_users: int = 12, n_clips: int = 72) -> list[Clip]:
    """Cued clips of a population of other simulated users (seed ``cfg.seed + 7777``, so none of them
    is a study user): what context-free baselines are fitted on and CCHP is trained on."""
    from collect.synth.users import SimulatedUser, sample_users

    from dataclasses import replace

    out = []
    for spec in sample_users(n_users, seed=cfg.seed + POPULATION_SEED_OFFSET, n_inconsistent=0):
        spec = replace(spec, id="P" + spec.id[1:])  # U01 -> P01: not a study user
        out += context_clips(SimulatedUser(spec, seed=1), cfg, n_clips)
    return out


def write_population(root, cfg: StudyConfig, n_users: int = 12, n_clips: int = 72):
    """Write :func:`population_clips` as a clip data set with split ``population`` (all clips train),
    for ``cchp train DATASET --split population``. Returns the data set path."""
    from annotate.dataset import ClipDataset, Split, write_dataset

    clips = population_clips(cfg, n_users, n_clips)
    users = {c.user: {"synthetic": True, "population_seed": cfg.seed + POPULATION_SEED_OFFSET} for c in clips}
    path = write_dataset(root, clips, users=users, rate_hz=cfg.rate_hz)
    ids = tuple(c.id for c in clips)
    ClipDataset(path).save_split(Split("population", cfg.seed, tuple(users), (), ids, (), ()))
    return path


class PerUserMotionCloning:
    """Motion cloning fitted on each user's own context (a context-using policy without a network).

    Honours :mod:`cchp.model.contract`: ``predict``/``stepper`` fit the cloning map
    on the context clips given (a list of ``(x, y)``), then mirror the hand.
    """

    name = "mc-context"
    uses_context = True

    def __init__(self, rate_hz: float = 30.0) -> None:
        self.rate_hz = float(rate_hz)

    def _fit(self, context: Context | None):
        from cchp.model import MotionCloning

        if not context:
            raise DataError("mc-context needs the user's context clips")
        clips = [Clip(f"c{i}", "u", "tx+", 1, x, np.ones(x.shape[:2], np.float32), y,
                      np.arange(len(x)) / self.rate_hz) for i, (x, y) in enumerate(context)]
        return MotionCloning.fit(clips, rate_hz=self.rate_hz)

    def predict(self, x: np.ndarray, context: Context | None = None) -> np.ndarray:
        return self._fit(context).predict(x)

    def stepper(self, context: Context | None = None):
        return self._fit(context).stepper()
