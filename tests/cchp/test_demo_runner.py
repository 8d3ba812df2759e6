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


def _record(name: str, work, ctx, needs=("first",)) -> dict:
    import os

    print(f"stage {name} says hello")  # a pooled stage's output goes to its stage.log
    (work / "out.txt").write_text(name)
    return {"name": name, "pid": os.getpid(), "upstream": [ctx.summary(n)["name"] for n in needs]}


def _first(ctx, work):
    return _record("first", work, ctx, ())


def _left(ctx, work):
    return _record("left", work, ctx)


def _right(ctx, work):
    return _record("right", work, ctx)


def _last(ctx, work):
    return _record("last", work, ctx, ("left", "right"))


def _broken(ctx, work):
    raise DataError("right broke")


def _dag(right=_right):
    return [Stage("first", "First", _first, alone=True), Stage("left", "Left", _left, ("first",)),
            Stage("right", "Right", right, ("first",)), Stage("last", "Last", _last, ("left", "right"))]


def test_two_workers_run_the_same_stages_with_the_same_outputs(tmp_path):
    import os

    one = run_stages(_dag(), RunContext(tmp_path / "one", {"seed": 0}))
    two = run_stages(_dag(), RunContext(tmp_path / "two", {"seed": 0}, workers=2))
    assert list(two) == list(one) == ["first", "left", "right", "last"]  # the list's order, whatever finished first
    strip = lambda d: {n: {k: v for k, v in r["summary"].items() if k != "pid"} for n, r in d.items()}  # noqa: E731
    assert strip(two) == strip(one) and [r["key"] for r in two.values()] == [r["key"] for r in one.values()]
    assert two["first"]["summary"]["pid"] == os.getpid()  # an `alone` stage runs in the demo's process
    assert {two[n]["summary"]["pid"] for n in ("left", "right", "last")}.isdisjoint({os.getpid()})
    assert "stage left says hello" in (tmp_path / "two" / "left" / "stage.log").read_text()
    again = run_stages(_dag(), RunContext(tmp_path / "two", {"seed": 0}, workers=2))
    assert all(r["skipped"] for r in again.values())


def test_a_failed_worker_stage_names_its_log_and_resumes(tmp_path):
    with pytest.raises(StageFailed, match=r"stage 'right' failed: right broke \(its output: .*stage.log\)"):
        run_stages(_dag(right=_broken), RunContext(tmp_path, {"seed": 0}, workers=2))
    assert (tmp_path / "first" / "stage.json").exists() and not (tmp_path / "right").exists()
    done = run_stages(_dag(), RunContext(tmp_path, {"seed": 0}, workers=2))
    assert done["first"]["skipped"] and not done["right"]["skipped"] and not done["last"]["skipped"]
