"""``cchp validate``: replay a model's twist predictions on the simulated Gen3, clip by clip.

For each clip the model predicts twists from the keypoints (with the user's
context when the model uses one); the arm executes them from the start pose
through the resolved-rate controller; the report says, per clip, how far the
achieved twist was from the commanded one, which limits acted, whether the
arm hit itself or left the workspace, how close it came to a singularity, and
how far the box ended from where the true (labelled) motion would have put
it after ``window_s`` seconds: the paper's cumulative pose error, whose top
10 % over clips is its Fig. "top-10 % pose errors".

Units in reports: cm/s and deg/s for twist errors (the paper's), cm and deg
for pose errors, s for times.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from annotate.dataset import Clip, ClipDataset, Split
from cchp.model.contract import Context, TwistModel
from cchp.core.errors import DataError
from cchp.sim.bullet import Gen3Sim
from cchp.sim.replay import FLAG_NAMES, Replay, ReplayConfig, integrate_twists, pose_errors, replay_twists, \
    world_twists_to_base

SPLIT_SETS = ("test_in_sample", "test_out_sample", "train")


@dataclass(frozen=True)
class ValidateConfig:
    """Validator settings: the replay, the pose-error window (s) and the top fraction reported."""

    replay: ReplayConfig = field(default_factory=ReplayConfig)
    window_s: float = 5.0
    top_fraction: float = 0.10

    def __post_init__(self) -> None:
        if not (np.isfinite(self.window_s) and self.window_s > 0):
            raise DataError("window_s must be > 0 s")
        if not 0 < self.top_fraction <= 1:
            raise DataError("top_fraction must be in (0, 1]")


@dataclass
class ValidationResult:
    """``clips``: one JSON-ready dict per clip; ``summary``: totals; ``replays``: the arm data, per clip."""

    clips: list[dict]
    summary: dict
    config: dict
    replays: list[Replay] = field(default_factory=list)
    predictions: list[np.ndarray] = field(default_factory=list)
    replay_config: ReplayConfig | None = None

    def to_dict(self) -> dict:
        return {"format": "cchp.validate", "version": 1, "config": self.config, "summary": self.summary,
                "clips": self.clips}


def twist_errors(a: np.ndarray, b: np.ndarray) -> dict:
    """The paper's twist errors between (n, 6) twists: linear RMSE (cm/s), mean angular error (deg/s)."""
    dv = np.linalg.norm(a[:, :3] - b[:, :3], axis=1)
    dw = np.linalg.norm(a[:, 3:] - b[:, 3:], axis=1)
    return {"trans_rmse_cm_s": float(np.sqrt(np.mean(dv**2)) * 100.0),
            "rot_err_deg_s": float(np.rad2deg(np.mean(dw)))}


def _window(n: int, dt: float, window_s: float) -> int:
    return int(min(n, round(window_s / dt)))


def clip_report(clip: Clip, pred: np.ndarray, rep: Replay, cfg: ValidateConfig) -> dict:
    """The per-clip report (JSON-ready) of one replay; ``pred`` (n, 6) world-frame predictions."""
    dt = rep.dt
    bad = ~np.all(np.isfinite(pred), axis=1)
    pred = np.where(bad[:, None], 0.0, pred)  # what the controller executes for a non-finite twist
    y_base = world_twists_to_base(clip.y, cfg.replay)
    p_base = world_twists_to_base(pred, cfg.replay)
    m = _window(rep.n, dt, cfg.window_s)
    truth = integrate_twists(rep.box[0], y_base[:m], dt)
    model_only = integrate_twists(rep.box[0], p_base[:m], dt)
    dp, dr = pose_errors(rep.box[: m + 1], truth)
    mp, mr = pose_errors(model_only, truth)
    first = np.flatnonzero(rep.collision)
    return {
        "id": clip.id, "user": clip.user, "label": clip.label, "type": clip.type, "n": rep.n,
        "duration_s": rep.n * dt,
        "commanded_vs_achieved": twist_errors(rep.commanded, rep.achieved),
        "prediction_vs_label": twist_errors(pred, clip.y),
        "nonfinite_predictions": int(bad.sum()),
        "limit_hits": {k: int(v.sum()) for k, v in rep.flags.items()},
        "self_collision_steps": int(rep.collision.sum()),
        "first_self_collision_s": float(first[0] * dt) if first.size else None,
        "self_collision_pairs": sorted("/".join(p) for p in rep.collision_pairs),
        "workspace_exit_steps": int(rep.outside.sum()),
        "manipulability_min": float(rep.manipulability.min()) if rep.n else None,
        "manipulability_mean": float(rep.manipulability.mean()) if rep.n else None,
        "max_joint_speed_fraction": float(np.max(np.abs(rep.qd) / cfg.replay.controller.joint_velocity_limits))
        if rep.n else 0.0,
        "window_s": m * dt,
        "cum_rot_err_deg": float(np.rad2deg(dr[-1])), "cum_trans_err_cm": float(dp[-1] * 100.0),
        "model_cum_rot_err_deg": float(np.rad2deg(mr[-1])), "model_cum_trans_err_cm": float(mp[-1] * 100.0),
        "safe": bool(not rep.collision.any() and not rep.outside.any() and not rep.flags["nonfinite"].any()),
    }


def top_fraction(values: Sequence[float], fraction: float) -> dict:
    """The largest ``fraction`` of ``values``: count, the threshold (smallest kept), mean, median, max."""
    v = np.sort(np.asarray(values, dtype=float))[::-1]
    if v.size == 0:
        return {"count": 0, "threshold": None, "mean": None, "median": None, "max": None}
    k = max(1, int(np.ceil(fraction * v.size)))
    top = v[:k]
    return {"count": k, "threshold": float(top[-1]), "mean": float(top.mean()), "median": float(np.median(top)),
            "max": float(top[0])}


def summarise(reports: list[dict], cfg: ValidateConfig, wall_s: float) -> dict:
    """Totals over clips: safety counts, twist errors, and the top fraction of cumulative pose errors."""
    if not reports:
        return {"n_clips": 0}
    mean = lambda path: float(np.mean([r[path[0]][path[1]] for r in reports]))  # noqa: E731
    return {
        "n_clips": len(reports), "wall_s": wall_s,
        "unsafe_clips": [r["id"] for r in reports if not r["safe"]],
        "clips_with_self_collision": sum(r["self_collision_steps"] > 0 for r in reports),
        "clips_with_workspace_exit": sum(r["workspace_exit_steps"] > 0 for r in reports),
        "limit_hit_steps": {k: sum(r["limit_hits"][k] for r in reports) for k in FLAG_NAMES},
        "manipulability_min": min(r["manipulability_min"] for r in reports if r["manipulability_min"] is not None),
        "commanded_vs_achieved": {k: mean(("commanded_vs_achieved", k)) for k in ("trans_rmse_cm_s", "rot_err_deg_s")},
        "prediction_vs_label": {k: mean(("prediction_vs_label", k)) for k in ("trans_rmse_cm_s", "rot_err_deg_s")},
        "top_cum_rot_err_deg": top_fraction([r["cum_rot_err_deg"] for r in reports], cfg.top_fraction),
        "top_model_cum_rot_err_deg": top_fraction([r["model_cum_rot_err_deg"] for r in reports], cfg.top_fraction),
        "top_cum_trans_err_cm": top_fraction([r["cum_trans_err_cm"] for r in reports], cfg.top_fraction),
        "top_fraction": cfg.top_fraction, "window_s": cfg.window_s,
    }


def predict_clip(model: TwistModel, clip: Clip, context: Context | None, online: bool, rate_hz: float) -> np.ndarray:
    """(n, 6) world-frame twists for a clip: the whole-clip prediction, or with ``online`` what the live
    policy (:class:`cchp.policy.OnlinePolicy`: the model's stepper behind the safety filter) outputs
    frame by frame."""
    if not online:
        return np.asarray(model.predict(clip.x, context), dtype=np.float64)
    from cchp.policy.assemble import UserContext, build_policy

    policy = build_policy(model, None if context is None else UserContext(list(context), rate_hz))
    policy.reset()
    return np.stack([np.asarray(policy.step(f, t_s=k / rate_hz), dtype=np.float64).reshape(6)
                     for k, f in enumerate(clip.x)])


def validate_clips(model: TwistModel, clips: Sequence[Clip], context_of: Callable[[Clip], Context | None],
                   cfg: ValidateConfig, rate_hz: float, sim: Gen3Sim | None = None,
                   progress: Callable | None = None, keep: bool = True, online: bool = False) -> ValidationResult:
    """Predict, replay and report every clip; ``context_of(clip)`` gives the model's context for it.

    ``rate_hz``: the clips' rate; the controller runs one step per frame
    (its ``dt`` is set to ``1 / rate_hz``). ``keep``: keep replays and
    predictions (for figures and the MCAP). ``online``: replay the live
    policy's output (see :func:`predict_clip`) instead of whole-clip predictions.
    """
    if not clips:
        raise DataError("no clips to validate (check the split and --set)")
    cfg = replace(cfg, replay=replace(cfg.replay, controller=replace(cfg.replay.controller, dt=1.0 / rate_hz)))
    q0 = cfg.replay.start_q()
    t0 = time.perf_counter()
    reports, replays, preds = [], [], []
    it = progress(clips, "validate", len(clips)) if progress else clips
    for clip in it:
        pred = predict_clip(model, clip, context_of(clip), online, rate_hz)
        if pred.shape != (clip.n, 6):
            raise DataError(f"model {model.name!r} returned shape {pred.shape} for clip {clip.id}, "
                            f"expected ({clip.n}, 6)")
        rep = replay_twists(pred, cfg.replay, sim, q0=q0)
        reports.append(clip_report(clip, pred, rep, cfg))
        if keep:
            replays.append(rep)
            preds.append(pred)
    summary = summarise(reports, cfg, time.perf_counter() - t0)
    return ValidationResult(reports, summary, asdict(cfg), replays, preds, cfg.replay)


def split_clips(ds: ClipDataset, split_name: str, which: str, limit: int | None = None) -> tuple[list[Clip], Split]:
    """The clips of set ``which`` (one of :data:`SPLIT_SETS`) of split ``split_name``, at most ``limit``."""
    if which not in SPLIT_SETS:
        raise DataError(f"--set must be one of {SPLIT_SETS}, got {which!r}")
    split = ds.load_split(split_name)
    ids = list(getattr(split, which))
    if not ids:
        raise DataError(f"split {split_name!r} has no {which} clips")
    return ds.clips(ids[:limit] if limit else ids), split


def context_picker(ds: ClipDataset, split, model: TwistModel, max_clips: int = 72) -> Callable[[Clip], Context | None]:
    """Context per clip: the user's train clips; for a user without any (out-of-sample),
    the user's other clips in the data set (the clip itself left out). None when the model needs none."""
    if not getattr(model, "uses_context", False):
        return lambda clip: None
    train = set(split.train)
    cache: dict[str, list[Clip]] = {}

    def pick(clip: Clip) -> Context:
        if clip.user not in cache:
            ids = ds.ids_of(clip.user)
            cache[clip.user] = ds.clips([i for i in ids if i in train] or ids)
        ctx = [(c.x, c.y) for c in cache[clip.user] if c.id != clip.id][:max_clips]
        if not ctx:
            raise DataError(f"user {clip.user} has no other clip to serve as context for {clip.id}")
        return ctx

    return pick
