"""``cchp train``: a thin layer over :func:`cchp.training.train` (heavy imports inside the command).

The flags that set a config field, and their defaults and help, are generated
from the config dataclasses (:class:`cchp.training.TrainConfig`,
:class:`cchp.training.SamplerConfig`; ``cchp eval`` takes
:class:`cchp.evaluation.EvalConfig`'s the same way, :func:`add_setting_flags`):
each field is declared once. Every other field of a training run is reached
with ``--set`` or a recipe.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cchp.core.commands import add_out
from cchp.core.errors import DataError, UsageError
from cchp.model.settings import Setting, coerce, parse_text, plain, settings_of
from cchp.training.config import SamplerConfig, TrainConfig
from cchp.training.recipe import recipe_names, settings_listing

TRAIN_EXAMPLE = """\
cchp train data/synth15 --split paper --model cchp -o models/cchp.pt
cchp train data/synth15 --split paper --model cchp_tf0.9 -o models/cchp_tf0.9.pt
cchp train data/synth15 --split paper --recipe paper --set sampler.p_match=0.3 -o models/paper.pt
cchp train data/mylab --split lab --init default --steps 300 -o models/mylab.pt
torchrun --nproc-per-node 2 -m cchp.cli train data/synth15 --split paper -o m.pt"""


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
            return coerce(s.type, parse_text(text), s.flag or s.name)  # a setting with a flag
        except DataError as e:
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


class _ListSettings(argparse.Action):
    def __init__(self, option_strings, dest, **kwargs) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        print(settings_listing())
        parser.exit()


def register(tree) -> None:
    p = tree.command("train", _train, help="train CCHP, RANP, the LSTM or motion cloning on a clip data set",
                     example=TRAIN_EXAMPLE)
    p.add_argument("dataset", help="clip data set folder")
    p.add_argument("--split", required=True, help="split name under DATASET/splits (or a split .json)")
    add_out(p, "checkpoint file to write (and resume from)")
    model = settings_of(TrainConfig)["model"]
    p.add_argument(model.flag, default=None, metavar="NAME", help=f"{model.help} (default {model.default})")
    p.add_argument("--recipe", metavar="NAME|FILE",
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
    p.add_argument("--init", metavar="CHECKPOINT", help="fine-tune: start from this checkpoint's weights and "
                                                        "normaliser (a file, or a released model: default, "
                                                        "ranp-default, lstm-default) instead of fresh ones")


def _flag_of(message: str) -> str:
    """``"--flag: "`` when a refused setting's message starts with the name of a setting that has a flag."""
    if message.startswith("a model is one of"):
        return "--model: "
    for cls in (TrainConfig, SamplerConfig):
        for name, s in settings_of(cls).items():
            if s.flag and message.startswith(f"{name} "):
                return f"{s.flag}: "
    return ""


def _train(args: argparse.Namespace) -> int:
    from cchp.core.console import emit
    from cchp.data.split import load_split_data
    from cchp.training.loop import train
    from cchp.checkpoint.release import resolve
    from cchp.training.recipe import resolve_config

    if Path(args.out).exists() and not args.resume:
        raise DataError(f"{args.out} exists (a checkpoint of another run?); pass --resume to continue the run "
                        "saved there, or -o a new path: a checkpoint is never replaced silently")
    try:
        cfg, row, recipe = resolve_config(args.model, args.recipe, args.config, given_settings(args), args.set)
    except DataError as e:  # the --recipe, --config file, flags or --set refused: a usage error
        hint = " (cchp train --list-settings)" if "no such setting" in str(e) or "has no setting" in str(e) else ""
        raise UsageError(f"{_flag_of(str(e))}{e}{hint}") from None
    if args.init and args.resume:
        raise UsageError("--init: a resumed run goes on from its own weights; drop --init or --resume")
    init = resolve(args.init) if args.init else None
    data = load_split_data(args.dataset, args.split)
    res = train(data, cfg, args.out, resume=args.resume, row=row, recipe=recipe, init=init)
    summary = {"checkpoint": str(args.out), "model": cfg.model, "row": row, "recipe": recipe, "steps": res.steps,
               "seconds": res.seconds, "stopped": res.stopped, "best_val_mse": res.best_val,
               "last": res.history[-1] if res.history else None, "config": cfg.to_dict(),
               "init": str(init) if init else None}
    emit(summary, args.json, lambda s: f"{s['row']}: {s['steps']} steps in {s['seconds']:.0f} s "
                                       f"({s['stopped']}), best validation MSE {s['best_val_mse']:.4g} -> "
                                       f"{s['checkpoint']}")
    return 0


