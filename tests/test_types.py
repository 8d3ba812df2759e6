"""The type checker: mypy, configured in pyproject.toml's ``[tool.mypy]``, is clean on the whole package
(cchp, collect, annotate, quality), and every package face lists its names once, as ``TYPE_CHECKING``
re-exports, which the type checker sees and :func:`cchp.core.public.lazy_getattr` reads at run time.

A scratch tree shows each check failing: a tiny package with a type error, a face the type checker would
not see as it is at run time; and a scratch face answers its names lazily.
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


def face_problems(init: Path) -> list[str]:
    """What keeps ``init`` from being a face a type checker sees as it is at run time (empty when nothing),
    read from the source: its names only as ``from x import Name as Name`` under ``if TYPE_CHECKING:`` (the
    one list :func:`cchp.core.public.lazy_getattr` reads), no second list of them, and the lazy
    ``__getattr__`` hidden from type checkers (``if not TYPE_CHECKING``)."""
    tree = ast.parse(init.read_text())
    problems = []
    hidden = False
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id in ("_PUBLIC", "__all__")
                                                for t in node.targets):
            problems.append(f"line {node.lineno}: a second list of the names (the re-exports are the list)")
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING":
            for imp in node.body:
                if not isinstance(imp, ast.ImportFrom) or imp.module is None:
                    problems.append(f"line {imp.lineno}: only `from x import Name as Name` under TYPE_CHECKING")
                    continue
                for a in imp.names:
                    if a.asname != a.name:
                        problems.append(f"{a.name}: re-export it as `{a.name} as {a.name}`")
        if (isinstance(node, ast.If) and isinstance(node.test, ast.UnaryOp) and isinstance(node.test.op, ast.Not)
                and isinstance(node.test.operand, ast.Name) and node.test.operand.id == "TYPE_CHECKING"):
            hidden = hidden or any(isinstance(s, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "__getattr__"
                                                                     for t in s.targets) for s in node.body)
    if not hidden:
        problems.append("the lazy __getattr__ is not under `if not TYPE_CHECKING:`")
    return problems


def faces() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("__init__.py") if "lazy_getattr" in p.read_text())


@pytest.mark.parametrize("init", faces(), ids=lambda p: str(p.relative_to(ROOT)))
def test_face_is_what_a_type_checker_sees(init):
    assert face_problems(init) == []


def test_a_face_a_type_checker_would_not_see_is_found_in_a_scratch_tree(tmp_path):
    init = tmp_path / "pkg" / "__init__.py"
    init.parent.mkdir()
    good = textwrap.dedent('''\
        from typing import TYPE_CHECKING

        from cchp.core.public import lazy_getattr

        if TYPE_CHECKING:
            from pkg import sub as sub
            from pkg.mod import Thing as Thing
        if not TYPE_CHECKING:
            __getattr__ = lazy_getattr(__name__)
        ''')
    init.write_text(good)
    assert face_problems(init) == []
    init.write_text(good.replace("if not TYPE", '_PUBLIC = {"Thing": "pkg.mod", "sub": "pkg.sub"}\nif not TYPE'))
    assert face_problems(init) == ["line 8: a second list of the names (the re-exports are the list)"]
    init.write_text(good.replace("Thing as Thing", "Thing"))
    assert face_problems(init) == ["Thing: re-export it as `Thing as Thing`"]
    init.write_text(good.replace("from pkg import sub as sub", "import pkg.sub"))
    assert face_problems(init) == ["line 6: only `from x import Name as Name` under TYPE_CHECKING"]
    init.write_text(good.replace("if not TYPE_CHECKING:\n    __getattr__", "if True:\n    __getattr__"))
    assert face_problems(init) == ["the lazy __getattr__ is not under `if not TYPE_CHECKING:`"]


def test_a_face_answers_its_names_lazily_and_refuses_others(tmp_path, monkeypatch):
    (tmp_path / "lazyface").mkdir()
    (tmp_path / "lazyface" / "__init__.py").write_text(textwrap.dedent('''\
        from typing import TYPE_CHECKING

        from cchp.core.public import lazy_getattr

        if TYPE_CHECKING:
            from lazyface import sub as sub
            from lazyface.mod import Thing as Thing
        if not TYPE_CHECKING:
            __getattr__ = lazy_getattr(__name__)
        '''))
    (tmp_path / "lazyface" / "mod.py").write_text("class Thing:\n    pass\n")
    (tmp_path / "lazyface" / "sub.py").write_text("X = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    import importlib

    try:
        face = importlib.import_module("lazyface")
        assert "lazyface.mod" not in sys.modules and "lazyface.sub" not in sys.modules
        assert face.__all__ == ["Thing", "sub"]
        assert face.Thing is importlib.import_module("lazyface.mod").Thing and face.sub.X == 1
        with pytest.raises(AttributeError):
            face.mod_private  # noqa: B018
    finally:
        for name in ("lazyface", "lazyface.mod", "lazyface.sub"):
            sys.modules.pop(name, None)
