"""The whole command tree follows one set of conventions (walked from ``cchp.cli.build_parser``).

- every command: ``--help`` with an example that parses, ``--debug``, a help line for every option,
  kebab-case option names;
- a command that writes a file or folder takes ``-o/--out``; a model is always ``--checkpoint``;
  speed limits are ``--max-linear`` / ``--max-angular``; spellings of earlier releases are gone;
- one quantity, one default (``--context-clips``, ``--host``);
- the examples in ``--help``, the README and docs/commands.md parse.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import re
import shlex
from pathlib import Path

import pytest

from cchp.cli import build_parser, command_reference

ROOT = Path(__file__).resolve().parents[1]

#: commands that write a file or a folder the user names
WRITERS = {"collect recover", "collect box", "collect board", "collect calibrate", "collect record", "datasets synth",
           "annotate derive", "annotate export-rerun", "context new-user", "validate", "study", "train", "eval",
           "demo"}
#: spellings of earlier releases, no option of any command
OLD = {"--output", "--ckpt", "--models-dir", "--policy", "--baseline-checkpoint", "--max-lin", "--max-ang",
       "--model-path", "--out-dir", "--set-name", "--world-index", "--ablation"}
#: options that must have one default wherever they appear
SHARED_DEFAULTS = ("--context-clips", "--host")
KEBAB = re.compile(r"^--[a-z0-9]+(-[a-z0-9]+)*$")


def _leaves(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield " ".join(path), parser
    for sub in subs:
        for name, child in sub.choices.items():
            yield from _leaves(child, path + (name,))


LEAVES = dict(_leaves(build_parser()))


def _visible(p: argparse.ArgumentParser):
    return [a for a in p._actions if a.help != argparse.SUPPRESS and not isinstance(a, argparse._HelpAction)]


def test_the_tree_has_every_stage():
    assert {"collect record", "annotate derive", "quality vet", "datasets split", "train", "eval", "validate",
            "study", "run", "context new-user", "demo"} <= set(LEAVES)


@pytest.mark.parametrize("name", sorted(LEAVES))
def test_command_conventions(name):
    p = LEAVES[name]
    assert p.epilog and p.epilog.startswith("example:"), f"{name}: no example in --help"
    assert any(a.dest == "debug" for a in p._actions), f"{name}: no --debug"
    for a in p._actions:
        assert not set(a.option_strings) & OLD, f"{name} {a.option_strings}: a spelling of an earlier release"
    for a in _visible(p):
        assert a.help, f"{name} {a.option_strings or a.dest}: no help text"
        for s in a.option_strings:
            assert s.startswith("-") and (len(s) == 2 or KEBAB.match(s)), f"{name} {s}: not kebab-case"
        if not a.option_strings:
            assert a.dest not in ("out", "output", "checkpoint", "ckpt"), f"{name}: positional {a.dest}"
        if a.dest == "out":
            assert a.option_strings == ["-o", "--out"], f"{name}: the output is {a.option_strings}"
        if a.dest == "checkpoint":
            assert a.option_strings == ["--checkpoint"], f"{name}: the model is {a.option_strings}"
    if name in WRITERS:
        assert any(a.dest == "out" and a.option_strings == ["-o", "--out"] for a in p._actions), \
            f"{name} writes files but has no -o/--out"


def test_one_default_for_one_quantity():
    for option in SHARED_DEFAULTS:
        seen = {name: a.default for name, p in LEAVES.items() for a in p._actions if option in a.option_strings}
        assert len(set(map(repr, seen.values()))) <= 1, f"{option} defaults differ: {seen}"


def _parses_cleanly(line: str) -> None:
    argv = shlex.split(line.split("#")[0])
    assert argv[0] == "cchp", line
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        try:
            args = build_parser().parse_args(argv[1:])
        except SystemExit as e:
            raise AssertionError(f"{line!r} does not parse: {err.getvalue().strip()}") from e
    assert getattr(args, "_handler", None) is not None, f"{line!r} names no command"


@pytest.mark.parametrize("name", sorted(LEAVES))
def test_help_examples_parse(name):
    for line in LEAVES[name].epilog.splitlines()[1:]:
        if line.strip().startswith("cchp "):
            _parses_cleanly(line.strip())


def _readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    found = re.findall(r"`(cchp [^`]+)`", text)
    for block in re.findall(r"```\n(.*?)```", text, re.S):
        found += [ln.strip() for ln in block.splitlines() if ln.strip().startswith("cchp ")]
    def is_mention(c: str) -> bool:  # "run `cchp annotate derive` first": a command's name, not a command line
        return c.split(maxsplit=1)[1].strip() in LEAVES

    return [c for c in found if "..." not in c and not is_mention(c)]


def test_readme_commands_parse():
    commands = _readme_commands()
    assert len(commands) >= 15
    for line in commands:
        _parses_cleanly(line)


def test_the_command_reference_is_current():
    """docs/commands.md is generated: `make docs` (``cchp.cli.command_reference``) rewrites it."""
    assert (ROOT / "docs" / "commands.md").read_text() == command_reference(), "run `make docs`"

