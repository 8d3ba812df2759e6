"""A package's public face, in one style for every package of the toolkit.

Each ``__init__.py`` lists what the package offers, name by name, once, and loads it on first use (so that
``import collect`` or ``import cchp`` stays cheap and ``cchp --help`` fast)::

    if TYPE_CHECKING:
        from collect import topics as topics
        from collect.mcap_reader import Recording as Recording

    if not TYPE_CHECKING:
        __getattr__ = lazy_getattr(__name__)

The ``TYPE_CHECKING`` imports are the list: each name re-exported (``Name as Name``) from the module that
defines it (``from collect import topics`` names the submodule itself), so that a type checker sees the
face's real types; it does not see the lazy ``__getattr__``, so a name outside the face is an error to it
as at run time (``tests/test_types.py`` checks both). At run time :func:`lazy_getattr` reads the same
imports from the face's source on the first name asked for, and ``__all__`` is their names, sorted.
Other stages import only names listed here (``tests/test_layers.py`` checks).
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["face_names", "lazy_getattr"]


def face_names(source: str) -> dict[str, str]:
    """{name: the module it is imported from} of a face's ``if TYPE_CHECKING:`` re-exports, read from the
    face's ``source`` text."""
    import ast

    names = {}
    for node in ast.parse(source).body:
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
            for imp in node.body:
                if isinstance(imp, ast.ImportFrom) and imp.module:
                    names.update({a.asname or a.name: imp.module for a in imp.names})
    return names


def lazy_getattr(package: str) -> Callable[[str], Any]:
    """A module ``__getattr__`` for the face ``package`` that imports each of its names (:func:`face_names`,
    read once, on the first name asked for) on first access, and answers ``__all__``."""
    public: dict[str, str] = {}

    def __getattr__(name: str) -> Any:
        if not public:
            path = sys.modules[package].__file__
            assert path is not None  # a face is a package's __init__.py
            public.update(face_names(Path(path).read_text(encoding="utf-8")))
        if name == "__all__":
            return sorted(public)
        if name not in public:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        module = public[name]
        if module != package:  # ``from module import name``: an attribute, else a submodule of that name
            value = getattr(importlib.import_module(module), name, _MISSING)
            if value is not _MISSING:
                return value
        return importlib.import_module(f"{module}.{name}")

    return __getattr__


_MISSING = object()


def software_version() -> str:
    """The installed toolkit's version (``cobot-handling`` in pyproject.toml), ``0+unknown`` when it is run
    from a tree that was never installed; recordings, ``cchp --version`` and the release record it."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("cobot-handling")
    except PackageNotFoundError:
        return "0+unknown"
