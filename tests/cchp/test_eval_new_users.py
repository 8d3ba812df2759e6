"""Table I's two New-user columns (Table I's context and the five-minute one), and a split of new users only
scored by a model trained on another data set."""

import importlib.util
import json
import pathlib

import numpy as np
import pytest
import torch

from annotate.dataset import ClipDataset, Split
from cchp.checkpoint import load_model, save
from cchp.cli import main
from cchp.core.errors import DataError
from cchp.data.split import load_split_data
from cchp.evaluation.table import EvalConfig, run_table, table_markdown, table_text
from cchp.evaluation.figures import plot_new_user_contexts
from cchp.model import CCHP, CCHPConfig, MotionCloning

_spec = importlib.util.spec_from_file_location("h7_toy_clips_nu", pathlib.Path(__file__).with_name("toy_clips.py"))
toy = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(toy)

TINY = dict(hidden=8, d_z=4, f_hand=(8, 8), f_phi=(8,), f_y=(8,), key_dim=4)


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    """A toy set (3 users of 8 clips, one new) and, from another seed, a set whose split has new users only."""
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("nu")
    home, _ = toy.make_dataset(root / "home", n_users=3, clips_per_user=8, n=15)
    lab, _ = toy.make_dataset(root / "lab", n_users=2, clips_per_user=8, n=15, seed=1)
    lab_ds = ClipDataset(lab)
    users = tuple(lab_ds.user_ids())
    lab_ds.save_split(Split("all_new", 0, (), users, (), (), tuple(lab_ds.ids)))
    return home, lab


def test_both_new_user_sizes_are_in_the_table(ds, tmp_path):
    data = load_split_data(ds[0], "toy")
    models = {"mc": MotionCloning.fit(data.train), "cchp": CCHP(CCHPConfig(**TINY))}
    r, case_map, _ = run_table(models, data, EvalConfig(context_clips=2, long_context_clips=5), "toy", "toy")
    long = r["new_user_long"]
    assert long["context_clips"] == 5 and set(long["rows"]) == {"mc", "cchp"}
    assert all(len(ctx) == 5 for _, _, ctx in case_map["new_user_long"])
    assert all(set(cells) == {"matching", "mis_motion", "new_user", "noisy"} for cells in r["rows"].values())
    # a longer context changes a context model's cell, not a context-free one's
    assert long["rows"]["cchp"] != r["rows"]["cchp"]["new_user"]
    assert long["rows"]["mc"] == r["rows"]["mc"]["new_user"]
    assert set(long["per_user"]["cchp"]) == {t.user for t, _, _ in case_map["new_user"]}
    # at Table I's size the second column is the first exactly (the same contexts)
    same, _, _ = run_table(models, data, EvalConfig(context_clips=2, long_context_clips=2), "toy", "toy")
    assert same["new_user_long"]["rows"] == {n: c["new_user"] for n, c in same["rows"].items()}
    text, md = table_text(r), table_markdown(r)
    assert "New user (2)" in text and "New user (5)" in text and "| New user (2) | New user (5) |" in md
    assert "Per user, new user: 5 context clips" in md and r["context_fewer"] == {"new_user": {}, "new_user_long": {}}
    assert plot_new_user_contexts(r, tmp_path / "nu.png") and (tmp_path / "nu.png").read_bytes()[:4] == b"\x89PNG"
    # the five-minute default: the new user has 7 other clips, all of them its context, and the table says so
    five, case_map, _ = run_table(models, data, EvalConfig(context_clips=2), "toy", "toy")
    new = data.test_out[0].user
    assert five["new_user_long"]["context_clips"] == 32 and five["context_fewer"]["new_user_long"] == {new: 7}
    assert all(len(ctx) == 7 for _, _, ctx in case_map["new_user_long"])
    assert f"New user (32): users with fewer other clips have all of them as context: {new} 7" in table_text(five)
    off, _, _ = run_table(models, data, EvalConfig(context_clips=2, long_context_clips=None), "toy", "toy")
    assert off["new_user_long"] is None and "New user (32)" not in table_markdown(off)
    assert not plot_new_user_contexts(off, tmp_path / "none.png")
    # the demo report's Table I shows both columns (and one where the eval had one)
    from cchp.demo.report import table_one

    page = table_one(json.loads(json.dumps(five)))
    assert "<th>New user (2)</th><th>New user (32)</th><th>Noisy</th>" in page
    cchp_long = five["new_user_long"]["rows"]["cchp"]
    assert f"<td>({cchp_long['trans_rmse_cm_s']:.2f}, {cchp_long['rot_err_deg_s']:.3f})</td>" in page
    assert "New user (32)" not in table_one(off) and "<th>New user (2)</th><th>Noisy</th>" in table_one(off)


def _train_elsewhere(home, out, *opts):
    return main(["train", str(home), "--split", "toy", "--steps", "2", "--val-every", "1", "--batch-size", "2",
                 "--threads", "1", "-o", str(out), *opts, "--json"])


def test_a_split_of_new_users_only_is_scored_by_a_model_trained_elsewhere(ds, tmp_path, capsys):
    home, lab = ds
    assert _train_elsewhere(home, tmp_path / "cchp.pt") == 0
    assert _train_elsewhere(home, tmp_path / "mc.pt", "--model", "mc") == 0
    capsys.readouterr()
    # training on the lab's split is still refused: it has no train clips
    assert main(["train", str(lab), "--split", "all_new", "-o", str(tmp_path / "x.pt")]) == 1
    assert "has no train clips" in capsys.readouterr().err
    code = main(["eval", str(lab), "--split", "all_new", "--checkpoint", str(tmp_path / "cchp.pt"), "--checkpoint",
                 f"mc={tmp_path / 'mc.pt'}", "--context-clips", "2", "--long-context-clips", "6", "--threads", "1",
                 "-o", str(tmp_path / "rep"), "--json"])
    assert code == 0
    r = json.loads(capsys.readouterr().out)
    assert list(r["rows"]) == ["cchp", "mc"] and r["counts"] == {"matching": 0, "mis_motion": 0, "new_user": 16,
                                                                "noisy": 0}
    for row, cells in r["rows"].items():
        assert cells["matching"] is None and cells["mis_motion"] is None and cells["noisy"] is None
        assert cells["new_user"]["trans_rmse_cm_s"] > 0
        assert r["new_user_long"]["rows"][row]["trans_rmse_cm_s"] > 0
    assert set(r["zero_twist"]) == {"new_user"}
    # the model's own normalisation from its home data, not the lab's: the cell is the checkpoint's prediction
    model = load_model(tmp_path / "cchp.pt")
    data = load_split_data(lab, "all_new", need_train=False)
    again, _, _ = run_table({"cchp": model}, data, EvalConfig(context_clips=2, long_context_clips=6), "lab", "all_new")
    assert again["rows"]["cchp"]["new_user"] == pytest.approx(r["rows"]["cchp"]["new_user"], rel=1e-6)
    assert not np.allclose(model.norm.feat_mean, 0.0)
    md = (tmp_path / "rep" / "table.md").read_text()
    assert "| Matching | Mis-motion | New user (2) | New user (6) | Noisy |" in md and "| NA | NA | (" in md
    assert (tmp_path / "rep" / "new_user_contexts.png").exists()
    assert json.loads((tmp_path / "rep" / "table.json").read_text())["new_user_long"] == r["new_user_long"]


def test_splits_that_cannot_be_scored_are_one_line(ds, tmp_path, capsys):
    home, _ = ds
    hd = ClipDataset(home)
    s = hd.load_split("toy")
    no_test = tmp_path / "no_test.json"
    no_test.write_text(json.dumps(Split("no_test", 0, s.in_sample_users, (), s.train, (), ()).to_dict()))
    mc = tmp_path / "mc.pt"
    save(mc, MotionCloning.fit(load_split_data(home, "toy").train))
    assert main(["eval", str(home), "--split", str(no_test), "--checkpoint", str(mc)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "has no test clips" in err[0]
    orphan = tmp_path / "orphan.json"  # in-sample users with test clips and no train clips
    orphan.write_text(json.dumps(Split("orphan", 0, s.in_sample_users, s.out_sample_users, (), s.test_in_sample,
                                       s.test_out_sample).to_dict()))
    assert main(["eval", str(home), "--split", str(orphan), "--checkpoint", str(mc)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no train clips" in err[0] and "out-sample" in err[0]


def test_a_model_of_another_frame_rate_is_refused(ds):
    data = load_split_data(ds[0], "toy")
    with pytest.raises(DataError, match="60 Hz"):
        run_table({"mc": MotionCloning.fit(data.train, rate_hz=60.0)}, data, EvalConfig(context_clips=2), "toy", "toy")
