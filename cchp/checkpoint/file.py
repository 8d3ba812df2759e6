"""Model checkpoints: one file that carries everything needed to run or resume a model.

A checkpoint is a ``torch.save`` dict of plain types and tensors (loaded with
``weights_only=True``, so opening one never runs code), version 4::

    {"format": "cchp.checkpoint", "version": 4,
     "model": "cchp"|"ranp"|"lstm"|"mc",        # the architecture (cchp.model.REGISTRY)
     "row": "cchp_tf0.5" | "cchp" | ... | None,  # the registry name it was trained as (None: not recorded)
     "config": {...},                            # every field of the model's config class
                                                 # (CCHPConfig, LSTMConfig; MC: its fitted map)
     "weights": {name: tensor} | None,           # the state dict (None for MC)
     "normaliser": {"feat_mean", "feat_std", "y_std", "clip"} | None,   # None for MC
     "feature_version": "hand-v2",               # the feature set the model reads (cchp.features)
     "rate_hz": 30.0,
     "meta": {"dataset": {"manifest", "split", "split_name"} (sha256 of the files),
              "train": {"train": {...}, "sampler": {...}, "model": {"name", ...}}, "recipe": "default"},
     "train_state": {"step", "best", "bad", "history", "current", "optimizer", "finished",
                     "sampler_rng", "torch_gen"} | None,
     "content_sha256": "sha256:..."}             # of model, row, config, weights, normaliser, features, rate

The content hash is checked on every load: a file whose weights or settings
changed after it was written (a flipped byte on a disk or in a copy) is
refused with one line, and so is a version 3 or 4 file without the hash (every
such checkpoint is written with one) or a version 2 to 4 file with a
top-level key its layout does not have (the hash's key name changed).
Checkpoints written before the hash existed (version 1, and version 2 before
December 2026) load without the check.

Older versions are read through :mod:`cchp.checkpoint.migrations` (version 1,
the layout before the model registry, is documented there; version 3 had
CCHP's ``ridge_fixed``, now gone: a model trained with it is refused). Writes are
atomic (temporary file, then ``os.replace``): an interrupted save leaves the
previous checkpoint intact.
"""

from __future__ import annotations

from pathlib import Path

from cchp.checkpoint.migrations import migrate
from cchp.core.errors import CchpError, DataError
from cchp.core.files import atomic_open
from cchp.features.clips import Normaliser
from cchp.features.hand import FEATURE_VERSION, check_feature_version
from cchp.model.registry import ARCHITECTURES, ModelSpec, model_spec

FORMAT = "cchp.checkpoint"
VERSION = 4


def save(path: str | Path, model, meta: dict | None = None, train_state: dict | None = None,
         row: str | None = None) -> Path:
    """Write ``model`` (any model of :data:`cchp.model.REGISTRY`) to ``path``; ``row``: the registry
    name it was trained as (default: its architecture)."""
    import torch

    path = Path(path)
    config, weights = ModelSpec.dump(model)
    norm = getattr(model, "norm", None)
    doc = {"format": FORMAT, "version": VERSION, "model": model.name, "row": row or model.name,
           "config": config, "weights": weights, "normaliser": None if norm is None else norm.to_dict(),
           "feature_version": FEATURE_VERSION, "rate_hz": float(model.rate_hz),
           "meta": {**model.meta, **(meta or {})}, "train_state": train_state}
    doc["content_sha256"] = content_hash(doc)
    with atomic_open(path) as f:
        torch.save(doc, f)
    return path


def read(path: str | Path) -> dict:
    """The checkpoint dict in the current layout (older versions migrated); DataError when missing,
    corrupt or of another format or an unknown version. ``path`` may name a released model
    (:func:`cchp.checkpoint.release.resolve`: ``default``, ``ranp-default``, ...)."""
    import torch

    from cchp.checkpoint.release import resolve

    path = resolve(path)
    if path.is_dir():
        raise DataError(f"{path} is a folder; name one checkpoint file in it")
    try:
        doc = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError as e:
        raise DataError(f"no checkpoint at {path} (train one with `cchp train`, or name a released model: "
                        "default, cchp-default, ranp-default, lstm-default, mc-default)") from e
    except Exception as e:  # torch raises many types for a bad file
        raise DataError(f"cannot read checkpoint {path}: {type(e).__name__}: {str(e)[:120]}") from e
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise DataError(f"{path} is not a cchp checkpoint")
    check_content(path, doc)
    try:
        return migrate(doc, VERSION)
    except DataError as e:
        raise DataError(f"{path}: {e}") from e


_HASHED = ("model", "row", "config", "normaliser", "feature_version", "rate_hz")
#: the top-level keys of a version 2 to 4 checkpoint (the module docstring)
_LAYOUT = frozenset({"format", "version", *_HASHED, "weights", "meta", "train_state", "content_sha256"})
#: every checkpoint of this version or later carries ``content_sha256`` (version 2 did from December 2026)
HASHED_SINCE = 3


def check_content(path: Path, doc: dict) -> None:
    """DataError ("is damaged") when ``doc``'s content hash does not match it, when a version that always
    carries one (:data:`HASHED_SINCE` on) lacks it, or when a version 2 to 4 file holds a key its layout
    has not (the hash's key renamed by a changed byte, say)."""
    v = doc.get("version")
    damaged = f"{path} is damaged"
    advice = "(a changed byte on disk or in a copy); copy it again or retrain"
    if v in (2, 3, 4) and set(doc) - _LAYOUT:
        raise DataError(f"{damaged}: it holds keys no version {v} checkpoint has, {sorted(set(doc) - _LAYOUT)[:3]} "
                        f"{advice}")
    if "content_sha256" not in doc:
        if isinstance(v, int) and HASHED_SINCE <= v <= VERSION:
            raise DataError(f"{damaged}: a version {v} checkpoint carries a content hash and this one has none "
                            f"{advice}")
        return
    if doc["content_sha256"] != content_hash(doc):
        raise DataError(f"{damaged}: its weights or settings do not match the content hash written with them "
                        f"{advice}")


def content_hash(doc: dict) -> str:
    """``sha256:`` of what makes a checkpoint's model: the fields in ``_HASHED`` (canonical JSON) and every
    weight tensor (name, dtype, shape, bytes); the training state and metadata are not part of it."""
    import hashlib
    import json

    import torch

    h = hashlib.sha256(json.dumps({k: doc.get(k) for k in _HASHED}, sort_keys=True, default=repr).encode())
    for name, t in sorted((doc.get("weights") or {}).items()):
        t = t.detach().cpu().contiguous()
        h.update(f"|{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return "sha256:" + h.hexdigest()


def model_from_doc(doc: dict):
    """Build the model a (current-layout) checkpoint dict describes: weights loaded, eval mode."""
    name = doc.get("model")
    if name not in ARCHITECTURES:
        raise DataError(f"checkpoint names an unknown model {name!r} (known: {', '.join(ARCHITECTURES)})")
    check_feature_version(doc.get("feature_version"))
    try:
        norm = None if doc["normaliser"] is None else Normaliser.from_dict(doc["normaliser"])
        return model_spec(name).load(doc["config"], doc["weights"], norm, float(doc["rate_hz"]),
                                     dict(doc.get("meta") or {}))
    except (KeyError, TypeError, RuntimeError, CchpError) as e:
        raise DataError(f"checkpoint of model {name!r} is inconsistent: {str(e)[:160]}") from e


def load_model(path: str | Path):
    """Load a trained model (a :class:`cchp.model.contract.TwistModel`; keypoints (n, 21, 3) m in, twists (n, 6)
    m/s rad/s out, world frame) from a checkpoint file of any version."""
    return model_from_doc(read(path))
