"""Recipes: named training settings shipped with the package, and how a run's config is put together.

A recipe is a JSON file in the settings layout of :mod:`cchp.training.config`,
with a one-line ``description``, optionally the ``models`` it applies to and a
recipe it ``extends``::

    {"description": "...", "models": ["cchp"], "extends": "default",
     "train": {...}, "sampler": {...}, "model": {...}}

The packaged recipes (``cchp/training/recipes/*.json``): ``default`` (every
setting at its declared default), ``paper`` (the paper's configuration) and
Table I's ablations of CCHP ``pm0.1``, ``pm1.0``, ``tf0.1``, ``tf0.5``,
``tf0.9`` (the registry rows ``cchp_<recipe>``). ``cchp train`` builds its
config in layers, each over the one before: the recipe (``--recipe``, or the
one a Table I row names), a ``--config`` file (the same layout, e.g. a
checkpoint's ``meta.train``), the named flags (``--steps``, ``--p-match``,
...), then each ``--set key=value`` in order (:func:`resolve_config`).

A key is ``section.field`` (``sampler.remap_p``, ``model.ridge_dim``) or a
field name alone where only one section has it (``remap_p``).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from cchp.core.errors import DataError
from cchp.model.registry import REGISTRY, model_spec, row_for
from cchp.model.settings import Setting, parse_text, plain, settings_of, type_name
from cchp.training.config import SamplerConfig, TrainConfig, train_fields

SECTIONS = ("train", "sampler", "model")


@dataclass(frozen=True)
class Recipe:
    """A loaded recipe: its ``name`` (or file path), ``description``, the ``models`` it applies to (empty:
    all) and its ``settings`` (sections train / sampler / model, the recipes it extends merged in)."""

    name: str
    description: str
    models: tuple[str, ...]
    settings: dict


def recipe_names() -> list[str]:
    """The packaged recipes' names, sorted."""
    return sorted(p.name[:-5] for p in _recipe_dir().iterdir() if p.name.endswith(".json"))


def _recipe_dir():
    return resources.files("cchp.training") / "recipes"


def load_recipe(name: str, _seen: tuple[str, ...] = ()) -> Recipe:
    """A packaged recipe by name, or a recipe file by path (DataError naming the known recipes otherwise)."""
    packaged = _recipe_dir() / f"{name}.json"
    if packaged.is_file():
        text, where = packaged.read_text(), name
    elif name.endswith(".json") or "/" in name:
        try:
            text, where = Path(name).read_text(), name
        except OSError as e:
            raise DataError(f"cannot read recipe {name}: {e.strerror or e}") from e
    else:
        raise DataError(f"no recipe {name!r} (packaged: {', '.join(recipe_names())}; or a .json file)")
    if where in _seen:
        raise DataError(f"recipe {where} extends itself ({' -> '.join(_seen + (where,))})")
    doc = _json(text, f"recipe {where}")
    extra = sorted(set(doc) - {"description", "models", "extends", *SECTIONS})
    if extra:
        raise DataError(f"recipe {where}: unknown key(s) {', '.join(extra)}")
    settings = sections(doc, f"recipe {where}")
    if doc.get("extends"):
        settings = merge(load_recipe(str(doc["extends"]), _seen + (where,)).settings, settings)
    models = tuple(doc.get("models") or ())
    for m in models:
        model_spec(m)
    return Recipe(where, str(doc.get("description", "")), models, settings)


def _json(text: str, what: str) -> dict:
    try:
        doc = json.loads(text)
    except ValueError as e:
        raise DataError(f"{what} is not JSON: {e}") from e
    if not isinstance(doc, dict):
        raise DataError(f"{what} must be a JSON object")
    return doc


def sections(doc: dict, what: str) -> dict:
    """The train / sampler / model sections of a settings document (each a dict, maybe empty)."""
    out = {}
    for s in SECTIONS:
        part = doc.get(s) or {}
        if not isinstance(part, dict):
            raise DataError(f"{what}: section {s} must be an object")
        out[s] = dict(part)
    return out


def merge(base: dict, over: dict) -> dict:
    """Settings ``over`` laid over ``base``, section by section."""
    return {s: {**base.get(s, {}), **over.get(s, {})} for s in SECTIONS}


def declared(arch: str) -> dict[str, dict[str, Setting]]:
    """Every setting a run of ``arch`` can take, by section (train, sampler, and the model's config)."""
    spec = model_spec(arch)
    return {"train": train_fields(), "sampler": settings_of(SamplerConfig),
            "model": settings_of(spec.settings) if spec.settings else {}}


def resolve_key(key: str, arch: str) -> tuple[str, str]:
    """``section.field`` or a bare field name -> (section, field) for a run of ``arch`` (DataError if none or
    ambiguous)."""
    decl = declared(arch)
    if "." in key:
        section, name = key.split(".", 1)
        if section not in SECTIONS:
            raise DataError(f"setting {key}: no section {section!r} (sections: {', '.join(SECTIONS)})")
        if name == "name" and section == "model":
            raise DataError("model.name is not a setting: it is the model the run trains")
        if name not in decl[section]:
            raise DataError(f"setting {key}: {section} has no setting {name!r}")
        return section, name
    found = [s for s in SECTIONS if key in decl[s]]
    if len(found) != 1:
        if found:
            raise DataError(f"setting {key}: ambiguous (it is in {' and '.join(found)}: write section.{key})")
        raise DataError(f"setting {key}: no such setting")
    return found[0], key


def parse_assignments(items: list[str], arch: str) -> dict:
    """``key=value`` items -> settings (values as :func:`cchp.model.settings.parse_text` reads them)."""
    out: dict[str, dict] = {s: {} for s in SECTIONS}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise DataError(f"a setting is KEY=VALUE, got {item!r}")
        section, name = resolve_key(key.strip(), arch)
        out[section][name] = parse_text(value.strip())
    return out


def read_config_file(path: str) -> dict:
    """A ``--config`` file: settings in the layout of :mod:`cchp.training.config` (a ``description`` allowed)."""
    try:
        text = Path(path).read_text()
    except OSError as e:
        raise DataError(f"cannot read settings file {path}: {e.strerror or e}") from e
    doc = _json(text, f"settings file {path}")
    extra = sorted(set(doc) - {"description", *SECTIONS})
    if extra:
        raise DataError(f"settings file {path}: unknown key(s) {', '.join(extra)} (sections: {', '.join(SECTIONS)})")
    return sections(doc, f"settings file {path}")


def resolve_config(model: str | None = None, recipe: str | None = None, config_file: str | None = None,
                   flags: dict | None = None, assignments: Sequence[str] = ()) -> tuple[TrainConfig, str, str]:
    """The run's config from its layers (module docstring) -> (config, registry row, recipe name).

    ``model``: a registry name (a Table I row brings its recipe; None: the ``--config`` file's model, else
    cchp); ``flags``: settings given by named flags.
    """
    file_settings = read_config_file(config_file) if config_file else {s: {} for s in SECTIONS}
    named = file_settings["model"].pop("name", None)
    name = model or named or settings_of(TrainConfig)["model"].default
    spec = model_spec(name)
    if named is not None and model_spec(named).arch != spec.arch:
        raise DataError(f"settings file {config_file} is a {named} config, not one of {name}")
    if recipe and spec.recipe != "default" and recipe != spec.recipe:
        raise DataError(f"model {name} trains recipe {spec.recipe}, not {recipe}: train model {spec.arch} with recipe "
                        f"{recipe}")
    r = load_recipe(recipe or spec.recipe)
    if r.models and spec.arch not in r.models:
        raise DataError(f"recipe {r.name} applies to model {' | '.join(r.models)}, not {spec.arch}")
    settings = merge(merge(merge(r.settings, file_settings), flags or {}), parse_assignments(list(assignments),
                                                                                            spec.arch))
    settings["model"]["name"] = spec.arch
    return TrainConfig.from_dict(settings), row_for(spec.arch, r.name), r.name


def infer_row(arch: str, train_settings: dict) -> str:
    """The Table I row a run of ``arch`` with these settings (a checkpoint's ``meta.train``) was: the row whose
    recipe's every setting it has, else ``arch``. For checkpoints that did not record their row (version 1)."""
    for name, spec in REGISTRY.items():
        if spec.arch != arch or spec.recipe == "default":
            continue
        own = load_recipe(spec.recipe).settings
        if any(own[s] for s in SECTIONS) and all(train_settings.get(s, {}).get(k, _MISSING) == v
                                                 for s in SECTIONS for k, v in own[s].items()):
            return name
    return arch


_MISSING = object()


def settings_listing() -> str:
    """Every setting with its default, flag and help line, one a line (``cchp train --list-settings``)."""
    lines = []
    decl = {"train": train_fields(), "sampler": settings_of(SamplerConfig)}
    for section, fields in decl.items():
        for name, s in fields.items():
            lines.append(_line(f"{section}.{name}", s))
    by_class: dict[type, list[str]] = {}
    for name, spec in REGISTRY.items():
        if spec.settings is not None and spec.arch == name:
            by_class.setdefault(spec.settings, []).append(name)
    for cls, archs in by_class.items():
        for name, s in settings_of(cls).items():
            lines.append(_line(f"model.{name}", s, f"{', '.join(archs)}"))
    recipes = [f"  {n}: {load_recipe(n).description}" for n in recipe_names()]
    return "\n".join(["settings (--set KEY=VALUE; KEY as section.name, or the name alone where unique):", *lines,
                      "recipes (--recipe NAME):", *recipes])


def _line(key: str, s: Setting, models: str = "") -> str:
    flag = f", {s.flag}" if s.flag else ""
    where = f" [{models}]" if models else ""
    return f"  {key} = {json.dumps(plain(s.default))} ({type_name(s.type)}{flag}){where}: {s.help}"
