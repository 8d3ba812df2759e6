"""Review edits reach every reader of a data set, and bad data sets are refused in one line.

Each command is run as a user runs it (a subprocess): exit code, one line on stderr, inputs unchanged.
"""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from annotate.dataset import MAX_ABS_COORD_M, Clip, ClipDataset, Split, write_dataset
from annotate.review.store import AnnotationStore
from cchp.core.errors import DataError

LABELS = ("tx+", "tx-", "ry+", "ry-", "tz+rx-", "ty-rz+")


def _clip(user: str, i: int, n: int = 40) -> Clip:
    rng = np.random.default_rng([ord(user[-1]), i])
    x = (rng.normal(0.0, 0.02, (n, 21, 3)) + np.array([0.4, 0.0, 0.3])).astype(np.float32)
    y = rng.normal(0.0, 0.05, (n, 6)).astype(np.float32)
    label = LABELS[i % len(LABELS)]
    return Clip(f"{user}-{i:03d}", user, label, 2 if len(label) > 3 else 1, x, np.ones((n, 21)), y,
                np.arange(n) / 30.0, source={"recording": f"sha256:{user}", "t0_ns": 0})


@pytest.fixture
def dataset(tmp_path):
    """4 users x 12 clips (each label twice), a data set folder."""
    root = tmp_path / "ds"
    write_dataset(root, [_clip(u, i) for u in ("U01", "U02", "U03", "U04") for i in range(12)])
    return root


def _reject_user(root, user: str) -> None:
    store = AnnotationStore(root / "annotations.json", {"kind": "dataset", "name": root.name, "hash": None})
    for cid in ClipDataset(root).ids_of(user):
        store.edit(cid, status="rejected")


def test_rejected_clips_never_reach_a_reader(dataset):
    _reject_user(dataset, "U02")
    store = AnnotationStore(dataset / "annotations.json", {"kind": "dataset"})
    store.edit("U01-000", start_s=0.2, end_s=0.9)
    store.edit("U01-001", label="tz-")
    ds = ClipDataset(dataset)
    assert "U02" not in ds.user_ids() and len(ds) == 36 and len(ds.rejected) == 12
    trimmed = ds.clip("U01-000")
    assert trimmed.n == 22 and trimmed.t[0] == 0.0 and trimmed.source["trim_s"] == pytest.approx([0.2, 0.9])
    assert ds.clip("U01-001").label == "tz-" and ds.entries["U01-001"]["label"] == "tz-"
    raw = ClipDataset(dataset, reviewed=False)
    assert len(raw) == 48 and raw.clip("U01-000").n == 40 and raw.clip("U01-001").label == "tx-"


def test_split_vet_and_info_see_the_review(dataset, cli, digest):
    _reject_user(dataset, "U02")
    before = digest(dataset)
    r = cli("datasets", "split", dataset, "--in-sample", "2", "--out-sample", "1", "--include-rejected", "--json")
    assert r.code == 0, r.err
    split = json.loads((dataset / "splits" / "paper.json").read_text())
    every = split["train"] + split["test_in_sample"] + split["test_out_sample"]
    assert "U02" not in split["in_sample_users"] + split["out_sample_users"]
    assert not any(c.startswith("U02") for c in every)
    r = cli("quality", "vet", dataset, "--dry-run", "--no-html", "--json")
    assert r.code == 0, r.err and "U02" not in json.loads(r.out)["users"]
    assert set(json.loads(r.out)["users"]) == {"U01", "U03", "U04"}
    r = cli("datasets", "info", dataset, "--json")
    info = json.loads(r.out)
    assert r.code == 0 and info["kept"] == 36 and len(info["edits"]["rejected"]) == 12
    assert info["users"]["U02"] == {"clips": 12, "kept": 0}
    after = digest(dataset)
    assert {k: v for k, v in after.items() if k in before} == before  # nothing the data set held changed


def test_a_split_made_before_a_rejection_drops_the_rejected_clips(dataset):
    ds = ClipDataset(dataset)
    ds.save_split(Split("old", 0, ("U01", "U02"), ("U03",), tuple(ds.ids_of("U01")[:6] + ds.ids_of("U02")[:6]),
                        tuple(ds.ids_of("U01")[6:]), tuple(ds.ids_of("U03"))))
    _reject_user(dataset, "U02")
    split = ClipDataset(dataset).load_split("old")
    assert len(split.train) == 6 and split.extra["dropped_by_review"] == 6


@pytest.mark.parametrize("change, message", [
    (lambda d: d.update(in_sample_users=d["in_sample_users"] + ["U09"]), "users not in the data set"),
    (lambda d: d.update(out_sample_users=d["in_sample_users"][:1]), "both in-sample and out-sample"),
    (lambda d: d.update(train=d["train"] + d["test_in_sample"][:1]), "in two of train/test"),
    (lambda d: d.update(train=d["train"] + ["U07-001"]), "not in the data set"),
    (lambda d: d.update(test_out_sample=d["test_out_sample"] + d["train"][:1], train=d["train"][1:]),
     "outside its user list"),
])
def test_bad_splits_are_refused(dataset, cli, digest, change, message):
    assert cli("datasets", "split", dataset, "--in-sample", "3", "--out-sample", "1", "--include-rejected").code == 0
    path = dataset / "splits" / "paper.json"
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))
    before = digest(dataset)
    r = cli("validate", dataset, "--split", "paper", "--checkpoint", "mc", "-o", dataset.parent / "v")
    assert r.code == 1 and len(r.err_lines) == 1 and message in r.err and "Traceback" not in r.err
    assert digest(dataset) == before


def _corrupt(root, how: str) -> None:
    npz = root / "clips" / "U03.npz"
    if how == "truncated":
        npz.write_bytes(npz.read_bytes()[:500])
    elif how == "empty":
        npz.write_bytes(b"")
    elif how == "glitch":  # a 3-frame 50 m keypoint glitch in one clip
        with np.load(npz) as z:
            arrays = {k: z[k] for k in z.files}
        arrays["U03-004.x"][10:13, 8] = 50.0
        np.savez_compressed(npz, **arrays)
    elif how == "inf":
        with np.load(npz) as z:
            arrays = {k: z[k] for k in z.files}
        arrays["U03-004.x"][3, 0] = np.inf
        np.savez_compressed(npz, **arrays)
    elif how == "n":
        m = json.loads((root / "manifest.json").read_text())
        m["clips"][30]["n"] = 41
        (root / "manifest.json").write_text(json.dumps(m))


@pytest.mark.parametrize("how, message", [("truncated", "truncated or not an .npz"), ("empty", "truncated or not"),
                                          ("glitch", "50 m from the origin in 3 frames"), ("inf", "infinite"),
                                          ("n", "the manifest says n = 41")])
def test_damaged_data_sets_give_one_line(dataset, cli, digest, how, message):
    _corrupt(dataset, how)
    before = digest(dataset)
    r = cli("datasets", "info", dataset)
    assert r.code == 1 and len(r.err_lines) == 1 and message in r.err, r.err
    assert digest(dataset) == before
    r = cli("quality", "vet", dataset, "--no-html", "--dry-run", "--json")  # vet names what it could not use
    u03 = json.loads(r.out)["users"]["U03"]
    assert r.code == 0 and (u03["status"] == "error" or any(message in m for m in u03["messages"])), u03


def test_keypoint_range_is_one_definition():
    from cchp.policy.safety import SafetyConfig

    assert SafetyConfig().max_abs_coord_m == MAX_ABS_COORD_M
    far = _clip("U01", 0)
    with pytest.raises(DataError, match="beyond 5 m"):
        Clip(far.id, far.user, far.label, far.type, far.x + 6.0, far.conf, far.y, far.t)


def test_vet_fails_when_no_user_can_be_vetted(tmp_path, cli):
    root = tmp_path / "one"
    write_dataset(root, [_clip("U01", 0), _clip("U02", 1)])  # one clip a user: nothing to compare
    r = cli("quality", "vet", root, "--no-html")
    assert r.code == 1 and len(r.err_lines) == 1 and "no user of" in r.err and "could be vetted" in r.err
    assert not (root / "vetting.json").exists()


def test_derive_refuses_a_recording_given_twice(small_recording, tmp_path, cli):
    r = cli("annotate", "derive", small_recording.path, small_recording.path, "-o", tmp_path / "d")
    assert r.code == 1 and len(r.err_lines) == 1 and "same recording" in r.err
    assert not (tmp_path / "d" / "manifest.json").exists()


@pytest.mark.parametrize("option, value", [("--margin-before", "1e9"), ("--margin-after", "-1"), ("--max-gap", "1e6")])
def test_derive_refuses_margins_out_of_range(small_recording, tmp_path, cli, option, value):
    r = cli("annotate", "derive", small_recording.path, "-o", tmp_path / "d", option, value)
    assert r.code == 2 and len(r.err_lines) == 1 and option in r.err and "must be" in r.err  # a usage error


def test_a_duplicate_clip_id_in_a_manifest_is_refused(dataset):
    m = json.loads((dataset / "manifest.json").read_text())
    m["clips"].append(dict(m["clips"][0]))
    (dataset / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(DataError, match="appears twice"):
        ClipDataset(dataset)


def test_npz_read_errors_are_data_errors(dataset):
    (dataset / "clips" / "U01.npz").write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(DataError, match="truncated or not an .npz"):
        ClipDataset(dataset).clip("U01-000")
    assert zipfile.is_zipfile(dataset / "clips" / "U02.npz")


def test_files_written_atomically_are_readable_by_colleagues(dataset, cli):
    import os
    import stat

    old = os.umask(0o022)
    try:
        assert cli("datasets", "split", dataset, "--in-sample", "2", "--out-sample", "1", "--include-rejected").code == 0
        assert cli("quality", "vet", dataset).code == 0
        AnnotationStore(dataset / "annotations.json", {"kind": "dataset"}).edit("U01-000", status="accepted")
    finally:
        os.umask(old)
    for rel in ("manifest.json", "clips/U01.npz", "splits/paper.json", "vetting.json", "vetting.html",
                "annotations.json"):
        assert stat.S_IMODE(os.stat(dataset / rel).st_mode) == 0o644, rel


def test_a_context_that_does_not_see_the_hand_is_refused(tmp_path):
    from quality.context import load_context

    root = tmp_path / "ctx"
    blind = _clip("N01", 1)
    blind.x[:] = np.nan
    write_dataset(root, [_clip("N01", 0), blind])
    with pytest.raises(DataError, match="hardly see the hand"):
        load_context(root)
    write_dataset(root, [_clip("N01", 0), _clip("N01", 2)])
    assert len(load_context(root)) == 2


def test_training_and_its_checkpoint_see_the_review(dataset, cli, tmp_path):
    import os
    import stat

    from cchp.data.split import load_split_data

    assert cli("datasets", "split", dataset, "--in-sample", "3", "--out-sample", "1", "--include-rejected").code == 0
    split = ClipDataset(dataset).load_split("paper")
    user = ClipDataset(dataset).entries[split.train[0]]["user"]
    _reject_user(dataset, user)
    AnnotationStore(dataset / "annotations.json", {"kind": "dataset"}).edit(split.train[-1], start_s=0.0, end_s=0.5)
    data = load_split_data(dataset, "paper")
    assert not any(c.id.startswith(user) for c in data.train)
    assert len(data.train) == len(split.train) - sum(1 for i in split.train if i.startswith(user))
    old = os.umask(0o022)
    try:
        r = cli("train", dataset, "--split", "paper", "--model", "mc", "-o", tmp_path / "mc.pt")
    finally:
        os.umask(old)
    assert r.code == 0, r.err
    assert stat.S_IMODE(os.stat(tmp_path / "mc.pt").st_mode) == 0o644


# every field of a data set is checked where it enters (issue 31) --------------------------------

def _split_first(root) -> None:
    ds = ClipDataset(root)
    ds.save_split(Split("s", 0, ("U01", "U02", "U03"), ("U04",),
                        tuple(i for u in ("U01", "U02", "U03") for i in ds.ids_of(u)[:6]),
                        tuple(i for u in ("U01", "U02", "U03") for i in ds.ids_of(u)[6:]), tuple(ds.ids_of("U04"))))


def _edit_manifest(root, edit) -> None:
    m = json.loads((root / "manifest.json").read_text())
    edit(m)
    (root / "manifest.json").write_text(json.dumps(m))


def _edit_arrays(root, user: str, edit) -> None:
    npz = root / "clips" / f"{user}.npz"
    with np.load(npz) as z:
        arrays = {k: z[k] for k in z.files}
    edit(arrays)
    np.savez_compressed(npz, **arrays)


def _set_clip(key: str, value, index: int = 4):
    return lambda m: m["clips"][index].update({key: value})


def _y(value: float, column: int):
    def edit(arrays):
        arrays["U01-001.y"][5, column] = value
    return edit


#: (what, manifest edit or None, array edit of U01 or None, words of the one line)
BAD_FIELDS = [
    ("label tq+", _set_clip("label", "tq+"), None, "bad motion label 'tq+'"),
    ("type 1 on tz+rx-", _set_clip("type", 1), None, "type 1 does not match label 'tz+rx-'"),
    ("label spelt rotation first", _set_clip("label", "rx-tz+"), None, "is spelt 'tz+rx-'"),
    ("rate 0 Hz", lambda m: m.update(rate_hz=0), None, "rate_hz must be a number of 1..1000 Hz, got 0"),
    ("rate -30 Hz", lambda m: m.update(rate_hz=-30.0), None, "got -30.0"),
    ("rate 60 Hz, steps 1/30 s", lambda m: m.update(rate_hz=60.0), None, "are not 1 / rate_hz = 0.01667 s"),
    ("twist 1e6 m/s", None, _y(1e6, 0), "linear speed of 1e+06 m/s (beyond 5 m/s"),
    ("twist 1e3 rad/s", None, _y(-1e3, 4), "angular speed of 1e+03 rad/s (beyond 20 rad/s"),
]


@pytest.mark.parametrize("what, manifest, arrays, words", BAD_FIELDS, ids=[b[0] for b in BAD_FIELDS])
def test_a_field_out_of_its_range_is_refused_by_info_train_and_eval(dataset, cli, digest, tmp_path, capsys, what,
                                                                     manifest, arrays, words):
    from cchp.cli import main

    _split_first(dataset)
    if manifest:
        _edit_manifest(dataset, manifest)
    if arrays:
        _edit_arrays(dataset, "U01", arrays)
    before = digest(dataset)
    r = cli("datasets", "info", dataset)  # the console script itself, in its own process
    assert r.code == 1 and len(r.err_lines) == 1 and words in r.err and "Traceback" not in r.err, r.err
    for args in (["train", dataset, "--split", "s", "--model", "mc", "-o", tmp_path / "m.pt"],
                 ["eval", dataset, "--split", "s", "--checkpoint", "mc-default"]):  # the same entry point, in-process
        capsys.readouterr()
        code, err = main([str(a) for a in args]), capsys.readouterr().err.strip().splitlines()
        assert code == 1 and len(err) == 1 and words in err[0] and "Traceback" not in err[0], (args, err)
    assert digest(dataset) == before and not (tmp_path / "m.pt").exists()


def test_a_context_with_an_impossible_twist_is_refused_by_run(dataset, cli, digest, tmp_path):
    _edit_arrays(dataset, "U01", _y(1e6, 0))
    before = digest(dataset)
    r = cli("run", "--checkpoint", "default", tmp_path / "no.mcap", "--context", dataset, "--user", "U01")
    assert r.code == 1 and len(r.err_lines) == 1 and "linear speed of 1e+06 m/s" in r.err, r.err
    assert digest(dataset) == before


def test_twist_and_rate_ranges_are_one_definition():
    from annotate.clips import ClipConfig
    from annotate.dataset import MAX_BOX_ANGULAR_SPEED_RAD_S, MAX_BOX_SPEED_M_S, RATE_RANGE_HZ

    ok = _clip("U01", 0)
    for column, limit in ((0, MAX_BOX_SPEED_M_S), (5, MAX_BOX_ANGULAR_SPEED_RAD_S)):
        y = ok.y.copy()
        y[3, column] = limit * 1.01
        with pytest.raises(DataError, match="speed of"):
            Clip(ok.id, ok.user, ok.label, ok.type, ok.x, ok.conf, y, ok.t)
        y[3, column] = limit * 0.99
        Clip(ok.id, ok.user, ok.label, ok.type, ok.x, ok.conf, y, ok.t)
    for rate in (RATE_RANGE_HZ[0] / 2, RATE_RANGE_HZ[1] * 2):
        with pytest.raises(DataError, match="clip rate must be within"):
            ClipConfig(rate_hz=rate)


# splits and vetting agree with the reviewed data (issue 31) -----------------------------------

def _made_split(root, cli) -> dict:
    r = cli("datasets", "split", root, "--in-sample", "3", "--out-sample", "1", "--include-rejected")
    assert r.code == 0, r.err
    return json.loads((root / "splits" / "paper.json").read_text())


def test_a_matching_list_naming_out_sample_clips_is_refused(dataset, cli, digest, tmp_path):
    doc = _made_split(dataset, cli)
    doc["matching"] += doc["test_out_sample"][:2]
    (dataset / "splits" / "paper.json").write_text(json.dumps(doc))
    before = digest(dataset)
    for args in (("eval", dataset, "--split", "paper", "--checkpoint", "mc-default"),
                 ("train", dataset, "--split", "paper", "--model", "mc", "-o", tmp_path / "m.pt")):
        r = cli(*args)
        assert r.code == 1 and len(r.err_lines) == 1 and "matching names 2 clips outside test_in_sample" in r.err, r.err
    assert digest(dataset) == before and not (tmp_path / "m.pt").exists()


def test_after_a_relabel_eval_uses_the_reviewed_matching_lists(dataset, cli, digest):
    doc = _made_split(dataset, cli)
    ds = ClipDataset(dataset)
    train_labels = {(ds.entries[i]["user"], ds.entries[i]["label"]) for i in doc["train"]}
    cid = doc["matching"][0]  # its motion is in its user's train clips: relabel it to one that is not
    user = ds.entries[cid]["user"]
    new = next(m for m in ("tx+", "tx-", "ty+", "ty-", "tz+", "tz-", "rx+", "rz-") if (user, m) not in train_labels)
    AnnotationStore(dataset / "annotations.json", {"kind": "dataset"}).edit(cid, label=new)
    split = ClipDataset(dataset).load_split("paper")
    assert cid in split.extra["mis_motion"] and cid not in split.extra["matching"]
    assert split.extra["matching_rederived"] == 1
    assert len(split.extra["matching"]) == len(doc["matching"]) - 1
    before = digest(dataset)
    r = cli("eval", dataset, "--split", "paper", "--checkpoint", "mc-default", "--json")
    assert r.code == 0, r.err
    counts = json.loads(r.out)["counts"]
    assert counts["matching"] == len(doc["matching"]) - 1 and counts["mis_motion"] == len(doc["mis_motion"]) + 1
    assert digest(dataset) == before  # the split file keeps what was drawn; readers derive the sides


def test_split_refuses_a_vetting_made_before_the_review(dataset, cli, digest):
    assert cli("quality", "vet", dataset, "--no-html").code == 0
    store = AnnotationStore(dataset / "annotations.json", {"kind": "dataset"})
    store.edit("U01-000", note="looks fine")  # a note changes no clip: the vetting still holds
    r = cli("datasets", "split", dataset, "--in-sample", "1", "--out-sample", "1")
    assert "made before the review edits" not in r.err, r.err
    store.edit("U02-003", status="rejected")
    before = digest(dataset)
    r = cli("datasets", "split", dataset, "--in-sample", "1", "--out-sample", "1")
    assert r.code == 1 and len(r.err_lines) == 1, r.err
    assert "made before the review edits" in r.err and f"run `cchp quality vet {dataset}` again" in r.err
    assert digest(dataset) == before
    assert cli("quality", "vet", dataset, "--no-html").code == 0
    r = cli("datasets", "split", dataset, "--in-sample", "1", "--out-sample", "1")
    assert "made before the review edits" not in r.err
