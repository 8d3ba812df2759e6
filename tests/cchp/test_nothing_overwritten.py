"""Nothing a user made is replaced silently, and every option is checked before anything is written.

Each command runs as a user runs it (a subprocess): exit code, one line on stderr, inputs unchanged.
"""

import importlib.util
import pathlib

_spec = importlib.util.spec_from_file_location("overwrite_toy_clips", pathlib.Path(__file__).with_name("toy_clips.py"))
toy = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(toy)


def test_train_refuses_an_existing_checkpoint_without_resume(tmp_path, cli, digest):
    root, _ = toy.make_dataset(tmp_path / "ds", n_users=2, clips_per_user=6, n=30)
    other = tmp_path / "other.pt"
    other.write_bytes(b"a checkpoint of another run")
    before = digest(tmp_path)
    r = cli("train", root, "--split", "toy", "--model", "mc", "-o", other)
    assert r.code == 1 and len(r.err_lines) == 1 and "Traceback" not in r.err, r.err
    assert f"{other} exists" in r.err and "--resume" in r.err and "new path" in r.err
    assert digest(tmp_path) == before
    r = cli("train", root, "--split", "toy", "--model", "mc", "-o", tmp_path / "new.pt")
    assert r.code == 0 and (tmp_path / "new.pt").exists(), r.err


def test_write_protocol_refuses_an_existing_file(tmp_path, cli, digest):
    mine = tmp_path / "protocol.json"
    mine.write_text('{"my": "own protocol"}')
    before = digest(tmp_path)
    r = cli("context", "new-user", "--write-protocol", "-o", mine)
    assert r.code == 1 and len(r.err_lines) == 1, r.err
    assert f"{mine} exists" in r.err and "Traceback" not in r.err
    assert digest(tmp_path) == before
    r = cli("context", "new-user", "--write-protocol", "-o", tmp_path / "new.json")
    assert r.code == 0 and (tmp_path / "new.json").exists(), r.err


def test_live_checks_its_options_before_writing_the_context(tmp_path, cli):
    out = tmp_path / "live" / "s.mcap"
    for args, code, words in ((("--stall-timeout", "5"), 2, "the stall timeout must be in (0, 0.2] s"),
                              (("--max-linear", "5"), 2, "--max-linear must be in (0, 0.5] m/s"),
                              (("--max-seconds", "0"), 2, "--max-seconds must be > 0")):
        r = cli("live", "--simulate", "--no-view", *args, "-o", out)
        assert r.code == code and len(r.err_lines) == 1 and words in r.err and "Traceback" not in r.err, r.err
        assert not (tmp_path / "live").exists() or list((tmp_path / "live").iterdir()) == []
