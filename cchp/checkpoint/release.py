"""Released models: weights-only checkpoints shipped inside the package, loadable by name.

The release folder (``cchp/checkpoint/released/``) holds one checkpoint per
Table I row (``mc.pt``, ``lstm.pt``, ``ranp.pt``, ``cchp.pt``: the model and
normaliser, no optimiser or training state) and ``release.json``, which
records for each file its sha256, its content hash, the recipe, the data
set it was trained on (the generator's command, version and seed, the
manifest and split hashes), the training time and load, its validation
history, and the Table I row it gives on the small fixed subset in
``tests/data/release-subset`` (a test reproduces it).

Names (:func:`resolve`): ``default`` and ``cchp-default`` are the released
CCHP, ``ranp-default``, ``lstm-default`` and ``mc-default`` the baselines,
``released`` the folder (``cchp eval --checkpoint released`` picks up every
row). A path that exists always wins over a name, so a lab's own file named
``default`` is never shadowed.
"""

from __future__ import annotations

import json
from pathlib import Path

from cchp.core.errors import DataError
from cchp.core.files import file_sha256

RELEASE_DIR = Path(__file__).resolve().parent / "released"
INDEX = "release.json"
ROWS = ("mc", "lstm", "ranp", "cchp")
ALIASES = {"default": "cchp", **{f"{row}-default": row for row in ROWS}}
FOLDER_NAME = "released"


def release_names() -> tuple[str, ...]:
    """Every name :func:`resolve` knows, the folder's first."""
    return (FOLDER_NAME, *ALIASES)


def release_index(folder: Path | None = None) -> dict:
    """The release record (``release.json``) of ``folder`` (default :data:`RELEASE_DIR`); DataError when the
    release is missing."""
    path = (folder or RELEASE_DIR) / INDEX
    try:
        return json.loads(path.read_text())
    except FileNotFoundError as e:
        raise DataError(f"this installation has no released models ({path} is missing)") from e
    except ValueError as e:
        raise DataError(f"{path} is not valid JSON: {e}") from e


def released_file(row: str, folder: Path | None = None, check: bool = True) -> Path:
    """The released checkpoint of ``row`` (mc, lstm, ranp, cchp), its file hash checked against the record."""
    folder = folder or RELEASE_DIR
    doc = release_index(folder)
    entry = doc.get("models", {}).get(row)
    if entry is None:
        raise DataError(f"the release has no {row!r} model (it has: {', '.join(doc.get('models', {}))})")
    path = folder / entry["file"]
    if not path.is_file():
        raise DataError(f"released model {row!r} is missing: {path}")
    if check and file_sha256(path) != entry["file_sha256"]:
        raise DataError(f"released model {path} does not match the hash in {folder / INDEX} (a damaged copy?); "
                        "reinstall the package")
    return path


def resolve(spec: str | Path) -> Path:
    """A checkpoint argument -> a path: an existing path as given, else a release name
    (:func:`release_names`), else the path as given (loading it then says it is missing)."""
    path = Path(spec)
    if path.exists():
        return path
    name = str(spec)
    if name == FOLDER_NAME:
        release_index()
        return RELEASE_DIR
    if name in ALIASES:
        return released_file(ALIASES[name])
    return path
