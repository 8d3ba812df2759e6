"""The command tree every stage adds its commands to, and the conventions it enforces.

A stage's CLI module has ``register(tree: CommandTree)``; the top-level
``cchp.cli`` builds the parser and calls each stage's ``register`` (no
registration by import side effects). Every leaf command gets ``--help``
with an example, ``--debug`` (traceback on errors) and, where it prints
results, ``--json``.
"""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Callable, Iterator, Mapping

from cchp.core.errors import DataError, UsageError

__all__ = ["CommandTree", "Handler", "HelpFormatter", "add_checkpoint", "add_out", "add_speed_limits",
           "check_speed_limits", "option_values"]

Handler = Callable[[argparse.Namespace], int | None]


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the line breaks of descriptions and examples."""


class CommandTree:
    """Builds the argparse tree; stages add their commands through it."""

    def __init__(self, parser: argparse.ArgumentParser, group_help: Mapping[str, str] | None = None) -> None:
        self._group_help = dict(group_help or {})
        self._top = parser.add_subparsers(title="commands", metavar="COMMAND")
        self._groups: dict[str, argparse._SubParsersAction] = {}

    def group(self, name: str) -> argparse._SubParsersAction:
        """The sub-command action of group ``name`` (``cchp NAME ...``)."""
        if name not in self._groups:
            gp = self._top.add_parser(name, help=self._group_help.get(name, name),
                                      formatter_class=HelpFormatter)
            gp.set_defaults(_group_parser=gp)
            self._groups[name] = gp.add_subparsers(title="commands", metavar="COMMAND")
        return self._groups[name]

    def command(self, name: str, handler: Handler, *, help: str, example: str,
                group: str | None = None, json_output: bool = True,
                description: str | None = None) -> argparse.ArgumentParser:
        """Add a leaf command; returns its parser for the command's own arguments.

        ``example`` is one or more command lines shown under ``--help``.
        ``handler(args)`` returns an exit code (None means 0).
        """
        action = self.group(group) if group else self._top
        epilog = "example:\n" + "\n".join("  " + line for line in example.strip().splitlines())
        p = action.add_parser(name, help=help, description=description or help,
                              epilog=epilog, formatter_class=HelpFormatter)
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help="show a traceback on errors")
        if json_output:
            p.add_argument("--json", action="store_true", help="print results as JSON on stdout")
        p.set_defaults(_handler=handler)
        return p


# shared options: one spelling for one quantity across the whole command tree ------------------


def add_out(parser: argparse.ArgumentParser, help: str, *, required: bool = True,
            default: str | None = None) -> argparse.Action:
    """``-o/--out PATH``: the file or folder a command writes."""
    return parser.add_argument("-o", "--out", required=required, default=default, metavar="PATH", help=help)


@contextlib.contextmanager
def option_values() -> Iterator[None]:
    """Around building a command's settings from its options: a DataError there (a config refusing an
    option's value) is a usage error, exit 2."""
    try:
        yield
    except DataError as e:
        raise UsageError(str(e)) from None


def add_checkpoint(parser: argparse.ArgumentParser, help: str, *, repeat: bool = False,
                   required: bool = False) -> argparse.Action:
    """``--checkpoint M``: a trained model (repeatable where a command takes several, ``NAME=PATH``)."""
    if repeat:
        return parser.add_argument("--checkpoint", action="append", default=None, required=required,
                                   metavar="[NAME=]PATH", help=help)
    return parser.add_argument("--checkpoint", required=required, metavar="PATH", help=help)


def add_speed_limits(parser: argparse.ArgumentParser, max_linear: float, max_angular: float) -> None:
    """``--max-linear`` (m/s) and ``--max-angular`` (rad/s), the twist limits of the safety filter."""
    parser.add_argument("--max-linear", type=float, default=max_linear, metavar="M_S",
                        help=f"largest linear speed commanded, m/s (default {max_linear})")
    parser.add_argument("--max-angular", type=float, default=max_angular, metavar="RAD_S",
                        help=f"largest angular speed commanded, rad/s (default {max_angular})")


def check_speed_limits(args: argparse.Namespace, top_linear: float, top_angular: float) -> None:
    """UsageError unless ``--max-linear`` is in (0, ``top_linear``] m/s and ``--max-angular`` in
    (0, ``top_angular``] rad/s (the arm's own limits): a bad option value is a usage error."""
    for flag, value, top, unit in (("--max-linear", args.max_linear, top_linear, "m/s"),
                                   ("--max-angular", args.max_angular, top_angular, "rad/s")):
        if not 0 < value <= top:
            raise UsageError(f"{flag} must be in (0, {top:g}] {unit} (the arm's limit), got {value:g}")
