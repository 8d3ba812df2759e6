"""Generated recordings: readable by the recorder's reader, true to their ground truth, reproducible."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from annotate.dataset import ClipDataset
from collect import open_recording
from collect.streams import read_box_track, read_cues, read_hand3d, read_truth_style, read_truth_twist
from annotate.truth import write_truth_dataset
from collect.synth.generate import generate
from collect.synth.hand_model import bone_lengths


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> tuple[Path, Path, object]:
    root = tmp_path_factory.mktemp("synth")
    res = generate(root / "rec", n_users=2, clips_per_user=3, seed=5, keep_truth=True, processes=1,
                   progress=False)
    write_truth_dataset(res, root / "clips")
    return root, root / "clips", res


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def test_reader_accepts_every_file_and_sees_the_recorder_topics(small):
    _, _, res = small
    assert len(res.recordings) == 2
    for path in res.recordings:
        rec = open_recording(path)
        rec.verify()
        have = set(rec.topics())
        assert {"/cam0/hand2d", "/cam1/hand2d", "/cam0/aruco", "/cam1/aruco", "/hand/keypoints", "/box/track",
                "/cue", "/truth/twist", "/truth/hand", "/truth/style"} <= have
        assert rec.metadata["session"]["synthetic"] == "true"
        assert json.loads(rec.metadata["synthetic"]["user"])["id"] == rec.metadata["session"]["user_id"]
        assert rec.calibration is not None and len(rec.calibration.cameras) == 2
        assert rec.protocol is not None and len(rec.protocol.cues) == 3
        cues = read_cues(rec)
        assert [c.event for c in cues] == ["countdown", "start", "end"] * 3
        style = read_truth_style(rec)
        assert style["user"] == rec.metadata["session"]["user_id"] and isinstance(style["consistent"], bool)


def test_collect_info_accepts_the_files(small):
    from collect.info import recording_info

    _, _, res = small
    for path in res.recordings:
        info = recording_info(path)
        assert info["topics"]


def test_true_bone_lengths_are_constant_and_sensed_ones_within_noise(small):
    _, _, res = small
    rec = open_recording(res.recordings[0])
    from collect.streams import read_truth_hand

    _, truth, _ = read_truth_hand(rec)
    bl = bone_lengths(truth)
    assert np.all(np.ptp(bl, axis=0) < 5e-6)  # micrometre rounding in the file
    _, xyz, _ = read_hand3d(rec)
    sensed = bone_lengths(xyz)
    ok = np.isfinite(sensed)
    assert ok.mean() > 0.5
    # triangulated from noisy 2D detections: no drift over the session, spread within a centimetre, and
    # near the truth (noise makes short bones look longer: |L + e| > L on average)
    med = np.nanmedian(sensed, axis=0)
    half = len(sensed) // 2
    drift = np.nanmedian(sensed[:half], axis=0) - np.nanmedian(sensed[half:], axis=0)
    assert np.all(np.abs(drift) < 0.005)
    assert np.all(np.nanmedian(np.abs(sensed - med), axis=0) < 0.015)
    assert np.all(np.abs(med - bl[0]) < 0.012)


def test_true_twists_integrate_to_the_true_box_poses(small):
    _, _, res = small
    t_ns, twist, pos, quat = read_truth_twist(open_recording(res.recordings[1]))
    dt = np.diff(t_ns) / 1e9
    p = pos[0] + np.concatenate([np.zeros((1, 3)), np.cumsum(twist[:-1, :3] * dt[:, None], axis=0)])
    assert np.abs(p - pos).max() < 1e-4
    R = Rotation.from_quat(quat[0])
    err = []
    for k in range(len(t_ns) - 1):
        R = Rotation.from_rotvec(twist[k, 3:] * dt[k]) * R
        err.append((Rotation.from_quat(quat[k + 1]) * R.inv()).magnitude())
    assert max(err) < 1e-4


def test_box_track_follows_the_truth(small):
    _, _, res = small
    rec = open_recording(res.recordings[0])
    bt = read_box_track(rec)
    t_true, _, pos, _ = read_truth_twist(rec)
    assert bt.valid.mean() > 0.9
    p_true = np.stack([np.interp(bt.t_ns, t_true, pos[:, i]) for i in range(3)], axis=1)
    err = np.linalg.norm(bt.position - p_true, axis=1)[bt.valid]
    assert np.median(err) < 0.003


def test_clip_dataset_from_the_generator(small):
    _, clips, res = small
    ds = ClipDataset(clips)
    assert len(ds) == 6 and ds.user_ids() == ["U01", "U02"]
    for uid in ds.user_ids():
        assert {"family", "consistent", "lag"} <= set(ds.users[uid])
    c = ds.clip("U01-000")
    rec = open_recording(res.recordings[0])
    assert c.source["recording"] == rec.content_hash()
    assert c.n == 151 and c.x.shape == (151, 21, 3) and c.y.shape == (151, 6)
    assert c.label == rec.protocol.cues[0].label and c.type == rec.protocol.cues[0].motion.type
    # the label's commanded components carry the motion
    d = np.abs(rec.protocol.cues[0].motion.direction()) > 0
    peak = np.abs(c.y).max(axis=0)
    for group in (slice(0, 3), slice(3, 6)):
        on, off = peak[group][d[group]], peak[group][~d[group]]
        if on.size:
            assert on.min() > 4 * off.max()


def test_same_seed_gives_byte_identical_files_whatever_the_process_count(tmp_path):
    one = generate(tmp_path / "a", n_users=2, clips_per_user=1, seed=9, processes=1, progress=False)
    two = generate(tmp_path / "b", n_users=2, clips_per_user=1, seed=9, processes=2, progress=False)
    other = generate(tmp_path / "c", n_users=1, clips_per_user=1, seed=10, processes=1, progress=False)
    assert [_sha(p) for p in one.recordings] == [_sha(p) for p in two.recordings]
    assert _sha(other.recordings[0]) != _sha(one.recordings[0])


def test_refuses_to_overwrite_and_bad_arguments(small, tmp_path):
    from cchp.core.errors import DataError

    _, _, res = small
    with pytest.raises(DataError, match="--overwrite"):
        generate(res.recordings[0].parent, n_users=1, clips_per_user=1, seed=5, progress=False)
    with pytest.raises(DataError):  # a domain error: `cchp datasets synth` words it as a usage error (exit 2)
        generate(tmp_path, n_users=0)
    with pytest.raises(DataError):
        generate(tmp_path, clips_per_user=73)
