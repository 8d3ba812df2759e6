"""Table I: settings and contexts, metric units, N/A cells, JSON layout, figures, and the CLI."""

import importlib.util
import json
import pathlib

import numpy as np
import pytest
import torch

from cchp.checkpoint import save
from cchp.cli import main
from cchp.data.split import load_split_data
from cchp.evaluation.table import EvalConfig, cases, errors, predict_cases, run_table, table_markdown
from cchp.evaluation.figures import cumulative_rotation_error, write_figures
from cchp.features.clips import hand_noise
from cchp.model import CCHP, CCHPConfig, MotionCloning

_spec = importlib.util.spec_from_file_location("h6_toy_clips_e", pathlib.Path(__file__).with_name("toy_clips.py"))
toy = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(toy)

TINY = dict(hidden=8, d_z=4, f_hand=(8, 8), f_phi=(8,), f_y=(8,), key_dim=4)


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    torch.set_num_threads(1)
    root, _ = toy.make_dataset(tmp_path_factory.mktemp("toye"), n_users=3, clips_per_user=8, n=15)
    # make one in-sample test clip a mis-motion: relabel it so that train lacks its motion
    return root


@pytest.fixture(scope="module")
def data(ds):
    d = load_split_data(ds, "toy")
    d.matching.discard(d.test_in[0].id)
    return d


def test_contexts_follow_the_settings(data):
    cm = cases(data, EvalConfig(context_clips=2))
    for target, _, ctx in cm["matching"]:
        assert any(c.label == target.label for c in ctx)
        assert all(c.id in {t.id for t in data.train} and c.user == target.user for c in ctx)
    for target, _, ctx in cm["mis_motion"]:
        assert all(c.label != target.label for c in ctx)
    for target, _, ctx in cm["new_user"]:
        assert target.id not in {c.id for c in ctx} and all(c.user == target.user for c in ctx)
    assert len(cm["noisy"]) == len(cm["matching"]) and len(cm["new_user"]) == len(data.test_out)


def test_noise_is_a_rigid_perturbation_of_the_expected_size():
    rng = np.random.default_rng(0)
    x = rng.normal(0, 0.05, (2000, 21, 3)).astype(np.float32)
    xn = hand_noise(x, 0.005, 0.0, np.random.default_rng(1))
    d = (xn - x)
    assert np.allclose(d, d[:, :1], atol=1e-6) and np.std(d[:, 0]) == pytest.approx(0.005, rel=0.05)
    xr = hand_noise(x, 0.0, 0.025, np.random.default_rng(1))
    np.testing.assert_allclose(np.linalg.norm(xr - xr[:, :1], axis=2), np.linalg.norm(x - x[:, :1], axis=2),
                               atol=1e-6)


def test_metric_units():
    y = np.zeros((4, 6))
    pred = np.zeros((4, 6))
    pred[:, 0] = 0.03  # 3 cm/s
    pred[:, 5] = np.deg2rad(10.0)
    sq, ang, n = errors(pred, y)
    assert 100 * np.sqrt(sq / n) == pytest.approx(3.0) and np.rad2deg(ang / n) == pytest.approx(10.0)
    w = np.zeros((150, 6))
    w[:, 3] = np.deg2rad(2.0)  # 2 deg/s for 5 s = 10 deg
    assert cumulative_rotation_error(w, np.zeros((150, 6)), 30.0) == pytest.approx(10.0, abs=1e-6)


def test_table_layout_and_na_cells(data, tmp_path):
    models = {"mc": MotionCloning.fit(data.train), "cchp": CCHP(CCHPConfig(**TINY))}
    cfg = EvalConfig(context_clips=2, max_targets=3)
    r, case_map, preds = run_table(models, data, cfg, "toy", "toy")
    assert set(r) >= {"dataset", "split", "rows"} and list(r["rows"]) == ["mc", "cchp"]
    assert r["rows"]["mc"]["mis_motion"] is None
    for s in ("matching", "mis_motion", "new_user", "noisy"):
        assert set(r["rows"]["cchp"][s]) == {"trans_rmse_cm_s", "rot_err_deg_s"}
    assert "| Motion cloning | (" in table_markdown(r) and "NA" in table_markdown(r)
    # per-user cells recombine to the setting's cell (weighted by steps); zero twist is a reference row
    for name in ("mc", "cchp"):
        for s, per in r["per_user"][name].items():
            n = sum(c["n_steps"] for c in per.values())
            trans = np.sqrt(sum(c["n_steps"] * c["trans_rmse_cm_s"] ** 2 for c in per.values()) / n)
            rot = sum(c["n_steps"] * c["rot_err_deg_s"] for c in per.values()) / n
            assert trans == pytest.approx(r["rows"][name][s]["trans_rmse_cm_s"], rel=1e-9)
            assert rot == pytest.approx(r["rows"][name][s]["rot_err_deg_s"], rel=1e-9)
            assert set(per) == {t.user for t, _, _ in case_map[s]}
    y = np.concatenate([t.y for t, _, _ in case_map["new_user"]]).astype(np.float64)
    zero = r["zero_twist"]["new_user"]
    assert zero["trans_rmse_cm_s"] == pytest.approx(100 * np.sqrt((y[:, :3] ** 2).sum(1).mean()), rel=1e-9)
    assert zero["rot_err_deg_s"] == pytest.approx(np.rad2deg(np.linalg.norm(y[:, 3:], axis=1).mean()), rel=1e-9)
    md = table_markdown(r)
    assert "| Zero twist (reference) |" in md and "Per user, new user:" in md
    files = write_figures(models, case_map, preds, data.rate_hz, tmp_path)
    assert [f.name for f in files] == ["cumulative_rotation_error.png", "attention.png"]
    assert all(f.read_bytes()[:4] == b"\x89PNG" for f in files)


def test_cli_eval_writes_table_and_json(ds, data, tmp_path, capsys):
    save(tmp_path / "mc.pt", MotionCloning.fit(data.train))
    code = main(["eval", str(ds), "--split", "toy", "--checkpoint", str(tmp_path), "-o", str(tmp_path / "rep"),
                 "--context-clips", "2", "--max-targets", "3", "--threads", "1", "--json"])
    assert code == 0 and torch.get_num_threads() == 1
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert out["rows"]["mc"]["new_user"]["trans_rmse_cm_s"] > 0
    assert json.loads((tmp_path / "rep" / "table.json").read_text())["rows"] == out["rows"]
    assert (tmp_path / "rep" / "table.md").exists()


def test_cli_eval_names_checkpoints_by_row_path_and_folder(ds, data, tmp_path, capsys):
    """--checkpoint ROW=PATH, a plain PATH (its row from the checkpoint) and a folder."""
    models = tmp_path / "models"
    models.mkdir()
    mc = MotionCloning.fit(data.train)
    save(models / "mc.pt", mc)
    save(tmp_path / "other.pt", mc, row="cchp_tf0.5")  # recorded as another row
    base = ["eval", str(ds), "--split", "toy", "--context-clips", "2", "--max-targets", "2", "--json"]

    def rows(*opts):
        assert main([*base, *opts]) == 0
        captured = capsys.readouterr()
        return json.loads(captured.out)["rows"], captured.err

    new, err = rows("--checkpoint", str(models), "--checkpoint", f"mine={tmp_path / 'other.pt'}",
                    "--checkpoint", str(tmp_path / "other.pt"))
    assert list(new) == ["mc", "mine", "cchp_tf0.5"] and new["mine"] == new["mc"] and err == ""
    assert main([*base, "--checkpoint", str(tmp_path / "other.pt"), "--checkpoint", str(tmp_path / "other.pt")]) == 2
    assert "name them ROW=PATH" in capsys.readouterr().err


def test_cli_errors_are_one_line(ds, tmp_path, capsys):
    assert main(["eval", str(ds), "--split", "toy"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--checkpoint" in err[0]
    assert main(["eval", str(ds), "--split", "toy", "--checkpoint", str(tmp_path), "--threads", "0"]) == 2
    assert "--threads" in capsys.readouterr().err
    assert main(["train", str(ds), "--split", "toy", "-o", str(tmp_path / "m.pt"), "--threads", "0"]) == 2
    assert "--threads" in capsys.readouterr().err
    assert main(["train", str(ds), "--split", "nosuch", "-o", str(tmp_path / "m.pt")]) == 1
    assert "no split" in capsys.readouterr().err
    assert main(["train", str(ds), "--split", "toy", "--model", "gpt", "-o", str(tmp_path / "m.pt")]) == 2
    assert main(["train", str(ds), "--split", "toy", "--model", "lstm", "--recipe", "tf0.5",
                 "-o", str(tmp_path / "m.pt")]) == 2
    assert "applies to model cchp" in capsys.readouterr().err
    assert main(["train", str(ds), "--split", "toy", "--model", "cchp_tf0.5", "--recipe", "pm0.1",
                 "-o", str(tmp_path / "m.pt")]) == 2
    assert main(["train", str(ds), "--split", "toy", "--set", "no_such=1", "-o", str(tmp_path / "m.pt")]) == 2
    assert "no such setting" in capsys.readouterr().err
    assert main(["run", "--checkpoint", str(tmp_path / "none.pt"), "x.mcap"]) == 1
    assert "no checkpoint" in capsys.readouterr().err


def _train(ds, out, *opts):
    return main(["train", str(ds), "--split", "toy", "--steps", "2", "--val-every", "1", "--batch-size", "2",
                 "-o", str(out), *opts, "--json"])


def test_cli_model_settings(ds, tmp_path, capsys):
    from cchp.checkpoint import load_model

    for bad in (["--model", "lstm", "--set", "model.ridge_dim=8"], ["--set", "ridge_dim=-1"],
                ["--model", "mc", "--set", "ridge_prior=1"], ["--set", "model.ridge_ref_steps=-3"],
                ["--model", "lstm", "--set", "ridge_ref_steps=100"], ["--set", "model.hidden=[1,2]"]):
        assert main(["train", str(ds), "--split", "toy", "-o", str(tmp_path / "m.pt"), *bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and ("ridge_" in err[0] or "hidden" in err[0])
        assert not (tmp_path / "m.pt").exists()
    for opts, want in ((["--set", "model.ridge_dim=null"], (None, True, True)), (["--set", "ridge_dim=5"], (5, True, True)),
                       (["--set", "ridge_prior=1", "--set", "model.ridge_residual=true"], (64, True, True)),
                       (["--set", "ridge_prior=0", "--set", "ridge_residual=false"], (64, False, False)),
                       (["--recipe", "paper"], (None, False, False))):
        out = tmp_path / f"r{len(opts)}{opts[-1]}.pt"
        assert _train(ds, out, "--model", "ranp", *opts) == 0
        capsys.readouterr()
        c = load_model(out).config
        assert (c.ridge_dim, c.ridge_prior, c.ridge_residual) == want
        # the prior is worth a training context's typical steps: context clips x the median train clip
        assert c.ridge_ref_steps == (None if c.ridge_dim is None else 6 * _median_train_steps(ds))
    for opts, want in ((["--set", "ridge_ref_steps=null"], None), (["--set", "model.ridge_ref_steps=250"], 250.0)):
        out = tmp_path / f"ref{opts[-1]}.pt"
        assert _train(ds, out, "--model", "cchp", *opts) == 0
        capsys.readouterr()
        assert load_model(out).config.ridge_ref_steps == want


def test_cli_recipe_names_the_row(ds, tmp_path, capsys):
    from cchp.checkpoint import read

    assert _train(ds, tmp_path / "tf.pt", "--recipe", "tf0.5") == 0
    assert json.loads(capsys.readouterr().out)["row"] == "cchp_tf0.5" and read(tmp_path / "tf.pt")["row"] == "cchp_tf0.5"


def _median_train_steps(ds) -> float:
    from cchp.data.split import validation_split
    from cchp.training import TrainConfig

    data = load_split_data(ds, "toy")
    fit, _ = validation_split(data.train, TrainConfig().val_fraction, TrainConfig().seed)
    return float(np.median([c.y.shape[0] for c in fit]))


def test_cli_train_mc(ds, tmp_path, capsys):
    assert main(["train", str(ds), "--split", "toy", "--model", "mc", "-o", str(tmp_path / "mc.pt"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["model"] == "mc"


def test_batched_predictions_equal_single_clip_predict(data):
    m = CCHP(CCHPConfig(**TINY))
    items = cases(data, EvalConfig(context_clips=2, max_targets=3))["new_user"]
    for (t, x, ctx), p in zip(items, predict_cases(m, items)):
        np.testing.assert_allclose(p, m.predict(x, [(c.x, c.y) for c in ctx]), atol=1e-5)
