"""The demo's claims: every claim of the paper beside the run's figure, interval and the paper's, met or not."""

import importlib.util
import pathlib

import numpy as np
import pytest

from cchp.demo import paired as pd
from cchp.demo.claims import claims, study_claims, table_claims
from cchp.demo.paper import TABLE_I, noise_added
from cchp.demo.report import claims_lead, provenance, render_html, results

_spec = importlib.util.spec_from_file_location("claims_demo_summaries",
                                               pathlib.Path(__file__).with_name("demo_summaries.py"))
_fx = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_fx)
PAPER, fixture_run, study_doc, table = _fx.PAPER, _fx.fixture_run, _fx.study_doc, _fx.table

NEW6 = "Table I, New user (6 context clips)"


def _by_claim(rows):
    return {c["claim"]: c for c in (r.to_dict() if hasattr(r, "to_dict") else r for r in rows)}


def test_the_fixture_is_the_papers_table():
    assert {m: [TABLE_I[m][s] for s in _fx.SETTINGS] for m in TABLE_I} == PAPER
    assert noise_added("cchp") == pytest.approx((np.sqrt(4.4 ** 2 - 3.7 ** 2), np.sqrt(8.585 ** 2 - 5.776 ** 2)))


def test_the_papers_own_table_meets_its_claims_but_robustness_against_the_lstm():
    rows = _by_claim(table_claims(table(PAPER), "eval"))
    assert len(rows) == 11
    met = {c: r["met"] for c, r in rows.items()}
    # the paper's Noisy column: CCHP adds 6.35 deg/s of rotation error, the LSTM 6.02
    assert met.pop("Table I, Noisy (6 context clips): CCHP's added error at most the LSTM's") is False
    assert met.pop("Table I, Noisy (6 context clips): CCHP's added error at most the lab ridge's") is None
    assert met.pop("fig:cumulative_error: CCHP's top-10 % cumulative rotation error (5 s) below MC's") is None
    assert all(v is True for v in met.values()), met
    ratio = rows[f"{NEW6}: CCHP / MC translational error"]
    assert ratio["paper"].startswith("0.93") and ratio["run"].startswith("0.93")
    assert all(r["interval"] == "n/a" and r["resolved"] is None for r in rows.values())  # no per-target errors


def test_a_worse_cchp_fails_and_a_missing_row_has_no_figure():
    cells = {m: list(cs) for m, cs in PAPER.items()}
    cells["cchp"][2] = (4.3, 6.0)  # new user: translation better than MC (4.4) but ratio 0.98 > 0.93
    del cells["lstm"]
    rows = _by_claim(table_claims(table(cells), "eval"))
    assert rows[f"{NEW6}: CCHP below MC"]["met"] is True
    assert rows[f"{NEW6}: CCHP / MC translational error"]["met"] is False
    assert rows[f"{NEW6}: CCHP below the LSTM"]["met"] is None
    cells["cchp"][3] = (6.0, 8.0)  # noisy: CCHP now adds (4.8, 5.8), MC (3.8, 9.0)
    row = _by_claim(table_claims(table(cells), "eval"))["Table I, Noisy (6 context clips): CCHP's added error at most MC's"]
    assert row["met"] is False and row["line"].startswith("NOT MET: ")


def test_per_target_errors_give_intervals_the_five_minute_rows_and_the_lab_ridge():
    long = {"cchp": (4.5, 7.0), "mc": (4.4, 8.499), "lstm": (4.5, 12.328), "ranp": (4.6, 7.2)}
    paired = _fx.paired_summary(PAPER, {m: (c, PAPER[m][0], PAPER[m][3]) for m, c in long.items()})
    rows = _by_claim(table_claims(table(PAPER, long=long), "eval_release", paired))
    assert len(rows) == 19
    assert rows["Table I, New user (32 context clips): CCHP below MC"]["met"] is False
    assert rows["Table I, New user (32 context clips): CCHP / MC translational error"]["run"].startswith("1.02")
    beat = rows[f"{NEW6}: CCHP below MC"]
    assert beat["run"] == "(4.10, 6.83) vs (4.40, 8.50)"  # the per-target sums add up to the table's cells
    assert beat["interval"].startswith("CCHP - MC: trans -0.30 [") and beat["resolved"] in (True, False)
    ridge = rows["Table I, Noisy (6 context clips): CCHP's added error at most the lab ridge's"]
    assert ridge["met"] is False and "CCHP - the lab ridge" in ridge["interval"]  # the ridge adds (1.3, 2.5)
    assert rows["Table I, Noisy (32 context clips): CCHP's added error at most the lab ridge's"]["met"] is None
    cum = rows["fig:cumulative_error: CCHP's top-10 % cumulative rotation error (5 s) below MC's"]
    assert cum["met"] is True and cum["resolved"] is True


def test_a_family_where_cchp_adds_more_fails_the_noise_claim():
    paired = _fx.paired_summary(PAPER, {})
    noisy = paired["sizes"]["6"]["noisy"]
    for i, u in enumerate(noisy["users"]):
        if u == "U02":  # mirror: CCHP's noisy errors tripled
            noisy["sums"]["cchp"][i] = [3 * v if j < 2 else v for j, v in enumerate(noisy["sums"]["cchp"][i])]
    row = _by_claim(table_claims(table(PAPER), "eval_release", paired))[
        "Table I, Noisy (6 context clips): CCHP's added error at most RANP's"]
    assert row["met"] is False and "not in families mirror" in row["run"]


def test_an_interval_across_the_boundary_says_not_resolved():
    cells = {m: list(cs) for m, cs in PAPER.items()}
    cells["ranp"][2] = (4.12, 6.85)  # RANP a hair worse than CCHP in New user
    rows = _by_claim(table_claims(table(cells), "eval_release", _fx.paired_summary(cells, {})))
    row = rows[f"{NEW6}: CCHP below RANP"]
    assert row["met"] is True and row["resolved"] is False and row["verdict"] == "met, not resolved"


def test_paired_differences_resample_within_users():
    users = ["a"] * 3 + ["b"] * 5
    idx = pd.resample(users, draws=50, seed=1)
    assert idx.shape == (50, 8) and np.all(idx[:, :3] < 3) and np.all(idx[:, 3:] >= 3)
    a = np.array(_fx.clip_sums((2.0, 4.0), ["a", "b"], per_user=4))
    b = np.array(_fx.clip_sums((3.0, 5.0), ["a", "b"], per_user=4, seed=3))
    d = pd.difference(a, b, pd.resample(["a"] * 4 + ["b"] * 4))
    assert [x["value"] for x in d] == pytest.approx([-1.0, -1.0]) and all(x["lo"] <= x["value"] <= x["hi"] for x in d)
    assert pd.noise_added(np.array([3.0, 5.0]), np.array([5.0, 4.0])).tolist() == pytest.approx([4.0, -3.0])


@pytest.mark.parametrize("n_users,n_tasks,ratio,met", [(8, 3, 0.5, True), (3, 2, 0.5, False), (8, 3, 0.8, False)])
def test_effort_claims_need_the_ratio_the_test_and_the_size(n_users, n_tasks, ratio, met):
    rows = study_claims(study_doc(n_users, n_tasks, ratio), "study")
    assert [c.claim for c in rows] == [f"User study (fig:traj_effort): CCHP {m} effort / MC"
                                       for m in ("distance", "rotation", "time")]
    distance, rotation, time = rows
    assert distance.met is met and time.met is met
    assert rotation.met is (n_users >= 8 and n_tasks >= 3)  # rotation needs less effort, not 0.6 x
    assert "t-test p = " in time.run and "Wilcoxon p = " in time.run and f"{n_users} x {n_tasks}" in time.run
    assert time.interval.startswith("[")


def test_claims_prefer_the_released_table_and_name_the_models(tmp_path):
    ctx = fixture_run(tmp_path)
    doc = claims({n: r["summary"] for n, r in ctx.done.items()})
    assert doc["sources"] == {"table": "eval_release", "paired": "paired", "study": "study"}
    assert doc["about"]["study"] == "cchp-default against mc-default"
    res = results(ctx, 2.0)["claims"]
    assert "released models (v9, 1 January 2027)" in res["about"]["eval_release"]
    assert "20000 steps" in res["about"]["eval_release"]
    verdicts = {c["claim"]: c["met"] for c in res["claims"]}
    assert verdicts.pop("Table II: participants find that CCHP understands them and collaborates better") is None
    assert sum(v is False for v in verdicts.values()) == 3  # the LSTM (6 and 32 clips), the fixture's lab ridge
    assert claims_lead(res).startswith(f"{sum(v is True for v in verdicts.values())} of {len(res['claims'])} claims met")
    no_release = claims({n: r["summary"] for n, r in fixture_run(tmp_path, with_release=False).done.items()})
    assert no_release["sources"]["table"] == "eval" and no_release["sources"]["paired"] is None
    assert not all(c["met"] for c in no_release["claims"])


def test_a_resumed_run_reports_the_whole_pipelines_time(tmp_path):
    ctx = fixture_run(tmp_path, skipped=True)  # every stage kept from an earlier run
    prov = provenance(ctx, 10.7)
    expected = sum(r["wall_s"] for r in ctx.done.values())
    assert prov["wall_total_s"] == pytest.approx(expected) and expected > 100
    assert prov["wall_this_run_s"] == pytest.approx(10.7)
    page = render_html(ctx, results(ctx, 10.7))
    assert f"total wall time {expected:.1f} s" in page and "this invocation 10.7 s" in page
    assert "cchp 5.8 at step 10 -&gt; 4.9 at step 30" in page  # the short trainings' proof that they learn
