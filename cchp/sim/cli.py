"""``cchp validate``: replay a model's predictions on the simulated Kinova Gen3 (PyBullet)."""

from __future__ import annotations

import argparse
from pathlib import Path

from cchp.core.commands import CommandTree, add_checkpoint, add_out, add_speed_limits, check_speed_limits
from cchp.core.errors import UsageError

EXAMPLE = """\
cchp validate data/clips --split paper --checkpoint mc -o validate-out
cchp validate data/clips --split paper --checkpoint models/cchp.pt --subset test_out_sample --limit 20 --json
cchp validate data/clips --split paper --checkpoint mc --start 0.5 0.0 0.35 --max-linear 0.25 --gui
cchp validate live/NEW01.mcap -o validate-live   # a cchp live recording: the twists sent, on the simulated arm"""

#: ``--checkpoint mc`` (when no file of that name exists): motion cloning fitted here on the split's train clips
FIT_HERE = "mc"


def register(tree: CommandTree) -> None:
    from cchp.model.contract import CONTEXT_CLIPS
    from cchp.sim import gen3

    p = tree.command("validate", _validate, help="replay a model's twists (or those a cchp live session sent) on a "
                     "simulated Kinova Gen3 and report safety and pose errors", example=EXAMPLE)
    p.add_argument("dataset", help="clip data set folder (manifest.json), or a cchp live recording (.mcap): its "
                                   "sent twists replayed on the simulated arm, its policy re-run on its hand "
                                   "(docs/live.md)")
    p.add_argument("--split", help="split name in DATASET/splits (or a split .json path); required for a clip "
                                   "data set")
    p.add_argument("--subset", dest="which", default="test_in_sample",
                   choices=("test_in_sample", "test_out_sample", "train"), help="which clips of the split")
    add_checkpoint(p, "trained model checkpoint (cchp train), or 'mc': motion cloning fitted here on the "
                      "split's train clips")
    p.add_argument("--limit", type=int, help="validate at most this many clips")
    p.add_argument("--context-clips", type=int, default=CONTEXT_CLIPS, help=f"context clips per user for context "
                   f"models (default {CONTEXT_CLIPS}, as everywhere; a five-minute context has 32) "
                   "(the user's train clips, else the user's other clips)")
    p.add_argument("--start", type=float, nargs=3, metavar=("X", "Y", "Z"),
                   help="box start position in base_link (m); default: where Kinova's home pose holds it")
    p.add_argument("--start-rotvec", type=float, nargs=3, metavar=("RX", "RY", "RZ"),
                   help="box start orientation as a rotation vector in base_link (rad)")
    p.add_argument("--world-yaw", type=float, default=0.0, help="robot base yaw against the data's world frame (deg)")
    add_speed_limits(p, gen3.MAX_LINEAR_SPEED, gen3.MAX_ANGULAR_SPEED)  # the arm controller's (Kinova's own)
    p.add_argument("--window", type=float, default=5.0, help="pose-error window (s), the paper's 5 s")
    add_out(p, "output folder: report.json, figures, sim.mcap (default validate-out)", required=False,
            default="validate-out")
    p.add_argument("--no-mcap", action="store_true", help="do not write sim.mcap")
    p.add_argument("--no-figures", action="store_true", help="do not draw the PNG figures")
    p.add_argument("--no-collisions", action="store_true", help="skip self-collision checks (faster)")
    p.add_argument("--online", action="store_true", help="replay the live policy (the model's stepper behind the "
                   "safety filter, frame by frame) instead of whole-clip predictions")
    p.add_argument("--gui", action="store_true", help="show PyBullet's window (needs a display)")
    p.add_argument("--urdf", help="check self-collisions on this Gen3 URDF (e.g. Kinova's own, same link names) "
                   "instead of the generated one; the held box is then not collision-checked")
    p.add_argument("--context", help="a live recording: the context data set to re-run the policy with (default: "
                                     "the one the session recorded)")
    p.add_argument("--user", help="a live recording: the context's user (default: the session's)")
    p.add_argument("--no-policy", action="store_true", help="a live recording: do not re-run the policy on the "
                                                            "recorded hand (only the sent twists are checked)")


def _configs(args: argparse.Namespace):
    from cchp.sim import gen3
    from cchp.sim.control import ControllerConfig
    from cchp.sim.replay import ReplayConfig
    from cchp.sim.validate import ValidateConfig

    if args.limit is not None and args.limit < 1:
        raise UsageError("--limit must be >= 1")
    if args.context_clips < 1:
        raise UsageError("--context-clips must be >= 1")
    check_speed_limits(args, gen3.MAX_LINEAR_SPEED, gen3.MAX_ANGULAR_SPEED)
    ctl = ControllerConfig(max_linear=args.max_linear, max_angular=args.max_angular)
    rep = ReplayConfig(controller=ctl, start_position=tuple(args.start) if args.start else None,
                       start_rotvec=tuple(args.start_rotvec) if args.start_rotvec else None,
                       world_yaw_deg=args.world_yaw, check_collisions=not args.no_collisions)
    return ValidateConfig(replay=rep, window_s=args.window)


def _fits_here(args: argparse.Namespace) -> bool:
    """``--checkpoint mc`` with no file of that name: motion cloning is fitted on the split's train clips."""
    return args.checkpoint == FIT_HERE and not Path(FIT_HERE).exists()


def _model(args: argparse.Namespace, ds, split):
    if not args.checkpoint:
        raise UsageError("--checkpoint is required: a checkpoint file, or 'mc' (motion cloning fitted here)")
    if not _fits_here(args):
        from cchp.checkpoint import load_model

        return load_model(args.checkpoint)
    from cchp.model import MotionCloning

    return MotionCloning.fit(ds.clips(split.train), rate_hz=ds.rate_hz)


def _text(result: dict) -> str:
    s = result["summary"]
    top = s["top_cum_rot_err_deg"]
    lines = [f"validated {s['n_clips']} clips in {s['wall_s']:.1f} s",
             f"  commanded vs achieved: {s['commanded_vs_achieved']['trans_rmse_cm_s']:.2f} cm/s, "
             f"{s['commanded_vs_achieved']['rot_err_deg_s']:.2f} deg/s",
             f"  prediction vs label:   {s['prediction_vs_label']['trans_rmse_cm_s']:.2f} cm/s, "
             f"{s['prediction_vs_label']['rot_err_deg_s']:.2f} deg/s",
             f"  top {100 * s['top_fraction']:.0f}% cumulative rotation error after {s['window_s']:.0f} s: "
             f"mean {top['mean']:.1f} deg (from {top['threshold']:.1f} deg)",
             f"  self-collision clips {s['clips_with_self_collision']}, workspace exits "
             f"{s['clips_with_workspace_exit']}, min manipulability {s['manipulability_min']:.4f}",
             "  limit hits (steps): " + ", ".join(f"{k} {v}" for k, v in s["limit_hit_steps"].items())]
    if s["unsafe_clips"]:
        lines.append(f"  UNSAFE clips: {', '.join(s['unsafe_clips'][:10])}")
    lines += [f"  {k}: {v}" for k, v in result.get("outputs", {}).items()]
    return "\n".join(lines)


#: who validates a recording file given to ``cchp validate`` (kind -> ``fn(args, configs, fits_here) -> exit
#: code``): ``cchp.live`` adds its own (:func:`cchp.live.cli.register`), so this layer needs nothing above it
_RECORDING_VALIDATORS: dict = {}


def add_recording_validator(kind: str, validate) -> None:
    """Let ``cchp validate REC.mcap`` hand a recording file to ``validate(args, configs, fits_here)``."""
    _RECORDING_VALIDATORS[kind] = validate


def _is_live(args: argparse.Namespace) -> bool:
    """DATASET is a file (a cchp live recording) rather than a clip data set folder."""
    p = Path(args.dataset)
    return p.is_file() or (not p.exists() and p.suffix.lower() == ".mcap")


def _validate(args: argparse.Namespace) -> int:
    import json

    if _is_live(args):
        if "live" not in _RECORDING_VALIDATORS:
            raise UsageError(f"{args.dataset}: no validator of recording files is registered (cchp.live)")
        return _RECORDING_VALIDATORS["live"](args, _configs(args), fits_here=_fits_here(args))
    if not args.split:
        raise UsageError("--split is required for a clip data set (a cchp live recording needs none)")

    from annotate.dataset import ClipDataset
    from cchp.core.files import atomic_write_json
    from cchp.core.console import emit, progress, to_json
    from cchp.sim import figures
    from cchp.sim.bullet import Gen3Sim
    from cchp.sim.mcap_out import write_sim_mcap
    from cchp.sim.validate import context_picker, split_clips, validate_clips

    cfg = _configs(args)
    ds = ClipDataset(args.dataset)
    clips, split = split_clips(ds, args.split, args.which, args.limit)
    model = _model(args, ds, split)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    keep = not (args.no_mcap and args.no_figures)
    with Gen3Sim(cfg.replay.box, gui=args.gui, urdf_path=args.urdf) as sim:
        pick = context_picker(ds, split, model, args.context_clips)
        res = validate_clips(model, clips, pick, cfg, ds.rate_hz, sim, progress=progress, keep=keep,
                             online=args.online)
    doc = res.to_dict() | {"dataset": str(ds.root), "split": split.name, "set": args.which,
                           "model": getattr(model, "name", "?"),
                           "checkpoint": None if _fits_here(args) else args.checkpoint,
                           "online": args.online}
    outputs = {"report": str(out / "report.json")}
    if not args.no_figures:
        outputs["figure_errors"] = str(figures.error_distribution(res, out / "cumulative_rotation_error.png"))
        outputs["figure_worst"] = str(figures.worst_clip(res, out / "worst_clip.png"))
    if not args.no_mcap:
        path = write_sim_mcap(out / "sim.mcap", [c.id for c in clips], res.replays, [c.y for c in clips],
                              res.replay_config,
                              {"dataset": str(ds.root), "split": split.name, "model": str(doc["model"])})
        outputs["mcap"] = str(path)
    doc["outputs"] = outputs
    atomic_write_json(out / "report.json", json.loads(to_json(doc)))
    emit(doc, args.json, _text)
    return 0

