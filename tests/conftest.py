"""Fixtures every test folder can use: the command line in a subprocess, and a digest of files; and how the
tests share the machine's two cores.

``make test`` runs the tests in two pytest-xdist workers (``-n auto --maxprocesses 2``), a test file at a time
in file order (``--dist loadfile --no-loadscope-reorder`` in pyproject.toml), so a module-scoped fixture is built
once and a module's tests keep their order. Each worker, and every command a test starts from it, uses one
thread for torch, OpenMP and BLAS (unless the environment says otherwise), so the two workers share the two
cores instead of each asking for both; a test that sets a thread count itself (``--threads``,
``torch.set_num_threads``) still gets it. A test marked ``realtime`` (paced by the wall clock) runs with no
other test beside it, at the start of the run (:func:`pytest_runtest_protocol`).
"""

from __future__ import annotations

import fcntl
import hashlib
import importlib.util
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

if os.environ.get("PYTEST_XDIST_WORKER"):  # set by pytest-xdist in its workers, before this file is imported
    for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_var, "1")
    if "torch" in sys.modules and os.environ["OMP_NUM_THREADS"] == "1":
        sys.modules["torch"].set_num_threads(1)


_LOCKS = pytest.StashKey[str]()


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node):
    """xdist, in the controller: every worker gets one folder for the two lock files of pytest_runtest_protocol."""
    config = node.config
    if _LOCKS not in config.stash:
        folder = tempfile.mkdtemp(prefix="cchp-tests-")
        for name in ("gate", "turn"):
            Path(folder, name).touch()
        config.stash[_LOCKS] = folder
        config.add_cleanup(lambda: shutil.rmtree(folder, ignore_errors=True))
    node.workerinput["cchp_locks"] = config.stash[_LOCKS]


@pytest.hookimpl(trylast=True)
def pytest_collection_modifyitems(config, items):
    """In an xdist worker: the ``realtime`` test files first (in file order), so that the two workers run them
    one after the other at the start instead of one of them waiting for a long test of the other later on."""
    if "cchp_locks" in getattr(config, "workerinput", {}):
        items.sort(key=lambda item: item.get_closest_marker("realtime") is None)  # stable: file order kept


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """In an xdist worker: a ``realtime`` test (set-up, call and tear-down) holds ``turn`` exclusively, any other
    test shares it, so a test paced by the wall clock runs as it would alone, not beside a training on the other
    worker. A realtime test waiting for its turn holds ``gate``, which a test must pass to share ``turn``: no new
    test starts beside the one it waits for."""
    folder = getattr(item.config, "workerinput", {}).get("cchp_locks")
    if folder is None:
        return (yield)
    with open(Path(folder, "gate"), "rb") as gate, open(Path(folder, "turn"), "rb") as turn:
        if item.get_closest_marker("realtime"):
            fcntl.flock(gate, fcntl.LOCK_EX)
            fcntl.flock(turn, fcntl.LOCK_EX)
        else:
            fcntl.flock(gate, fcntl.LOCK_SH)
            fcntl.flock(turn, fcntl.LOCK_SH)
            fcntl.flock(gate, fcntl.LOCK_UN)
        try:
            return (yield)
        finally:
            fcntl.flock(turn, fcntl.LOCK_UN)
            fcntl.flock(gate, fcntl.LOCK_UN)


class CliResult:
    """Exit code, stdout and stderr of one ``cchp`` run."""

    def __init__(self, proc: subprocess.CompletedProcess) -> None:
        self.code, self.out, self.err = proc.returncode, proc.stdout, proc.stderr

    @property
    def err_lines(self) -> list[str]:
        return [ln for ln in self.err.splitlines() if ln.strip()]


@pytest.fixture
def cli():
    """``cli(*args, timeout=120) -> CliResult``: run ``python -m cchp.cli ARGS`` in a subprocess."""

    def run(*args, timeout: float = 120.0) -> CliResult:
        proc = subprocess.run([sys.executable, "-m", "cchp.cli", *map(str, args)], capture_output=True, text=True,
                              timeout=timeout)
        return CliResult(proc)

    return run


@pytest.fixture
def digest():
    """``digest(path) -> {relative path: sha256}`` of a file or of every file below a folder."""

    def of(path: Path) -> dict[str, str]:
        path = Path(path)
        files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
        return {str(p.relative_to(path.parent if path.is_file() else path)): hashlib.sha256(p.read_bytes()).hexdigest()
                for p in files}

    return of


def _helper_module(name: str):
    spec = importlib.util.spec_from_file_location(f"cchp_tests_{name}", Path(__file__).with_name(f"{name}.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _browser_module():
    return _helper_module("browser")


@pytest.fixture(scope="session")
def foxglove_client():
    """``tests/foxglove_client.py``: ``Client(url, topics)``, a Foxglove WebSocket client thread."""
    return _helper_module("foxglove_client")


@pytest.fixture(scope="session")
def browser():
    """``tests/browser.py``: headless Chromium (``browser.Page``); skips without one (``make chromium`` installs it)."""
    mod = _browser_module()
    path = mod.chromium()
    if path is None:
        pytest.skip("no chromium on PATH: `make chromium` installs Debian's package (as root with apt-get)")
    mod.PATH = path
    return mod
