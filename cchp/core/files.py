"""Files: reading the toolkit's small JSON files, a file's hash, and atomic writes.

Every file the toolkit writes in place of an older one (manifests, vetting,
annotations, checkpoints, reports, recovered recordings) goes through
:func:`atomic_open`: the bytes go to a temporary file in the same folder,
are flushed to disk, and only then replace the target (``os.replace``), so
an interrupted write leaves the previous file intact. The new file gets the
permissions a plain ``open(path, "w")`` would give (``0o666`` less the
umask), not the private ``0o600`` of a temporary file.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from cchp.core.errors import DataError

__all__ = ["atomic_open", "atomic_write_bytes", "atomic_write_json", "file_sha256", "read_json"]


def read_json(path: str | Path, what: str) -> Any:
    """Parse the JSON file at ``path``; a missing or unreadable file raises DataError naming ``what``."""
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError as e:
        raise DataError(f"{what} file not found: {path}") from e
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DataError(f"cannot read {what} {path}: {e}") from e


def file_sha256(path: str | Path) -> str:
    """``"sha256:<hex>"`` of the bytes of the file at ``path`` (read in blocks)."""
    with open(path, "rb") as f:
        return "sha256:" + hashlib.file_digest(f, "sha256").hexdigest()


def _plain_mode() -> int:
    """The mode a plain ``open(..., "w")`` gives a new file: 0o666 less the process umask."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


@contextlib.contextmanager
def atomic_open(path: str | Path) -> Iterator[IO[bytes]]:
    """A binary file to write ``path`` through; it replaces ``path`` only when the block ends without error.

    The parent folder is created. On an exception (or Ctrl-C) the temporary
    file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, _plain_mode())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (:func:`atomic_open`)."""
    with atomic_open(path) as f:
        f.write(data)


def atomic_write_json(path: str | Path, obj: object) -> None:
    """Write ``obj`` as strict JSON (indent 1, no NaN, trailing newline) to ``path`` atomically."""
    atomic_write_bytes(path, (json.dumps(obj, indent=1, allow_nan=False) + "\n").encode())
