"""Reading the toolkit's small JSON files (calibration, box model, protocol, board) with one clear error."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from cchp.errors import DataError


def read_json(path: str | Path, what: str) -> Any:
    """Parse the JSON file at ``path``; a missing or unreadable file raises DataError naming ``what``."""
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError as e:
        raise DataError(f"{what} file not found: {path}") from e
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DataError(f"cannot read {what} {path}: {e}") from e
