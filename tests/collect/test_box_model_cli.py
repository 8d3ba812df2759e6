"""`cchp collect box` describes a real cube (face ids, marker turns) and box models that cannot exist are refused."""

from __future__ import annotations

import contextlib
import copy
import hashlib
import io
import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from cchp.cli import main
from cchp.core.errors import DataError
from collect.box import detect_markers, make_detector
from collect.box_model import BoxModel, cube_box, default_box, describe, face_turn_deg

IDS = "+x=4,-x=5,+y=2,-y=0,+z=3,-z=1"


def _cli(*args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    return code, out.getvalue(), err.getvalue()


def _subprocess(*args):
    return subprocess.run([sys.executable, "-m", "cchp.cli", *args], capture_output=True, text=True, timeout=120)


def _one_line(r, code):
    lines = r.stderr.strip().splitlines()
    assert r.returncode == code and len(lines) == 1 and lines[0].startswith("cchp: error:"), r.stderr
    assert "Traceback" not in r.stderr
    return lines[0]


def test_box_writes_the_layout_it_was_given_and_prints_it(tmp_path):
    code, out, err = _cli("collect", "box", "-o", str(tmp_path / "box.json"), "--side-mm", "100", "--marker-mm", "80",
                          "--ids", IDS, "--marker-rotation=-y=90,+z=180", "--dpi", "100")
    assert code == 0, err
    assert "a 100 mm cube, 80 mm DICT_4X4_50 markers" in out
    assert "face -y  marker id   0, marker top towards box -x, turned 90 deg" in out
    assert "face +z  marker id   3, marker top towards box -y, turned 180 deg" in out
    assert "face +x  marker id   4, marker top towards box +z" in out
    model = BoxModel.load(tmp_path / "box.json")
    assert {f.name: f.marker_id for f in model.faces} == {"+x": 4, "-x": 5, "+y": 2, "-y": 0, "+z": 3, "-z": 1}
    assert {f.name: face_turn_deg(f) for f in model.faces} == {"+x": 0, "-x": 0, "+y": 0, "-y": 90, "+z": 180, "-z": 0}
    assert model.size_m == (0.1, 0.1, 0.1) and model.marker_size_m == 0.08


def test_the_printed_sheet_carries_each_marker_turned_as_the_model_says(tmp_path):
    code, _, err = _cli("collect", "box", "-o", str(tmp_path / "box.json"), "--ids", IDS,
                        "--marker-rotation=-y=90", "--dpi", "100")
    assert code == 0, err
    model = BoxModel.load(tmp_path / "box.json")
    sheet = cv2.imread(str(tmp_path / "box.png"), cv2.IMREAD_GRAYSCALE)
    found = detect_markers(make_detector(model), sheet)
    assert sorted(found) == [0, 1, 2, 3, 4, 5]
    upright, turned = found[4], found[0]  # +x upright, -y turned 90 deg counter-clockwise
    assert abs(upright[0, 1] - upright[1, 1]) < 2 and upright[1, 0] > upright[0, 0]   # top edge left -> right
    assert abs(turned[0, 0] - turned[1, 0]) < 2 and turned[0, 1] > turned[1, 1]       # top edge now on the left


def test_default_layout_is_unchanged():
    m, d = cube_box(), default_box()
    assert [(f.name, f.marker_id) for f in m.faces] == list(zip(["+x", "-x", "+y", "-y", "+z", "-z"], range(6)))
    np.testing.assert_array_equal(d.faces[0].R, [[0, 0, 1], [1, 0, 0], [0, 1, 0]])
    assert describe(d)[4] == "face +z  marker id   4, marker top towards box +y"


def test_a_face_without_a_marker_and_a_bigger_dictionary(tmp_path):
    code, out, err = _cli("collect", "box", "-o", str(tmp_path / "b.json"), "--dictionary", "DICT_ARUCO_ORIGINAL",
                          "--ids", "+x=1000,-x=7,+y=8,-y=9,+z=10,-z=none", "--dpi", "100", "--json")
    assert code == 0, err
    r = json.loads(out)
    assert [f["name"] for f in r["faces"]] == ["+x", "-x", "+y", "-y", "+z"] and r["faces"][0]["marker_id"] == 1000


BAD_OPTIONS = [(["--ids", "+x=0,-x=0,+y=2,-y=3,+z=4,-z=5"], "marker id 0 is on both +x and -x"),
               (["--ids", "+x=0,-x=1,+y=2,-y=3,+z=4,-z=50"], "-z=50: not a marker id of DICT_4X4_50 (0..49)"),
               (["--ids", "+x=0,-x=1"], "missing +y -y +z -z"),
               (["--ids", "+x=0,-x=1,+y=2,-y=3,+z=4,-w=5"], "unknown face '-w'"),
               (["--ids", "+x=0,+x=1"], "face +x is given twice"),
               (["--ids", "+x=a,-x=1,+y=2,-y=3,+z=4,-z=5"], "+x=a: not a marker id"),
               (["--marker-rotation", "45"], "steps of 90 degrees"),
               (["--marker-rotation=-y=ninety"], "not an angle"),
               (["--side-mm", "100", "--marker-mm", "100"], "--marker-mm (100) must be positive and smaller"),
               (["--dictionary", "DICT_9X9_1"], "--dictionary 'DICT_9X9_1' is not one of"),
               (["--dpi", "5"], "--dpi: dpi must be between 72 and 1200, got 5")]


@pytest.mark.parametrize("extra, words", BAD_OPTIONS, ids=[w for _, w in BAD_OPTIONS])
def test_bad_box_options_give_one_line_and_write_nothing(tmp_path, extra, words):
    r = _subprocess("collect", "box", "-o", str(tmp_path / "box.json"), *extra)
    assert words in _one_line(r, 2)
    assert list(tmp_path.iterdir()) == []


def _bad(d, what):
    d = copy.deepcopy(d)
    f = d["faces"]
    if what == "id outside":
        f[2]["marker_id"] = 50
    elif what == "duplicate":
        f[4]["marker_id"] = 1
    elif what == "size zero":
        d["size_m"] = [0.12, 0.0, 0.12]
    elif what == "size negative":
        d["size_m"] = [-0.12, 0.12, 0.12]
    elif what == "marker too big":
        d["marker_size_m"] = 0.125
    elif what == "marker zero":
        d["marker_size_m"] = 0.0
    elif what == "id not an integer":
        f[0]["marker_id"] = 1.5
    elif what == "no faces":
        d["faces"] = []
    return d


BAD_MODELS = [("id outside", "faces[2] (+y): marker_id 50 is not in DICT_4X4_50 (ids 0..49)"),
              ("duplicate", "faces[1] and faces[4] (+z) both carry marker id 1"),
              ("size zero", "size_m must be 3 positive lengths"), ("size negative", "size_m must be 3 positive"),
              ("marker too big", "faces[0] (+x): the 125.0 mm marker does not fit on the 120.0 x 120.0 mm face"),
              ("marker zero", "marker_size_m must be in (0, 1)"), ("id not an integer", "faces[0].marker_id must be"),
              ("no faces", "faces is empty")]


@pytest.mark.parametrize("what, words", BAD_MODELS, ids=[b[0] for b in BAD_MODELS])
def test_load_refuses_impossible_models_naming_file_and_field(tmp_path, what, words):
    path = tmp_path / "box.json"
    path.write_text(json.dumps(_bad(default_box().to_dict(), what)))
    with pytest.raises(DataError) as e:
        BoxModel.load(path)
    assert str(e.value) == f"box model {path}: {words}" or (str(e.value).startswith(f"box model {path}: ")
                                                           and words in str(e.value)), str(e.value)


@pytest.mark.parametrize("what, words", BAD_MODELS[:2] + BAD_MODELS[4:5], ids=["outside", "duplicate", "big"])
def test_record_refuses_an_impossible_box_before_doing_anything(tmp_path, what, words):
    from collect.synth.rig import default_rig

    box = tmp_path / "box.json"
    box.write_text(json.dumps(_bad(default_box().to_dict(), what)))
    calib = tmp_path / "calib.json"
    default_rig().save(calib)
    before = [hashlib.sha256(p.read_bytes()).hexdigest() for p in (box, calib)]
    out = tmp_path / "rec.mcap"
    r = _subprocess("collect", "record", "--cam0", str(tmp_path), "--cam1", str(tmp_path), "--calibration", str(calib),
                    "--box", str(box), "--user", "U", "--handler", "H", "-o", str(out))
    line = _one_line(r, 1)
    assert line.startswith(f"cchp: error: box model {box}: ") and words in line
    assert not out.exists() and [hashlib.sha256(p.read_bytes()).hexdigest() for p in (box, calib)] == before
