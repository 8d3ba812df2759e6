"""The layers of the toolkit, read from the source (ast), function-local imports included.

    cchp.core  <  collect  <  annotate  <  quality  <  the model side (cchp.*)  <  cchp.cli, cchp.demo

and inside the model side, packages in the order of :data:`MODEL_ORDER`::

    features < model < checkpoint < data < training < evaluation < policy < robot < sim < live

A module imports only from its own layer or below, and a model-side package only from itself or the
packages before it; the kernel (``cchp.core``) imports nothing else of the toolkit; no two modules and
no two packages import each other, directly or round a loop; ``cchp/`` holds at its root only
``core/``, ``cli.py``, ``__init__.py`` and packages; a name imported from another stage is in that
stage's public face (its ``__init__``'s ``if TYPE_CHECKING:`` re-exports, or for the kernel the imported
module's ``__all__``).
"""

from __future__ import annotations

import ast
import textwrap
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("collect", "annotate", "quality", "cchp")
LAYERS = {"cchp.core": 0, "collect": 1, "annotate": 2, "quality": 3, "cchp": 4, "top": 5}
TOP = ("cchp.cli", "cchp.demo")
#: the model side's packages, bottom to top
MODEL_ORDER = ("cchp.features", "cchp.model", "cchp.checkpoint", "cchp.data", "cchp.training", "cchp.evaluation",
               "cchp.policy", "cchp.robot", "cchp.sim", "cchp.live")


@dataclass(frozen=True)
class Import:
    source: str  # importing module
    target: str  # imported module (a submodule where ``from pkg import sub`` names one)
    names: tuple[str, ...]  # names taken from ``target`` (empty for ``import x``)
    line: int


def stage(module: str) -> str:
    """The stage a module belongs to (a key of LAYERS)."""
    if module == "cchp.core" or module.startswith("cchp.core."):
        return "cchp.core"
    if any(module == t or module.startswith(t + ".") for t in TOP):
        return "top"
    return module.split(".")[0]


def model_package(module: str) -> str | None:
    """The model-side package of a module (an entry of MODEL_ORDER), else None."""
    return next((p for p in MODEL_ORDER if module == p or module.startswith(p + ".")), None)


def _module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_module(root: Path, dotted: str) -> bool:
    base = root.joinpath(*dotted.split("."))
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


def scan(root: Path) -> tuple[set[str], list[Import]]:
    """Every module of the toolkit's packages under ``root`` and every import of a toolkit module in them."""
    modules, imports = set(), []
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            name = _module_name(root, path)
            modules.add(name)
            is_pkg = path.name == "__init__.py"
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.Import):
                    for a in node.names:
                        if a.name.split(".")[0] in PACKAGES:
                            imports.append(Import(name, a.name, (), node.lineno))
                elif isinstance(node, ast.ImportFrom):
                    if node.level:
                        base = name.split(".") if is_pkg else name.split(".")[:-1]
                        base = base[: len(base) - node.level + 1]
                        target = ".".join(base + ([node.module] if node.module else []))
                    else:
                        target = node.module or ""
                    if target.split(".")[0] not in PACKAGES:
                        continue
                    plain = []
                    for a in node.names:
                        if _is_module(root, f"{target}.{a.name}"):
                            imports.append(Import(name, f"{target}.{a.name}", (), node.lineno))
                        else:
                            plain.append(a.name)
                    if plain:
                        imports.append(Import(name, target, tuple(plain), node.lineno))
    return modules, imports


def _face(root: Path, package: str) -> dict[str, str]:
    """``package``'s public face read without importing: {name: the module its ``if TYPE_CHECKING:`` re-export
    imports it from} (:func:`cchp.core.public.face_names`); empty when it has no such face."""
    from cchp.core.public import face_names

    init = root.joinpath(*package.split(".")) / "__init__.py"
    return face_names(init.read_text()) if init.is_file() else {}


def _static_public(root: Path, package: str) -> set[str]:
    """Names of ``package``'s public face, read without importing: its re-exports, else ``__all__``."""
    face = _face(root, package)
    if face:
        return set(face)
    base = root.joinpath(*package.split("."))
    path = base / "__init__.py" if (base / "__init__.py").is_file() else base.with_suffix(".py")
    if not path.is_file():
        return set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets):
            return set(ast.literal_eval(node.value))
    return set()


def _cycles(modules: set[str], imports: list[Import]) -> list[list[str]]:
    """Strongly connected components of more than one module (or a module importing itself): Tarjan."""
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for imp in imports:
        if imp.target in modules:
            graph[imp.source].add(imp.target)
    index, low, on_stack, stack, out, counter = {}, {}, set(), [], [], [0]

    def visit(v: str) -> None:
        work = [(v, iter(sorted(graph[v])))]
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        while work:
            node, it = work[-1]
            advanced = False
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                    advanced = True
                    break
                if w in on_stack:
                    low[node] = min(low[node], index[w])
            if advanced:
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == node:
                        break
                if len(comp) > 1 or node in graph[node]:
                    out.append(sorted(comp))

    for m in sorted(modules):
        if m not in index:
            visit(m)
    return out


def violations(root: Path) -> list[str]:
    """Every broken layering rule under ``root``, one line each (empty when the tree is clean)."""
    modules, imports = scan(root)
    found = []
    for imp in imports:
        src, dst = stage(imp.source), stage(imp.target)
        where = f"{imp.source}:{imp.line} imports {imp.target}"
        if src == "cchp.core" and dst != "cchp.core":
            found.append(f"{where}: the kernel imports nothing else of the toolkit")
        elif LAYERS[dst] > LAYERS[src]:
            found.append(f"{where}: {src} may not import from {dst}, a layer above it")
        if src == dst or dst == "top":
            continue
        if dst == "cchp.core":
            public = _static_public(root, imp.target) | _static_public(root, "cchp.core")
        else:
            public = _static_public(root, dst)
        # ``from x import name`` takes names; ``import x.mod`` / ``from x import mod`` takes the module itself
        names = imp.names or (imp.target.rsplit(".", 1)[-1],)
        for name in names:
            if name not in public:
                found.append(f"{where} name {name!r}: not in the public face of {dst}")
    for pkg in sorted(m for m in modules if _is_module(root, m) and (root.joinpath(*m.split(".")) / "__init__.py").is_file()):
        for name, module in sorted(_face(root, pkg).items()):
            if _is_module(root, f"{pkg}.{name}") and module != pkg:  # ``from pkg import name``: the submodule
                found.append(f"{pkg}: public name {name!r} is also a submodule's name (importing the submodule hides it)")
    for comp in _cycles(modules, imports):
        found.append("import cycle: " + " -> ".join(comp))
    return found + _model_side(root, modules, imports)


def _model_side(root: Path, modules: set[str], imports: list[Import]) -> list[str]:
    """The model side's own rules: nothing loose at ``cchp/``'s root, packages in MODEL_ORDER, no cycle
    between packages."""
    found = []
    for m in sorted(modules):
        if stage(m) == "cchp" and m != "cchp" and model_package(m) is None:
            found.append(f"{m}: cchp/ holds at its root only core/, cli.py, __init__.py and the packages of "
                         f"the model side ({', '.join(p.split('.')[1] for p in MODEL_ORDER)})")
    packages = {p for p in map(model_package, modules) if p}
    for imp in imports:
        src, dst = model_package(imp.source), model_package(imp.target)
        if src and dst and src != dst and MODEL_ORDER.index(dst) > MODEL_ORDER.index(src):
            found.append(f"{imp.source}:{imp.line} imports {imp.target}: {src} may not import from {dst}, "
                         "a package above it")
    package_imports = [Import(model_package(i.source), model_package(i.target), (), i.line) for i in imports
                       if model_package(i.source) and model_package(i.target)
                       and model_package(i.source) != model_package(i.target)]
    for comp in _cycles(packages, package_imports):
        found.append("package cycle: " + " -> ".join(comp))
    return found


def test_the_toolkit_keeps_its_layers():
    assert violations(ROOT) == []


def test_every_public_name_resolves():
    import importlib

    for package in ("cchp.core", "collect", "collect.synth", "collect.detectors", "annotate", "annotate.review",
                    "quality", "cchp", "cchp.sim", "cchp.demo", "cchp.live", "cchp.checkpoint", "cchp.robot",
                    "cchp.features", "cchp.data", "cchp.model", "cchp.evaluation", "cchp.policy"):
        mod = importlib.import_module(package)
        assert list(mod.__all__) == sorted(mod.__all__), package
        for name in mod.__all__:
            assert getattr(mod, name) is not None, f"{package}.{name}"
        with pytest.raises(AttributeError):
            getattr(mod, "no_such_name")


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        path = tmp_path / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(textwrap.dedent(text))
    for pkg in PACKAGES:
        (tmp_path / pkg).mkdir(exist_ok=True)
        (tmp_path / pkg / "__init__.py").touch()
    return tmp_path


CLEAN = {
    "cchp/core/__init__.py": "",
    "cchp/core/errors.py": "__all__ = ['DataError']\nclass DataError(Exception): pass\n",
    "collect/__init__.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from collect.io import read as read\n",
    "collect/io.py": "from cchp.core.errors import DataError\ndef read(): pass\ndef _private(): pass\n",
    "annotate/__init__.py": "",
    "annotate/derive.py": "from collect.io import read\n",
}


def test_a_clean_scratch_tree_passes(tmp_path):
    assert violations(_tree(tmp_path, CLEAN)) == []


def test_an_import_back_up_fails(tmp_path):
    root = _tree(tmp_path, {**CLEAN, "collect/io.py": "def read():\n    from annotate.derive import x\n"})
    assert violations(root) == ["collect.io:2 imports annotate.derive: collect may not import from annotate, "
                                "a layer above it",
                                "collect.io:2 imports annotate.derive name 'x': not in the public face of annotate",
                                "import cycle: annotate.derive -> collect.io"]


def test_the_kernel_importing_a_stage_fails(tmp_path):
    root = _tree(tmp_path, {**CLEAN, "cchp/core/errors.py": "import collect.io\n"})
    assert any("the kernel imports nothing else" in v for v in violations(root))


def test_a_cycle_inside_a_stage_fails_even_through_a_function_local_import(tmp_path):
    root = _tree(tmp_path, {**CLEAN, "cchp/model/__init__.py": "", "cchp/model/net.py": "from cchp.model.fit import fit\n",
                            "cchp/model/fit.py": "def fit():\n    from cchp.model.net import Net\n"})
    assert violations(root) == ["import cycle: cchp.model.fit -> cchp.model.net"]


def test_a_model_package_importing_one_above_it_fails(tmp_path):
    root = _tree(tmp_path, {**CLEAN, "cchp/sim/__init__.py": "", "cchp/live/__init__.py": "",
                            "cchp/sim/cli.py": "def run():\n    from cchp.live.cli import check\n",
                            "cchp/live/cli.py": "def check(): pass\n"})
    assert violations(root) == ["cchp.sim.cli:2 imports cchp.live.cli: cchp.sim may not import from cchp.live, "
                                "a package above it"]


def test_a_cycle_between_packages_fails(tmp_path):
    root = _tree(tmp_path, {**CLEAN, "cchp/sim/__init__.py": "", "cchp/live/__init__.py": "",
                            "cchp/sim/a.py": "from cchp.live.b import x\n", "cchp/live/b.py": "x = 1\n",
                            "cchp/live/c.py": "from cchp.sim.d import y\n", "cchp/sim/d.py": "y = 1\n"})
    found = violations(root)
    assert "package cycle: cchp.live -> cchp.sim" in found and not any(v.startswith("import cycle") for v in found)


def test_a_loose_module_at_the_root_of_cchp_fails(tmp_path):
    root = _tree(tmp_path, {**CLEAN, "cchp/evaluate.py": "x = 1\n"})
    assert violations(root) == ["cchp.evaluate: cchp/ holds at its root only core/, cli.py, __init__.py and the packages "
                                "of the model side (features, model, checkpoint, data, training, evaluation, policy, "
                                "robot, sim, live)"]


def test_a_public_name_hidden_by_a_submodule_fails(tmp_path):
    face = CLEAN["collect/__init__.py"] + "    from collect.other import io as io\n"
    root = _tree(tmp_path, {**CLEAN, "collect/__init__.py": face,
                            "collect/other.py": "io = 1\n"})
    assert violations(root) == ["collect: public name 'io' is also a submodule's name (importing the submodule hides it)"]


def test_a_private_cross_stage_name_fails(tmp_path):
    root = _tree(tmp_path, {**CLEAN, "annotate/derive.py": "from collect.io import _private\n"})
    assert violations(root) == ["annotate.derive:1 imports collect.io name '_private': "
                                "not in the public face of collect"]


def test_loading_a_checkpoint_needs_neither_the_data_module_nor_annotate():
    import subprocess
    import sys

    code = ("import sys\nfrom cchp.checkpoint import load_model\n"
            "for name in ('default', 'ranp-default', 'lstm-default', 'mc-default'):\n    load_model(name)\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('annotate', 'quality', 'collect')\n"
            "             or m.startswith(('cchp.data', 'cchp.training', 'cchp.evaluation'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
