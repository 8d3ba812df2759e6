"""docs/code-map.md cites only names that exist: every `file.py:Name` and `file.py:Class.method` resolves,
read from the source (ast), and each flow goes through at least three stages of its chain."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CITE = re.compile(r"`([\w/]+\.py):([\w.]+)`")


def defined(path: Path) -> set[str]:
    """Top-level functions, classes and assignments of a module, and ``Class.method`` for its classes."""
    names: set[str] = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        if isinstance(node, ast.ClassDef):
            names |= {f"{node.name}.{n.name}" for n in node.body
                      if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))}
        elif isinstance(node, ast.Assign):
            names |= {t.id for t in node.targets if isinstance(t, ast.Name)}
    return names


def missing(root: Path, text: str) -> list[str]:
    """Every citation in ``text`` whose file or name does not exist under ``root``, one line each."""
    out = []
    for path, name in CITE.findall(text):
        file = root / path
        if not file.is_file():
            out.append(f"{path}:{name}: no such file")
        elif name not in defined(file):
            out.append(f"{path}:{name}: {path} defines no {name}")
    return out


def test_every_name_the_code_map_cites_exists():
    text = (ROOT / "docs" / "code-map.md").read_text()
    assert len(CITE.findall(text)) > 30
    assert missing(ROOT, text) == []


def test_each_flow_is_a_chain_of_steps():
    text = (ROOT / "docs" / "code-map.md").read_text()
    flows = re.split(r"^## ", text, flags=re.M)[1:]
    assert len(flows) == 3
    for flow in flows:
        steps = re.findall(r"^\d+\. ", flow, flags=re.M)
        assert len(steps) >= 5, flow.splitlines()[0]


def test_a_code_map_citing_a_missing_name_fails(tmp_path):
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "m.py").write_text("class A:\n    def go(self):\n        pass\n\ndef f():\n    pass\n")
    good = "`pkg/m.py:A.go` then `pkg/m.py:f`"
    assert missing(tmp_path, good) == []
    assert missing(tmp_path, good + " and `pkg/m.py:A.stop`, `pkg/gone.py:f`") == [
        "pkg/m.py:A.stop: pkg/m.py defines no A.stop", "pkg/gone.py:f: no such file"]
