"""The end-to-end demo (``cchp demo``): it runs the lab's commands in order on simulated users.

:class:`DemoConfig` (what it runs), :func:`run_stages` (the resumable runner: each stage writes into a
hidden ``.NAME.partial`` folder renamed only when complete), the report in :mod:`cchp.demo.report`.
The demo sits at the top of the layers with ``cchp.cli``: it calls the command line.
"""

from typing import TYPE_CHECKING

from cchp.core.public import lazy_getattr

if TYPE_CHECKING:  # the face: the names other stages may use (lazy_getattr reads them at run time)
    from cchp.demo.config import DemoConfig as DemoConfig
    from cchp.demo.runner import run_stages as run_stages

if not TYPE_CHECKING:  # a type checker sees only the names above
    __getattr__ = lazy_getattr(__name__)
