"""The end-to-end demo (``cchp demo``): it runs the lab's commands in order on simulated users.

:class:`DemoConfig` (what it runs), :func:`run_stages` (the resumable runner: each stage writes into a
hidden ``.NAME.partial`` folder renamed only when complete), the report in :mod:`cchp.demo.report`.
The demo sits at the top of the layers with ``cchp.cli``: it calls the command line.
"""

from cchp.core.public import lazy_getattr

_PUBLIC = {"DemoConfig": "cchp.demo.config", "run_stages": "cchp.demo.runner"}
__all__ = sorted(_PUBLIC)
__getattr__ = lazy_getattr(__name__, _PUBLIC)
