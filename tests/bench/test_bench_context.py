"""bench/bench_context.py and bench/user_ridge.py: the ridge from sufficient statistics equals the ridge
fitted on the rows; the comparison runs on any data set (no generator truth), per family where the truth
names them."""

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import bench_context  # noqa: E402 (a script folder, not a package)
import user_ridge  # noqa: E402


def _direct(fit_f, fit_y, test_f, lam):
    a = np.concatenate(fit_f)
    mu, sd = a.mean(0), a.std(0)
    z = (a - mu) / sd
    y = np.concatenate(fit_y)
    b = y.mean(0)
    w = np.linalg.solve(z.T @ z / len(z) + lam * np.eye(z.shape[1]), z.T @ (y - b) / len(z))
    return (np.concatenate(test_f) - mu) / sd @ w + b


@pytest.mark.parametrize("dual", [False, True])
@pytest.mark.parametrize("lam", [0.01, 1.0, 30.0])
def test_sums_give_the_rows_ridge(lam, dual):
    """The ridge from the clips' sums (primal), or from their rows where they are fewer than the features
    (dual), is the ridge fitted on the rows."""
    rng = np.random.default_rng(3)
    dim = 90 if dual else 5  # 48 fitted rows
    feats = [rng.normal(2.0, 3.0, (n, dim)) for n in (20, 31, 17, 11, 40)]
    w_true = rng.normal(size=(dim, 6))
    ys = [f @ w_true + 0.5 + rng.normal(0, 0.3, (len(f), 6)) for f in feats]
    sums = user_ridge.ClipSums(feats, ys)
    fit, test = np.array([0, 2, 3]), np.array([1, 4])
    [ridge, other] = sums.fit(fit, [lam, 10 * lam], feats, ys)
    pred = np.concatenate([ridge.predict(feats[i]) for i in test])
    ref = _direct([feats[i] for i in fit], [ys[i] for i in fit], [feats[i] for i in test], lam)
    np.testing.assert_allclose(pred, ref, rtol=1e-9, atol=1e-9)
    assert not np.allclose(other.predict(feats[1]), ridge.predict(feats[1]))


def test_bad_sizes_are_one_line_errors():
    from cchp.core.errors import DataError

    with pytest.raises(DataError, match="--sizes"):
        bench_context._sizes("6,x")
    with pytest.raises(DataError, match=">= 1"):
        bench_context._sizes("0,all")
    assert bench_context._sizes("6,all") == [6, None]


def test_a_wrong_generator_seed_is_refused():
    from bench_floor import check_generator

    from cchp.core.errors import DataError
    from collect.synth.handler import sample_handler

    facts = {f"U{i + 1:02d}": {"handler_delay_s": round(sample_handler(np.random.default_rng([0, 29, i])).delay_s, 4)}
             for i in range(15)}
    check_generator(facts, 0, 15)  # the seed that made them
    estimated = {u: {"lag_s": f["handler_delay_s"] + 0.004} for u, f in facts.items()}  # a derived set's estimates
    check_generator(estimated, 0, 15)
    for seed in (1, 2, 3, 4):
        with pytest.raises(DataError, match=f"seed {seed}"):
            check_generator(facts, seed, 15)


def test_the_generator_families_must_be_those_of_the_data_set():
    import argparse

    from bench_floor import Generator, add_generator_args, check_families, generator_of

    from cchp.core.errors import DataError, UsageError
    from collect.synth.users import sample_users

    made = sample_users(18, 11, 4, ("remap", "cross", "mimic"))  # `synth --users 18 --seed 11 --inconsistent 4 ...`
    facts = {s.id: {"family": s.family} for s in made}
    ap = argparse.ArgumentParser()
    add_generator_args(ap, seed_required=False)
    gen = generator_of(ap.parse_args("--seed 11 --users 18 --inconsistent 4 --families remap,cross,mimic".split()))
    assert gen == Generator(11, 18, 4, ("remap", "cross", "mimic"))
    assert [s.family for s in gen.users()] == [s.family for s in made]
    check_families(facts, gen)
    check_families({u: {} for u in facts}, Generator(11, 18))  # a derived set names no family: only the flags say
    with pytest.raises(DataError, match="--families and --inconsistent"):
        check_families(facts, Generator(11, 18))  # the default five: the wrong users, refused
    assert generator_of(ap.parse_args([])) is None
    with pytest.raises(UsageError, match="--families"):
        generator_of(ap.parse_args("--seed 1 --families remap,nope".split()))


def _toy():
    spec = importlib.util.spec_from_file_location("bench_ctx_toy_clips", Path(__file__).resolve().parents[1] / "cchp"
                                                  / "toy_clips.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def plain_set(tmp_path_factory):
    """A data set written by annotate.dataset.write_dataset from plain arrays (no generator truth): 3 users
    of 6 clips, 2 of them new, and a motion-cloning checkpoint."""
    from cchp.checkpoint import save
    from cchp.data.split import load_split_data
    from cchp.model import MotionCloning

    root = tmp_path_factory.mktemp("plain")
    toy = _toy()
    toy.make_dataset(root, n_users=3, clips_per_user=6, n=12, out_users=2)
    save(root / "mc.pt", MotionCloning.fit(load_split_data(root, "toy").train))
    return root


def test_runs_on_a_data_set_without_generator_truth(plain_set, capsys):
    from cchp.model import CCHP, CCHPConfig
    from cchp.checkpoint import save

    save(plain_set / "cchp.pt", CCHP(CCHPConfig(hidden=8, d_z=4, f_hand=(8, 8), f_phi=(8,), f_y=(8,), key_dim=4)))
    args = [str(plain_set), "--split", "toy", "--checkpoint", str(plain_set / "mc.pt"), "--checkpoint",
            f"cchp={plain_set / 'cchp.pt'}", "--sizes", "2,32,all", "--lambdas", "1,100", "--repeats", "2",
            "--folds", "2", "--lab-users", "0", "--json"]  # the lab ridge: its own test
    assert bench_context.main(args) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["truth"].startswith("none") and list(res["groups"]) == ["all"]
    by_size = res["groups"]["all"]
    assert list(by_size) == ["2", "32", "all - 1/2"] and by_size["2"]["users"] == ["U01", "U02"]
    for row in by_size.values():
        for c in (row["ridge"], *row["models"].values()):
            assert c["trans_rmse_cm_s"] > 0 and c["rot_err_deg_s"] >= 0 and c["n_steps"] == 2 * 6 * 12
        assert set(row["models"]) == {"mc", "cchp"}
    assert by_size["2"]["models"]["mc"] == by_size["32"]["models"]["mc"]  # context-free: k does not matter
    assert by_size["2"]["models"]["cchp"] != by_size["32"]["models"]["cchp"]
    # every new user has 6 clips: at 32 the ridge fits 5 and the model's context holds the 5 others
    assert res["fewer_fitted"] == {"2": {}, "32": {"U01": 5, "U02": 5}}
    assert by_size["32"]["ridge"] != by_size["2"]["ridge"]
    assert bench_context.main(args[:-1]) == 0
    text = capsys.readouterr().out
    assert "hindsight ridge" in text and "generator truth: none" in text and "U01 (6)" in text
    assert "in_sample" not in res
    # --in-sample: every model's Matching and Noisy cells per size (MC's scored once, the same at every size),
    # their ratio and the error the noise adds, sqrt(N^2 - M^2) per metric
    assert bench_context.main([*args, "--in-sample"]) == 0
    ins = json.loads(capsys.readouterr().out)["in_sample"]
    assert list(ins) == ["all"] and list(ins["all"]) == ["2", "32"] and list(ins["all"]["2"]) == ["mc", "cchp"]
    assert ins["all"]["2"]["mc"] == ins["all"]["32"]["mc"]
    for row in (ins["all"]["2"]["cchp"], ins["all"]["2"]["mc"]):
        assert row["matching"]["n_steps"] == row["noisy"]["n_steps"] > 0 and row["matching"] != row["noisy"]
        assert row["ratio"] == row["noisy"]["trans_rmse_cm_s"] / row["matching"]["trans_rmse_cm_s"]
        for k in ("trans_rmse_cm_s", "rot_err_deg_s"):
            d = row["noisy"][k] ** 2 - row["matching"][k] ** 2
            assert row["added"][k] == pytest.approx(np.sign(d) * np.sqrt(abs(d)))
    assert bench_context.main([*args[:-1], "--in-sample"]) == 0
    text = capsys.readouterr().out
    assert "Noisy / Matching" in text and "sqrt(Noisy^2 - Matching^2)" in text
    # --paired: the two rows' New-user difference per group and size, the cells' own difference
    assert bench_context.main([*args, "--paired", "cchp,mc"]) == 0
    pr = json.loads(capsys.readouterr().out)["paired"]["cchp - mc"]["all"]
    for lab, row in by_size.items():
        d = row["models"]["cchp"]["trans_rmse_cm_s"] - row["models"]["mc"]["trans_rmse_cm_s"]
        assert pr[lab]["trans"]["diff"] == pytest.approx(d) and pr[lab]["trans"]["lo"] <= d <= pr[lab]["trans"]["hi"]
    for bad in ("cchp", "cchp,cchp", "cchp,lstm"):
        assert bench_context.main([*args, "--paired", bad]) == 2
        assert "--paired" in capsys.readouterr().err
    # --in-sample-users keeps whole users (here the only one, U00), so its cells are the full run's
    assert bench_context.main([*args, "--in-sample", "--in-sample-users", "1"]) == 0
    assert json.loads(capsys.readouterr().out)["in_sample"] == ins
    assert bench_context.main([*args, "--in-sample", "--in-sample-users", "0"]) == 2
    assert "--in-sample-users" in capsys.readouterr().err


def test_the_lab_ridge_takes_its_strength_from_the_in_sample_users(plain_set, capsys):
    """The lab ridge's strength per size and metric is the one that did best on the in-sample users' own ridges
    (here U00, the only one), never on the new users' scores; without truth it fits what the hindsight ridge fits, so
    it is never better than the hindsight ridge, which picks on the new users themselves. Its in-sample ridges are
    also scored on the Noisy column's hands."""
    from cchp.data.split import load_split_data
    from cchp.evaluation.table import EvalConfig

    lambdas = [0.01, 1.0, 1000.0]
    args = [str(plain_set), "--split", "toy", "--sizes", "2,4", "--lambdas", ",".join(map(str, lambdas)),
            "--repeats", "2", "--json"]
    assert bench_context.main(args) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["lab"]["users"] == ["U00"]
    data = load_split_data(plain_set, "toy", need_train=False)
    mine = [c for c in [*data.train, *data.test_in] if c.user == "U00"]
    uc = user_ridge.user_clips(mine, None, data.rate_hz, EvalConfig())
    sums, _, noisy = user_ridge.user_ridge(uc, [2, 4], lambdas, 2, 6)
    for s in (2, 4):
        bt, br = user_ridge.best_strengths(sums[s])
        assert res["lab"]["lambdas"][str(s)] == {"trans": lambdas[bt], "rot": lambdas[br]}
        nz = res["lab"]["noise"]["all"][str(s)]
        assert nz["clean"] == user_ridge.at_strengths(sums[s], (bt, br))
        assert nz["noisy"] == user_ridge.at_strengths(noisy[s], (bt, br)) != nz["clean"]
        assert nz["ratio"] == pytest.approx(nz["noisy"]["trans_rmse_cm_s"] / nz["clean"]["trans_rmse_cm_s"])
        d = nz["noisy"]["rot_err_deg_s"] ** 2 - nz["clean"]["rot_err_deg_s"] ** 2
        assert nz["added"]["rot_err_deg_s"] == pytest.approx(np.sign(d) * np.sqrt(abs(d)))
        row = res["groups"]["all"][str(s)]
        for m in ("trans_rmse_cm_s", "rot_err_deg_s"):
            assert row["lab_ridge"][m] >= row["ridge"][m] - 1e-12
        assert row["lab_ridge"]["n_steps"] == row["ridge"]["n_steps"]
    assert bench_context.main(args[:-1]) == 0
    text = capsys.readouterr().out
    assert "lab ridge" in text and "lambda lab" in text and "Noisy / clean" in text
    assert bench_context.main([*args, "--lab-users", "0"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["lab"] is None and "lab_ridge" not in res["groups"]["all"]["2"]
    assert bench_context.main([*args[:-1], "--lab-users", "-1"]) == 2
    assert "--lab-users" in capsys.readouterr().err


def test_lab_users_are_taken_in_turn_from_each_family():
    fam = {"A1": "x", "A2": "x", "A3": "x", "B1": "y", "C1": "z", "C2": "z"}
    assert user_ridge.lab_users(list(fam), fam, 4) == ["A1", "A2", "B1", "C1"]
    assert user_ridge.lab_users(list(fam), fam, 99) == sorted(fam)
    assert user_ridge.lab_users(["U2", "U1", "U3"], {}, 2) == ["U1", "U2"]


def test_families_and_improvised_clips_come_from_the_data_sets_truth(plain_set, tmp_path, capsys):
    """Where the manifest carries the truth (family per user, own-or-improvised per clip), the groups are the
    families and the improvised clips are scored at zero twist, outside the ridge's fit."""
    from annotate.dataset import ClipDataset, write_dataset

    ds = ClipDataset(plain_set)
    clips = ds.clips()
    for i, c in enumerate(clips):
        c.extra["synthetic_own_style"] = i % 6 != 5  # the last clip of each user improvised
    fam = {"U00": "mimic", "U01": "mimic", "U02": "mirror"}
    write_dataset(tmp_path, clips, {u: {"family": f, "synthetic": True} for u, f in fam.items()}, rate_hz=ds.rate_hz)
    (tmp_path / "splits").mkdir()
    (tmp_path / "splits" / "toy.json").write_text((plain_set / "splits" / "toy.json").read_text())
    assert bench_context.main([str(tmp_path), "--split", "toy", "--sizes", "2", "--lambdas", "1", "--repeats", "1",
                               "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["truth"] == "the data set's own flags" and res["families"] == {"U01": "mimic", "U02": "mirror"}
    assert {g: r["2"]["users"] for g, r in res["groups"].items()} == {"all": ["U01", "U02"], "mimic": ["U01"],
                                                                     "mirror": ["U02"]}
    mine = [c for c in clips if c.user == "U02"]
    uc = user_ridge.user_clips(mine, {c.id: c.extra["synthetic_own_style"] for c in mine}, ds.rate_hz)
    y = np.asarray(mine[5].y, np.float64)
    zero = [(y[:, :3] ** 2).sum(), np.linalg.norm(y[:, 3:], axis=1).sum(), 12]
    assert len(uc.feats) == 5 and uc.zero == pytest.approx(zero)
    assert set(res["lambdas"]) == {"all", "mimic", "mirror"}  # each group's ridge at its own best strength
    lab = res["groups"]["all"]["2"]["lab_ridge"]  # fits and scores the improvised clips like the others
    assert lab["n_steps"] == 2 * 6 * 12 and lab != res["groups"]["all"]["2"]["ridge"]
    per = res["per_user_ridge"]
    a = res["groups"]["all"]["2"]["ridge"]
    assert a["n_steps"] == 2 * 6 * 12  # improvised steps scored (at zero), each step once
    n = sum(per[u]["2"]["n_steps"] for u in per)
    sq = sum(per[u]["2"]["n_steps"] * per[u]["2"]["trans_rmse_cm_s"] ** 2 for u in per)
    assert a["trans_rmse_cm_s"] == pytest.approx(np.sqrt(sq / n), rel=1e-9)


def test_a_split_without_new_users_is_one_line(plain_set, tmp_path, capsys):
    from annotate.dataset import ClipDataset, Split

    ds = ClipDataset(plain_set)
    s = ds.load_split("toy")
    json_path = tmp_path / "in_only.json"
    json_path.write_text(json.dumps(Split("in_only", 0, s.in_sample_users, (), s.train, s.test_in_sample,
                                          ()).to_dict()))
    assert bench_context.main([str(plain_set), "--split", str(json_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no out-sample" in err[0]


def test_paired_difference_against_a_direct_bootstrap():
    """The paired bootstrap is the difference of the two cells, its interval the percentiles of the same
    resampled clips for both models (stratified by user); the same model twice gives exactly zero."""
    import paired

    rng = np.random.default_rng(0)
    users = ["A"] * 7 + ["B"] * 5
    steps = rng.integers(20, 60, 12).astype(float)
    a = np.stack([rng.uniform(0.5, 2, 12) * steps * 1e-3, rng.uniform(0.1, 0.3, 12) * steps, steps], axis=1)
    b = a * np.array([1.3, 1.1, 1.0])
    res = paired.paired_difference(a, b, users, draws=500, seed=4)
    cell = lambda e: (100 * np.sqrt(e[0] / e[2]), np.rad2deg(e[1] / e[2]))  # noqa: E731
    assert res["trans"]["diff"] == pytest.approx(cell(a.sum(0))[0] - cell(b.sum(0))[0])
    assert res["rot"]["diff"] == pytest.approx(cell(a.sum(0))[1] - cell(b.sum(0))[1]) and res["rot"]["diff"] < 0
    r = np.random.default_rng(4)
    ia, ib = np.flatnonzero(np.array(users) == "A"), np.flatnonzero(np.array(users) == "B")
    idx = np.concatenate([ia[r.integers(0, 7, (500, 7))], ib[r.integers(0, 5, (500, 5))]], axis=1)
    boot = [cell(a[i].sum(0))[0] - cell(b[i].sum(0))[0] for i in idx]
    assert res["trans"]["lo"] == pytest.approx(np.percentile(boot, 2.5))
    assert res["trans"]["lo"] <= res["trans"]["diff"] <= res["trans"]["hi"] < 0
    same = paired.paired_difference(a, a, users)
    assert all(v == {"diff": 0.0, "lo": 0.0, "hi": 0.0} for v in same.values())
    with pytest.raises(ValueError, match="same n"):
        paired.paired_difference(a, b[:5], users)
