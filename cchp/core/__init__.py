"""The toolkit's kernel: what every stage shares; it imports nothing else of the toolkit.

- :mod:`cchp.core.errors`: the exception family (:class:`CchpError`, :class:`UsageError`,
  :class:`DataError`, :class:`SafetyError`) that the command line turns into one line;
- :mod:`cchp.core.console`: results on stdout (text or ``--json``), logs and progress bars on stderr;
- :mod:`cchp.core.commands`: :class:`CommandTree`, the command tree the stages register on, and the
  shared options (``-o/--out``, ``--checkpoint``, the speed limits);
- :mod:`cchp.core.files`: :func:`read_json`, :func:`file_sha256`, :func:`atomic_open`, :func:`atomic_write_bytes`,
  :func:`atomic_write_json`;
- :mod:`cchp.core.so3`: rotation vectors, matrices and quaternions (one module for the whole toolkit);
- :mod:`cchp.core.public`: :func:`lazy_getattr`, the one style of every package's ``__init__``, and
  :func:`software_version`, the installed toolkit's version;
- :mod:`cchp.core.workers`: :func:`die_with_parent`, so that worker processes end with their parent.

The layers (core < collect < annotate < quality < the model side < the command line) are checked by
``tests/test_layers.py``.
"""

from typing import TYPE_CHECKING

from cchp.core.public import lazy_getattr

if TYPE_CHECKING:  # the face: the names other stages may use (lazy_getattr reads them at run time)
    from cchp.core import so3 as so3
    from cchp.core.commands import CommandTree as CommandTree
    from cchp.core.errors import (
        CchpError as CchpError, DataError as DataError, SafetyError as SafetyError, UsageError as UsageError)
    from cchp.core.files import (
        atomic_open as atomic_open, atomic_write_bytes as atomic_write_bytes, atomic_write_json as atomic_write_json,
        file_sha256 as file_sha256, read_json as read_json)
    from cchp.core.public import lazy_getattr as lazy_getattr, software_version as software_version
    from cchp.core.workers import die_with_parent as die_with_parent

if not TYPE_CHECKING:  # a type checker sees only the names above
    __getattr__ = lazy_getattr(__name__)
