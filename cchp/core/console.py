"""Shared console conventions for every `cchp` command.

- results go to stdout (human text, or JSON with ``--json``);
- logs and progress bars go to stderr;
- progress bars are tqdm bars that hide themselves when stderr is not a TTY.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Callable, Iterable, Iterator
from typing import Any, TypeVar

__all__ = ["emit", "json_event", "log", "progress", "to_json"]

T = TypeVar("T")


def progress(iterable: Iterable[T], desc: str, total: int | None = None, unit: str = "it") -> Iterator[T]:
    """Wrap ``iterable`` in a stderr progress bar (silent when stderr is not a TTY)."""
    from tqdm import tqdm

    yield from tqdm(iterable, desc=desc, total=total, unit=unit, file=sys.stderr,
                    disable=not sys.stderr.isatty(), leave=False, dynamic_ncols=True)


def _json_default(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if hasattr(obj, "__fspath__"):
        return str(obj)
    raise TypeError(f"cannot encode {type(obj).__name__} as JSON")


def _finite(obj: Any) -> Any:
    """Replace NaN/inf floats by None: strict JSON has no NaN."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def to_json(result: Any, indent: int | None = 2) -> str:
    """Strict JSON text of ``result`` (numpy scalars/arrays allowed; NaN -> null)."""
    plain = json.loads(json.dumps(result, default=_json_default))
    return json.dumps(_finite(plain), indent=indent, allow_nan=False)


def emit(result: Any, as_json: bool, text: Callable[[Any], str] | None = None) -> None:
    """Print ``result`` to stdout: JSON when ``as_json``, else ``text(result)``."""
    if as_json or text is None:
        print(to_json(result))
    else:
        print(text(result))


def json_event(event: str, fields: Any = None) -> None:
    """One JSON Lines event on stdout: ``{"event": event, "wall_ns": <time.time_ns()>, **fields}``.

    The live commands (``collect record``, ``context new-user --live``, ``live``) print these with
    ``--json``: one line per status tick, cue, verdict or fault, and last one ``"summary"`` line, so a
    script reads stdout line by line.
    """
    import time

    doc = {"event": str(event), "wall_ns": time.time_ns(), **(dict(fields) if fields else {})}
    print(to_json(doc, indent=None), flush=True)


def log(message: str) -> None:
    """A log line on stderr."""
    print(message, file=sys.stderr, flush=True)
