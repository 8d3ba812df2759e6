"""The demo's claims: the paper's figures beside the run's, met or not; the report's whole-pipeline time."""

import importlib.util
import pathlib

import pytest

from cchp.demo.claims import claims, study_claims, table_claims
from cchp.demo.report import provenance, render_html, results

_spec = importlib.util.spec_from_file_location("claims_demo_summaries",
                                               pathlib.Path(__file__).with_name("demo_summaries.py"))
_fx = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_fx)
PAPER, fixture_run, study_doc, table = _fx.PAPER, _fx.fixture_run, _fx.study_doc, _fx.table


def _by_claim(rows):
    return {c["claim"]: c for c in (r.to_dict() if hasattr(r, "to_dict") else r for r in rows)}


def test_the_papers_own_table_meets_every_table_claim():
    rows = _by_claim(table_claims(table(PAPER), "eval"))
    assert len(rows) == 5 and all(c["met"] is True for c in rows.values())
    ratio = rows["Table I, New user (6 context clips): CCHP / MC translational error"]
    assert ratio["paper"].startswith("0.93") and ratio["run"].startswith("0.93")


def test_a_worse_cchp_fails_and_a_missing_row_has_no_figure():
    cells = {m: list(cs) for m, cs in PAPER.items()}
    cells["cchp"][2] = (4.3, 6.0)  # new user: translation better than MC (4.4) but ratio 0.98 > 0.93
    del cells["lstm"]
    rows = _by_claim(table_claims(table(cells), "eval"))
    assert rows["Table I, New user (6 context clips): CCHP below MC"]["met"] is True
    assert rows["Table I, New user (6 context clips): CCHP / MC translational error"]["met"] is False
    assert rows["Table I, New user (6 context clips): CCHP below LSTM"]["met"] is None
    cells["cchp"][3] = (6.0, 8.0)  # noisy: rotation better, translation worse than MC
    assert _by_claim(table_claims(table(cells), "eval"))["Table I, Noisy: CCHP below MC"]["met"] is False


def test_the_five_minute_context_column_adds_its_claims():
    long = {"cchp": (4.5, 7.0), "mc": (4.4, 8.499), "lstm": (4.5, 12.328)}
    rows = _by_claim(table_claims(table(PAPER, long=long), "eval"))
    assert len(rows) == 8
    assert rows["Table I, New user (32 context clips): CCHP below MC"]["met"] is False
    assert rows["Table I, New user (32 context clips): CCHP / MC translational error"]["run"].startswith("1.02")


@pytest.mark.parametrize("n_users,n_tasks,ratio,met", [(8, 3, 0.5, True), (3, 2, 0.5, False), (8, 3, 0.8, False)])
def test_effort_claims_need_the_ratio_the_test_and_the_size(n_users, n_tasks, ratio, met):
    rows = study_claims(study_doc(n_users, n_tasks, ratio), "study")
    assert [c.claim for c in rows] == [f"User study: CCHP {m} effort / MC" for m in ("distance", "rotation", "time")]
    distance, rotation, time = rows
    assert distance.met is met and time.met is met
    assert rotation.met is (n_users >= 8 and n_tasks >= 3)  # rotation needs less effort, not 0.6 x
    assert "t-test p = " in time.run and "Wilcoxon p = " in time.run and f"{n_users} x {n_tasks}" in time.run


def test_claims_prefer_the_released_table_and_name_the_models(tmp_path):
    ctx = fixture_run(tmp_path)
    doc = claims({n: r["summary"] for n, r in ctx.done.items()})
    assert doc["sources"] == {"table": "eval_release", "study": "study"}
    assert doc["about"]["study"] == "cchp-default against mc-default"
    res = results(ctx, 2.0)["claims"]
    assert "released models" in res["about"]["eval_release"] and "20000 steps" in res["about"]["eval_release"]
    assert all(c["met"] is True for c in res["claims"])  # the paper's table and a half-effort study
    no_release = claims({n: r["summary"] for n, r in fixture_run(tmp_path, with_release=False).done.items()})
    assert no_release["sources"]["table"] == "eval"
    assert not all(c["met"] for c in no_release["claims"])


def test_a_resumed_run_reports_the_whole_pipelines_time(tmp_path):
    ctx = fixture_run(tmp_path, skipped=True)  # every stage kept from an earlier run
    prov = provenance(ctx, 10.7)
    expected = sum(r["wall_s"] for r in ctx.done.values())
    assert prov["wall_total_s"] == pytest.approx(expected) and expected > 100
    assert prov["wall_this_run_s"] == pytest.approx(10.7)
    page = render_html(ctx, results(ctx, 10.7))
    assert f"total wall time {expected:.1f} s" in page and "this invocation 10.7 s" in page
