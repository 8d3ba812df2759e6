"""The clip data set: a folder that plain numpy and json can read (docs/dataset-format.md).

::

    DATASET/
      manifest.json      {"format": "cchp.clips", "version": 1, "rate_hz": 30.0,
                          "users": {...}, "clips": [{"id", "user", "label", "type", "n",
                                                    "file", "source"}, ...]}
      clips/<user>.npz   "<id>.x" (n, 21, 3) float32 m world frame, "<id>.conf" (n, 21) float32,
                         "<id>.y" (n, 6) float32 twist (vx vy vz [m/s], wx wy wz [rad/s]) world frame,
                         "<id>.t" (n,) float64 s
      splits/<name>.json {"name", "seed", "in_sample_users", "out_sample_users",
                          "train", "test_in_sample", "test_out_sample"}
      vetting.json       per-user verdicts (written by quality)

Writes are atomic per file (temporary name, then ``os.replace``) so that a
killed writer never leaves a half-written file that a reader trusts.
"""

from __future__ import annotations

import io
import json
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cchp.core.files import atomic_write_bytes, atomic_write_json
from cchp.core.errors import DataError

FORMAT = "cchp.clips"
VERSION = 1
N_KP = 21


@dataclass(eq=False)
class Clip:
    """One labelled clip.

    x: (n, 21, 3) float32 keypoints, metres, world frame (NaN = missing);
    conf: (n, 21) float32 in [0, 1]; y: (n, 6) float32 box twist, world frame;
    t: (n,) float64 seconds on the clip's time base.
    """

    id: str
    user: str
    label: str
    type: int
    x: np.ndarray
    conf: np.ndarray
    y: np.ndarray
    t: np.ndarray
    source: dict = field(default_factory=dict)
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.x = np.asarray(self.x, dtype=np.float32)
        self.conf = np.asarray(self.conf, dtype=np.float32)
        self.y = np.asarray(self.y, dtype=np.float32)
        self.t = np.asarray(self.t, dtype=np.float64)
        n = self.t.shape[0] if self.t.ndim == 1 else -1
        for name, arr, shape in (("x", self.x, (n, N_KP, 3)), ("conf", self.conf, (n, N_KP)),
                                 ("y", self.y, (n, 6))):
            if arr.shape != shape:
                raise DataError(f"clip {self.id}: {name} has shape {arr.shape}, expected {shape}")
        if n < 1:
            raise DataError(f"clip {self.id}: empty clip")
        if not np.all(np.isfinite(self.y)):
            raise DataError(f"clip {self.id}: y (twist label) must be finite")
        if n > 1 and not np.all(np.diff(self.t) > 0):
            raise DataError(f"clip {self.id}: times must increase strictly")

    @property
    def n(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True)
class Split:
    """A per-user split: lists of clip ids (see ``quality.splits`` for how it is made)."""

    name: str
    seed: int
    in_sample_users: tuple[str, ...]
    out_sample_users: tuple[str, ...]
    train: tuple[str, ...]
    test_in_sample: tuple[str, ...]
    test_out_sample: tuple[str, ...]
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"name": self.name, "seed": self.seed, "in_sample_users": list(self.in_sample_users),
                "out_sample_users": list(self.out_sample_users), "train": list(self.train),
                "test_in_sample": list(self.test_in_sample), "test_out_sample": list(self.test_out_sample),
                **self.extra}

    @classmethod
    def from_dict(cls, d: Mapping) -> "Split":
        keys = ("name", "seed", "in_sample_users", "out_sample_users", "train", "test_in_sample",
                "test_out_sample")
        missing = [k for k in keys if k not in d]
        if missing:
            raise DataError(f"split file lacks {missing}")
        extra = {k: v for k, v in d.items() if k not in keys}
        return cls(str(d["name"]), int(d["seed"]), *(tuple(map(str, d[k])) for k in keys[2:]), extra=extra)


def _write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def write_dataset(root: str | Path, clips: Iterable[Clip], users: Mapping[str, dict] | None = None,
                  rate_hz: float = 30.0, extra: Mapping | None = None) -> Path:
    """Write clips as a data set folder; the manifest is written last (a reader trusts only it).

    Overwrites an existing data set's manifest and user files but keeps its
    ``splits/``, ``vetting.json`` and annotation files.
    """
    root = Path(root)
    clips = list(clips)
    ids = [c.id for c in clips]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise DataError(f"duplicate clip ids: {dup[:5]}")
    by_user: dict[str, list[Clip]] = {}
    for c in clips:
        by_user.setdefault(c.user, []).append(c)
    entries = []
    for user, ucl in by_user.items():
        rel = f"clips/{user}.npz"
        arrays = {}
        for c in ucl:
            arrays |= {f"{c.id}.x": c.x, f"{c.id}.conf": c.conf, f"{c.id}.y": c.y, f"{c.id}.t": c.t}
            entries.append({"id": c.id, "user": c.user, "label": c.label, "type": int(c.type), "n": c.n,
                            "file": rel, "source": c.source, **c.extra})
        _write_npz(root / rel, arrays)
    user_facts = {u: dict((users or {}).get(u, {})) for u in by_user}
    manifest = {"format": FORMAT, "version": VERSION, "rate_hz": float(rate_hz), "users": user_facts,
                "clips": entries, **(extra or {})}
    atomic_write_json(root / "manifest.json", manifest)
    return root


class ClipDataset:
    """A data set folder opened for reading; arrays load lazily, one user file at a time."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        path = self.root / "manifest.json"
        try:
            m = json.loads(path.read_text())
        except FileNotFoundError as e:
            raise DataError(f"{self.root} is not a clip data set (no manifest.json)") from e
        except (OSError, json.JSONDecodeError, UnicodeDecodeError) as e:
            raise DataError(f"cannot read {path}: {e}") from e
        if not isinstance(m, dict) or m.get("format") != FORMAT:
            raise DataError(f"{path} is not a '{FORMAT}' manifest")
        if m.get("version") != VERSION:
            raise DataError(f"{path}: unsupported data set version {m.get('version')!r} (reads {VERSION})")
        self.manifest: dict = m
        self.rate_hz = float(m.get("rate_hz", 30.0))
        self.users: dict[str, dict] = dict(m.get("users", {}))
        self.entries: dict[str, dict] = {}
        for e in m.get("clips", []):
            if not {"id", "user", "label", "type", "file"} <= set(e):
                raise DataError(f"{path}: clip entry lacks id/user/label/type/file: {str(e)[:80]}")
            self.entries[str(e["id"])] = e
        self._cache: dict[str, dict[str, np.ndarray]] = {}

    def __len__(self) -> int:
        return len(self.entries)

    @property
    def ids(self) -> list[str]:
        return list(self.entries)

    def user_ids(self) -> list[str]:
        """Users in manifest order of first appearance."""
        return list(dict.fromkeys(e["user"] for e in self.entries.values()))

    def ids_of(self, user: str) -> list[str]:
        return [i for i, e in self.entries.items() if e["user"] == user]

    def _arrays(self, rel: str) -> dict[str, np.ndarray]:
        if rel not in self._cache:
            path = self.root / rel
            try:
                with np.load(path, allow_pickle=False) as z:
                    self._cache[rel] = {k: z[k] for k in z.files}
            except FileNotFoundError as e:
                raise DataError(f"data set file missing: {path}") from e
            except (OSError, ValueError) as e:
                raise DataError(f"cannot read {path}: {e}") from e
        return self._cache[rel]

    def clip(self, clip_id: str) -> Clip:
        """Load one clip by id (DataError when unknown or its arrays are missing)."""
        e = self.entries.get(clip_id)
        if e is None:
            raise DataError(f"no clip {clip_id!r} in {self.root}")
        arr = self._arrays(e["file"])
        try:
            x, conf, y, t = (arr[f"{clip_id}.{k}"] for k in ("x", "conf", "y", "t"))
        except KeyError as err:
            raise DataError(f"{e['file']} lacks array {err} of clip {clip_id}") from err
        known = {"id", "user", "label", "type", "n", "file", "source"}
        return Clip(clip_id, e["user"], e["label"], int(e["type"]), x, conf, y, t,
                    source=dict(e.get("source", {})), extra={k: v for k, v in e.items() if k not in known})

    def clips(self, ids: Iterable[str] | None = None) -> list[Clip]:
        return [self.clip(i) for i in (self.ids if ids is None else ids)]

    # splits -----------------------------------------------------------------
    def split_path(self, name: str) -> Path:
        return self.root / "splits" / f"{name}.json"

    def load_split(self, name: str) -> Split:
        """Load ``splits/<name>.json`` (or a path to a split file) and check its ids exist."""
        path = Path(name) if name.endswith(".json") else self.split_path(name)
        try:
            split = Split.from_dict(json.loads(path.read_text()))
        except FileNotFoundError as e:
            have = sorted(p.stem for p in (self.root / "splits").glob("*.json"))
            raise DataError(f"no split {name!r} in {self.root} (have {have}; make one with "
                            f"`cchp datasets split {self.root}`)") from e
        except (OSError, json.JSONDecodeError) as e:
            raise DataError(f"cannot read split {path}: {e}") from e
        unknown = [i for i in split.train + split.test_in_sample + split.test_out_sample if i not in self.entries]
        if unknown:
            raise DataError(f"split {name!r} names {len(unknown)} clips not in the data set, e.g. {unknown[:3]}")
        return split

    def save_split(self, split: Split) -> Path:
        path = self.split_path(split.name)
        atomic_write_json(path, split.to_dict())
        return path
