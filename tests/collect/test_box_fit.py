"""A box model that does not fit the cube is reported, per frame and for the recording (recorder and info)."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest

from cchp.cli import main
from cchp.core.so3 import exp_map
from collect import messages as M
from collect.box import detect_markers, estimate_box_pose, make_detector
from collect.box_fit import MISFIT, BoxFit
from collect.box_model import cube_box
from collect.render import RenderEffects, box_views, stereo_rig, write_videos
from collect.recording import RecordingWriter
from collect.streams import read_box_track

CALIB = stereo_rig(baseline_m=0.36, distance_m=0.8, height_m=0.4, target=(0.0, 0.0, 0.2))
#: the real cube: ids laid out unlike the default, one marker glued turned
REAL_IDS = {"+x": 4, "-x": 5, "+y": 2, "-y": 0, "+z": 3, "-z": 1}
REAL = cube_box(0.1, 0.08, REAL_IDS, {"-y": 90})


def _angle(Ra, Rb):
    return float(np.degrees(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1))))


def _track(model, n=24, seed=0):
    """Estimate the REAL cube's pose with ``model`` on rendered frames of random orientation."""
    rng = np.random.default_rng(seed)
    det, fit, err = make_detector(model), BoxFit(), []
    for _ in range(n):
        R, t = exp_map(rng.normal(size=3)), np.array([0.0, 0.0, 0.2])
        imgs = box_views(CALIB, REAL, R, t, rng, RenderEffects(noise=2), supersample=1)
        p = estimate_box_pose(CALIB.cameras, [detect_markers(det, im, model.marker_ids) for im in imgs], model)
        fit.add(p.valid, p.n_markers, p.n_rejected, p.flags, p.reproj_px)
        if p.valid:
            err.append(_angle(p.R, R))
    return fit.summary(), float(np.median(err))


def test_the_right_model_fits_and_the_wrong_layouts_do_not():
    right, right_err = _track(REAL)
    assert right["fits"] and right["rejecting_frames"] <= 1 and right_err < 1.0
    wrong, wrong_err = _track(cube_box(0.1, 0.08))  # the default layout: ids 0..5 on +x -x +y -y +z -z
    assert wrong["fits"] is False and wrong["rejecting_share"] > 0.8 and wrong["markers_rejected_share"] > 0.3
    assert wrong["residual_median_px"] < 1.5  # each marker alone fits: the residual alone would not tell
    assert wrong_err > 30 and wrong["verdict"].startswith(MISFIT)
    unturned, _ = _track(cube_box(0.1, 0.08, REAL_IDS))  # right ids, but the turned marker taken as upright
    assert unturned["fits"] is False


def test_the_verdict_rules():
    fit = BoxFit()
    for _ in range(4):
        fit.add(True, 2, 1, ("outlier_markers_rejected",), 0.5)
    assert fit.summary()["fits"] is None and "not judged" in fit.summary()["verdict"]
    fit.add(True, 2, 2, ("outlier_markers_rejected",), 0.5)
    s = fit.summary()
    assert s["fits"] is False and s["markers_rejected_share"] == pytest.approx(6 / 16)
    assert s["verdict"].startswith(f"{MISFIT}: 5 of 5 tracked frames with two or more markers rejected some (38% of 16")
    old = BoxFit()  # recordings written before n_markers_rejected: the flag tells
    for k in range(10):
        old.add(True, 3, None, ("outlier_markers_rejected",) if k < 3 else (), 0.4)
    old.add(False, 0, None, ("no_markers",), None)
    s = old.summary()
    assert s["fits"] is True and s["rejecting_frames"] == 3 and s["markers_seen"] is None and s["frames"] == 11


def test_an_old_recording_without_the_new_field_still_reads_and_is_judged(tmp_path):
    from collect.info import recording_info

    with RecordingWriter(tmp_path / "old.mcap") as w:
        for k in range(8):
            msg = M.box_track_message(k * 10**8, np.zeros(3), np.array([0, 0, 0, 1.0]), 2, 0.3,
                                      ("outlier_markers_rejected",))
            assert "n_markers_rejected" not in msg
            w.write("/box/track", "cchp.BoxTrack", msg, k * 10**8)
    assert read_box_track(tmp_path / "old.mcap").n_rejected.tolist() == [-1] * 8
    box = recording_info(tmp_path / "old.mcap")["box"]
    assert box["fits"] is False and box["markers_seen"] is None and box["rejecting_frames"] == 8


def _cli(*args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    d = tmp_path_factory.mktemp("boxfit")
    n = 30
    R0 = exp_map([0.5, -0.4, 0.3])
    R = np.stack([exp_map(np.radians(3 * k) * np.array([0.6, 0.5, 0.3])) @ R0 for k in range(n)])
    t = np.tile([0.0, 0.0, 0.2], (n, 1))
    paths = write_videos(CALIB, REAL, R, t, d, supersample=1)
    CALIB.save(d / "calib.json")
    return d, paths


def _record(d, paths, box, out):
    return _cli("collect", "record", "--cam0", str(paths[0]), "--cam1", str(paths[1]), "--calibration",
                str(d / "calib.json"), "--box", str(box), "--user", "U", "--handler", "H", "--protocol", "none",
                "-o", str(out))


def test_record_and_info_say_when_the_box_model_does_not_fit(videos, tmp_path):
    d, paths = videos
    assert _cli("collect", "box", "-o", str(tmp_path / "wrong.json"), "--side-mm", "100", "--marker-mm", "80",
                "--dpi", "100")[0] == 0
    code, out, err = _record(d, paths, tmp_path / "wrong.json", tmp_path / "wrong.mcap")
    assert code == 0, err
    head, warning = out.strip().splitlines()
    assert "box tracked" in head and warning.startswith(f"warning: {MISFIT}: ")
    code, out, err = _cli("collect", "info", str(tmp_path / "wrong.mcap"))
    assert code == 0 and f"; {MISFIT}: " in out
    code, out, err = _cli("collect", "info", str(tmp_path / "wrong.mcap"), "--json")
    box = json.loads(out)["box"]
    assert box["fits"] is False and box["rejecting_share"] > 0.5 and box["markers_rejected"] > 0
    bt = read_box_track(tmp_path / "wrong.mcap")
    assert (bt.n_rejected[bt.valid] >= 0).all() and (bt.n_rejected > 0).sum() == box["rejecting_frames"]


def test_the_right_box_model_records_without_a_warning(videos, tmp_path):
    d, paths = videos
    code, _, err = _cli("collect", "box", "-o", str(tmp_path / "right.json"), "--side-mm", "100", "--marker-mm", "80",
                        "--ids", ",".join(f"{k}={v}" for k, v in REAL_IDS.items()), "--marker-rotation=-y=90",
                        "--dpi", "100")
    assert code == 0, err
    code, out, err = _record(d, paths, tmp_path / "right.json", tmp_path / "right.mcap")
    assert code == 0, err
    assert len(out.strip().splitlines()) == 1 and "box tracked 100%" in out and "health clean" in out
    code, out, _ = _cli("collect", "info", str(tmp_path / "right.mcap"))
    assert "box model fits the markers seen: 0 of" in out
