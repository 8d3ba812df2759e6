"""The end-to-end demo (``cchp demo``): it runs the lab's commands in order on simulated users.

:class:`DemoConfig` (what it runs), :func:`run_stages` (the resumable runner: each stage writes into a
hidden ``.NAME.partial`` folder renamed only when complete), the report in :mod:`cchp.demo.report`.
The demo sits at the top of the layers with ``cchp.cli``: it calls the command line.
"""

from typing import TYPE_CHECKING

from cchp.core.public import lazy_getattr

if TYPE_CHECKING:  # the face as a type checker sees it (the same names as _PUBLIC)
    from cchp.demo.config import DemoConfig as DemoConfig
    from cchp.demo.runner import run_stages as run_stages

_PUBLIC = {"DemoConfig": "cchp.demo.config", "run_stages": "cchp.demo.runner"}
__all__ = sorted(_PUBLIC)
if not TYPE_CHECKING:  # a type checker sees only the names above
    __getattr__ = lazy_getattr(__name__, _PUBLIC)
