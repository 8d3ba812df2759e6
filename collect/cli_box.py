"""`cchp collect box`: write a cube's box model (which id on which face, how each marker is turned) and its
printable faces. Registered by :data:`cchp.cli._STAGE_MODULES`."""

from __future__ import annotations

import argparse

from cchp.core.commands import CommandTree, add_out
from cchp.core.errors import UsageError

_FACES = ("+x", "-x", "+y", "-y", "+z", "-z")  # collect.box_model.CUBE_FACES (kept here: no numpy at parse time)
_DEFAULT_IDS = ",".join(f"{f}={i}" for i, f in enumerate(_FACES))


def _pairs(text: str, option: str) -> dict[str, str]:
    """``FACE=VALUE,FACE=VALUE`` -> {face: value}; every face named once and known."""
    out: dict[str, str] = {}
    for item in (s.strip() for s in text.split(",")):
        face, eq, value = item.partition("=")
        face, value = face.strip(), value.strip()
        if not eq or not value:
            raise UsageError(f"{option} takes FACE=VALUE pairs separated by commas (e.g. +x=0,-x=1), got {item!r}")
        if face not in _FACES:
            raise UsageError(f"{option}: unknown face {face!r}; the cube's faces are {' '.join(_FACES)}")
        if face in out:
            raise UsageError(f"{option}: face {face} is given twice")
        out[face] = value
    return out


def parse_ids(text: str, dictionary: str) -> dict[str, int | None]:
    """``--ids``: every face once, ``FACE=ID`` or ``FACE=none``; ids distinct and inside ``dictionary``."""
    from collect.box_model import DICTIONARY_SIZES

    if dictionary not in DICTIONARY_SIZES:
        raise UsageError(f"--dictionary {dictionary!r} is not one of {', '.join(DICTIONARY_SIZES)}")
    raw = _pairs(text, "--ids")
    missing = [f for f in _FACES if f not in raw]
    if missing:
        raise UsageError(f"--ids must name every face ({' '.join(_FACES)}); missing {' '.join(missing)} "
                         f"(write FACE=none for a face without a marker)")
    n = DICTIONARY_SIZES[dictionary]
    ids: dict[str, int | None] = {}
    owner: dict[int, str] = {}
    for face, value in raw.items():
        if value.lower() == "none":
            ids[face] = None
            continue
        if not value.isdigit() or not 0 <= int(value) < n:
            raise UsageError(f"--ids {face}={value}: not a marker id of {dictionary} (0..{n - 1})")
        if int(value) in owner:
            raise UsageError(f"--ids: marker id {value} is on both {owner[int(value)]} and {face}; ids must differ")
        ids[face], owner[int(value)] = int(value), face
    if all(v is None for v in ids.values()):
        raise UsageError("--ids gives no face a marker")
    return ids


def parse_turns(text: str) -> dict[str, float]:
    """``--marker-rotation``: one angle for every face, or ``FACE=DEG`` pairs; multiples of 90 degrees."""
    raw = {f: text for f in _FACES} if "=" not in text else _pairs(text, "--marker-rotation")
    out = {}
    for face, value in raw.items():
        try:
            deg = float(value)
        except ValueError as e:
            raise UsageError(f"--marker-rotation {face}: {value!r} is not an angle in degrees") from e
        if deg % 90 != 0:
            raise UsageError(f"--marker-rotation {face}={value}: markers are turned in steps of 90 degrees "
                             "(0, 90, 180, 270)")
        out[face] = deg % 360
    return out


def _model_of(args: argparse.Namespace):
    """The box model the options describe (``--dpi`` checked too); a bad option value is a UsageError (exit 2)."""
    from cchp.core.errors import DataError
    from collect.board import check_dpi
    from collect.box_model import cube_box

    if not 0 < args.marker_mm < args.side_mm:
        raise UsageError(f"--marker-mm ({args.marker_mm:g}) must be positive and smaller than --side-mm "
                         f"({args.side_mm:g})")
    ids = parse_ids(args.ids, args.dictionary)
    try:
        check_dpi(args.dpi)
    except DataError as e:
        raise UsageError(f"--dpi: {e}") from None
    try:
        return cube_box(args.side_mm / 1000, args.marker_mm / 1000, ids, parse_turns(args.marker_rotation),
                        args.dictionary)
    except DataError as e:  # an option value the box model refuses
        raise UsageError(str(e)) from None


def _box(args: argparse.Namespace) -> int:
    from pathlib import Path

    import cv2

    from cchp.core.console import emit
    from cchp.core.errors import DataError
    from cchp.core.files import atomic_write_bytes
    from collect.box import printable_faces
    from collect.box_model import describe

    model = _model_of(args)
    out = Path(args.out)
    if out.suffix.lower() != ".json":
        raise UsageError(f"the box model file must end in .json, got {out.name}")
    sheet = out.with_suffix(".png")
    ok, png = cv2.imencode(".png", printable_faces(model, args.dpi))
    if not ok:
        raise DataError(f"cannot encode the printable faces for {sheet}")
    atomic_write_bytes(sheet, png.tobytes())
    model.save(out)
    result = {"model": str(out), "sheet": str(sheet), "side_mm": args.side_mm, "marker_mm": args.marker_mm,
              "dictionary": model.dictionary, "layout": describe(model),
              "faces": [{"name": f.name, "marker_id": f.marker_id} for f in model.faces]}
    emit(result, args.json, lambda r: "\n".join(
        [f"wrote {r['model']} and the printable faces {r['sheet']} (print at 100% scale): a {r['side_mm']:g} mm cube, "
         f"{r['marker_mm']:g} mm {r['dictionary']} markers"] + ["  " + line for line in r["layout"]]))
    return 0


def register(tree: CommandTree) -> None:
    p = tree.command("box", _box, group="collect",
                     help="write a cube box model (which marker on which face, how it is turned) and its "
                          "printable faces",
                     example="cchp collect box -o box.json\n"
                             "cchp collect box -o box.json --side-mm 100 --marker-mm 80 "
                             "--ids +x=4,-x=5,+y=2,-y=0,+z=3,-z=1 --marker-rotation=-y=90")
    add_out(p, "box model file (.json); the printable sheet goes next to it (.png)")
    p.add_argument("--side-mm", type=float, default=120.0, help="cube edge, mm (default 120)")
    p.add_argument("--marker-mm", type=float, default=90.0, help="printed marker side, mm (default 90)")
    p.add_argument("--ids", default=_DEFAULT_IDS, metavar="FACE=ID,...",
                   help=f"marker id on each face, every face once, FACE=none for no marker (default {_DEFAULT_IDS}); "
                        "a value that starts with a minus face takes '=': --ids=-x=1,...")
    p.add_argument("--marker-rotation", default="0", metavar="DEG|FACE=DEG,...",
                   help="how the markers are turned from upright (top towards box +z on the side faces, +y on "
                        "+z, -y on -z), counter-clockwise seen from outside, in steps of 90: one angle for "
                        "all faces or FACE=DEG pairs (default 0); a value that starts with a minus face takes "
                        "'=': --marker-rotation=-y=90")
    p.add_argument("--dictionary", default="DICT_4X4_50", help="ArUco dictionary of the markers (default "
                                                               "DICT_4X4_50)")
    p.add_argument("--dpi", type=int, default=300, help="print resolution (default 300)")
