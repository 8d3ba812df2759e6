"""Impossible calibrations are refused at load, naming the file and the field, before any command does anything."""

from __future__ import annotations

import copy
import hashlib
import json
import subprocess
import sys

import numpy as np
import pytest

from cchp.core.errors import DataError
from collect.calib_check import check_distortion
from collect.geometry import Calibration
from collect.render import stereo_rig, write_videos
from collect.synth.rig import default_rig

GOOD = default_rig().to_dict()


def _cam(d, i=0):
    return d["cameras"][i]


def _set(path: str, value):
    def edit(d):
        cam, field, *idx = path.split(".")
        target = d["cameras"][int(cam)]
        if not idx:
            target[field] = value
        else:
            row = target[field]
            for k in idx[:-1]:
                row = row[int(k)]
            row[int(idx[-1])] = value
    return edit


def _zero_k(d):
    _cam(d)["K"] = [[0.0] * 3 for _ in range(3)]


def _reflect(d):
    _cam(d)["R"] = (np.array(_cam(d)["R"]) * [[1], [1], [-1]]).tolist()


def _same_place(d):
    _cam(d, 1)["R"], _cam(d, 1)["t"] = _cam(d, 0)["R"], _cam(d, 0)["t"]


#: (what is wrong, edit, the words the one-line error must carry)
BAD = [("K all zeros", _zero_k, "K: must be"),
       ("K zeros, right layout", lambda d: _cam(d).update(K=[[0.0, 0, 0], [0, 0.0, 0], [0, 0, 1.0]]),
        "K: focal lengths"),
       ("negative focal length", _set("0.K.1.1", -560.0), "K: focal lengths"),
       ("pixel aspect", _set("0.K.1.1", 5 * 560.0), "pixel aspect"),
       ("principal point outside", _set("0.K.0.2", 900.0), "principal point (900, 239.5)"),
       ("distortion 1e6", _set("0.dist.0", 1e6), "dist: "),
       ("folding distortion", lambda d: _cam(d).update(dist=[-3.0, 0, 0, 0, 0]), "fold or stretch"),
       ("R not orthonormal", _set("0.R.0.0", 1.5), "R: not orthonormal"),
       ("R a reflection", _reflect, "R: determinant -1"),
       ("t not finite", _set("0.t.2", float("nan")), "t: must be a finite"),
       ("zero baseline", _same_place, "0.0 mm apart"),
       ("zero image size", _set("1.width", 0), "width/height"),
       ("camera 1e30 m away", _set("0.t.0", 1e30), "t: puts the camera 1e+30 m from the world origin"),
       ("t in millimetres", lambda d: _cam(d, 1).update(t=[v * 1000 for v in _cam(d, 1)["t"]]), "at most 10 m")]


def _write(tmp_path, edit):
    d = copy.deepcopy(GOOD)
    edit(d)
    path = tmp_path / "calib.json"
    path.write_text(json.dumps(d))  # NaN written as the JSON token NaN, as a careless tool would
    return path


@pytest.mark.parametrize("what, edit, words", BAD, ids=[b[0] for b in BAD])
def test_load_refuses_naming_file_camera_and_field(tmp_path, what, edit, words):
    path = _write(tmp_path, edit)
    with pytest.raises(DataError) as e:
        Calibration.load(path)
    msg = str(e.value)
    assert msg.startswith(f"calibration {path}: ") and words in msg, msg
    assert "camera" in msg and "\n" not in msg


def test_the_good_rig_and_real_lenses_pass():
    Calibration.from_dict(GOOD)
    for dist in ([-0.12, 0.05, 0, 0, 0], [-0.4, 0.2, 0.001, -0.002, 0.0], [0.05, -0.1, 0.001, -0.002, 0.02],
                 [-0.35, 0.15, 0, 0, -0.03]):
        check_distortion("cam0", 640, 480, np.array(_cam(GOOD)["K"]), np.array(dist))


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    d = tmp_path_factory.mktemp("vids")
    from collect.box import default_box

    calib = stereo_rig()
    paths = write_videos(calib, default_box(), np.stack([np.eye(3)] * 3), np.tile([0.0, 0.0, 0.2], (3, 1)), d,
                         supersample=1)
    return paths


def _hash(paths):
    return [hashlib.sha256(p.read_bytes()).hexdigest() for p in paths]


@pytest.mark.parametrize("what, edit, words", [BAD[0], BAD[2], BAD[5], BAD[10], BAD[12]],
                         ids=["K0", "fneg", "dist", "base", "far"])
def test_record_refuses_before_doing_anything(videos, tmp_path, what, edit, words):
    calib = _write(tmp_path, edit)
    inputs = [calib, *videos]
    before = _hash(inputs)
    out = tmp_path / "rec.mcap"
    r = subprocess.run([sys.executable, "-m", "cchp.cli", "collect", "record", "--cam0", str(videos[0]), "--cam1",
                        str(videos[1]), "--calibration", str(calib), "--user", "U", "--handler", "H", "--protocol",
                        "none", "-o", str(out)], capture_output=True, text=True, timeout=120)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 1 and len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[0].startswith(f"cchp: error: calibration {calib}: ") and words in lines[0]
    assert "argmin" not in r.stderr and not out.exists() and _hash(inputs) == before


def test_calibrate_refuses_impossible_given_intrinsics(videos, tmp_path):
    calib = _write(tmp_path, _zero_k)
    before = _hash([calib])
    (tmp_path / "v0").mkdir()
    (tmp_path / "v1").mkdir()
    r = subprocess.run([sys.executable, "-m", "cchp.cli", "collect", "calibrate", "--cam0", str(tmp_path / "v0"),
                        "--cam1", str(tmp_path / "v1"), "--squares", "7x5", "--square-mm", "40", "--marker-mm", "30",
                        "--dictionary", "DICT_5X5_100", "--intrinsics", str(calib), "-o", str(tmp_path / "c.json")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and r.stderr.count("\n") == 1 and f"calibration {calib}: camera cam0 K" in r.stderr
    assert not (tmp_path / "c.json").exists() and _hash([calib]) == before


def test_a_recording_with_an_impossible_calibration_names_the_attachment(tmp_path):
    from collect import RecordingError, RecordingWriter, open_recording

    bad = copy.deepcopy(GOOD)
    _zero_k(bad)
    with RecordingWriter(tmp_path / "r.mcap") as w:
        w.add_attachment("calibration.json", json.dumps(bad).encode(), "application/json")
    with pytest.raises(RecordingError, match=r"calibration.json attachment: camera cam0 K"):
        open_recording(tmp_path / "r.mcap").calibration
