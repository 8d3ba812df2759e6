"""`cchp collect board`, `box` and `calibrate` command lines: outputs and one-line errors."""

from __future__ import annotations

import contextlib
import io
import json

import cv2
import numpy as np
import pytest

from cchp.cli import main
from collect.board import BoardSpec, make_board
from collect.box import BoxModel, detect_markers, make_detector


def _run(*args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    return code, out.getvalue(), err.getvalue()


def test_board_command_writes_detectable_board_and_spec(tmp_path):
    code, out, err = _run("collect", "board", "-o", str(tmp_path / "b.png"), "--dpi", "100", "--squares", "6x4", "--json")
    assert code == 0, err
    r = json.loads(out)
    assert r["width_mm"] == 240 and r["height_mm"] == 160
    spec = json.loads((tmp_path / "b.json").read_text())
    assert spec["format"] == "cchp.board" and spec["squares_x"] == 6
    img = cv2.imread(str(tmp_path / "b.png"), cv2.IMREAD_GRAYSCALE)
    board = make_board(BoardSpec.from_dict(spec))
    _, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(img)
    assert ids is not None and len(ids) == 5 * 3  # every inner corner found


def test_box_command_writes_model_and_printable_faces(tmp_path):
    code, out, err = _run("collect", "box", "-o", str(tmp_path / "box.json"), "--dpi", "100")
    assert code == 0, err
    model = BoxModel.load(tmp_path / "box.json")
    sheet = cv2.imread(str(tmp_path / "box.png"), cv2.IMREAD_GRAYSCALE)
    assert sorted(detect_markers(make_detector(model), sheet)) == [0, 1, 2, 3, 4, 5]


def test_the_output_is_required(capsys):
    with pytest.raises(SystemExit) as e:
        main(["collect", "board"])
    assert e.value.code == 2 and "-o/--out" in capsys.readouterr().err


BAD_BOARD_OPTIONS = [(["--dictionary", "DICT_9X9_1"], "unknown marker dictionary 'DICT_9X9_1'"),
                     (["--squares", "2x2"], "at least 3 x 3 squares"),
                     (["--marker-mm", "50"], "marker_m must be positive and smaller than square_m"),
                     (["--squares", "20x20", "--dictionary", "DICT_4X4_50"], "too few markers"),
                     (["--dpi", "5"], "--dpi: dpi must be between 72 and 1200, got 5")]


@pytest.mark.parametrize("extra, words", BAD_BOARD_OPTIONS, ids=[w for _, w in BAD_BOARD_OPTIONS])
def test_a_bad_board_option_value_is_a_usage_error(tmp_path, extra, words):
    out = tmp_path / "out"
    out.mkdir()
    code, _, err = _run("collect", "board", "-o", str(out / "b.png"), *extra)
    assert code == 2 and err.count("\n") == 1 and err.startswith("cchp: error: ") and words in err, err
    assert list(out.iterdir()) == []


def test_bad_arguments_give_one_line(tmp_path):
    code, _, err = _run("collect", "board", "-o", str(tmp_path / "b.png"), "--squares", "seven")
    assert code == 2 and err.count("\n") == 1 and "7x5" in err
    code, _, err = _run("collect", "board", "-o", str(tmp_path / "b.jpg"))
    assert code == 2 and ".png" in err  # an option value: a usage error
    board = tmp_path / "board.json"
    board.write_text(json.dumps({"format": "cchp.board", "version": 1, **BoardSpec().to_dict()}))
    code, _, err = _run("collect", "calibrate", "--cam0", str(tmp_path / "none0"), "--cam1", str(tmp_path / "none1"),
                        "--board", str(board), "-o", str(tmp_path / "c.json"))
    assert code == 1 and err.count("\n") == 1 and "not a device index" in err
    (tmp_path / "v0").mkdir()
    (tmp_path / "v1").mkdir()
    for d in ("v0", "v1"):
        for i in range(3):
            cv2.imwrite(str(tmp_path / d / f"{i}.png"), np.full((48, 64), 128, np.uint8))
    code, _, err = _run("collect", "calibrate", "--cam0", str(tmp_path / "v0"), "--cam1", str(tmp_path / "v1"),
                        "-o", str(tmp_path / "c.json"))  # finds board.json beside the view folders
    assert code == 1 and "usable board views" in err and not (tmp_path / "c.json").exists()
