"""The toolkit's exception family.

Every stage raises a subclass of :class:`CchpError` for problems the user can
fix (bad files, bad arguments, inconsistent data). The command line turns
them into one line on stderr and a non-zero exit code; the message must say
what is wrong and, where possible, what to do about it.
"""

from __future__ import annotations

__all__ = ["CchpError", "DataError", "SafetyError", "UsageError"]


class CchpError(Exception):
    """Base class: a problem with the user's input or environment."""

    exit_code: int = 1


class UsageError(CchpError):
    """Wrong or missing command-line arguments (exit code 2)."""

    exit_code = 2


class DataError(CchpError):
    """A file or data set is missing, malformed or inconsistent (exit code 1)."""


class SafetyError(CchpError):
    """A command would violate a safety limit and was refused."""
