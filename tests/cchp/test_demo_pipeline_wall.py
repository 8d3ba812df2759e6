"""The demo's whole-pipeline time: the sum of the stages' recorded wall times, kept stages included."""

import time

import pytest

from cchp.demo.runner import RunContext, Stage, pipeline_wall_s, run_stages


def _stages():
    def run(ctx, work):
        time.sleep(0.05)
        return {"ok": True}

    return [Stage("a", "A", run), Stage("b", "B", run, ("a",))]


def test_a_resumed_run_keeps_the_recorded_times(tmp_path):
    first = run_stages(_stages(), RunContext(tmp_path, {"seed": 0}))
    total = pipeline_wall_s(first)
    assert total == pytest.approx(sum(r["wall_s"] for r in first.values())) and total >= 0.1
    again = run_stages(_stages(), RunContext(tmp_path, {"seed": 0}))
    assert all(r["skipped"] for r in again.values())
    assert pipeline_wall_s(again) == pytest.approx(total)  # not the near-zero time of the resumed invocation


def test_a_record_without_a_time_counts_zero():
    assert pipeline_wall_s({"a": {"wall_s": 2.5}, "b": {}}) == 2.5
