"""cchp.core.files: atomic writes keep the old file on failure and give a plain write's permissions."""

import json
import os
import stat

import pytest

from cchp.core.errors import DataError
from cchp.core.files import atomic_open, atomic_write_bytes, atomic_write_json, read_json


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_atomic_write_has_the_mode_of_a_plain_write(tmp_path, umask):
    old = os.umask(umask)
    try:
        plain = tmp_path / "plain.bin"
        plain.write_bytes(b"x")
        atomic_write_bytes(tmp_path / "atomic.bin", b"x")
    finally:
        os.umask(old)
    assert _mode(tmp_path / "atomic.bin") == _mode(plain) == 0o666 & ~umask


def test_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "m.json"
    atomic_write_json(target, {"a": 1})
    with pytest.raises(RuntimeError):
        with atomic_open(target) as f:
            f.write(b"half")
            raise RuntimeError("killed")
    assert json.loads(target.read_text()) == {"a": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json"]


def test_atomic_write_json_is_strict(tmp_path):
    with pytest.raises(ValueError):
        atomic_write_json(tmp_path / "x.json", {"a": float("nan")})
    assert not (tmp_path / "x.json").exists()


def test_read_json_errors_name_the_file(tmp_path):
    with pytest.raises(DataError, match="box model file not found"):
        read_json(tmp_path / "nope.json", "box model")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(DataError, match="cannot read calibration"):
        read_json(tmp_path / "bad.json", "calibration")
