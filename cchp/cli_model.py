"""``cchp train``, ``cchp eval`` and ``cchp run``: thin layers over :mod:`cchp.training`, :mod:`cchp.evaluate`
and :mod:`cchp.policy` (heavy imports inside the commands).

The flags that set a config field, and their defaults and help, are generated
from the config dataclasses (:class:`cchp.training.TrainConfig`,
:class:`cchp.training.SamplerConfig`, :class:`cchp.evaluate.EvalConfig`,
:class:`cchp.safety.SafetyConfig`): each field is declared once. Every other
field of a training run is reached with ``--set`` or a recipe.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cchp.core.commands import add_checkpoint, add_out, add_speed_limits, deprecated_alias, deprecation_notice
from cchp.core.errors import DataError, UsageError
from cchp.evaluate import EvalConfig
from cchp.model.registry import ROWS
from cchp.model.settings import Setting, coerce, parse_text, plain, settings_of
from cchp.safety import SafetyConfig
from cchp.training.config import SamplerConfig, TrainConfig
from cchp.training.recipe import recipe_names, settings_listing

TRAIN_EXAMPLE = """\
cchp train data/synth15 --split paper --model cchp -o models/cchp.pt
cchp train data/synth15 --split paper --model cchp_tf0.9 -o models/cchp_tf0.9.pt
cchp train data/synth15 --split paper --recipe paper --set sampler.p_match=0.3 -o models/paper.pt
torchrun --nproc-per-node 2 -m cchp.cli train data/synth15 --split paper -o m.pt"""

EVAL_EXAMPLE = """\
cchp eval data/synth15 --split paper --checkpoint models --out report
cchp eval data/synth15 --split paper --checkpoint cchp=models/cchp.pt --checkpoint mc=models/mc.pt --json
cchp eval data/lab --split all_new --checkpoint models --long-context-clips 24 --out report_lab"""

RUN_EXAMPLE = """\
cchp run --checkpoint models/cchp.pt session.mcap --context ctx_dataset --json
cchp run --checkpoint models/mc.pt session.mcap --max-linear 0.2"""

#: the history flags of ``cchp train`` that left the command line: flag -> (setting, value -> --set value)
HISTORY_FLAGS = {
    "--ridge-dim": ("model.ridge_dim", int, lambda v: v or None),
    "--ridge-prior": ("model.ridge_prior", int, bool),
    "--ridge-residual": ("model.ridge_residual", int, bool),
    "--ridge-ref-steps": ("model.ridge_ref_steps", float, lambda v: v or None),
    "--match-self": ("sampler.match_self", int, bool),
    "--remap-p": ("sampler.remap_p", float, float),
    "--p-tf-decay": ("train.p_tf_decay_steps", int, int),
}


def register(tree) -> None:
    _register_train(tree)
    _register_eval(tree)
    _register_run(tree)


# flags from declarations ---------------------------------------------------------------------

class _Given(argparse.Action):
    """Stores a setting's flag value and notes that it was given (so that it lies over the recipe)."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        setattr(namespace, self.dest, values)
        given = set(getattr(namespace, "_given", set()))
        given.add(self.dest)
        namespace._given = given


def _parse_as(s: Setting):
    def parse(text: str):
        try:
            return coerce(s.type, parse_text(text), s.flag)
        except UsageError as e:
            raise argparse.ArgumentTypeError(str(e)) from None

    parse.__name__ = s.name
    return parse


def add_setting_flags(parser: argparse.ArgumentParser, cls: type, section: str, skip: tuple[str, ...] = ()) -> None:
    """One flag per field of the dataclass ``cls`` that declares one (but ``skip``): default and help from the
    declaration, the value stored under ``SECTION.FIELD`` (``args._given`` names the flags given)."""
    for name, s in settings_of(cls).items():
        if s.flag and name not in skip:
            parser.add_argument(s.flag, dest=f"{section}.{name}", type=_parse_as(s), default=s.default,
                                action=_Given, metavar=s.flag.lstrip("-").upper().replace("-", "_"),
                                help=f"{s.help} (default {_shown(s.default)})")


def _shown(value) -> str:
    import json

    return json.dumps(plain(value))


def given_settings(args: argparse.Namespace) -> dict:
    """The settings the named flags gave, by section ({"train": {...}, "sampler": {...}})."""
    out: dict = {"train": {}, "sampler": {}, "model": {}}
    for dest in sorted(getattr(args, "_given", set())):
        section, name = dest.split(".", 1)
        if section in out:
            out[section][name] = getattr(args, dest)
    return out


# cchp train ------------------------------------------------------------------------------------

class _ListSettings(argparse.Action):
    def __init__(self, option_strings, dest, **kwargs) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        print(settings_listing())
        parser.exit()


class _HistoryFlag(argparse.Action):
    """A flag that left the command line: kept for one release as a spelling of ``--set``, with a notice."""

    def __init__(self, option_strings, dest, setting: str, convert, **kwargs) -> None:
        self.setting, self.convert = setting, convert
        super().__init__(option_strings, dest, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        value = self.convert(values)
        text = "null" if value is None else ("true" if value is True else "false" if value is False else str(value))
        deprecation_notice(option_string or "", f"--set {self.setting}={text} (or a recipe, cchp train "
                                                 f"--list-settings)")
        items = list(getattr(namespace, self.dest, None) or [])
        items.append(f"{self.setting}={text}")
        setattr(namespace, self.dest, items)


def _register_train(tree) -> None:
    p = tree.command("train", _train, help="train CCHP, RANP, the LSTM or motion cloning on a clip data set",
                     example=TRAIN_EXAMPLE)
    p.add_argument("dataset", help="clip data set folder")
    p.add_argument("--split", required=True, help="split name under DATASET/splits (or a split .json)")
    add_out(p, "checkpoint file to write (and resume from)")
    model = settings_of(TrainConfig)["model"]
    p.add_argument(model.flag, default=None, metavar="NAME", help=f"{model.help} (default {model.default})")
    recipe = p.add_argument("--recipe", metavar="NAME|FILE",
                            help="a recipe (named settings): " + ", ".join(recipe_names()) + ", or a recipe .json "
                                 "file (default: the one the model names, else default)")
    p.add_argument("--config", metavar="FILE", help="a settings file over the recipe ({\"train\": {...}, "
                                                     "\"sampler\": {...}, \"model\": {...}}, e.g. a checkpoint's "
                                                     "meta.train)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="set any train / sampler / model setting, last and over everything else (repeatable; "
                        "e.g. sampler.remap_p=0, model.ridge_dim=null; --list-settings shows them all)")
    p.add_argument("--list-settings", action=_ListSettings, help="print every setting with its default and exit")
    add_setting_flags(p, TrainConfig, "train", skip=("model",))
    add_setting_flags(p, SamplerConfig, "sampler")
    p.add_argument("--resume", action="store_true", help="continue the run saved in --out")
    deprecated_alias(p, "--ablation", recipe)
    for flag, (setting, kind, convert) in HISTORY_FLAGS.items():
        p.add_argument(flag, dest="set", action=_HistoryFlag, setting=setting, convert=convert, type=kind,
                       choices=(0, 1) if convert is bool else None, default=argparse.SUPPRESS,
                       help=argparse.SUPPRESS)


def _train(args: argparse.Namespace) -> int:
    from cchp.core.console import emit
    from cchp.data import load_split_data
    from cchp.training.loop import train
    from cchp.training.recipe import resolve_config

    if Path(args.out).exists() and not args.resume:
        raise DataError(f"{args.out} exists (a checkpoint of another run?); pass --resume to continue the run "
                        "saved there, or -o a new path: a checkpoint is never replaced silently")
    cfg, row, recipe = resolve_config(args.model, args.recipe, args.config, given_settings(args), args.set)
    data = load_split_data(args.dataset, args.split)
    res = train(data, cfg, args.out, resume=args.resume, row=row, recipe=recipe)
    summary = {"checkpoint": str(args.out), "model": cfg.model, "row": row, "recipe": recipe, "steps": res.steps,
               "seconds": res.seconds, "stopped": res.stopped, "best_val_mse": res.best_val,
               "last": res.history[-1] if res.history else None, "config": cfg.to_dict()}
    emit(summary, args.json, lambda s: f"{s['row']}: {s['steps']} steps in {s['seconds']:.0f} s "
                                       f"({s['stopped']}), best validation MSE {s['best_val_mse']:.4g} -> "
                                       f"{s['checkpoint']}")
    return 0


# cchp eval -------------------------------------------------------------------------------------

def _register_eval(tree) -> None:
    p = tree.command("eval", _eval, help="Table I (and its figures) for trained models on a split's test clips",
                     example=EVAL_EXAMPLE)
    p.add_argument("dataset", help="clip data set folder")
    p.add_argument("--split", required=True, help="split name under DATASET/splits (or a split .json)")
    ckpt = add_checkpoint(p, "a model to evaluate (repeatable): ROW=PATH, a checkpoint PATH (its row from the "
                             "checkpoint), or a folder of <row>.pt files (rows: " + " ".join(ROWS) + ")",
                          repeat=True, old=("--ckpt",))
    deprecated_alias(p, "--models-dir", ckpt)
    add_out(p, "folder for table.json, table.md and the figures (default: print only)", required=False)
    add_setting_flags(p, EvalConfig, "eval")
    p.add_argument("--threads", type=int, default=None,
                   help="torch CPU threads (default: torch's; 1 is fastest on a small machine that is doing "
                        "anything else)")


def eval_checkpoints(entries: list[str]) -> dict[str, Path]:
    """``--checkpoint`` entries -> {row: path}: folders (``released``: the models shipped with the package) first (every ``<row>.pt`` of :data:`ROWS` found, in
    Table I's order), then ``ROW=PATH`` and plain paths (a plain path's row from its checkpoint), in order."""
    from cchp.checkpoint.file import read
    from cchp.checkpoint.release import resolve

    resolved = {e: resolve(e) for e in entries}  # a folder, `released`, a release name or a path
    paths: dict[str, Path] = {}
    for d in (p for p in resolved.values() if p.is_dir()):
        paths.update({r: d / f"{r}.pt" for r in ROWS if (d / f"{r}.pt").exists()})
    for item in entries:
        if resolved[item].is_dir():
            continue
        row, sep, path = item.partition("=")
        if sep and not Path(item).exists():
            if not row or not path:
                raise UsageError(f"--checkpoint takes ROW=PATH, PATH or a folder, got {item!r}")
            paths[row] = Path(path)
            continue
        row = checkpoint_row(read(item))
        if row in paths:
            raise UsageError(f"two checkpoints for row {row} ({paths[row]}, {item}): name them ROW=PATH")
        paths[row] = Path(item)
    if not paths:
        raise UsageError("no checkpoints: give --checkpoint ROW=PATH, --checkpoint PATH or --checkpoint DIR "
                         "(a folder of <row>.pt files)")
    return paths


def checkpoint_row(doc: dict) -> str:
    """The Table I row a checkpoint was trained as: recorded since version 2, else read off its settings."""
    from cchp.training.recipe import infer_row

    return doc.get("row") or infer_row(doc["model"], (doc.get("meta") or {}).get("train") or {})


def _eval(args: argparse.Namespace) -> int:
    from cchp.checkpoint.file import load_model
    from cchp.core.console import emit, log, to_json
    from cchp.core.files import atomic_write_bytes
    from cchp.data import load_split_data
    from cchp.evaluate import plot_new_user_contexts, run_table, table_markdown, table_text, write_figures

    if args.threads is not None:
        if args.threads < 1:
            raise UsageError("--threads must be >= 1")
        import torch

        torch.set_num_threads(args.threads)
    models = {row: load_model(p) for row, p in eval_checkpoints(args.checkpoint or []).items()}
    data = load_split_data(args.dataset, args.split, need_train=False)  # a split of new users only is fine
    cfg = EvalConfig(**{name: getattr(args, f"eval.{name}") for name, s in settings_of(EvalConfig).items() if s.flag})
    result, case_map, preds = run_table(models, data, cfg, str(args.dataset), data.split.name)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(out / "table.json", (to_json(result) + "\n").encode())
        atomic_write_bytes(out / "table.md", table_markdown(result).encode())
        figures = write_figures(models, case_map, preds, data.rate_hz, out)
        if plot_new_user_contexts(result, out / "new_user_contexts.png"):
            figures.append(out / "new_user_contexts.png")
        for f in figures:
            log(f"wrote {f}")
    emit(result, args.json, table_text)
    return 0


# cchp run --------------------------------------------------------------------------------------

def _register_run(tree) -> None:
    p = tree.command("run", _run, help="run a trained policy (with its safety filter) on a recording's hand stream",
                     example=RUN_EXAMPLE)
    p.add_argument("old_checkpoint", nargs="?", help=argparse.SUPPRESS)  # `cchp run CKPT REC`, one more release
    p.add_argument("recording", help="MCAP recording with /hand/keypoints")
    add_checkpoint(p, "the trained model (cchp train), or a released one by name (default: 'default', the "
                      "released CCHP; also ranp-default, lstm-default, mc-default)")
    p.add_argument("--context", help="context clip data set (the user's clips); needed by cchp/ranp")
    p.add_argument("--user", help="use only this user's clips of the context data set")
    p.add_argument("--z", default="mean", choices=("mean", "sample"), help="z: mean of q(z|C) or one sample")
    limits = settings_of(SafetyConfig)
    add_speed_limits(p, limits["max_lin"].default, limits["max_ang"].default)


def _context_clips(path: str, user: str | None) -> list[tuple]:
    """The user's context clips, each checked (finite, within the physical range, the hand seen)."""
    from quality import load_context

    return load_context(path, user)


def _run(args: argparse.Namespace) -> int:
    from cchp.checkpoint.file import load_model
    from cchp.core.console import progress, to_json
    from cchp.policy import OnlinePolicy
    from collect import read_hand3d

    checkpoint = args.checkpoint
    if args.old_checkpoint:
        if checkpoint:
            raise UsageError("give the checkpoint once: cchp run --checkpoint CKPT RECORDING")
        deprecation_notice("cchp run CHECKPOINT RECORDING", "cchp run --checkpoint CHECKPOINT RECORDING")
        checkpoint = args.old_checkpoint
    model = load_model(checkpoint or "default")
    if model.uses_context and not args.context:
        raise UsageError(f"model {model.name} needs --context (a clip data set of the user)")
    ctx = _context_clips(args.context, args.user) if (model.uses_context and args.context) else None
    policy = OnlinePolicy(model, ctx, SafetyConfig(max_lin=args.max_linear, max_ang=args.max_angular), z_mode=args.z)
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
