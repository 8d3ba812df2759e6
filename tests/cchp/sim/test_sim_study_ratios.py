"""The study's effort ratios: paired by (user, task), CIs by users, tests over users; the CLI at 8 users x 3 tasks."""

import json

import numpy as np
import pytest
import scipy.stats

from cchp.core.errors import DataError
from cchp.sim.study import RATIO_METRICS, effort_ratios


def _episodes(n_users=8, n_tasks=3, ratio=0.5, seed=0):
    """CCHP ("a") needs ``ratio`` times MC's ("b") effort, with noise; MC fails every third task."""
    rng = np.random.default_rng(seed)
    a, b = [], []
    for u in range(n_users):
        for t in range(n_tasks):
            base = {"hand_translation_m": rng.uniform(1.0, 2.0), "hand_rotation_deg": rng.uniform(500, 900),
                    "time_s": rng.uniform(40, 70)}
            b.append({"user": f"U{u:02d}", "task": t, "success": t % 3 != 2, **base})
            a.append({"user": f"U{u:02d}", "task": t, "success": True,
                      **{k: v * ratio * rng.uniform(0.8, 1.2) for k, v in base.items()}})
    return {"cchp": a, "mc": b}


def test_effort_ratios_pair_by_user_and_task_and_test_over_users():
    eps = _episodes()
    r = effort_ratios(eps, ["cchp", "mc"], seed=0, n_boot=2000)
    assert set(r) == set(RATIO_METRICS)
    d = r["time_s"]
    a = np.array([e["time_s"] for e in eps["cchp"]])
    b = np.array([e["time_s"] for e in eps["mc"]])
    assert d["ratio"] == pytest.approx(a.mean() / b.mean()) and 0.4 < d["ratio"] < 0.6
    assert d["ci"][0] < d["ratio"] < d["ci"][1] and d["n_pairs"] == 24 and d["n_groups"] == 8
    ua, ub = a.reshape(8, 3).mean(1), b.reshape(8, 3).mean(1)  # the users' means: the paper's unit
    ref_t = scipy.stats.ttest_rel(ua, ub)
    assert d["ttest"]["statistic"] == pytest.approx(ref_t.statistic) and d["ttest"]["df"] == 7
    assert d["ttest"]["pvalue"] == pytest.approx(ref_t.pvalue) and d["ttest"]["pvalue"] < 0.05
    assert d["wilcoxon"]["pvalue"] == pytest.approx(scipy.stats.wilcoxon(ua, ub).pvalue) == 2 / 256
    s = r["success"]
    assert s["ratio"] == pytest.approx(1.0 / (16 / 24)) and s["geomean"] is None  # 0/1 values: no pair ratios
    # the order of the episodes does not matter, only (user, task)
    shuffled = {"cchp": eps["cchp"][::-1], "mc": eps["mc"]}
    assert effort_ratios(shuffled, ["cchp", "mc"], seed=0, n_boot=2000) == r


def test_equal_policies_give_ratio_one_and_no_evidence():
    eps = _episodes(ratio=1.0)
    eps["cchp"] = [dict(e) for e in eps["mc"]]
    r = effort_ratios(eps, ["cchp", "mc"], n_boot=200)
    assert r["time_s"]["ratio"] == 1.0 and r["time_s"]["ci"] == [1.0, 1.0]
    assert np.isnan(r["time_s"]["ttest"]["pvalue"]) and np.isnan(r["time_s"]["wilcoxon"]["pvalue"])


def test_effort_ratios_need_shared_episodes():
    eps = _episodes(n_users=2, n_tasks=1)
    eps["cchp"] = [dict(e, task=9) for e in eps["cchp"]]
    with pytest.raises(DataError, match="share no"):
        effort_ratios(eps, ["cchp", "mc"])


def test_cli_study_runs_8_users_by_3_tasks_and_writes_the_ratios(cli, tmp_path):
    """The claim's size is accepted end to end (tiny timeout: the statistics' plumbing, not the effort)."""
    r = cli("study", "--checkpoint", "mc-context", "--users", 8, "--tasks", 3, "--timeout", 0.1,
            "--context-clips", 1, "--population-users", 1, "-o", tmp_path, timeout=300)
    assert r.code == 0, r.err
    doc = json.loads((tmp_path / "study.json").read_text())
    assert doc["config"]["n_users"] == 8 and doc["config"]["n_tasks"] == 3
    assert all(len(v) == 24 for v in doc["episodes"].values())
    ratios = doc["summary"]["effort_ratios"]
    assert ratios["time_s"]["n_pairs"] == 24 and ratios["time_s"]["n_groups"] == 8
    assert ratios["time_s"]["ttest"]["df"] == 7 and ratios["time_s"]["wilcoxon"]["n"] == 8
    assert doc["checkpoints"]["test"] == "mc-context" and "population" in doc["checkpoints"]["baseline"]
    assert "effort ratio" in r.out and "Wilcoxon" in r.out
