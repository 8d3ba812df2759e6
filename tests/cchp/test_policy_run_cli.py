"""`cchp run`: a replayed recording's hand stream through a checkpoint and the safety filter."""

import importlib.util
import json
import pathlib

import numpy as np

from cchp.checkpoint import save
from cchp.cli import main
from cchp.model import CCHP, CCHPConfig, MotionCloning, MotionCloningParams
from collect.messages import hand3d_message
from collect.recording import RecordingWriter

_spec = importlib.util.spec_from_file_location("h6_toy_clips_r", pathlib.Path(__file__).with_name("toy_clips.py"))
toy = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(toy)
EYE = tuple(map(tuple, np.eye(3)))


def _recording(path, x):
    with RecordingWriter(path) as w:
        for i, frame in enumerate(x):
            t = 1_000_000_000 + i * 33_333_333
            w.write("/hand/keypoints", "cchp.HandKeypoints3D", hand3d_message(t, frame, np.ones(21)), t)
    return path


def test_run_prints_safe_twists_as_json_lines(tmp_path, capsys):
    clip = toy.make_clips(n_users=1, clips_per_user=2, n=30)[0]
    x = clip.x.astype(np.float64)
    x[10:20] = np.nan  # the hand is lost for a third of a second
    rec = _recording(tmp_path / "r.mcap", x)
    save(tmp_path / "mc.pt", MotionCloning(MotionCloningParams(EYE, 20.0, EYE, 20.0)))
    assert main(["run", "--checkpoint", str(tmp_path / "mc.pt"), str(rec), "--json", "--max-linear", "0.1"]) == 0
    captured = capsys.readouterr()
    lines = [json.loads(s) for s in captured.out.strip().splitlines()]
    assert len(lines) == 30
    tw = np.array([ln["twist"] for ln in lines])
    assert np.all(np.isfinite(tw)) and np.all(np.linalg.norm(tw[:, :3], axis=1) <= 0.1)
    assert lines[19]["status"] == "hand-lost" and np.all(tw[19] == 0)
    assert lines[5]["status"] == "ok"
    assert main(["run", str(rec)]) == 2  # the released default, a context model, without --context
    assert "--context" in capsys.readouterr().err


def test_run_context_model_needs_context(tmp_path, capsys):
    save(tmp_path / "c.pt", CCHP(CCHPConfig(hidden=8, d_z=4, f_hand=(8,), f_phi=(8,), f_y=(8,), key_dim=4)))
    assert main(["run", "--checkpoint", str(tmp_path / "c.pt"), str(tmp_path / "none.mcap")]) == 2
    assert "--context" in capsys.readouterr().err


def test_run_cchp_with_a_context_data_set(tmp_path, capsys):
    root, _ = toy.make_dataset(tmp_path / "ctx", n_users=2, clips_per_user=4, n=12, out_users=1)
    save(tmp_path / "c.pt", CCHP(CCHPConfig(hidden=8, d_z=4, f_hand=(8,), f_phi=(8,), f_y=(8,), key_dim=4)))
    rec = _recording(tmp_path / "r.mcap", toy.make_clips(n_users=1, clips_per_user=2, n=20)[0].x)
    assert main(["run", "--checkpoint", str(tmp_path / "c.pt"), str(rec), "--context", str(root), "--user", "U00",
                 "--z", "sample", "--json"]) == 0
    tw = np.array([json.loads(s)["twist"] for s in capsys.readouterr().out.strip().splitlines()])
    assert tw.shape == (20, 6) and np.all(np.isfinite(tw)) and np.all(np.linalg.norm(tw[:, :3], axis=1) <= 0.25)
    assert main(["run", "--checkpoint", str(tmp_path / "c.pt"), str(rec), "--context", str(root), "--user",
                 "NOBODY"]) == 1


def _bad_context(root, how: str) -> None:
    npz = root / "clips" / "U00.npz"
    with np.load(npz) as z:
        arrays = {k: z[k] for k in z.files}
    key = sorted(k for k in arrays if k.endswith(".x"))[0]
    arrays[key][:] = np.nan if how == "nan" else 1e30
    np.savez_compressed(npz, **arrays)


def test_run_refuses_a_context_that_is_all_nan_or_absurd(tmp_path, cli, digest):
    save(tmp_path / "c.pt", CCHP(CCHPConfig(hidden=8, d_z=4, f_hand=(8,), f_phi=(8,), f_y=(8,), key_dim=4)))
    rec = _recording(tmp_path / "r.mcap", toy.make_clips(n_users=1, clips_per_user=2, n=20)[0].x)
    for how, message in (("nan", "hardly see the hand"), ("far", "from the origin")):
        root, _ = toy.make_dataset(tmp_path / f"ctx-{how}", n_users=2, clips_per_user=4, n=12, out_users=1)
        _bad_context(root, how)
        before = digest(root)
        r = cli("run", "--checkpoint", tmp_path / "c.pt", rec, "--context", root, "--user", "U00")
        assert r.code == 1 and len(r.err_lines) == 1 and message in r.err and not r.out, r.err
        assert digest(root) == before


def test_train_refuses_a_keypoint_glitch_in_one_users_clips(tmp_path, cli, digest):
    root, _ = toy.make_dataset(tmp_path / "ds", n_users=3, clips_per_user=4, n=12, out_users=1)
    npz = root / "clips" / "U01.npz"
    with np.load(npz) as z:
        arrays = {k: z[k] for k in z.files}
    key = sorted(k for k in arrays if k.endswith(".x"))[1]
    arrays[key][3:6, 8] = 50.0  # a 3-frame 50 m glitch
    np.savez_compressed(npz, **arrays)
    before = digest(root)
    split = next((root / "splits").glob("*.json")).stem
    r = cli("train", root, "--split", split, "--model", "mc", "-o", tmp_path / "mc.pt")
    assert r.code == 1 and len(r.err_lines) == 1 and "50 m from the origin in 3 frames" in r.err, r.err
    assert not (tmp_path / "mc.pt").exists() and digest(root) == before
