"""The model registry, the recipes, the layered training config, --set, and the flags generated from the
config declarations."""

import argparse
import contextlib
import io
import json

import pytest

from cchp.cli import build_parser, main
from cchp.model.contract import CONTEXT_CLIPS
from cchp.core.errors import DataError
from cchp.evaluation.table import EvalConfig
from cchp.model import ARCHITECTURES, REGISTRY, ROWS, model_spec, row_for, row_label, settings_of
from cchp.training import (SamplerConfig, TrainConfig, load_recipe, parse_assignments, recipe_names, resolve_config,
                           resolve_key)

#: the Table I ablations as the command line spelled them before the recipes (cli_model.ABLATIONS)
OLD_ABLATIONS = {"pm0.1": {"p_match": 0.1}, "pm1.0": {"p_match": 1.0},
                 "tf0.1": {"p_tf_start": 0.1, "p_tf_end": 0.1}, "tf0.5": {"p_tf_start": 0.5, "p_tf_end": 0.5},
                 "tf0.9": {"p_tf_start": 0.9, "p_tf_end": 0.9}}


def _flat(cfg: TrainConfig) -> dict:
    d = cfg.to_dict()
    return {**d["train"], **d["sampler"], **{f"model.{k}": v for k, v in d["model"].items()}}


def test_the_registry_holds_table_one_in_order():
    assert ROWS == ("mc", "lstm", "ranp", "cchp", "cchp_pm0.1", "cchp_pm1.0", "cchp_tf0.1", "cchp_tf0.5",
                    "cchp_tf0.9")
    assert ARCHITECTURES == ("mc", "lstm", "ranp", "cchp")
    for name, spec in REGISTRY.items():
        assert spec.name == name and spec.arch in ARCHITECTURES and row_for(spec.arch, spec.recipe) == name
        assert load_recipe(spec.recipe).name == spec.recipe
    assert [n for n in ROWS if REGISTRY[n].uses_context] == ["ranp", "cchp", *ROWS[4:]]
    assert [n for n in ROWS if REGISTRY[n].teacher_forcing] == ["cchp", *ROWS[4:]]
    assert not REGISTRY["mc"].trains and all(REGISTRY[n].trains for n in ROWS[1:])
    assert row_label("cchp_tf0.5") == "CCHP p_TF=0.5" and row_label("mine") == "mine"
    with pytest.raises(DataError, match="cchp_pm0.1"):
        model_spec("gpt")


def test_the_recipes_are_the_old_flags():
    assert recipe_names() == ["default", "paper", "pm0.1", "pm1.0", "tf0.1", "tf0.5", "tf0.9"]
    default = _flat(TrainConfig())
    assert _flat(resolve_config("cchp")[0]) == default
    for recipe, change in OLD_ABLATIONS.items():
        cfg, row, name = resolve_config("cchp", recipe)
        assert (row, name) == (f"cchp_{recipe}", recipe)
        assert _flat(cfg) == {**default, **change}
        assert _flat(resolve_config(f"cchp_{recipe}")[0]) == _flat(cfg)
    # the paper: no ridge (ridge_dim, ridge_prior, ridge_residual, ridge_ref_steps off), no self-matching,
    # no remapping, the teacher-forcing decay over 600 steps
    paper = _flat(resolve_config("cchp", "paper")[0])
    assert paper == {**default, "p_tf_start": 0.9, "p_tf_hold_steps": 600, "p_tf_decay_steps": 600, "remap_p": 0.0, "match_self": False, "model.ridge_dim": None,
                     "model.ridge_prior": False, "model.ridge_residual": False, "model.ridge_ref_steps": None}
    with pytest.raises(DataError, match="applies to model cchp"):
        resolve_config("ranp", "tf0.5")
    with pytest.raises(DataError, match="no recipe"):
        resolve_config("cchp", "round4")


def test_layers_lie_in_order_recipe_config_flags_set(tmp_path):
    (tmp_path / "r.json").write_text(json.dumps({"description": "mine", "extends": "tf0.5",
                                                 "train": {"lr": 0.002, "max_steps": 40}}))
    (tmp_path / "c.json").write_text(json.dumps({"train": {"max_steps": 30, "seed": 4}, "sampler": {"p_match": 0.2},
                                                 "model": {"name": "cchp", "hidden": 16}}))
    cfg, row, recipe = resolve_config(None, str(tmp_path / "r.json"), str(tmp_path / "c.json"),
                                      {"train": {"seed": 5, "max_steps": 20}, "sampler": {}},
                                      ["seed=6", "model.f_hand=[16, 8]", "sampler.match_self=0", "max_minutes=null"])
    assert (row, recipe) == ("cchp", str(tmp_path / "r.json"))
    assert (cfg.p_tf_start, cfg.lr, cfg.max_steps, cfg.seed, cfg.max_minutes) == (0.5, 0.002, 20, 6, None)
    assert cfg.sampler.p_match == 0.2 and cfg.sampler.match_self is False
    assert cfg.model_overrides == {"hidden": 16, "f_hand": (16, 8)}
    # a checkpoint's meta.train is a --config file: it gives back the run's config
    (tmp_path / "again.json").write_text(json.dumps(cfg.to_dict()))
    assert resolve_config(None, None, str(tmp_path / "again.json"))[0] == cfg
    with pytest.raises(DataError, match="is a cchp config"):
        resolve_config("lstm", None, str(tmp_path / "c.json"))
    (tmp_path / "loop.json").write_text(json.dumps({"extends": str(tmp_path / "loop.json")}))
    with pytest.raises(DataError, match="extends itself"):
        load_recipe(str(tmp_path / "loop.json"))


def test_set_reaches_every_field_and_reads_its_type():
    for arch in ("cchp", "lstm"):
        decl = {"train": TrainConfig, "sampler": SamplerConfig, "model": model_spec(arch).settings}
        for section, cls in decl.items():
            for name in settings_of(cls):
                if section == "train" and name in ("model", "sampler", "model_overrides"):
                    continue
                assert resolve_key(f"{section}.{name}", arch) == (section, name)
    got = parse_assignments(["remap_p=0", "ridge_dim=null", "model.key_dim=8", "train.lr=1e-3", "match_self=true"],
                            "cchp")
    assert got == {"train": {"lr": 1e-3}, "sampler": {"remap_p": 0, "match_self": True},
                   "model": {"ridge_dim": None, "key_dim": 8}}
    for bad, why in (("model.name=lstm", "not a setting"), ("nosuch.x=1", "no section"), ("ridge_dim", "KEY=VALUE"),
                     ("model.layers=3", "no setting")):
        with pytest.raises(DataError, match=why):
            parse_assignments([bad], "cchp")
    with pytest.raises(DataError, match="takes int"):
        resolve_config("cchp", assignments=["max_steps=many"])


def _actions(command: str) -> dict[str, argparse.Action]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[command]
    return {s: a for a in sub._actions for s in a.option_strings}


def test_flags_and_their_defaults_come_from_the_declarations():
    train, ev = _actions("train"), _actions("eval")
    for cls, actions in ((TrainConfig, train), (SamplerConfig, train), (EvalConfig, ev)):
        for name, s in settings_of(cls).items():
            if s.flag and name != "model":
                a = actions[s.flag]
                assert a.default == s.default and s.help in a.help, s.flag
    assert train["--context-clips"].default == ev["--context-clips"].default == CONTEXT_CLIPS
    assert SamplerConfig().context_clips == EvalConfig().context_clips == CONTEXT_CLIPS == 6
    for gone in ("--ridge-dim", "--ridge-prior", "--ridge-residual", "--ridge-ref-steps", "--match-self", "--remap-p",
                 "--p-tf-decay", "--ablation"):
        assert gone not in train, gone  # settings reached with --set or a recipe


def test_list_settings_shows_every_setting_and_exits(capsys):
    with pytest.raises(SystemExit) as e:
        build_parser().parse_args(["train", "--list-settings"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    for key in ("train.p_tf_decay_steps = 0", "sampler.remap_p = 0.5", "sampler.match_self = true",
                "model.ridge_dim = 64", "model.ridge_ref_steps = null", "model.layers = 2"):
        assert key in text, key
    assert all(f"  {r}: " in text for r in recipe_names())


def test_train_records_row_recipe_and_config(tmp_path, capsys):
    import importlib.util
    import pathlib

    spec = importlib.util.spec_from_file_location("reg_toy_clips", pathlib.Path(__file__).with_name("toy_clips.py"))
    toy = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(toy)
    root, _ = toy.make_dataset(tmp_path / "ds", n_users=3, clips_per_user=8, n=12)
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(["train", str(root), "--split", "toy", "--model", "cchp_pm1.0", "--steps", "1", "--batch-size",
                     "2", "--set", "model.hidden=8", "-o", str(tmp_path / "m.pt"), "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["model"], out["row"], out["recipe"]) == ("cchp", "cchp_pm1.0", "pm1.0")
    assert out["config"]["sampler"]["p_match"] == 1.0 and out["config"]["model"] == {"name": "cchp", "hidden": 8}
    from cchp.checkpoint import read

    doc = read(tmp_path / "m.pt")
    assert doc["row"] == "cchp_pm1.0" and doc["meta"]["recipe"] == "pm1.0" and doc["meta"]["train"] == out["config"]
