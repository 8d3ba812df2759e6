"""Vetting: verdicts, diagnostics, bad input per user, the vetting file."""

import json

import numpy as np
import pytest

from annotate.dataset import ClipDataset, write_dataset
from cchp.core.errors import DataError
from quality.vet import ClipInput, VetConfig, vet_user
from quality.vetting import read_vetting, vet_dataset, write_vetting

RATE_HZ = 30.0
LABELS = ["tx+", "tx-", "ty+", "rz+", "rz-", "tx+ry-", "tz-rx+"] * 3


def _inputs(clips):
    return [ClipInput(c.id, c.label, c.x) for c in clips]


def test_consistent_accepted_inconsistent_rejected(fake_dataset):
    root = fake_dataset(n_users=3, inconsistent=("U02",), n=30)
    report = vet_dataset(ClipDataset(root))
    v = report.verdicts
    assert v["U01"].status == "accepted" and v["U01"].p_value < 1e-4
    assert v["U03"].status == "accepted" and v["U03"].p_value < 1e-4
    assert v["U02"].status == "rejected" and v["U02"].p_value > 1e-4
    assert v["U01"].n_same == 12 + 12  # the 12 doubled type-1 and the 12 doubled type-2 motions
    assert v["U01"].n_same + v["U01"].n_diff == 72 * 71 // 2
    assert v["U01"].same_mean < v["U01"].diff_mean


def test_pair_counts_follow_labels(fakes):
    rng = np.random.default_rng(0)
    v = vet_user("U", _inputs(fakes.user_clips("U", LABELS, rng, n=40)), RATE_HZ)
    assert v.n_same == 7 * 3  # 7 labels x C(3, 2)
    assert v.n_diff == 21 * 20 // 2 - 21
    assert v.distances.shape == (21, 21)


def test_alpha_is_configurable(fakes):
    rng = np.random.default_rng(1)
    clips = _inputs(fakes.user_clips("U", LABELS, rng, n=40))
    p = vet_user("U", clips, RATE_HZ).p_value
    assert vet_user("U", clips, RATE_HZ, VetConfig(alpha=p / 2)).status == "rejected"
    assert vet_user("U", clips, RATE_HZ, VetConfig(alpha=min(p * 2, 0.5))).status == "accepted"


def test_diagnostics_point_at_the_odd_clips(fakes):
    rng = np.random.default_rng(2)
    clips = fakes.user_clips("U", LABELS, rng, n=40)
    odd = {clips[0].id, clips[8].id}  # one tx+ and one tx- performed as other gestures
    for i, gesture in ((0, "tz+"), (8, "rz+ty-")):
        clips[i] = fakes.make_clip("U", i, clips[i].label, fakes.fake_x(gesture, rng, n=40))
    v = vet_user("U", _inputs(clips), RATE_HZ)
    assert set(v.redo) == odd
    motions = {m.label: m for m in v.motions}
    assert motions["tx+"].redo == [clips[0].id] and motions["tx-"].redo == [clips[8].id]
    assert motions["tx+"].ratio > 2 * motions["ty+"].ratio
    assert not motions["ty+"].redo
    by_id = {c.id: c for c in v.clips}
    assert by_id[clips[0].id].nearest_label != "tx+" and by_id[clips[1].id].nearest_label == "tx-"


def test_single_label_user_is_an_error_and_others_go_on(tmp_path, fakes):
    rng = np.random.default_rng(3)
    clips = fakes.user_clips("U01", ["tx+"] * 4, rng, n=30) + fakes.user_clips("U02", LABELS, rng, n=30)
    report = vet_dataset(ClipDataset(write_dataset(tmp_path / "d", clips)))
    bad = report.verdicts["U01"]
    assert bad.status == "error" and any("only one motion label (tx+)" in m for m in bad.messages)
    assert report.verdicts["U02"].status == "accepted"


def test_labels_with_single_clips_only_is_an_error(fakes):
    rng = np.random.default_rng(4)
    v = vet_user("U", _inputs(fakes.user_clips("U", ["tx+", "ty+", "tz+", "rx+"], rng, n=30)), RATE_HZ)
    assert v.status == "error" and any("fewer than two same-label pairs" in m for m in v.messages)


def test_motion_losing_its_second_clip_is_named(fakes):
    rng = np.random.default_rng(5)
    clips = fakes.user_clips("U", LABELS, rng, n=30)
    target = [c for c in clips if c.label == "rz-"]
    for c in target[:2]:
        c.x[:] = np.nan
    v = vet_user("U", _inputs(clips), RATE_HZ)
    assert v.status == "accepted"
    assert set(v.excluded) == {c.id for c in target[:2]}
    assert any("rz-" in m and "fewer than two usable clips" in m for m in v.messages)


def test_nan_frames_interpolated_with_a_message(fakes):
    rng = np.random.default_rng(6)
    clips = fakes.user_clips("U", LABELS, rng, n=30)
    clips[3].x[5:9] = np.nan
    clips[4].x[:, 0] = np.nan  # wrist lost throughout
    v = vet_user("U", _inputs(clips), RATE_HZ)
    assert any("1 clip(s) have frames with compared keypoints missing (4 frames interpolated" in m and clips[3].id in m
               for m in v.messages)
    assert clips[4].id in v.excluded and "every frame" in v.excluded[clips[4].id]
    assert v.status == "accepted"


def _add_empty_clip(root, user="U01"):
    m = json.loads((root / "manifest.json").read_text())
    npz = root / f"clips/{user}.npz"
    with np.load(npz) as z:
        arrays = {k: z[k] for k in z.files}
    cid = f"{user}-999"
    arrays |= {f"{cid}.x": np.zeros((0, 21, 3), np.float32), f"{cid}.conf": np.zeros((0, 21), np.float32),
               f"{cid}.y": np.zeros((0, 6), np.float32), f"{cid}.t": np.zeros(0)}
    np.savez(npz, **arrays)
    m["clips"].append({"id": cid, "user": user, "label": "tx+", "type": 1, "n": 0, "file": f"clips/{user}.npz"})
    (root / "manifest.json").write_text(json.dumps(m))
    return cid


def test_empty_clip_excluded_and_vetting_file_written(tmp_path, fakes):
    rng = np.random.default_rng(7)
    clips = fakes.user_clips("U01", LABELS, rng, n=30) + fakes.user_clips("U02", LABELS, rng, consistent=False, n=30)
    root = write_dataset(tmp_path / "d", clips, users={"U01": {}, "U02": {}})
    cid = _add_empty_clip(root)
    ds = ClipDataset(root)
    report = vet_dataset(ds)
    assert cid in report.verdicts["U01"].excluded and "empty" in report.verdicts["U01"].excluded[cid]
    before = sorted(p.name for p in (root / "clips").iterdir())
    path = write_vetting(ds, report)
    assert path == root / "vetting.json"
    d = read_vetting(root)
    assert d["accepted_users"] == ["U01"] and d["rejected_users"] == ["U02"]
    assert d["rejected_clips"] == [cid]
    assert d["users"]["U02"]["p_value"] > 1e-4 and d["config"]["alpha"] == 1e-4
    assert sorted(p.name for p in (root / "clips").iterdir()) == before
    assert len(ClipDataset(root)) == len(clips) + 1  # nothing deleted
    assert not list(root.glob(".vetting.json.*"))  # no temporary left behind


def test_unknown_user_and_bad_vetting_file(tmp_path, fakes):
    rng = np.random.default_rng(8)
    root = write_dataset(tmp_path / "d", fakes.user_clips("U01", LABELS, rng, n=20))
    with pytest.raises(DataError, match="no user"):
        vet_dataset(ClipDataset(root), users=["U09"])
    (root / "vetting.json").write_text("{")
    with pytest.raises(DataError, match="quality vet"):
        read_vetting(root)


@pytest.mark.parametrize("kwargs", [{"alpha": 0.0}, {"alpha": 1.5}, {"window": 0}, {"nan_policy": "zero"},
                                    {"max_nan_fraction": 1.0}, {"redo_ratio": 0.0}])
def test_vet_config_rejects_bad_values(kwargs):
    with pytest.raises(DataError):
        VetConfig(**kwargs)
