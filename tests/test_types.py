"""The type checker: mypy, configured in pyproject.toml's ``[tool.mypy]``, is clean on the whole package
(cchp, collect, annotate, quality), and every package face's ``TYPE_CHECKING`` re-exports are its ``_PUBLIC``.

A scratch tree shows each check failing: a tiny package with a type error, a face whose re-exports drift.
mypy's cache lives in the repository's ``.mypy_cache`` (a later run reads only what changed).
"""

from __future__ import annotations

import ast
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("cchp", "collect", "annotate", "quality")

pytest.importorskip("mypy", reason="mypy is in the test extra (make venv installs it)")


def mypy(cwd: Path, *args: str, cache: Path | None = None) -> subprocess.CompletedProcess:
    """``python -m mypy`` in ``cwd`` with its pyproject.toml (the configured settings), its cache under ``cache``."""
    cmd = [sys.executable, "-m", "mypy", "--cache-dir", str(cache or cwd / ".mypy_cache"), *args]
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=600)


def test_mypy_is_clean_on_the_package():
    r = mypy(ROOT)  # the packages, strictness and library overrides all come from [tool.mypy]
    assert r.returncode == 0, f"mypy found errors:\n{r.stdout}{r.stderr}"


def test_mypy_fails_on_a_type_error_in_a_scratch_tree(tmp_path):
    config = (ROOT / "pyproject.toml").read_text()
    start = config.index("[tool.mypy]")
    section = config[start:config.find("\n[", start + 1)] if "\n[" in config[start + 1:] else config[start:]
    (tmp_path / "pyproject.toml").write_text(section.replace('packages = ["cchp", "collect", "annotate", "quality"]',
                                                             'packages = ["scratch"]'))
    pkg = tmp_path / "scratch"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "good.py").write_text("def half(x: float) -> float:\n    return x / 2\n")
    assert mypy(tmp_path).returncode == 0
    (pkg / "bad.py").write_text("from scratch.good import half\n\nSHOUT: str = half(3.0)\n")
    r = mypy(tmp_path)
    assert r.returncode == 1 and "scratch/bad.py:3: error" in r.stdout and "[assignment]" in r.stdout, r.stdout


def face_drift(init: Path) -> list[str]:
    """Where ``init``'s ``TYPE_CHECKING`` re-exports differ from its ``_PUBLIC`` (empty when they agree), read
    from the source: each public name imported ``as`` itself from the module ``_PUBLIC`` names, and nothing else;
    the lazy ``__getattr__`` hidden from type checkers (``if not TYPE_CHECKING``)."""
    tree = ast.parse(init.read_text())
    public: dict[str, str] = {}
    typed: dict[str, str] = {}
    problems = []
    hidden = False
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "_PUBLIC" for t in node.targets):
            public = ast.literal_eval(node.value)
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
            for imp in node.body:
                if not isinstance(imp, ast.ImportFrom) or imp.module is None:
                    problems.append(f"line {imp.lineno}: only `from x import Name as Name` under TYPE_CHECKING")
                    continue
                for a in imp.names:
                    if a.asname != a.name:
                        problems.append(f"{a.name}: re-export it as `{a.name} as {a.name}`")
                    typed[a.asname or a.name] = imp.module
        if (isinstance(node, ast.If) and isinstance(node.test, ast.UnaryOp) and isinstance(node.test.op, ast.Not)
                and isinstance(node.test.operand, ast.Name) and node.test.operand.id == "TYPE_CHECKING"):
            hidden = hidden or any(isinstance(s, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "__getattr__"
                                                                     for t in s.targets) for s in node.body)
    for name in sorted(set(public) - set(typed)):
        problems.append(f"{name}: in _PUBLIC, not re-exported under TYPE_CHECKING")
    for name in sorted(set(typed) - set(public)):
        problems.append(f"{name}: re-exported under TYPE_CHECKING, not in _PUBLIC")
    for name in sorted(set(public) & set(typed)):
        module = public[name]
        if typed[name] != module and f"{typed[name]}.{name}" != module:
            problems.append(f"{name}: _PUBLIC says {module}, TYPE_CHECKING imports it from {typed[name]}")
    if public and not hidden:
        problems.append("the lazy __getattr__ is not under `if not TYPE_CHECKING:`")
    return problems


def faces() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("__init__.py") if "_PUBLIC" in p.read_text())


@pytest.mark.parametrize("init", faces(), ids=lambda p: str(p.relative_to(ROOT)))
def test_face_is_what_a_type_checker_sees(init):
    assert face_drift(init) == []


def test_face_drift_is_found_in_a_scratch_tree(tmp_path):
    init = tmp_path / "pkg" / "__init__.py"
    init.parent.mkdir()
    good = textwrap.dedent('''\
        from typing import TYPE_CHECKING

        from cchp.core.public import lazy_getattr

        if TYPE_CHECKING:
            from pkg import sub as sub
            from pkg.mod import Thing as Thing
        _PUBLIC = {"Thing": "pkg.mod", "sub": "pkg.sub"}
        __all__ = sorted(_PUBLIC)
        if not TYPE_CHECKING:
            __getattr__ = lazy_getattr(__name__, _PUBLIC)
        ''')
    init.write_text(good)
    assert face_drift(init) == []
    init.write_text(good.replace('"sub": "pkg.sub"', '"sub": "pkg.sub", "extra": "pkg.mod"'))
    assert face_drift(init) == ["extra: in _PUBLIC, not re-exported under TYPE_CHECKING"]
    init.write_text(good.replace("Thing as Thing", "Thing"))
    assert face_drift(init) == ["Thing: re-export it as `Thing as Thing`"]
    init.write_text(good.replace("if not TYPE_CHECKING:\n    __getattr__", "if True:\n    __getattr__"))
    assert face_drift(init) == ["the lazy __getattr__ is not under `if not TYPE_CHECKING:`"]
