"""A package's public face, in one style for every package of the toolkit.

Each ``__init__.py`` lists what the package offers, name by name, and loads
it on first use (so that ``import collect`` or ``import cchp`` stays cheap and
``cchp --help`` fast)::

    if TYPE_CHECKING:
        from collect import topics as topics
        from collect.mcap_reader import Recording as Recording

    _PUBLIC = {"Recording": "collect.mcap_reader", "topics": "collect.topics"}
    __all__ = sorted(_PUBLIC)
    if not TYPE_CHECKING:
        __getattr__ = lazy_getattr(__name__, _PUBLIC)

A value names the module that defines the name; an entry whose value is the
package plus the name itself (``"topics": "collect.topics"``) is that module.
Other stages import only names listed here (``tests/test_layers.py`` checks).
The ``TYPE_CHECKING`` imports are the same names, re-exported (``Name as Name``)
so that a type checker sees the face's real types; it does not see the lazy
``__getattr__``, so a name outside the face is an error to it as at run time
(``tests/test_types.py`` checks both).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["lazy_getattr"]


def lazy_getattr(package: str, public: Mapping[str, str]) -> Callable[[str], Any]:
    """A module ``__getattr__`` for ``package`` that imports each name of ``public`` on first access."""

    def __getattr__(name: str) -> Any:
        if name not in public:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        module = importlib.import_module(public[name])
        return module if public[name] == f"{package}.{name}" else getattr(module, name)

    return __getattr__


def software_version() -> str:
    """The installed toolkit's version (``cobot-handling`` in pyproject.toml), ``0+unknown`` when it is run
    from a tree that was never installed; recordings, ``cchp --version`` and the release record it."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("cobot-handling")
    except PackageNotFoundError:
        return "0+unknown"
