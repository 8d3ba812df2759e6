"""``cchp train``, ``cchp eval`` and ``cchp run``: thin layers over :mod:`cchp.train`,
:mod:`cchp.evaluate` and :mod:`cchp.policy` (heavy imports inside the commands)."""

from __future__ import annotations

import argparse
from pathlib import Path

from cchp.core.errors import DataError, UsageError


#: Table I's ablation rows: TrainConfig fields each one changes (row name "cchp_<key>").
ABLATIONS = {"pm0.1": {"p_match": 0.1}, "pm1.0": {"p_match": 1.0},
             "tf0.1": {"p_tf_start": 0.1, "p_tf_end": 0.1}, "tf0.5": {"p_tf_start": 0.5, "p_tf_end": 0.5},
             "tf0.9": {"p_tf_start": 0.9, "p_tf_end": 0.9}}


def register(tree) -> None:
    p = tree.command("train", _train, help="train CCHP, RANP, the LSTM or motion cloning on a clip data set",
                     example="cchp train data/synth15 --split paper --model cchp -o models/cchp.pt\n"
                             "cchp train data/synth15 --split paper --ablation tf0.9 -o models/cchp_tf0.9.pt\n"
                             "torchrun --nproc-per-node 2 -m cchp.cli train data/synth15 --split paper -o m.pt")
    p.add_argument("dataset", help="clip data set folder")
    p.add_argument("--split", required=True, help="split name under DATASET/splits (or a split .json)")
    p.add_argument("--model", default="cchp", help="cchp | ranp | lstm | mc (default cchp)")
    p.add_argument("-o", "--out", required=True, help="checkpoint file to write (and resume from)")
    p.add_argument("--steps", type=int, default=1500, help="maximum optimiser steps (default 1500)")
    p.add_argument("--minutes", type=float, default=None, help="stop after this many minutes")
    p.add_argument("--batch-size", type=int, default=32)
    p.add_argument("--lr", type=float, default=5e-4)
    p.add_argument("--p-match", type=float, default=0.5, help="p_M: probability the target motion is in context")
    p.add_argument("--match-self", type=int, choices=(0, 1), default=1,
                   help="1 (default): where the user has no other train clip of the target's motion, p_M puts "
                        "the target clip itself in the context; 0: the paper's sampler (docs/model.md)")
    p.add_argument("--p-tf", type=float, default=0.9, help="teacher forcing probability at the start")
    p.add_argument("--p-tf-hold", type=int, default=600, help="steps p_TF stays at its start value")
    p.add_argument("--p-tf-end", type=float, default=0.0, help="p_TF after its linear fall")
    p.add_argument("--p-tf-decay", type=int, default=300, help="steps of the linear fall (default 300)")
    p.add_argument("--context-clips", type=int, default=6)
    p.add_argument("--remap-p", type=float, default=0.5,
                   help="probability a user's twist axes are remapped in a batch (cchp, ranp; default 0.5; "
                        "0 = the paper's training; docs/model.md)")
    p.add_argument("--ridge-dim", type=int, default=None,
                   help="width of the context ridge read-out (cchp, ranp; default 64; 0 = off, the paper's wiring)")
    p.add_argument("--ridge-prior", type=int, choices=(0, 1), default=None,
                   help="1 (default): each context's ridge map shrinks towards a learned map; 0: towards zero")
    p.add_argument("--ridge-ref-steps", type=float, default=None,
                   help="context steps the ridge's prior is worth (default: the training contexts' typical "
                        "length, so a longer context leans on its own fit more; 0: the prior weighs the same "
                        "against any context, as before round 8)")
    p.add_argument("--ridge-residual", type=int, choices=(0, 1), default=None,
                   help="1 (default): the heads' mean is a correction added to the ridge read-out; 0: the "
                        "heads read it as an input only")
    p.add_argument("--val-fraction", type=float, default=0.1, help="train clips held out for early stopping")
    p.add_argument("--patience", type=int, default=8, help="validations without improvement before stopping")
    p.add_argument("--val-every", type=int, default=50, help="steps between validations (and early-stop checks)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=None,
                   help="torch CPU threads (default: torch's, all cores; the recurrences' time loops always "
                        "run on one, the batched products on these; pass 1 when the machine is busy)")
    p.add_argument("--resume", action="store_true", help="continue the run saved in --out")
    p.add_argument("--ablation", choices=sorted(ABLATIONS),
                   help="a Table I ablation of CCHP: pm0.1 / pm1.0 set p_M; tf0.1 / tf0.5 / tf0.9 a constant p_TF")

    p = tree.command("eval", _eval, help="Table I (and its figures) for trained models on a split's test clips",
                     example="cchp eval data/synth15 --split paper --models-dir models --out report\n"
                             "cchp eval data/synth15 --split paper --ckpt cchp=models/cchp.pt --ckpt mc=models/mc.pt "
                             "--json")
    p.add_argument("dataset", help="clip data set folder")
    p.add_argument("--split", required=True)
    p.add_argument("--ckpt", action="append", default=[], metavar="ROW=PATH",
                   help="a row's checkpoint (rows: mc lstm ranp cchp cchp_pm0.1 cchp_pm1.0 cchp_tf0.1 ...)")
    p.add_argument("--models-dir", help="folder with <row>.pt checkpoints (every row found is evaluated)")
    p.add_argument("--out", help="folder for table.json, table.md and the figures")
    p.add_argument("--context-clips", type=int, default=6)
    p.add_argument("--max-targets", type=int, default=None, help="cap target clips per setting (quick look)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=None,
                   help="torch CPU threads (1 is fastest on a small machine that is doing anything else)")

    p = tree.command("run", _run, help="run a trained policy (with its safety filter) on a recording's hand stream",
                     example="cchp run models/cchp.pt session.mcap --context ctx_dataset --json\n"
                             "cchp run models/mc.pt session.mcap --max-lin 0.2")
    p.add_argument("checkpoint")
    p.add_argument("recording", help="MCAP recording with /hand/keypoints")
    p.add_argument("--context", help="context clip data set (the user's clips); needed by cchp/ranp")
    p.add_argument("--user", help="use only this user's clips of the context data set")
    p.add_argument("--z", default="mean", choices=("mean", "sample"), help="z: mean of q(z|C) or one sample")
    p.add_argument("--max-lin", type=float, default=None, help="linear speed limit (m/s)")
    p.add_argument("--max-ang", type=float, default=None, help="angular speed limit (rad/s)")


def _train(args: argparse.Namespace) -> int:
    from cchp.core.console import emit
    from cchp.data import load_split_data
    from cchp.train import TrainConfig, train

    fields = dict(model=args.model, lr=args.lr, batch_size=args.batch_size, max_steps=args.steps,
                  max_minutes=args.minutes, p_tf_start=args.p_tf, p_tf_hold_steps=args.p_tf_hold,
                  p_tf_end=args.p_tf_end, p_tf_decay_steps=args.p_tf_decay, p_match=args.p_match,
                  match_self=bool(args.match_self),
                  context_clips=args.context_clips, remap_p=args.remap_p, val_fraction=args.val_fraction,
                  patience=args.patience, val_every=args.val_every, seed=args.seed, threads=args.threads)
    fields["model_overrides"] = _ridge_overrides(args)
    if args.ablation:
        if args.model != "cchp":
            raise UsageError("--ablation applies to --model cchp")
        fields.update(ABLATIONS[args.ablation])
    cfg = TrainConfig(**fields)
    data = load_split_data(args.dataset, args.split)
    res = train(data, cfg, args.out, resume=args.resume)
    summary = {"checkpoint": str(args.out), "model": args.model, "steps": res.steps, "seconds": res.seconds,
               "stopped": res.stopped, "best_val_mse": res.best_val,
               "last": res.history[-1] if res.history else None}
    emit(summary, args.json, lambda s: f"{s['model']}: {s['steps']} steps in {s['seconds']:.0f} s "
                                       f"({s['stopped']}), best validation MSE {s['best_val_mse']:.4g} -> "
                                       f"{s['checkpoint']}")
    return 0


def _ridge_overrides(args: argparse.Namespace) -> dict:
    """The CCHPConfig fields the --ridge-* options set (none given: the config's defaults)."""
    given = {"ridge_dim": args.ridge_dim, "ridge_prior": args.ridge_prior, "ridge_residual": args.ridge_residual,
             "ridge_ref_steps": args.ridge_ref_steps}
    over = {k: v for k, v in given.items() if v is not None}
    if over and args.model not in ("cchp", "ranp"):
        raise UsageError("--ridge-dim, --ridge-prior, --ridge-residual and --ridge-ref-steps apply to --model cchp "
                         "or ranp")
    if "ridge_ref_steps" in over:
        if over["ridge_ref_steps"] < 0:
            raise UsageError("--ridge-ref-steps must be >= 0 (0 = off)")
        over["ridge_ref_steps"] = over["ridge_ref_steps"] or None
    if "ridge_dim" in over:
        if over["ridge_dim"] < 0:
            raise UsageError("--ridge-dim must be >= 0 (0 = no ridge read-out)")
        over["ridge_dim"] = over["ridge_dim"] or None
    if over.get("ridge_dim", 64) is None and (over.get("ridge_prior") or over.get("ridge_residual")):
        raise UsageError("--ridge-prior and --ridge-residual need the ridge read-out (--ridge-dim > 0)")
    return {k: bool(v) if k in ("ridge_prior", "ridge_residual") else v for k, v in over.items()}


def _eval_models(args: argparse.Namespace) -> dict[str, Path]:
    from cchp.evaluate import ROWS

    paths: dict[str, Path] = {}
    if args.models_dir:
        d = Path(args.models_dir)
        if not d.is_dir():
            raise UsageError(f"--models-dir {d} is not a folder")
        paths.update({r: d / f"{r}.pt" for r in ROWS if (d / f"{r}.pt").exists()})
    for item in args.ckpt:
        row, sep, path = item.partition("=")
        if not sep or not row or not path:
            raise UsageError(f"--ckpt takes ROW=PATH, got {item!r}")
        paths[row] = Path(path)
    if not paths:
        raise UsageError("no checkpoints: give --ckpt ROW=PATH or --models-dir DIR with <row>.pt files")
    return paths


def _eval(args: argparse.Namespace) -> int:
    from cchp.checkpoint import load_model
    from cchp.core.console import emit, log, to_json
    from cchp.data import load_split_data
    from cchp.evaluate import EvalConfig, run_table, table_markdown, table_text, write_figures

    if args.threads is not None:
        if args.threads < 1:
            raise UsageError("--threads must be >= 1")
        import torch

        torch.set_num_threads(args.threads)
    models = {row: load_model(p) for row, p in _eval_models(args).items()}
    data = load_split_data(args.dataset, args.split)
    cfg = EvalConfig(context_clips=args.context_clips, seed=args.seed, max_targets=args.max_targets)
    result, case_map, preds = run_table(models, data, cfg, str(args.dataset), data.split.name)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "table.json").write_text(to_json(result) + "\n")
        (out / "table.md").write_text(table_markdown(result))
        for f in write_figures(models, case_map, preds, data.rate_hz, out):
            log(f"wrote {f}")
    emit(result, args.json, table_text)
    return 0


def _context_clips(path: str, user: str | None) -> list[tuple]:
    from annotate.dataset import ClipDataset

    ds = ClipDataset(path)
    ids = ds.ids_of(user) if user else ds.ids
    if not ids:
        raise DataError(f"context data set {path} has no clips" + (f" of user {user}" if user else ""))
    return [(c.x, c.y) for c in ds.clips(ids)]


def _run(args: argparse.Namespace) -> int:
    from cchp.checkpoint import load_model
    from cchp.core.console import progress, to_json
    from cchp.policy import OnlinePolicy
    from cchp.safety import SafetyConfig
    from collect.streams import read_hand3d

    model = load_model(args.checkpoint)
    if model.uses_context and not args.context:
        raise UsageError(f"model {model.name} needs --context (a clip data set of the user)")
    ctx = _context_clips(args.context, args.user) if (model.uses_context and args.context) else None
    over = {k: v for k, v in (("max_lin", args.max_lin), ("max_ang", args.max_ang)) if v is not None}
    policy = OnlinePolicy(model, ctx, SafetyConfig(**over), z_mode=args.z)
    t_ns, xyz, _ = read_hand3d(args.recording)
    if len(t_ns) == 0:
        raise DataError(f"{args.recording} has no /hand/keypoints messages")
    for t, frame in progress(zip(t_ns, xyz), "run", total=len(t_ns), unit="frame"):
        tw = policy.step(frame, t_s=int(t) * 1e-9)
        if args.json:
            print(to_json({"t_ns": int(t), "twist": tw.tolist(), "status": policy.status}, indent=None))
        else:
            print(f"{int(t)} " + " ".join(f"{v:+.4f}" for v in tw) + f" {policy.status}")
    return 0
