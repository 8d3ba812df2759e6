"""The `cchp` console script: one sub-command group per stage.

Each stage keeps its commands in its own ``<stage>/cli.py`` with a
``register(tree: CommandTree)`` function, listed explicitly in
:data:`_STAGE_MODULES` (no registration by import side effects). A stage's
CLI module imports its heavy dependencies inside the command functions so
that ``cchp --help`` stays fast.

Conventions shared by every command (see :meth:`CommandTree.command`):
``--help`` with an example, ``--json`` for machine-readable results,
``--debug`` for a traceback, exit 2 on usage errors and 1 on bad data, one
line on stderr for any error.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from cchp.core.commands import CommandTree, HelpFormatter
from cchp.core.errors import CchpError
from cchp.core.public import software_version

#: Stage CLI modules, in the order their groups appear in ``cchp --help``.
_STAGE_MODULES: tuple[str, ...] = (
    "collect.cli_recording_files",
    "collect.cli_box",
    "collect.cli_board",
    "collect.cli_calibrate",
    "collect.cli_record",
    "annotate.cli_synth",
    "annotate.cli",
    "quality.cli",
    "cchp.sim.cli",
    "cchp.sim.cli_study",
    "cchp.training.cli",
    "cchp.evaluation.cli",
    "cchp.policy.cli",
    "cchp.robot.cli",
    "cchp.live.cli",
    "cchp.demo.cli",
)

_GROUP_HELP = {
    "collect": "capture: calibration, recording, recording files (MCAP)",
    "annotate": "recordings -> labelled clips, review app, rerun export",
    "quality": "consistency vetting of users and clips (DTW + t-test)",
    "datasets": "synthetic users, per-user splits",
    "context": "the five-minute new-user context",
    "robot": "the robot link: the twist datagram's reference receiver",
}

def build_parser() -> argparse.ArgumentParser:
    """The full `cchp` argument parser with every stage's commands."""
    parser = argparse.ArgumentParser(
        prog="cchp", formatter_class=HelpFormatter,
        description="Cobot handling toolkit: record, vet, train and check gesture-commanded "
                    "robot handling policies (CCHP).",
        epilog="example:\n  cchp demo --quick --out demo-out\n  cchp collect info rec.mcap --json")
    parser.add_argument("--debug", action="store_true", help="show a traceback on errors")
    parser.add_argument("--version", action="version", version=f"%(prog)s {software_version()}")
    tree = CommandTree(parser, _GROUP_HELP)
    for module in _STAGE_MODULES:
        importlib.import_module(module).register(tree)
    return parser


def command_reference() -> str:
    """docs/commands.md: every command's ``--help``, generated from the parser (``make docs`` writes it)."""
    import os

    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "100"  # argparse wraps at the terminal width: a fixed width for a stable file
    try:
        return _reference(build_parser())
    finally:
        if old is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = old


def _reference(parser: argparse.ArgumentParser) -> str:
    parts = ["# Command reference", "",
             "Generated from the command tree by `make docs` (`cchp.cli.command_reference`); do not edit by hand.",
             "Every command also takes `--debug` (a traceback on errors) and, where it prints results, `--json`.",
             "", "```", parser.format_help().rstrip(), "```"]

    def walk(p: argparse.ArgumentParser, path: tuple[str, ...]) -> None:
        subs = [a for a in p._actions if isinstance(a, argparse._SubParsersAction)]
        for sub in subs:
            for name, child in sub.choices.items():
                walk(child, path + (name,))
        if not subs:
            parts.extend(["", f"## cchp {' '.join(path)}", "", "```", p.format_help().rstrip(), "```"])

    walk(parser, ())
    return "\n".join(parts) + "\n"


def _silence_stdout() -> None:
    """Point stdout at /dev/null so that the interpreter's final flush does not fail again."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    handler = getattr(args, "_handler", None)
    if handler is None:
        (getattr(args, "_group_parser", None) or parser).print_help(sys.stderr)
        return 2
    logging.basicConfig(stream=sys.stderr, level=logging.INFO, format="%(message)s")
    try:
        code = handler(args)
    except CchpError as e:
        if args.debug:
            raise
        print(f"cchp: error: {e}", file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        print("cchp: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # stdout closed early (e.g. piped to `head`): not an error of the data
        _silence_stdout()
        return 0
    except (OSError, ValueError) as e:
        if args.debug:
            raise
        print(f"cchp: error: {e}", file=sys.stderr)
        return 1
    except Exception as e:  # a bug: still one line, the traceback behind --debug
        if args.debug:
            raise
        print(f"cchp: internal error: {type(e).__name__}: {e} (run again with --debug for the traceback)",
              file=sys.stderr)
        return 1
    return int(code or 0)


if __name__ == "__main__":
    sys.exit(main())
