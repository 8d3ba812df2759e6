"""`cchp demo --quick` end to end: every stage writes its files, results.json holds the whole Table I."""

import json
import re

import pytest

from cchp.cli import main
from cchp.demo.stages import STAGES
from cchp.checkpoint.release import ROWS as RELEASED_ROWS
from cchp.checkpoint.release import release_names


@pytest.fixture(scope="module")
def quick_demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    assert main(["demo", "--quick", "--out", str(out)]) == 0
    return out


def test_every_stage_finished_with_its_files(quick_demo):
    for stage in STAGES:
        record = json.loads((quick_demo / stage.name / "stage.json").read_text())
        assert record["wall_s"] >= 0 and record["summary"]
    assert not list(quick_demo.glob(".*.partial"))
    assert list((quick_demo / "synth" / "recordings").glob("*.mcap"))
    assert (quick_demo / "derive" / "data" / "manifest.json").exists()
    assert (quick_demo / "derive" / "data" / "vetting.json").exists()
    assert (quick_demo / "derive" / "data" / "splits" / "paper.json").exists()
    assert {p.stem for p in (quick_demo / "train" / "models").glob("*.pt")} == set(RELEASED_ROWS)
    assert (quick_demo / "validate" / "cchp" / "sim.mcap").exists()
    assert (quick_demo / "context" / "context" / "manifest.json").exists()
    assert list((quick_demo / "export").glob("*.rrd"))


def test_results_hold_table_one_and_the_rest(quick_demo):
    res = json.loads((quick_demo / "results.json").read_text())
    assert set(res["table1"]["rows"]) == set(RELEASED_ROWS)  # the short trainings that prove the pipeline
    rows = res["table1_release"]["rows"]  # the released models on the demo's new users
    assert set(rows) == set(RELEASED_ROWS)
    for row, cells in rows.items():
        assert set(cells) == {"matching", "mis_motion", "new_user", "noisy"}
        for setting, cell in cells.items():
            if cell is None:
                assert row in ("mc", "lstm") and setting == "mis_motion"
            else:
                assert cell["trans_rmse_cm_s"] >= 0 and cell["rot_err_deg_s"] >= 0
    assert set(res["vetting"]["users"]) and res["online_step_ms"]["p50"] > 0
    assert res["study"]["policies"] and res["provenance"]["stage_wall_s"].keys() == {s.name for s in STAGES}
    for path in res["artifacts"].values():
        assert (quick_demo / path).exists() or path in release_names(), path


def test_report_links_only_existing_figures(quick_demo):
    page = (quick_demo / "report.html").read_text()
    assert "Table I" in page and "Provenance" in page
    images = re.findall(r'<img src="([^"]+)"', page)
    assert images and all((quick_demo / p).exists() for p in images)


def test_second_run_keeps_every_stage(quick_demo):
    assert main(["demo", "--quick", "--out", str(quick_demo)]) == 0
    res = json.loads((quick_demo / "results.json").read_text())
    assert set(res["provenance"]["stages_kept_from_earlier_run"]) == {s.name for s in STAGES}


@pytest.mark.slow
def test_same_seed_gives_the_same_table_one(quick_demo, tmp_path):
    assert main(["demo", "--quick", "--out", str(tmp_path)]) == 0
    first = json.loads((quick_demo / "results.json").read_text())["table1"]["rows"]
    again = json.loads((tmp_path / "results.json").read_text())["table1"]["rows"]
    assert again == first


def test_the_paired_errors_add_up_to_the_released_table(quick_demo):
    import numpy as np

    from cchp.demo.paired import cells

    table = json.loads((quick_demo / "eval_release" / "table.json").read_text())
    paired = json.loads((quick_demo / "paired" / "stage.json").read_text())["summary"]
    k, long = str(table["config"]["context_clips"]), table["new_user_long"]
    for setting, doc in paired["sizes"][k].items():
        for row, sums in doc["sums"].items():
            want = table["rows"].get(row, {}).get(setting) if row != "ridge" else None
            if want is not None:
                got = cells(np.sum(sums, axis=0))
                assert got == pytest.approx([want["trans_rmse_cm_s"], want["rot_err_deg_s"]], rel=1e-9), (setting, row)
    for row, sums in paired["sizes"][str(long["context_clips"])]["new_user"]["sums"].items():
        want = long["rows"][row]
        assert cells(np.sum(sums, axis=0)) == pytest.approx([want["trans_rmse_cm_s"], want["rot_err_deg_s"]], rel=1e-9)
    assert "ridge" in paired["sizes"][k]["noisy"]["sums"]
    res = json.loads((quick_demo / "results.json").read_text())
    assert all(c["line"].startswith(c["verdict"].upper()) for c in res["claims"]["claims"])


def _outputs(out):
    """Every stage's summary and results.json without wall times, latencies and the run's own folder."""
    drop = ("wall_s", "step_ms", "seconds", "provenance", "online_step_ms", "stage_wall_s", "wall_total_s",
            "wall_this_run_s")

    def clean(v):
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items() if k not in drop}
        if isinstance(v, list):
            return [clean(x) for x in v]
        return v.replace(str(out), "OUT") if isinstance(v, str) else v

    docs = {s.name: json.loads((out / s.name / "stage.json").read_text())["summary"] for s in STAGES}
    return clean(docs | {"results": json.loads((out / "results.json").read_text())})


@pytest.mark.slow
def test_two_workers_give_the_same_figures_as_one(quick_demo, tmp_path):
    assert main(["demo", "--quick", "--workers", "2", "--out", str(tmp_path)]) == 0
    one, two = _outputs(quick_demo), _outputs(tmp_path)
    assert two.keys() == one.keys()
    for name in one:
        assert two[name] == one[name], name
