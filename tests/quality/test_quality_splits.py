"""The appendix-B split: every rule, on a 15 x 72 data set of the default protocol."""

import json
import shutil
from collections import Counter

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from annotate.dataset import ClipDataset
from cchp.core.errors import DataError
from collect.protocol import default_protocol
from quality.splits import SplitConfig, make_split
from quality.vetting import vet_dataset, write_vetting


@pytest.fixture
def ds15(ds15_master, tmp_path):
    return ClipDataset(shutil.copytree(ds15_master, tmp_path / "ds15"))


def _label(ds, i):
    return ds.entries[i]["label"]


def test_every_rule_of_the_appendix(ds15):
    s = make_split(ds15, SplitConfig(seed=3))
    assert len(s.in_sample_users) == 10 and len(s.out_sample_users) == 5
    assert not set(s.in_sample_users) & set(s.out_sample_users)
    all_ids = s.train + s.test_in_sample + s.test_out_sample
    assert len(all_ids) == len(set(all_ids)) == 15 * 72
    for user in s.in_sample_users:
        train = [i for i in s.train if ds15.entries[i]["user"] == user]
        test = [i for i in s.test_in_sample if ds15.entries[i]["user"] == user]
        assert sorted(train + test) == sorted(ds15.ids_of(user))
        for typ, half in ((1, 12), (2, 24)):
            assert sum(ds15.entries[i]["type"] == typ for i in train) == half
            assert sum(ds15.entries[i]["type"] == typ for i in test) == half
        train_labels = {_label(ds15, i) for i in train}
        t2 = [i for i in test if ds15.entries[i]["type"] == 2]
        assert sum(_label(ds15, i) in train_labels for i in t2) == 12  # half of the 24
        counts = Counter(_label(ds15, i) for i in ds15.ids_of(user))
        for label, k in counts.items():
            if k == 2:  # one copy of each repeated motion on each side
                assert Counter(_label(ds15, i) for i in train)[label] == 1
        assert all(i in s.extra["matching"] for i in test if _label(ds15, i) in train_labels)
        assert all(i in s.extra["mis_motion"] for i in test if _label(ds15, i) not in train_labels)
        assert s.extra["per_user"][user]["type2_test_matching"] == 12
    for user in s.out_sample_users:
        assert sorted(i for i in s.test_out_sample if ds15.entries[i]["user"] == user) == sorted(ds15.ids_of(user))
    assert sorted(s.extra["matching"] + s.extra["mis_motion"]) == sorted(s.test_in_sample)


def test_type1_test_clips_all_match_with_default_protocol(ds15):
    s = make_split(ds15)
    t1 = [i for i in s.test_in_sample if ds15.entries[i]["type"] == 1]
    assert set(t1) <= set(s.extra["matching"]) and len(t1) == 120
    assert len(s.extra["mis_motion"]) == 120


def test_seeded_and_reproducible(ds15):
    a, b = make_split(ds15, SplitConfig(seed=1)), make_split(ds15, SplitConfig(seed=1))
    c = make_split(ds15, SplitConfig(seed=2))
    assert a.to_dict() == b.to_dict()
    assert (a.in_sample_users, a.train) != (c.in_sample_users, c.train)


def test_a_split_of_new_users_only(ds15, tmp_path, capsys):
    s = make_split(ds15, SplitConfig(name="new", n_in_sample=0, n_out_sample=15, include_rejected=True))
    assert s.in_sample_users == () and s.train == () and s.test_in_sample == ()
    assert len(s.out_sample_users) == 15 and set(s.test_out_sample) == set(ds15.ids)
    assert s.extra["matching"] == [] and s.extra["mis_motion"] == []
    for bad in ((-1, 3), (0, 0), (2, -1)):
        with pytest.raises(DataError, match="at least one user"):
            SplitConfig(n_in_sample=bad[0], n_out_sample=bad[1])
    from cchp.cli import main

    assert main(["datasets", "split", str(ds15.root), "--name", "new", "--in-sample", "0", "--out-sample", "4",
                 "--include-rejected", "--dry-run"]) == 0
    assert "in-sample (none); out-sample" in capsys.readouterr().out
    assert main(["datasets", "split", str(ds15.root), "--in-sample", "0", "--out-sample", "0", "--dry-run"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "at least one user" in err[0]


def test_rejected_users_excluded_unless_told(ds15):
    write_vetting(ds15, vet_dataset(ds15))
    s = make_split(ds15, SplitConfig(n_in_sample=9, n_out_sample=4))
    assert not {"U04", "U11"} & set(s.in_sample_users + s.out_sample_users)
    assert set(s.extra["excluded_users"]) == {"U04", "U11"}
    with pytest.raises(DataError, match="only 13 are eligible.*U04 rejected"):
        make_split(ds15)
    everyone = make_split(ds15, SplitConfig(include_rejected=True))
    assert len(everyone.in_sample_users + everyone.out_sample_users) == 15


def test_stale_vetting_file_refused(ds15):
    write_vetting(ds15, vet_dataset(ds15, users=["U01", "U02"]))
    m = json.loads((ds15.root / "manifest.json").read_text())
    m["note"] = "edited"
    (ds15.root / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(DataError, match="vet .* again"):
        make_split(ClipDataset(ds15.root), SplitConfig(n_in_sample=1, n_out_sample=1))


def test_stratified_split_gives_every_group_a_new_user(ds15):
    m = json.loads((ds15.root / "manifest.json").read_text())
    for i, u in enumerate(sorted(m["users"])):
        m["users"][u]["family"] = "abc"[i % 3]
    (ds15.root / "manifest.json").write_text(json.dumps(m))
    ds = ClipDataset(ds15.root)
    s = make_split(ds, SplitConfig(n_in_sample=9, n_out_sample=5, stratify="family", seed=4))
    groups = Counter(m["users"][u]["family"] for u in s.out_sample_users)
    assert sorted(groups.values()) == [1, 2, 2] and len(s.in_sample_users) == 9
    assert not set(s.in_sample_users) & set(s.out_sample_users)
    assert s.extra["config"]["stratify"] == "family"
    assert "stratify" not in make_split(ds).extra["config"]  # an unstratified split file is as before
    with pytest.raises(DataError, match="no 'hand'"):
        make_split(ds, SplitConfig(stratify="hand"))


def test_save_and_load_round_trip(ds15):
    s = make_split(ds15, SplitConfig(name="paper-s0"))
    path = ds15.save_split(s)
    back = ds15.load_split("paper-s0")
    assert path.name == "paper-s0.json"
    assert back.train == s.train and back.extra["matching"] == s.extra["matching"]


@pytest.mark.parametrize("kwargs", [{"name": "a/b"}, {"name": ""}, {"n_in_sample": -1}, {"n_out_sample": -1},
                                    {"n_in_sample": 0, "n_out_sample": 0}])
def test_split_config_rejects_bad_values(kwargs):
    with pytest.raises(DataError):
        SplitConfig(**kwargs)


def test_protocol_assumption_holds():
    labels = Counter(c.label for c in default_protocol().cues)
    assert sorted(Counter(labels.values()).items()) == [(1, 24), (2, 24)]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["tx+", "ty-", "rz+", "rx-", "tz+"]), st.integers(1, 2)),
                min_size=1, max_size=30), st.integers(0, 1000))
def test_split_user_clips_properties(items, seed):
    import random

    from quality.splits import split_user_clips

    entries = [{"id": f"c{i}", "label": f"{lab}{'ry+' if t == 2 and lab[0] == 't' else ''}", "type": t}
               for i, (lab, t) in enumerate(items)]
    for e in entries:
        e["type"] = 2 if e["label"].endswith("ry+") else 1
    train, test = split_user_clips(entries, random.Random(seed))
    assert sorted(train + test) == sorted(e["id"] for e in entries)
    by_id = {e["id"]: e for e in entries}
    for typ in (1, 2):
        a = sum(by_id[i]["type"] == typ for i in train)
        b = sum(by_id[i]["type"] == typ for i in test)
        assert abs(a - b) <= 1
    counts = Counter(e["label"] for e in entries)
    for label, k in counts.items():
        if k >= 2:
            assert any(by_id[i]["label"] == label for i in train) and any(by_id[i]["label"] == label for i in test)


def test_public_names_resolve():
    import quality

    assert callable(quality.distance_matrix) and callable(quality.ttest_ind) and quality.SplitConfig
    with pytest.raises(AttributeError):
        quality.no_such_name
