"""`cchp collect board` and the board of `cchp collect calibrate` (registered by
:data:`cchp.cli._STAGE_MODULES`; heavy imports inside the handlers).

The board a calibration uses is never guessed (:func:`calibration_board`): ``--board FILE``, else a
``board.json`` in the folder that holds the views (the parent of ``--cam0`` / ``--cam1``), else all four
board options given explicitly.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from cchp.core.commands import CommandTree, add_out
from cchp.core.errors import UsageError

_BOARD_OPTIONS = (("--squares", "squares"), ("--square-mm", "square_mm"), ("--marker-mm", "marker_mm"),
                  ("--dictionary", "dictionary"))
_BOARD_DEFAULTS = {"squares": "7x5", "square_mm": 40.0, "marker_mm": 30.0, "dictionary": "DICT_5X5_100"}


def _board_spec(args: argparse.Namespace):
    """The board the options describe; a bad option value is a UsageError (exit 2)."""
    from cchp.core.errors import DataError
    from collect.board import BoardSpec

    try:
        sx, sy = (int(v) for v in args.squares.lower().split("x"))
    except ValueError as e:
        raise UsageError(f"--squares must look like 7x5, got {args.squares!r}") from e
    try:
        return BoardSpec(sx, sy, args.square_mm / 1000, args.marker_mm / 1000, args.dictionary)
    except DataError as e:
        raise UsageError(f"board options (--squares, --square-mm, --marker-mm, --dictionary): {e}") from None


def _check_image_options(out: str, dpi: int) -> None:
    """``out`` an image file and ``dpi`` a print resolution (UsageError otherwise), before anything is drawn."""
    from cchp.core.errors import DataError
    from collect.board import IMAGE_SUFFIXES, check_dpi

    if Path(out).suffix.lower() not in IMAGE_SUFFIXES:
        raise UsageError(f"the board image must end in {', '.join(IMAGE_SUFFIXES)}, got {Path(out).name}")
    try:
        check_dpi(dpi)
    except DataError as e:
        raise UsageError(f"--dpi: {e}") from None


def add_board_args(p: argparse.ArgumentParser, defaults: bool) -> None:
    """The board options; without ``defaults`` (calibrate) they have none: all are given, or none."""
    d = _BOARD_DEFAULTS if defaults else dict.fromkeys(_BOARD_DEFAULTS)
    shown = (lambda v: f" (default {v})") if defaults else (lambda v: " (no default)")
    p.add_argument("--squares", default=d["squares"], help="squares across x down" + shown("7x5"))
    p.add_argument("--square-mm", type=float, default=d["square_mm"], help="printed square side, mm" + shown(40))
    p.add_argument("--marker-mm", type=float, default=d["marker_mm"], help="printed marker side, mm" + shown(30))
    p.add_argument("--dictionary", default=d["dictionary"], help="ArUco dictionary" + shown("DICT_5X5_100"))


def _board(args: argparse.Namespace) -> int:
    import json

    from cchp.core.console import emit
    from cchp.core.files import atomic_write_bytes
    from collect.board import write_printable

    spec = _board_spec(args)
    out = args.out
    _check_image_options(out, args.dpi)
    out = write_printable(spec, out, dpi=args.dpi)
    spec_path = Path(out).with_suffix(".json")
    board = {"format": "cchp.board", "version": 1, **spec.to_dict()}
    atomic_write_bytes(spec_path, json.dumps(board, indent=2).encode())
    w, h = spec.size_m
    emit({"image": str(out), "board": str(spec_path), "dpi": args.dpi, "width_mm": w * 1000, "height_mm": h * 1000},
         args.json, lambda r: f"wrote {r['image']} ({r['width_mm']:.0f} x {r['height_mm']:.0f} mm at {r['dpi']} dpi, "
                              f"print at 100% scale) and {r['board']}")
    return 0


def _load_board(path: str | Path):
    from cchp.core.errors import DataError
    from cchp.core.files import read_json
    from collect.board import BoardSpec

    d = read_json(path, "board")
    if not isinstance(d, dict) or d.get("format") != "cchp.board":
        raise DataError(f"{path} is not a board file (write one with `cchp collect board`)")
    try:
        return BoardSpec.from_dict(d)
    except DataError as e:
        raise DataError(f"board {path}: {e}") from e


def _board_beside(cams: tuple[str, str]) -> Path | None:
    """``board.json`` in the folder holding the views (parent of the view folders or videos)."""
    found = {(Path(os.path.abspath(c)).parent / "board.json") for c in cams if Path(c).exists()}
    found = {p for p in found if p.is_file()}
    if len(found) > 1 and len({p.read_bytes() for p in found}) > 1:
        raise UsageError(f"two different board files beside the views ({', '.join(map(str, sorted(found)))}); "
                         "name one with --board")
    return min(found) if found else None


def calibration_board(args: argparse.Namespace):
    """The board of ``calibrate`` and where it came from: ``(BoardSpec, source)`` (never a guessed size)."""
    given = [opt for opt, dest in _BOARD_OPTIONS if getattr(args, dest) is not None]
    if args.board and given:
        raise UsageError(f"give the board once: --board {args.board} or the options {', '.join(given)}, not both")
    if args.board:
        return _load_board(args.board), str(args.board)
    if given:
        missing = [opt for opt, _ in _BOARD_OPTIONS if opt not in given]
        if missing:
            raise UsageError(f"without --board give every board option; missing {', '.join(missing)} (a guessed "
                             "board size calibrates at the wrong scale)")
        return _board_spec(args), "options"
    beside = _board_beside((args.cam0, args.cam1))
    if beside is None:
        raise UsageError("calibrate needs the printed board: --board board.json (written next to the image by "
                         "`cchp collect board`), a board.json in the folder that holds the view folders, or all of "
                         "--squares, --square-mm, --marker-mm and --dictionary")
    return _load_board(beside), str(beside)


def register(tree: CommandTree) -> None:
    p = tree.command("board", _board, group="collect", help="write a printable ChArUco calibration board",
                     example="cchp collect board -o board.png\n"
                             "cchp collect board -o board.png --squares 9x6 --square-mm 30")
    add_out(p, "image to write (.png or .tif); the board file goes next to it")
    p.add_argument("--dpi", type=int, default=300, help="print resolution (default 300)")
    add_board_args(p, defaults=True)
