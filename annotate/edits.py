"""Review edits: the annotations file's format, its validation, and applying the edits to clips.

::

    {"format": "cchp.annotations", "version": 1,
     "source": {"kind": "dataset" | "recording", "name": str, "hash": "sha256:..." | null},
     "clips": {"<clip id>": {"status": "pending" | "accepted" | "rejected",
                             "start_s": float | null, "end_s": float | null,
                             "label": str | null, "note": str}},
     "undo": [{"clip": "<clip id>", "before": {...} | null, "session": str}, ...]}

``start_s`` / ``end_s`` are seconds on the clip's time base (``t``) that
trim it; ``label`` replaces the cue's label; null keeps the original.
A data set's edits live in ``DATASET/annotations.json``; every reader of the
data set (:class:`annotate.dataset.ClipDataset`) applies them, so rejected
clips never reach a split, the vetting or training. The file is written by
:class:`annotate.review.store.AnnotationStore`; this module only reads.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

from cchp.core.errors import DataError
from collect.protocol import Motion

__all__ = ["FORMAT", "STATUSES", "VERSION", "apply_edits", "blank_entry", "read_edits", "summarise_edits",
           "validate_entry"]

FORMAT = "cchp.annotations"
VERSION = 1
STATUSES = ("pending", "accepted", "rejected")
MAX_NOTE = 2000


def blank_entry() -> dict:
    """The annotation of a clip nobody has edited."""
    return {"status": "pending", "start_s": None, "end_s": None, "label": None, "note": ""}


def validate_entry(clip_id: str, e: dict) -> dict:
    """``e`` checked and normalised (the label in its canonical spelling); DataError naming the clip."""
    e = {**blank_entry(), **e}
    if e["status"] not in STATUSES:
        raise DataError(f"clip {clip_id}: status must be one of {STATUSES}, got {e['status']!r}")
    if e["label"] is not None:
        e["label"] = Motion.parse(e["label"]).label
    s, t = e["start_s"], e["end_s"]
    for name, v in (("start_s", s), ("end_s", t)):
        if v is not None and not (isinstance(v, (int, float)) and np.isfinite(v)):
            raise DataError(f"clip {clip_id}: {name} must be a finite number of seconds or null, got {v!r}")
    if s is not None and t is not None and not float(s) < float(t):
        raise DataError(f"clip {clip_id}: start ({s} s) must be before end ({t} s)")
    if not isinstance(e["note"], str) or len(e["note"]) > MAX_NOTE:
        raise DataError(f"clip {clip_id}: a note is text of at most {MAX_NOTE} characters")
    return e


def read_document(path: Path) -> dict:
    """The annotations file at ``path`` as a dict (format and version checked)."""
    try:
        d = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DataError(f"cannot read annotations {path}: {e}") from e
    if not isinstance(d, dict) or d.get("format") != FORMAT or d.get("version") != VERSION:
        raise DataError(f"{path} is not a '{FORMAT}' version {VERSION} file")
    if not isinstance(d.get("clips", {}), dict) or not isinstance(d.get("undo", []), list):
        raise DataError(f"{path}: 'clips' must be an object and 'undo' a list")
    return d


def read_edits(path: str | Path) -> dict[str, dict]:
    """Every clip's validated annotation in the file at ``path`` ({} when there is no file)."""
    path = Path(path)
    if not path.exists():
        return {}
    return {str(k): validate_entry(str(k), v) for k, v in read_document(path).get("clips", {}).items()}


def apply_edits(clips: Iterable, edits: Mapping[str, dict], keep_pending: bool = True) -> list:
    """The reviewed version of ``clips`` (``annotate.dataset.Clip`` objects); the clips are not changed.

    Rejected clips are dropped (and pending ones too unless ``keep_pending``);
    a trim keeps the frames with ``start_s <= t <= end_s`` and restarts ``t``
    at 0 (``source["trim_s"]`` records the kept span on the old time base); a
    relabel replaces the label and the type follows it. ``extra["review"]``
    is the clip's status.
    """
    out = []
    for c in clips:
        e = edits.get(c.id) or blank_entry()
        if e["status"] == "rejected" or (e["status"] == "pending" and not keep_pending):
            continue
        lo = -np.inf if e["start_s"] is None else float(e["start_s"])
        hi = np.inf if e["end_s"] is None else float(e["end_s"])
        keep = (c.t >= lo - 1e-9) & (c.t <= hi + 1e-9)
        if not keep.any():
            raise DataError(f"clip {c.id}: its trim {lo}..{hi} s keeps no frame (edit it in `cchp annotate serve`)")
        label = e["label"] or c.label
        t = c.t[keep]
        src = dict(c.source, trim_s=[float(t[0]), float(t[-1])]) if not keep.all() else dict(c.source)
        out.append(dataclasses.replace(c, label=label, type=Motion.parse(label).type, x=c.x[keep],
                                       conf=c.conf[keep], y=c.y[keep], t=t - t[0], source=src,
                                       extra={**c.extra, "review": e["status"], "note": e["note"]}))
    return out


def summarise_edits(edits: Mapping[str, dict], known: Iterable[str]) -> dict:
    """What the edits change: clip ids rejected, trimmed, relabelled, accepted; ids not in the data set."""
    known = set(known)
    out: dict = {"rejected": [], "trimmed": [], "relabelled": [], "accepted": [], "unknown": []}
    for cid, e in sorted(edits.items()):
        if cid not in known:
            out["unknown"].append(cid)
            continue
        if e["status"] == "rejected":
            out["rejected"].append(cid)
            continue
        if e["status"] == "accepted":
            out["accepted"].append(cid)
        if e["start_s"] is not None or e["end_s"] is not None:
            out["trimmed"].append(cid)
        if e["label"] is not None:
            out["relabelled"].append(cid)
    return out
