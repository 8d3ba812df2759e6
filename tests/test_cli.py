"""The shared command-line conventions."""

import subprocess
import sys

from cchp.cli import build_parser, main


def test_top_level_help_lists_groups(capsys):
    parser = build_parser()
    text = parser.format_help()
    assert "example:" in text


def test_no_command_exits_2(capsys):
    assert main([]) == 2


def test_unknown_command_is_usage_error():
    proc = subprocess.run([sys.executable, "-m", "cchp.cli", "no-such-command"], capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr


def test_every_leaf_command_has_an_example():
    parser = build_parser()

    def leaves(p):
        for action in p._actions:
            if action.__class__.__name__ == "_SubParsersAction":
                for sub in action.choices.values():
                    yield from leaves(sub)
                return
        yield p

    for leaf in leaves(parser):
        if leaf is parser:
            continue
        assert leaf.epilog and "example:" in leaf.epilog, leaf.prog
