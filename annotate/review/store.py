"""The review annotations file: clip edits kept beside the data, never inside it.

::

    {"format": "cchp.annotations", "version": 1,
     "source": {"kind": "dataset" | "recording", "name": str, "hash": "sha256:..." | null},
     "clips": {"<clip id>": {"status": "pending" | "accepted" | "rejected",
                             "start_s": float | null, "end_s": float | null,
                             "label": str | null, "note": str}},
     "undo": [{"clip": "<clip id>", "before": {...} | null}, ...]}

``start_s`` / ``end_s`` are seconds on the clip's time base (``t``) that
trim it; ``label`` replaces the cue's label; null keeps the original. Every
edit is written at once, atomically (temporary file + ``os.replace``), with
the clip's previous entry pushed on ``undo``, so a reload shows the saved
state and undo survives a restart. A recording's annotations name it by
content hash; opening them against another file is an error.
"""

from __future__ import annotations

import json
import threading
from pathlib import Path

import numpy as np

from cchp.core.files import atomic_write_json
from cchp.core.errors import DataError
from collect.protocol import Motion

FORMAT = "cchp.annotations"
VERSION = 1
STATUSES = ("pending", "accepted", "rejected")
MAX_UNDO = 1000
MAX_NOTE = 2000


def default_path(source: Path) -> Path:
    """``DATASET/annotations.json`` or ``REC.annotations.json`` beside a recording."""
    return source / "annotations.json" if source.is_dir() else source.with_name(source.stem + ".annotations.json")


def blank_entry() -> dict:
    return {"status": "pending", "start_s": None, "end_s": None, "label": None, "note": ""}


class AnnotationStore:
    """Load, edit (with undo) and atomically save one annotations file. Thread-safe."""

    def __init__(self, path: str | Path, source: dict) -> None:
        self.path = Path(path)
        self._lock = threading.Lock()
        self.source = dict(source)
        self.clips: dict[str, dict] = {}
        self.undo_stack: list[dict] = []
        if self.path.exists():
            self._load()

    def _load(self) -> None:
        try:
            d = json.loads(self.path.read_text())
        except (OSError, json.JSONDecodeError, UnicodeDecodeError) as e:
            raise DataError(f"cannot read annotations {self.path}: {e}") from e
        if not isinstance(d, dict) or d.get("format") != FORMAT or d.get("version") != VERSION:
            raise DataError(f"{self.path} is not a '{FORMAT}' version {VERSION} file")
        theirs = d.get("source", {}).get("hash")
        if theirs and self.source.get("hash") and theirs != self.source["hash"]:
            raise DataError(f"{self.path} annotates another recording ({theirs[:19]}...), not "
                            f"{self.source.get('name')}; move it away or pass --annotations NEW.json")
        self.clips = {str(k): {**blank_entry(), **v} for k, v in d.get("clips", {}).items()}
        self.undo_stack = list(d.get("undo", []))

    def entry(self, clip_id: str) -> dict:
        """The clip's current annotation (a copy; pending/blank when never edited)."""
        with self._lock:
            return dict(self.clips.get(clip_id, blank_entry()))

    def edit(self, clip_id: str, **fields) -> dict:
        """Change ``status``, ``start_s``/``end_s``, ``label`` or ``note`` of a clip; saves at once."""
        unknown = set(fields) - set(blank_entry())
        if unknown:
            raise DataError(f"unknown annotation fields {sorted(unknown)}")
        with self._lock:
            before = self.clips.get(clip_id)
            new = {**(before or blank_entry()), **fields}
            _validate(clip_id, new)
            self.clips[clip_id] = new
            self.undo_stack.append({"clip": clip_id, "before": None if before is None else dict(before)})
            del self.undo_stack[:-MAX_UNDO]
            self._save()
            return dict(new)

    def undo(self) -> str | None:
        """Revert the last edit (saved at once); returns its clip id, or None when nothing to undo."""
        with self._lock:
            if not self.undo_stack:
                return None
            last = self.undo_stack.pop()
            if last["before"] is None:
                self.clips.pop(last["clip"], None)
            else:
                self.clips[last["clip"]] = dict(last["before"])
            self._save()
            return str(last["clip"])

    def _save(self) -> None:
        atomic_write_json(self.path, {"format": FORMAT, "version": VERSION, "source": self.source,
                                      "clips": self.clips, "undo": self.undo_stack})


def _validate(clip_id: str, e: dict) -> None:
    if e["status"] not in STATUSES:
        raise DataError(f"clip {clip_id}: status must be one of {STATUSES}, got {e['status']!r}")
    if e["label"] is not None:
        e["label"] = Motion.parse(e["label"]).label
    s, t = e["start_s"], e["end_s"]
    if s is not None and t is not None and not float(s) < float(t):
        raise DataError(f"clip {clip_id}: start ({s} s) must be before end ({t} s)")
    if not isinstance(e["note"], str) or len(e["note"]) > MAX_NOTE:
        raise DataError(f"clip {clip_id}: a note is text of at most {MAX_NOTE} characters")


def apply_annotations(clips, store: AnnotationStore, keep_pending: bool = True) -> list:
    """The reviewed version of ``clips`` (``annotate.dataset.Clip`` objects): rejected clips
    dropped (and pending ones too unless ``keep_pending``), trims cut on the clip's time base
    ``t`` (the kept part starts at ``t = 0`` again, ``source["trim_s"]`` records the cut),
    relabels applied (type follows the new label). The data set itself is not changed."""
    from annotate.dataset import Clip

    out = []
    for c in clips:
        e = store.entry(c.id)
        if e["status"] == "rejected" or (e["status"] == "pending" and not keep_pending):
            continue
        lo = -np.inf if e["start_s"] is None else float(e["start_s"])
        hi = np.inf if e["end_s"] is None else float(e["end_s"])
        keep = (c.t >= lo - 1e-9) & (c.t <= hi + 1e-9)
        if not keep.any():
            raise DataError(f"clip {c.id}: its trim {lo}..{hi} s keeps no frame")
        label = e["label"] or c.label
        t = c.t[keep]
        src = dict(c.source, trim_s=[float(t[0]), float(t[-1])]) if not keep.all() else dict(c.source)
        out.append(Clip(c.id, c.user, label, Motion.parse(label).type, c.x[keep], c.conf[keep], c.y[keep],
                        t - t[0], source=src, extra={**c.extra, "review": e["status"], "note": e["note"]}))
    return out
