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
import sys
from collections.abc import Callable, Iterator, Mapping

from cchp.core.errors import DataError, UsageError

__all__ = ["CommandTree", "Handler", "HelpFormatter", "add_checkpoint", "add_out", "add_speed_limits", "deprecated_alias",
           "deprecation_notice", "option_values", "resolve_out"]

Handler = Callable[[argparse.Namespace], int | None]


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the line breaks of descriptions and examples; hides deprecated spellings (:func:`deprecated_alias`)."""

    def _format_action_invocation(self, action: argparse.Action) -> str:
        old = getattr(action, "old_spellings", None)
        if not old:
            return super()._format_action_invocation(action)
        shown = argparse.Action([s for s in action.option_strings if s not in old], action.dest, nargs=action.nargs,
                                metavar=action.metavar, help=action.help)
        return super()._format_action_invocation(shown)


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

_DEPRECATING: dict[type, type] = {}


def _deprecating(cls: type) -> type:
    """A subclass of the argparse action class ``cls`` that prints a notice when used by an old spelling."""
    if cls not in _DEPRECATING:
        def __call__(self, parser, namespace, values, option_string=None):
            old = getattr(self, "old_spellings", {})
            if option_string in old:
                deprecation_notice(option_string, [s for s in self.option_strings if s not in old][-1])
                transform = old[option_string]
                if transform is not None:
                    values = transform(values)
            cls.__call__(self, parser, namespace, values, option_string)

        _DEPRECATING[cls] = type(f"Deprecating{cls.__name__}", (cls,), {"__call__": __call__})
    return _DEPRECATING[cls]


def deprecation_notice(old: str, new: str) -> None:
    """One line on stderr: ``old`` still works this release; ``new`` is the spelling to use."""
    print(f"cchp: warning: {old} is deprecated and will be removed in the next release; use {new}",
          file=sys.stderr)


def deprecated_alias(parser: argparse.ArgumentParser, old: str, action: argparse.Action,
                     transform: Callable[[str], str] | None = None) -> None:
    """Accept ``old`` as a spelling of the option ``action`` (what add_argument returned), for one release.

    The old spelling is the same argparse action (so a required option given
    by its old spelling counts as given), hidden from ``--help``, and prints a
    one-line notice when used. ``transform`` maps the old spelling's value to
    the new one's (e.g. ``P`` -> ``baseline=P``).
    """
    if old in parser._option_string_actions:
        raise ValueError(f"{old} is already an option of {parser.prog}")
    if not isinstance(action, tuple(_DEPRECATING.values())):
        action.__class__ = _deprecating(type(action))
        action.old_spellings = {}
    action.old_spellings[old] = transform
    action.option_strings.append(old)
    parser._option_string_actions[old] = action


def add_out(parser: argparse.ArgumentParser, help: str, *, required: bool = True, old: tuple[str, ...] = (),
            default: str | None = None, legacy_positional: bool = False) -> argparse.Action:
    """``-o/--out PATH``: the file or folder a command writes (old spellings in ``old`` kept for one release).

    With ``legacy_positional`` the command also takes its output as a
    positional argument, as before, with a deprecation notice; its handler
    then calls :func:`resolve_out` to get the path.
    """
    if legacy_positional:
        parser.add_argument("legacy_out", nargs="?", default=None, help=argparse.SUPPRESS)
        parser.set_defaults(_out_required=required)
        required = False
    action = parser.add_argument("-o", "--out", required=required, default=default, metavar="PATH", help=help)
    for spelling in old:
        deprecated_alias(parser, spelling, action)
    return action


@contextlib.contextmanager
def option_values() -> Iterator[None]:
    """Around building a command's settings from its options: a DataError there (a config refusing an
    option's value) is a usage error, exit 2."""
    try:
        yield
    except DataError as e:
        raise UsageError(str(e)) from None


def resolve_out(args: argparse.Namespace) -> str | None:
    """``-o/--out``, or the deprecated positional output (with a notice); UsageError when a required one is missing."""
    legacy = getattr(args, "legacy_out", None)
    if legacy is not None:
        if args.out is not None:
            raise UsageError(f"give the output once: -o {args.out} (the positional {legacy} is its old spelling)")
        deprecation_notice(f"the positional output {legacy}", f"-o {legacy}")
        return legacy
    if args.out is None and getattr(args, "_out_required", False):
        raise UsageError("-o/--out PATH is required (where the output goes)")
    return args.out


def add_checkpoint(parser: argparse.ArgumentParser, help: str, *, repeat: bool = False, required: bool = False,
                   old: tuple[str, ...] = ()) -> argparse.Action:
    """``--checkpoint M``: a trained model (repeatable where a command takes several, ``NAME=PATH``)."""
    if repeat:
        action = parser.add_argument("--checkpoint", action="append", default=None, required=required,
                                     metavar="[NAME=]PATH", help=help)
    else:
        action = parser.add_argument("--checkpoint", required=required, metavar="PATH", help=help)
    for spelling in old:
        deprecated_alias(parser, spelling, action)
    return action


def add_speed_limits(parser: argparse.ArgumentParser, max_linear: float, max_angular: float) -> None:
    """``--max-linear`` (m/s) and ``--max-angular`` (rad/s), the twist limits of the safety filter.

    The short spellings ``--max-lin`` / ``--max-ang`` are kept for one release.
    """
    lin = parser.add_argument("--max-linear", type=float, default=max_linear, metavar="M_S",
                              help=f"largest linear speed commanded, m/s (default {max_linear})")
    ang = parser.add_argument("--max-angular", type=float, default=max_angular, metavar="RAD_S",
                              help=f"largest angular speed commanded, rad/s (default {max_angular})")
    deprecated_alias(parser, "--max-lin", lin)
    deprecated_alias(parser, "--max-ang", ang)
