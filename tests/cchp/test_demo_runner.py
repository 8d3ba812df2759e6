"""The demo's resumable stage runner: skips finished stages, never trusts a half-written one."""

import json

import pytest

from cchp.demo.runner import RunContext, Stage, StageFailed, run_stages
from cchp.core.errors import DataError


def _stages(calls, fail_at=None):
    def make(name):
        def run(ctx, work):
            calls.append(name)
            (work / "out.txt").write_text(name)
            if name == fail_at:
                raise DataError(f"{name} broke")
            return {"name": name, "upstream": [ctx.summary(n)["name"] for n in ctx.done]}
        return run

    return [Stage("a", "A", make("a")), Stage("b", "B", make("b"), ("a",)), Stage("c", "C", make("c"), ("b",))]


def test_runs_all_then_skips_all(tmp_path):
    calls = []
    done = run_stages(_stages(calls), RunContext(tmp_path, {"seed": 0}))
    assert calls == ["a", "b", "c"] and not any(r["skipped"] for r in done.values())
    assert (tmp_path / "c" / "out.txt").read_text() == "c"
    assert json.loads((tmp_path / "b" / "stage.json").read_text())["summary"]["upstream"] == ["a"]
    calls.clear()
    done = run_stages(_stages(calls), RunContext(tmp_path, {"seed": 0}))
    assert calls == [] and all(r["skipped"] for r in done.values())


def test_failed_stage_leaves_no_trusted_output_and_resumes(tmp_path):
    calls = []
    with pytest.raises(StageFailed, match="stage 'b' failed: b broke"):
        run_stages(_stages(calls, fail_at="b"), RunContext(tmp_path, {"seed": 0}))
    assert (tmp_path / "a" / "stage.json").exists()
    assert not (tmp_path / "b").exists()  # only the hidden partial folder holds b's output
    calls.clear()
    run_stages(_stages(calls), RunContext(tmp_path, {"seed": 0}))
    assert calls == ["b", "c"]
    assert not list(tmp_path.glob(".*.partial"))


def test_changed_config_reruns(tmp_path):
    calls = []
    run_stages(_stages(calls), RunContext(tmp_path, {"seed": 0}))
    calls.clear()
    run_stages(_stages(calls), RunContext(tmp_path, {"seed": 1}))
    assert calls == ["a", "b", "c"]


def test_changed_code_reruns(tmp_path, monkeypatch):
    from cchp.demo import runner

    calls = []
    run_stages(_stages(calls), RunContext(tmp_path, {"seed": 0}))
    calls.clear()
    monkeypatch.setattr(runner, "code_fingerprint", lambda: "0123456789abcdef")
    run_stages(_stages(calls), RunContext(tmp_path, {"seed": 0}))
    assert calls == ["a", "b", "c"]


def test_code_fingerprint_covers_the_sources():
    from cchp.demo.runner import code_fingerprint

    fp = code_fingerprint()
    assert len(fp) == 16 and int(fp, 16) >= 0 and code_fingerprint() == fp
