"""Model checkpoints: one file that carries everything needed to run or resume a model.

A checkpoint is a ``torch.save`` dict of plain types and tensors (loaded with
``weights_only=True``, so opening one never runs code)::

    {"format": "cchp.checkpoint", "version": 1, "model": "cchp"|"ranp"|"lstm"|"mc",
     "config": {...}, "normaliser": {... "feature_version"}, "rate_hz": 30.0,
     "state_dict": {...} | None, "mc": {...} | None,
     "meta": {"dataset": {"path", "manifest", "split", "split_name"}, "train": {...}, ...},
     "train_state": {"step", "optimizer", "best", "rng", ...} | None}

Writes are atomic (temporary file, then ``os.replace``): an interrupted save
leaves the previous checkpoint intact.
"""

from __future__ import annotations

from pathlib import Path

from cchp.core.errors import DataError
from cchp.core.files import atomic_open

FORMAT = "cchp.checkpoint"
VERSION = 1


def save(path: str | Path, model, meta: dict | None = None, train_state: dict | None = None) -> Path:
    """Write ``model`` (any model of :mod:`cchp.baselines` / :mod:`cchp.model`) to ``path``."""
    import torch

    path = Path(path)
    doc = {"format": FORMAT, "version": VERSION, "model": model.name, "rate_hz": float(getattr(model, "rate_hz", 30.0)),
           "meta": {**getattr(model, "meta", {}), **(meta or {})}, "train_state": train_state,
           "state_dict": None, "mc": None, "config": None, "normaliser": None}
    if model.name == "mc":
        from cchp.features import FEATURE_VERSION

        doc["mc"] = model.params.to_dict()
        doc["rate_hz"] = float(model.params.rate_hz)
        doc["feature_version"] = FEATURE_VERSION  # MC reads the wrist and palm velocity features
    else:
        doc["config"] = model.config.to_dict()
        doc["normaliser"] = model.norm.to_dict()
        doc["state_dict"] = {k: v.detach().clone() for k, v in model.net.state_dict().items()}
    with atomic_open(path) as f:
        torch.save(doc, f)
    return path


def read(path: str | Path) -> dict:
    """The checkpoint dict (DataError when missing, corrupt or of another format/version)."""
    import torch

    path = Path(path)
    try:
        doc = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError as e:
        raise DataError(f"no checkpoint at {path} (train one with `cchp train`)") from e
    except Exception as e:  # torch raises many types for a bad file
        raise DataError(f"cannot read checkpoint {path}: {type(e).__name__}: {str(e)[:120]}") from e
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise DataError(f"{path} is not a cchp checkpoint")
    if doc.get("version") != VERSION:
        raise DataError(f"{path}: unsupported checkpoint version {doc.get('version')!r} (reads {VERSION})")
    return doc


def model_from_doc(doc: dict):
    """Build the model a checkpoint dict describes (weights loaded, eval mode)."""
    from cchp.baselines import LSTMConfig, LSTMTwistModel, MotionCloning, MotionCloningParams, _lstm_net
    from cchp.data import Normaliser
    from cchp.features import check_feature_version
    from cchp.model import CCHPConfig, CCHPNet, NetTwistModel

    name = doc.get("model")
    meta = doc.get("meta") or {}
    try:
        if name == "mc":
            check_feature_version(doc.get("feature_version"))
            p = dict(doc["mc"])
            p["q_v"], p["q_w"] = tuple(map(tuple, p["q_v"])), tuple(map(tuple, p["q_w"]))
            return MotionCloning(MotionCloningParams(**p))
        norm = Normaliser.from_dict(doc["normaliser"])
        rate = float(doc.get("rate_hz", 30.0))
        if name in ("cchp", "ranp"):
            net = CCHPNet(CCHPConfig.from_dict(doc["config"]))
            net.load_state_dict(doc["state_dict"])
            return NetTwistModel(name, net, norm, rate, meta)
        if name == "lstm":
            net = _lstm_net(LSTMConfig(**doc["config"]))
            net.load_state_dict(doc["state_dict"])
            return LSTMTwistModel(net, norm, rate, meta)
    except (KeyError, TypeError, RuntimeError) as e:
        raise DataError(f"checkpoint of model {name!r} is inconsistent: {str(e)[:160]}") from e
    raise DataError(f"checkpoint names an unknown model {name!r} (known: cchp, ranp, lstm, mc)")


def load_model(path: str | Path):
    """Load a trained model (a :class:`cchp.contract.TwistModel`) from a checkpoint file."""
    doc = read(path)
    model = model_from_doc(doc)
    if not hasattr(model, "meta"):
        model.meta = {}
    model.meta = {**doc.get("meta", {}), **model.meta}
    return model
