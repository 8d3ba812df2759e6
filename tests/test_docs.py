"""The docs describe the product as it is, and what they cite exists.

- docs/model.md gives every recipe field a reason and describes every recipe;
- every relative link in README.md, docs/ and notes/ reaches a file that exists (and a heading, where it
  names one); nothing points outside the repository;
- every repository path the docs quote (``cchp/...``, ``bench/...``) exists;
- every ``cchp ...`` the docs quote names a command and options it has; a whole command line in a code
  block parses;
- docs/ and the README tell the product, not its development rounds (those are in notes/).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
NOTES = sorted((ROOT / "notes").glob("*.md"))
#: top-level folders of the repository: a quoted path that starts with one names a file of the repository
REPO_DIRS = ("cchp", "collect", "annotate", "quality", "bench", "scripts", "tests", "docs", "notes")


def _rel(path: Path) -> str:
    return str(path.relative_to(ROOT))


def _table_fields(text: str) -> set[str]:
    """Field names in the first column of docs/model.md's "Defaults and why" table (with or without a prefix)."""
    section = text.split("## Defaults and why", 1)[1].split("\n## ", 1)[0]
    names = set()
    for row in re.findall(r"^\| `([^`]+)` \| [^|]+ \| ([^|]+) \|$", section, re.M):
        if row[1].strip():
            names.add(row[0].split(".")[-1])
    return names


def test_model_md_gives_every_recipe_field_a_reason_and_describes_every_recipe():
    from cchp.model import CCHPConfig, LSTMConfig
    from cchp.training import SamplerConfig, TrainConfig

    text = (ROOT / "docs" / "model.md").read_text()
    listed = _table_fields(text)
    for cls in (TrainConfig, SamplerConfig, CCHPConfig, LSTMConfig):
        missing = [f.name for f in dataclasses.fields(cls) if f.name not in listed]
        assert not missing, f"docs/model.md gives no reason for {cls.__name__} {missing}"
    recipes = sorted(p.stem for p in (ROOT / "cchp" / "training" / "recipes").glob("*.json"))
    assert recipes
    for name in recipes:
        assert f"| `{name}` |" in text, f"recipe {name} is not described in docs/model.md"


def _slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def _anchors(md: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", md.read_text(), flags=re.S)
    return {_slug(h) for h in re.findall(r"^#+ (.+)$", text, re.M)}


def _links(md: Path) -> list[str]:
    text = re.sub(r"```.*?```", "", md.read_text(), flags=re.S)
    return [t for t in re.findall(r"\]\(([^)\s]+)\)", text) if not re.match(r"[a-z]+:", t)]


def test_slug_matches_githubs_anchors():
    assert _slug("Table I (`cchp eval`)") == "table-i-cchp-eval"
    assert _slug("Online policy and safety filter") == "online-policy-and-safety-filter"


@pytest.mark.parametrize("md", DOCS + NOTES, ids=_rel)
def test_every_relative_link_resolves(md):
    for link in _links(md):
        target, _, anchor = link.partition("#")
        path = (md.parent / target) if target else md
        assert path.exists(), f"{_rel(md)} links {link}: {target} does not exist"
        assert ROOT in path.resolve().parents or path.resolve() == ROOT, f"{_rel(md)} links {link}, outside the repo"
        if anchor and path.suffix == ".md":
            assert anchor in _anchors(path), f"{_rel(md)} links {link}: {_rel(path)} has no heading #{anchor}"


def test_nothing_points_outside_the_repository():
    files = [ROOT / "README.md", ROOT / "pyproject.toml", *(ROOT / "docs").glob("*.md")]
    files += [p for pkg in ("collect", "annotate", "quality", "cchp") for p in (ROOT / pkg).rglob("*.py")]
    for path in files:
        text = path.read_text()
        assert "../shared" not in text and "DESIGN.md" not in text, path


@pytest.mark.parametrize("md", DOCS, ids=_rel)
def test_every_repository_path_the_docs_quote_exists(md):
    dirs = "|".join(REPO_DIRS)
    for path in re.findall(rf"`((?:{dirs})/[\w./*-]*)`", md.read_text()):
        path = path.rstrip("/")
        found = any(ROOT.glob(path)) if "*" in path else (ROOT / path).exists()
        assert found, f"{_rel(md)} quotes {path}, which does not exist"


def _leaves(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    yield path, parser
    for sub in (a for a in parser._actions if isinstance(a, argparse._SubParsersAction)):
        for name, child in sub.choices.items():
            yield from _leaves(child, path + (name,))


def _doc_commands(md: Path) -> list[tuple[str, bool]]:
    """(command, whole line) for every `cchp ...` the page quotes: inline (a mention, maybe of a few options)
    or a line of a code block (a whole command, unless it shows a usage with [...] or ...)."""
    text = md.read_text()
    found = []
    for block in re.findall(r"```[a-z]*\n(.*?)```", text, re.S):
        for line in block.replace("\\\n", " ").splitlines():
            line = line.split("#")[0].strip()
            if line.startswith("cchp "):
                found.append((line, not re.search(r"\.\.\.|\[|<", line)))
    prose = re.sub(r"```.*?```", "", text, flags=re.S)
    found += [(" ".join(c.split()), False) for c in re.findall(r"`(cchp [^`]+)`", prose)]
    return found


COMMAND_DOCS = [md for md in DOCS if md.name != "commands.md"]  # commands.md is --help itself (test_cli_conventions)


@pytest.mark.parametrize("md", COMMAND_DOCS, ids=_rel)
def test_every_cchp_command_the_docs_quote_exists(md):
    from cchp.cli import build_parser

    tree = dict(_leaves(build_parser()))
    for line, whole in _doc_commands(md):
        words = shlex.split(line)[1:]
        path: tuple[str, ...] = ()
        while words and path + (words[0],) in tree:
            path += (words.pop(0),)
        parser = tree[path]
        assert path, f"{_rel(md)} quotes {line!r}: no such command"
        options = {s for a in parser._actions for s in a.option_strings}
        for word in words:
            option = word.strip("[]").split("=")[0]
            if re.match(r"--?[a-z]", option):
                assert option in options, f"{_rel(md)} quotes {line!r}: cchp {' '.join(path)} has no {option}"
        if whole:
            err = io.StringIO()
            with contextlib.redirect_stderr(err):
                try:
                    args = build_parser().parse_args(shlex.split(line)[1:])
                except SystemExit as e:
                    raise AssertionError(f"{_rel(md)}: {line!r} does not parse: {err.getvalue().strip()}") from e
            assert getattr(args, "_handler", None) is not None, f"{_rel(md)}: {line!r} names no command"


def test_the_docs_quote_commands():
    """The command test above reads something: the docs quote whole command lines and mentions."""
    quoted = [c for md in COMMAND_DOCS for c in _doc_commands(md)]
    assert sum(whole for _, whole in quoted) >= 10 and len(quoted) >= 50


@pytest.mark.parametrize("md", DOCS, ids=_rel)
def test_the_docs_tell_the_product_not_its_rounds(md):
    """A default's reason is stated as measured, with its date; the round that measured it is in notes/."""
    hits = re.findall(r"[^\n]*\brounds? \d+[^\n]*", md.read_text(), re.I)
    assert not hits, f"{_rel(md)} tells the development rounds (move them to notes/): {hits[:3]}"
