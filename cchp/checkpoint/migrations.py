"""Checkpoint migrations: each older layout, read as it was written, turned into the current one.

A checkpoint of version ``v`` goes through ``MIGRATIONS[v]``, ``MIGRATIONS[v + 1]``, ...
until it is at :data:`cchp.checkpoint.file.VERSION`; the models then load only the
current layout. Version 1 (every checkpoint written before the model
registry) is::

    {"format": "cchp.checkpoint", "version": 1, "model": "cchp"|"ranp"|"lstm"|"mc",
     "config": {...} | None (mc), "normaliser": {..., "feature_version"} | None (mc),
     "rate_hz": 30.0, "state_dict": {...} | None (mc), "mc": {...} | None,
     "feature_version": "hand-v2" (mc only),
     "meta": {"dataset": {"manifest", "split", "split_name"}, "train": {flat TrainConfig fields,
              "model_overrides": {...}}},
     "train_state": {"step", "best", "bad", "history", "current", "optimizer", "finished",
                     "sampler_rng", "torch_gen"} | None}

Version 2 (:mod:`cchp.checkpoint.file`) differs in: ``weights`` for
``state_dict``; MC's fitted map as its ``config`` (no ``mc`` key); one
``feature_version`` for every model (the normaliser no longer carries it);
``row``, the registry name the model was trained as (None for a v1
checkpoint, which did not record it); a complete ``config`` (every field of
the config class); and ``meta.train`` in the settings layout
``{"train": {...}, "sampler": {...}, "model": {"name", ...}}``. The weights,
normaliser statistics and training state are carried over unchanged, so a
migrated checkpoint gives the very outputs it gave before.
"""

from __future__ import annotations

from collections.abc import Callable

from cchp.core.errors import DataError

#: CCHP config fields a v1 checkpoint may lack (written before the ridge read-out or one of its options):
#: a missing field was the option off, as the v1 reader took it; the sizes are unused then
V1_CCHP_MISSING = {"ridge_dim": None, "ridge_in": 32, "ridge_taps": 9, "ridge_stride": 3, "ridge_lambda": 1.0,
                   "ridge_prior": False, "ridge_residual": False, "ridge_ref_steps": None}
#: the v1 TrainConfig fields that are the sampler's in v2
V1_SAMPLER_FIELDS = ("p_match", "context_clips", "batch_size", "noise_var", "remap_p", "match_self")


def v1_train_settings(flat: dict) -> dict:
    """A v1 ``meta.train`` (flat TrainConfig fields, ``model``, ``model_overrides``) in the v2 settings layout.

    Only the fields the v1 checkpoint holds are carried; none is invented."""
    flat = dict(flat)
    model = {"name": flat.pop("model")} if "model" in flat else {}
    model.update(flat.pop("model_overrides", None) or {})
    sampler = {k: flat.pop(k) for k in V1_SAMPLER_FIELDS if k in flat}
    return {"train": flat, "sampler": sampler, "model": model}


def v1_to_v2(doc: dict) -> dict:
    """A version 1 checkpoint dict (module docstring) -> version 2, weights and statistics unchanged."""
    name = doc.get("model")
    meta = dict(doc.get("meta") or {})
    if isinstance(meta.get("train"), dict):
        meta["train"] = v1_train_settings(meta["train"])
    out = {"format": doc.get("format"), "version": 2, "model": name, "row": None,
           "rate_hz": float(doc.get("rate_hz", 30.0)), "meta": meta, "train_state": doc.get("train_state")}
    try:
        if name == "mc":  # the v1 layout kept MC's map apart from the networks' config
            out.update(config=dict(doc["mc"]), weights=None, normaliser=None,
                       feature_version=doc.get("feature_version"))
        else:
            norm = dict(doc["normaliser"])
            config = dict(doc["config"])
            if name in ("cchp", "ranp"):  # the v1 CCHP config's optional fields (the v1 reader's rule)
                config = {**V1_CCHP_MISSING, **config}
            out.update(config=config, weights=doc["state_dict"], feature_version=norm.pop("feature_version", None),
                       normaliser=norm)
    except (KeyError, TypeError) as e:
        raise DataError(f"version 1 checkpoint of model {name!r} is inconsistent: {type(e).__name__}: {e}") from e
    return out


def v2_to_v3(doc: dict) -> dict:
    """Version 2 -> 3: CCHP / RANP configs gained ``ridge_fixed`` (the ridge features' fixed part); a
    version 2 model had none (None). Nothing else changed."""
    out = {**doc, "version": 3}
    if doc.get("model") in ("cchp", "ranp") and isinstance(doc.get("config"), dict):
        out["config"] = {"ridge_fixed": None, **doc["config"]}
    return out


def v3_to_v4(doc: dict) -> dict:
    """Version 3 -> 4: CCHP / RANP configs lost ``ridge_fixed`` (the ridge features' fixed part, an option
    measured worse and removed, notes/model-rounds.md). A model trained without it (``None``, every
    released and default one) loads unchanged; one trained with it is refused (DataError): retrain it."""
    out = {**doc, "version": 4}
    config = doc.get("config")
    if doc.get("model") in ("cchp", "ranp") and isinstance(config, dict) and "ridge_fixed" in config:
        if config["ridge_fixed"] is not None:
            raise DataError(f"this {doc['model']} was trained with model.ridge_fixed={config['ridge_fixed']}, "
                            "a setting this toolkit no longer has: retrain it")
        out["config"] = {k: v for k, v in config.items() if k != "ridge_fixed"}
    return out


#: version -> the function that turns a checkpoint of that version into the next one
MIGRATIONS: dict[int, Callable[[dict], dict]] = {1: v1_to_v2, 2: v2_to_v3, 3: v3_to_v4}


def migrate(doc: dict, version: int) -> dict:
    """A checkpoint dict of any known version -> the layout of ``version`` (DataError for an unknown one)."""
    v = doc.get("version")
    while v != version:
        if v not in MIGRATIONS:
            raise DataError(f"unsupported checkpoint version {doc.get('version')!r} (reads 1 to {version})")
        doc = MIGRATIONS[v](doc)
        v = doc["version"]
    return doc
