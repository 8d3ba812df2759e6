"""Fixtures every test folder can use: the command line in a subprocess, and a digest of files."""

from __future__ import annotations

import hashlib
import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest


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
