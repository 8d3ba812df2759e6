"""The toolkit's kernel: what every stage shares, importing nothing else of the toolkit.

- :mod:`cchp.core.errors`: the exception family (:class:`CchpError`, :class:`UsageError`,
  :class:`DataError`, :class:`SafetyError`) that the command line turns into one line;
- :mod:`cchp.core.console`: results on stdout (text or ``--json``), logs and progress bars on stderr;
- :mod:`cchp.core.commands`: :class:`CommandTree`, the command tree the stages register on;
- :mod:`cchp.core.files`: :func:`read_json`, :func:`atomic_open`, :func:`atomic_write_bytes`,
  :func:`atomic_write_json`;
- :mod:`cchp.core.so3`: rotation vectors, matrices and quaternions (one module for the whole toolkit).

The layering (core < collect < annotate < quality < cchp < the command line) is checked by
``tests/test_layers.py``.
"""

from cchp.core.errors import CchpError, DataError, SafetyError, UsageError

__all__ = ["CchpError", "DataError", "SafetyError", "UsageError"]
