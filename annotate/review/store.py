"""The review annotations file: clip edits kept beside the data, never inside it.

The format, its validation and how a reader applies it are in
:mod:`annotate.edits`. Every edit is written at once, atomically
(temporary file + ``os.replace``), with the clip's previous entry pushed on
``undo``, so a reload shows the saved state and undo survives a restart. A
recording's annotations name it by content hash; opening them against
another file is an error.

Several sessions may edit one file at the same time (two reviewers, two
browser tabs, two ``cchp annotate serve``): each edit re-reads the file and
writes it back under an exclusive lock (``flock`` on the file's folder), so
no session overwrites another's edits. An undo reverts this session's last
edit (a session that has made none yet reverts the file's last edit, as
after a restart) and is refused when another session has changed that clip
since.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import threading
import uuid
from collections.abc import Iterator
from pathlib import Path

from annotate.edits import FORMAT, VERSION, apply_edits, blank_entry, read_document, validate_entry
from cchp.core.errors import DataError
from cchp.core.files import atomic_write_json

MAX_UNDO = 1000

__all__ = ["AnnotationStore", "apply_annotations", "default_path"]


def default_path(source: Path) -> Path:
    """``DATASET/annotations.json`` or ``REC.annotations.json`` beside a recording."""
    return source / "annotations.json" if source.is_dir() else source.with_name(source.stem + ".annotations.json")


@contextlib.contextmanager
def _folder_lock(folder: Path) -> Iterator[None]:
    """An exclusive advisory lock on ``folder`` (held for one read-modify-write of an annotations file)."""
    folder.mkdir(parents=True, exist_ok=True)
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing the descriptor releases the lock


class AnnotationStore:
    """Load, edit (with undo) and atomically save one annotations file. Thread- and process-safe."""

    def __init__(self, path: str | Path, source: dict) -> None:
        self.path = Path(path)
        self._lock = threading.Lock()
        self.source = dict(source)
        self.session = uuid.uuid4().hex[:12]
        self.clips: dict[str, dict] = {}
        self.undo_stack: list[dict] = []
        if self.path.exists():
            self._load()

    def _load(self) -> None:
        d = read_document(self.path)
        theirs = d.get("source", {}).get("hash")
        if theirs and self.source.get("hash") and theirs != self.source["hash"]:
            raise DataError(f"{self.path} annotates another recording ({theirs[:19]}...), not "
                            f"{self.source.get('name')}; move it away or pass --annotations NEW.json")
        self.clips = {str(k): {**blank_entry(), **v} for k, v in d.get("clips", {}).items()}
        self.undo_stack = list(d.get("undo", []))

    def refresh(self) -> None:
        """Re-read the file: see the edits other sessions saved since."""
        with self._lock, _folder_lock(self.path.parent):
            if self.path.exists():
                self._load()

    def entry(self, clip_id: str) -> dict:
        """The clip's current annotation (a copy; pending/blank when never edited)."""
        with self._lock:
            return dict(self.clips.get(clip_id, blank_entry()))

    def edit(self, clip_id: str, **fields) -> dict:
        """Change ``status``, ``start_s``/``end_s``, ``label`` or ``note`` of a clip; saves at once."""
        unknown = set(fields) - set(blank_entry())
        if unknown:
            raise DataError(f"unknown annotation fields {sorted(unknown)}")
        with self._lock, _folder_lock(self.path.parent):
            if self.path.exists():
                self._load()
            before = self.clips.get(clip_id)
            new = validate_entry(clip_id, {**(before or blank_entry()), **fields})
            self.clips[clip_id] = new
            self.undo_stack.append({"clip": clip_id, "before": None if before is None else dict(before),
                                    "after": dict(new), "session": self.session})
            del self.undo_stack[:-MAX_UNDO]
            self._save()
            return dict(new)

    def undo(self) -> str | None:
        """Revert this session's last edit (saved at once); its clip id, or None when nothing to undo."""
        with self._lock, _folder_lock(self.path.parent):
            if self.path.exists():
                self._load()
            mine = [i for i, u in enumerate(self.undo_stack) if u.get("session") == self.session]
            if not mine and not self.undo_stack:
                return None
            i = mine[-1] if mine else len(self.undo_stack) - 1
            last = self.undo_stack[i]
            cid = str(last["clip"])
            if "after" in last and self.clips.get(cid, blank_entry()) != {**blank_entry(), **last["after"]}:
                raise DataError(f"clip {cid} was edited by another session since; undo refused (edit it again)")
            del self.undo_stack[i]
            if last["before"] is None:
                self.clips.pop(cid, None)
            else:
                self.clips[cid] = dict(last["before"])
            self._save()
            return cid

    def _save(self) -> None:
        atomic_write_json(self.path, {"format": FORMAT, "version": VERSION, "source": self.source,
                                      "clips": self.clips, "undo": self.undo_stack})


def apply_annotations(clips, store: AnnotationStore, keep_pending: bool = True) -> list:
    """The reviewed version of ``clips`` under ``store``'s edits (:func:`annotate.edits.apply_edits`)."""
    return apply_edits(clips, {cid: store.entry(cid) for cid in store.clips}, keep_pending)
