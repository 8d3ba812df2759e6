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
      annotations.json   review edits (annotate.edits), applied by every reader

Writes are atomic per file (temporary name, then ``os.replace``) so that a
killed writer never leaves a half-written file that a reader trusts.

:class:`ClipDataset` is the one loader every stage uses. By default it is the
*reviewed* data set: clips rejected in ``cchp annotate serve`` are gone (from
``ids``, ``clips()`` and every split), trims and relabels are applied. Every
clip is checked as it loads: arrays of the documented shapes, ``n`` as in the
manifest, ``t`` finite and increasing, ``y`` finite, keypoints finite or NaN
and within :data:`MAX_ABS_COORD_M` of the world origin (the same limit the
online policy applies to live frames).
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from annotate.edits import apply_edits, read_edits
from cchp.core.errors import DataError
from cchp.core.files import atomic_write_bytes, atomic_write_json
from collect.protocol import Motion

FORMAT = "cchp.clips"
VERSION = 1
N_KP = 21
#: keypoints farther than this from the world origin [m] are not a hand at a table: a clip holding
#: one is refused at load, and the online policy treats such a frame as malformed input
MAX_ABS_COORD_M = 5.0
#: box twists faster than these are not a box carried by a handler [m/s, rad/s, norms of v and w]:
#: a clip holding one is refused (a pose glitch, or a twist in the wrong units)
MAX_BOX_SPEED_M_S = 5.0
MAX_BOX_ANGULAR_SPEED_RAD_S = 20.0
#: the clip rates a data set may have [Hz] (``cchp annotate derive --rate`` takes the same range)
RATE_RANGE_HZ = (1.0, 1000.0)
#: a step of ``t`` may differ from ``1 / rate_hz`` by this fraction of it (derive rounds times to 1 ns)
STEP_TOLERANCE = 1e-3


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
        self._check_values()

    def _check_values(self) -> None:
        """Refuse values no sensor gives: non-finite ``t``/``y``, infinite or far keypoints, bad ``conf``."""
        if not np.all(np.isfinite(self.t)) or (self.t.size > 1 and not np.all(np.diff(self.t) > 0)):
            raise DataError(f"clip {self.id}: times must be finite and increase strictly")
        if not np.all(np.isfinite(self.y)):
            raise DataError(f"clip {self.id}: y (the twist) has {int(np.sum(~np.isfinite(self.y)))} "
                            "non-finite values")
        self._check_twist_range()
        if np.any(np.isinf(self.x)):
            raise DataError(f"clip {self.id}: x has infinite keypoints (missing ones must be NaN)")
        far = np.nanmax(np.abs(self.x), axis=(1, 2), initial=0.0) > MAX_ABS_COORD_M
        if far.any():
            raise DataError(f"clip {self.id}: keypoints up to {np.nanmax(np.abs(self.x)):.3g} m from the origin "
                            f"in {int(far.sum())} frames (beyond {MAX_ABS_COORD_M:g} m: a triangulation glitch?); "
                            "reject or trim the clip in `cchp annotate serve`, or re-derive it")
        c = self.conf[np.isfinite(self.conf)]
        if c.size and (c.min() < 0 or c.max() > 1):
            raise DataError(f"clip {self.id}: conf must lie in [0, 1]")

    def _check_twist_range(self) -> None:
        """Refuse box speeds beyond :data:`MAX_BOX_SPEED_M_S` / :data:`MAX_BOX_ANGULAR_SPEED_RAD_S`."""
        for what, part, limit, unit in (("linear", self.y[:, :3], MAX_BOX_SPEED_M_S, "m/s"),
                                        ("angular", self.y[:, 3:], MAX_BOX_ANGULAR_SPEED_RAD_S, "rad/s")):
            top = float(np.linalg.norm(part.astype(np.float64), axis=1).max())
            if top > limit:
                raise DataError(f"clip {self.id}: y has a {what} speed of {top:.3g} {unit} (beyond {limit:g} {unit}: "
                                "no handler moves a box that fast; a pose glitch, or a twist in other units?)")

    def check_rate(self, rate_hz: float) -> None:
        """Refuse time steps that are not ``1 / rate_hz`` s (within :data:`STEP_TOLERANCE` of it)."""
        if self.t.size > 1:
            steps = np.diff(self.t) * rate_hz
            worst = float(np.abs(steps - 1.0).max())
            if worst > STEP_TOLERANCE:
                raise DataError(f"clip {self.id}: its time steps ({float(np.median(steps)) / rate_hz:.4g} s) are not "
                                f"1 / rate_hz = {1 / rate_hz:.4g} s of the data set's {rate_hz:g} Hz")

    @property
    def n(self) -> int:
        return int(self.t.shape[0])


def check_entry(e: Mapping, where: str) -> None:
    """A manifest clip entry's ``label`` is a motion in its one spelling and ``type`` its number of components."""
    try:
        motion = Motion.parse(str(e["label"]))
    except DataError as err:
        raise DataError(f"{where}: clip {e['id']}: {err}") from None
    if motion.label != e["label"]:
        raise DataError(f"{where}: clip {e['id']}: label {e['label']!r} is spelt {motion.label!r} "
                        "(one translation, then one rotation)")
    if isinstance(e["type"], bool) or e["type"] != motion.type:
        raise DataError(f"{where}: clip {e['id']}: type {e['type']!r} does not match label {e['label']!r} "
                        f"(type {motion.type}: its number of components)")


def check_rate(rate, where: str) -> float:
    """The data set's ``rate_hz`` as a float; DataError unless it is a number within :data:`RATE_RANGE_HZ`."""
    lo, hi = RATE_RANGE_HZ
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not lo <= rate <= hi:
        raise DataError(f"{where}: rate_hz must be a number of {lo:g}..{hi:g} Hz, got {rate!r}")
    return float(rate)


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
        in_users, out_users, train, test_in, test_out = (tuple(map(str, d[k])) for k in keys[2:])
        return cls(str(d["name"]), int(d["seed"]), in_users, out_users, train, test_in, test_out, extra=extra)


def _write_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)  # type: ignore[arg-type]  # numpy's stub matches **arrays to allow_pickle too
    atomic_write_bytes(path, buf.getvalue())


def write_dataset(root: str | os.PathLike, clips: Iterable[Clip], users: Mapping[str, dict] | None = None,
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
        arrays: dict[str, np.ndarray] = {}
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
    """A data set folder opened for reading; arrays load lazily, one user file at a time.

    ``reviewed`` (default): the data set as its review left it (``annotations.json``
    applied: rejected clips left out everywhere, trims and relabels applied);
    ``reviewed=False``: every clip as derived (what the review app shows).
    ``self.edits`` holds the applied annotations, ``self.rejected`` the ids left out.
    """

    def __init__(self, root: str | Path, reviewed: bool = True) -> None:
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
        self.rate_hz = check_rate(m.get("rate_hz", 30.0), str(path))
        self.users: dict[str, dict] = dict(m.get("users", {}))
        self.entries: dict[str, dict] = {}
        for entry in m.get("clips", []):
            if not {"id", "user", "label", "type", "file"} <= set(entry):
                raise DataError(f"{path}: clip entry lacks id/user/label/type/file: {str(entry)[:80]}")
            if str(entry["id"]) in self.entries:
                raise DataError(f"{path}: clip id {entry['id']!r} appears twice")
            check_entry(entry, str(path))
            self.entries[str(entry["id"])] = entry
        self._cache: dict[str, dict[str, np.ndarray]] = {}
        self._manifest_users = {str(e["user"]) for e in self.entries.values()} | set(self.users)
        self.reviewed = reviewed
        self.edits: dict[str, dict] = read_edits(self.root / "annotations.json") if reviewed else {}
        self.rejected: list[str] = [i for i, ed in self.edits.items() if ed["status"] == "rejected" and i in self.entries]
        for cid in self.rejected:
            del self.entries[cid]
        for cid, ed in self.edits.items():  # a relabel changes the label (and type) the splits see
            if cid in self.entries and ed["label"] is not None:
                self.entries[cid] = {**self.entries[cid], "label": ed["label"], "type": Motion.parse(ed["label"]).type}

    def review_edits(self) -> dict[str, dict]:
        """Every validated edit of ``annotations.json`` ({} without one), also when opened ``reviewed=False``."""
        return self.edits if self.reviewed else read_edits(self.root / "annotations.json")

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
            except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as e:
                raise DataError(f"cannot read {path} (truncated or not an .npz file?): "
                                f"{type(e).__name__}: {str(e)[:80]}") from e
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
        if "n" in e and int(e["n"]) != len(t):
            raise DataError(f"clip {clip_id}: the manifest says n = {e['n']} but its arrays have {len(t)} frames")
        known = {"id", "user", "label", "type", "n", "file", "source"}
        clip = Clip(clip_id, e["user"], e["label"], int(e["type"]), x, conf, y, t,
                    source=dict(e.get("source", {})), extra={k: v for k, v in e.items() if k not in known})
        clip.check_rate(self.rate_hz)
        return apply_edits([clip], self.edits)[0] if clip_id in self.edits else clip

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
        return self._checked_split(name, split)

    def _checked_split(self, name: str, split: Split) -> Split:
        """``split`` without the clips review rejected; DataError on unknown or overlapping users or clips."""
        gone = set(self.rejected)
        lists = {k: [i for i in getattr(split, k) if i not in gone] for k in ("train", "test_in_sample", "test_out_sample")}
        every = [i for ids in lists.values() for i in ids]
        unknown = [i for i in every if i not in self.entries]
        if unknown:
            raise DataError(f"split {name!r} names {len(unknown)} clips not in the data set, e.g. {unknown[:3]}")
        if len(set(every)) != len(every):
            twice = sorted({i for i in every if every.count(i) > 1})
            raise DataError(f"split {name!r} puts {len(twice)} clips in two of train/test, e.g. {twice[:3]}: "
                            "make the split again with `cchp datasets split`")
        users = self._manifest_users
        ins, outs = set(split.in_sample_users), set(split.out_sample_users)
        for what, names in (("in-sample", ins), ("out-sample", outs)):
            if names - users:
                raise DataError(f"split {name!r} names {what} users not in the data set: {sorted(names - users)}")
        if ins & outs:
            raise DataError(f"split {name!r} has users both in-sample and out-sample: {sorted(ins & outs)}")
        for key, allowed in (("train", ins), ("test_in_sample", ins), ("test_out_sample", outs)):
            wrong = [i for i in lists[key] if self.entries[i]["user"] not in allowed]
            if wrong:
                raise DataError(f"split {name!r}: {key} holds clips of users outside its user list, e.g. {wrong[:3]}")
        dropped = len(split.train) + len(split.test_in_sample) + len(split.test_out_sample) - len(every)
        extra = {**split.extra, **self._matching(name, split.extra, lists),
                 **({"dropped_by_review": dropped} if dropped else {})}
        return Split(split.name, split.seed, split.in_sample_users, split.out_sample_users,
                     tuple(lists["train"]), tuple(lists["test_in_sample"]), tuple(lists["test_out_sample"]), extra=extra)

    def _stored_sides(self, name: str, extra: Mapping, test_in: set[str]) -> dict[str, set[str]]:
        """The split's stored ``matching`` / ``mis_motion`` lists (less the clips review rejected), checked:
        lists of ids of ``test_in`` only, no id in both (DataError otherwise)."""
        gone, stored = set(self.rejected), {}
        for key in ("matching", "mis_motion"):
            ids = extra.get(key)
            if ids is None:
                continue
            if not isinstance(ids, list) or not all(isinstance(i, str) for i in ids):
                raise DataError(f"split {name!r}: {key} must be a list of clip ids")
            stray = [i for i in ids if i not in test_in and i not in gone]
            if stray:
                raise DataError(f"split {name!r}: {key} names {len(stray)} clips outside test_in_sample, e.g. "
                                f"{stray[:3]}: make the split again with `cchp datasets split`")
            stored[key] = {i for i in ids if i not in gone}
        both = stored.get("matching", set()) & stored.get("mis_motion", set())
        if both:
            raise DataError(f"split {name!r}: clips both matching and mis-motion, e.g. {sorted(both)[:3]}")
        return stored

    def _matching(self, name: str, extra: Mapping, lists: Mapping[str, list[str]]) -> dict:
        """The split's ``matching`` / ``mis_motion`` made again from the reviewed labels ({} when it has
        neither): a test-in-sample clip is matching when its user has a train clip of its label. Where the
        stored lists disagree (a relabel or rejection since the split), the labels win and
        ``matching_rederived`` counts the clips that changed side."""
        stored = self._stored_sides(name, extra, set(lists["test_in_sample"]))
        if not stored:
            return {}  # a reader derives them from the labels (``cchp.data.matching_ids``)
        seen = {(self.entries[i]["user"], self.entries[i]["label"]) for i in lists["train"]}
        match = [i for i in lists["test_in_sample"] if (self.entries[i]["user"], self.entries[i]["label"]) in seen]
        out: dict = {"matching": match, "mis_motion": [i for i in lists["test_in_sample"] if i not in set(match)]}
        if "matching" in stored and stored["matching"] != set(match):
            out["matching_rederived"] = len(stored["matching"] ^ set(match))
        return out

    def save_split(self, split: Split) -> Path:
        path = self.split_path(split.name)
        atomic_write_json(path, split.to_dict())
        return path
