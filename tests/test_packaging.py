"""SciPy (and so filterpy) must stay out of the runtime dependency tree (docs/architecture.md)."""

from importlib.metadata import PackageNotFoundError, distribution

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name


def _runtime_closure(root: str) -> set[str]:
    seen: set[str] = set()
    todo = [root]
    while todo:
        name = canonicalize_name(todo.pop())
        if name in seen:
            continue
        seen.add(name)
        try:
            reqs = distribution(name).requires or []
        except PackageNotFoundError:
            continue
        for text in reqs:
            req = Requirement(text)
            if req.marker is not None and not req.marker.evaluate({"extra": ""}):
                continue  # extras (test, bench) and other-platform requirements
            todo.append(req.name)
    return seen


def test_no_scipy_in_runtime_tree():
    closure = _runtime_closure("cobot-handling")
    assert "torch" in closure and "numpy" in closure  # the walk really reads the installed metadata
    assert "scipy" not in closure
    assert "filterpy" not in closure
