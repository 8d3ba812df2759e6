"""Config fields declared once: each carries its default, a help line and (if it has one) its command-line flag.

Every config dataclass of the model side (:class:`cchp.model.CCHPConfig`,
:class:`cchp.model.LSTMConfig`, :class:`cchp.training.TrainConfig`,
:class:`cchp.training.SamplerConfig`, :class:`cchp.evaluation.EvalConfig`)
declares its fields with :func:`setting`. The command line generates its flags
and their defaults from these declarations (``cchp train``, ``cchp eval``),
and recipes, ``--config`` files and ``--set key=value`` go through
:func:`coerce`, so a value means the same whichever way it is given.

No torch and no numpy here: ``cchp --help`` reads these declarations.
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from dataclasses import dataclass
from typing import Any

from cchp.core.errors import DataError

_NO_DEFAULT = dataclasses.MISSING


def setting(default: Any = _NO_DEFAULT, help: str = "", *, flag: str | None = None,
            factory: typing.Callable[[], Any] | None = None) -> Any:
    """A dataclass field with its help line (and its flag, e.g. ``"--steps"``); ``factory`` for mutable defaults."""
    if not help:
        raise ValueError("every setting needs a help line")
    meta = {"help": help, "flag": flag}
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


@dataclass(frozen=True)
class Setting:
    """One declared field: ``name``, resolved ``type``, ``default``, ``help`` line and ``flag`` (or None)."""

    name: str
    type: Any
    default: Any
    help: str
    flag: str | None


def settings_of(cls: type) -> dict[str, Setting]:
    """The declared fields of the dataclass ``cls``, in declaration order (types resolved)."""
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        if f.default is not _NO_DEFAULT:
            default = f.default
        elif f.default_factory is not _NO_DEFAULT:
            default = f.default_factory()
        else:
            default = None
        out[f.name] = Setting(f.name, hints[f.name], default, f.metadata.get("help", ""), f.metadata.get("flag"))
    return out


def type_name(tp: Any) -> str:
    """A short name of a field type for messages and listings (``int``, ``float or null``, ``list of int``)."""
    args = typing.get_args(tp)
    if _is_optional(tp):
        return f"{type_name(next(a for a in args if a is not type(None)))} or null"
    if typing.get_origin(tp) is tuple:
        return f"list of {type_name(args[0])}"
    return getattr(tp, "__name__", str(tp))


def _is_optional(tp: Any) -> bool:
    return typing.get_origin(tp) in (typing.Union, types.UnionType) and type(None) in typing.get_args(tp)


def parse_text(text: str) -> Any:
    """A value written on the command line: a JSON literal (``null``, ``true``, ``0.5``, ``[128, 64]``), else the text."""
    try:
        return json.loads(text)
    except ValueError:
        return text


_TRUE, _FALSE = ("true", "1", "yes", "on"), ("false", "0", "no", "off")


def coerce(tp: Any, value: Any, key: str) -> Any:
    """``value`` (from JSON or :func:`parse_text`) as the field type ``tp``; DataError naming ``key`` otherwise.

    ``null`` / ``none`` for optional fields; ``0`` / ``1`` / ``true`` / ``false`` for booleans;
    a list (or comma-separated text) for tuples; an integer where a float is asked.
    """
    if _is_optional(tp):
        if value is None or (isinstance(value, str) and value.lower() in ("null", "none")):
            return None
        return coerce(next(a for a in typing.get_args(tp) if a is not type(None)), value, key)
    if typing.get_origin(tp) is tuple:
        items = value.split(",") if isinstance(value, str) else value
        if not isinstance(items, (list, tuple)):
            raise DataError(f"{key} takes a list ({type_name(tp)}), got {value!r}")
        inner = typing.get_args(tp)[0]
        return tuple(coerce(inner, parse_text(v.strip()) if isinstance(v, str) else v, key) for v in items)
    if tp is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, int) and value in (0, 1):
            return bool(value)
        if isinstance(value, str) and value.lower() in _TRUE + _FALSE:
            return value.lower() in _TRUE
    elif tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
    elif tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
    elif tp is str:
        if isinstance(value, str):
            return value
    elif tp is dict:
        if isinstance(value, dict):
            return dict(value)
    else:
        raise DataError(f"{key} cannot be set from text (type {type_name(tp)})")
    raise DataError(f"{key} takes {type_name(tp)}, got {value!r}")


def plain(value: Any) -> Any:
    """A config value as JSON-ready plain data (tuples become lists, nested dataclasses dicts)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, (tuple, list)):
        return [plain(v) for v in value]
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    return value


def from_plain(cls: type, d: dict, what: str, *, missing_ok: bool = False) -> Any:
    """The inverse of :func:`plain` for a flat config dataclass: every field named, each coerced to its type.

    Unknown fields are an error; so are missing ones unless ``missing_ok`` (then the default).
    """
    decl = settings_of(cls)
    unknown = sorted(set(d) - set(decl))
    missing = sorted(set(decl) - set(d))
    if unknown:
        raise DataError(f"{what}: unknown field(s) {', '.join(unknown)} (known: {', '.join(decl)})")
    if missing and not missing_ok:
        raise DataError(f"{what}: missing field(s) {', '.join(missing)}")
    return cls(**{k: coerce(decl[k].type, v, f"{what}.{k}") for k, v in d.items()})
