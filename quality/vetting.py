"""Vetting a whole clip data set and its ``vetting.json`` file.

``vetting.json`` (written atomically, next to ``manifest.json``; no clip is
ever deleted)::

    {"format": "cchp.vetting", "version": 1, "created_utc": "...",
     "manifest_sha256": "<hex of manifest.json when vetted>",
     "review_sha256": "<hex of the review edits that change clips, when vetted>", "config": {...},
     "users": {"U01": {"status": "accepted" | "rejected" | "error", "p_value", "statistic",
                        "n_same_pairs", "n_diff_pairs", "same_mean", "diff_mean", "messages": [...],
                        "excluded_clips": {id: reason}, "redo_clips": [...], "motions": {...},
                        "clips": {...}}, ...},
     "accepted_users": [...], "rejected_users": [...], "error_users": [...],
     "rejected_clips": [...]}   # clips that could not be compared (empty, mostly NaN, unreadable)
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from annotate.dataset import ClipDataset
from cchp.core.files import atomic_write_json
from cchp.core.errors import DataError
from quality.vet import ClipInput, UserVerdict, VetConfig, vet_user

FORMAT = "cchp.vetting"
VERSION = 1
FILENAME = "vetting.json"
#: ``review_sha256`` of a data set without review edits (and of a vetting.json older than the field)
EMPTY_REVIEW_SHA256 = hashlib.sha256(b"[]").hexdigest()


@dataclass
class VettingReport:
    """Verdicts of every vetted user, in data set order."""

    dataset: str
    config: VetConfig
    verdicts: dict[str, UserVerdict]
    manifest_sha256: str
    elapsed_s: float = 0.0
    review_sha256: str | None = None

    def users_with(self, status: str) -> list[str]:
        return [u for u, v in self.verdicts.items() if v.status == status]

    def to_dict(self) -> dict:
        return {"format": FORMAT, "version": VERSION,
                "created_utc": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
                "dataset": self.dataset, "manifest_sha256": self.manifest_sha256,
                "review_sha256": self.review_sha256,
                "config": self.config.to_dict(), "elapsed_s": self.elapsed_s,
                "users": {u: v.to_dict() for u, v in self.verdicts.items()},
                "accepted_users": self.users_with("accepted"), "rejected_users": self.users_with("rejected"),
                "error_users": self.users_with("error"),
                "rejected_clips": [c for v in self.verdicts.values() for c in v.excluded]}


def manifest_hash(ds: ClipDataset) -> str:
    """sha256 hex of the data set's manifest.json (vetting.json records the manifest it judged)."""
    return hashlib.sha256((ds.root / "manifest.json").read_bytes()).hexdigest()


def review_hash(ds: ClipDataset) -> str:
    """sha256 hex of the review edits that change what a reader sees (rejections, trims, relabels; not notes
    or acceptances), read from ``annotations.json``: vetting.json records the review it judged. A data set
    without edits has the hash of an empty list, as has a vetting.json written before this field."""
    edits = ds.review_edits()
    effective = sorted([cid, e["status"] == "rejected", e["start_s"], e["end_s"], e["label"]] for cid, e in edits.items()
                       if e["status"] == "rejected" or e["label"] is not None
                       or e["start_s"] is not None or e["end_s"] is not None)
    return hashlib.sha256(json.dumps(effective, separators=(",", ":")).encode()).hexdigest()


def user_inputs(ds: ClipDataset, user: str) -> tuple[list[ClipInput], dict[str, str]]:
    """The user's clips as vetting inputs, plus ``{clip id: reason}`` for clips that cannot be loaded."""
    inputs, broken = [], {}
    for cid in ds.ids_of(user):
        try:
            c = ds.clip(cid)
        except DataError as e:
            broken[cid] = str(e)
            continue
        inputs.append(ClipInput(c.id, c.label, c.x))
    return inputs, broken


def vet_dataset(ds: ClipDataset, cfg: VetConfig = VetConfig(), users: Iterable[str] | None = None,
                wrap: Callable[[Iterable[str]], Iterable[str]] | None = None) -> VettingReport:
    """Vet every user of ``ds`` (or ``users``); ``wrap`` may add a progress bar around the user loop."""
    import time

    t0 = time.perf_counter()
    known = ds.user_ids()
    chosen = list(known if users is None else users)
    unknown = [u for u in chosen if u not in known]
    if unknown:
        raise DataError(f"no user(s) {unknown} in {ds.root} (users: {known})")
    if not chosen:
        raise DataError(f"{ds.root} has no clips to vet")
    verdicts: dict[str, UserVerdict] = {}
    for user in (wrap(chosen) if wrap else chosen):
        inputs, broken = user_inputs(ds, user)
        v = vet_user(user, inputs, ds.rate_hz, cfg)
        for cid, reason in broken.items():
            v.excluded[cid] = reason
            v.messages.insert(0, f"clip {cid} excluded: {reason}")
        verdicts[user] = v
    return VettingReport(str(ds.root), cfg, verdicts, manifest_hash(ds), time.perf_counter() - t0, review_hash(ds))


def write_vetting(ds: ClipDataset, report: VettingReport) -> Path:
    """Write ``DATASET/vetting.json`` atomically; returns its path."""
    from cchp.core.console import to_json

    path = ds.root / FILENAME
    atomic_write_json(path, json.loads(to_json(report.to_dict())))
    return path


def read_vetting(root: str | Path) -> dict | None:
    """The data set's vetting file as a dict, or None when it has not been vetted."""
    path = Path(root) / FILENAME
    if not path.exists():
        return None
    try:
        d = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise DataError(f"cannot read {path}: {e} (run `cchp quality vet {root}` again)") from e
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise DataError(f"{path} is not a '{FORMAT}' file (run `cchp quality vet {root}` again)")
    return d
