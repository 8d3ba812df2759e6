"""``cchp eval``: Table I and its figures for trained models, a thin layer over :mod:`cchp.evaluation`."""

from __future__ import annotations

import argparse
from pathlib import Path

from cchp.core.commands import add_checkpoint, add_out
from cchp.core.errors import UsageError
from cchp.evaluation.table import EvalConfig
from cchp.model.registry import ROWS
from cchp.model.settings import settings_of
from cchp.training.cli import add_setting_flags

EVAL_EXAMPLE = """\
cchp eval data/synth15 --split paper --checkpoint models --out report
cchp eval data/synth15 --split paper --checkpoint cchp=models/cchp.pt --checkpoint mc=models/mc.pt --json
cchp eval data/lab --split all_new --checkpoint models --long-context-clips 24 --out report_lab"""


def register(tree) -> None:
    p = tree.command("eval", _eval, help="Table I (and its figures) for trained models on a split's test clips",
                     example=EVAL_EXAMPLE)
    p.add_argument("dataset", help="clip data set folder")
    p.add_argument("--split", required=True, help="split name under DATASET/splits (or a split .json)")
    add_checkpoint(p, "a model to evaluate (repeatable): ROW=PATH, a checkpoint PATH (its row from the "
                      "checkpoint), or a folder of <row>.pt files (rows: " + " ".join(ROWS) + ")",
                   repeat=True)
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
    from cchp.data.split import load_split_data
    from cchp.evaluation.figures import plot_new_user_contexts, write_figures
    from cchp.evaluation.table import run_table, table_markdown, table_text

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


