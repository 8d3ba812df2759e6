"""`cchp collect calibrate` on rendered sessions: the board is never guessed, the world view is chosen and
checked level, unused views are named, and intrinsics can be fixed or given."""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from cchp.cli import main
from cchp.core.so3 import exp_map
from collect.board import BoardSpec
from collect.geometry import Calibration
from collect.render import RenderEffects, board_quad, charuco_views, render_view, stereo_rig

SPEC = BoardSpec()
TRUTH = stereo_rig(distance_m=0.6, height_m=0.6, target=(0.14, -0.1, 0.0), dist=[-0.12, 0.05, 0, 0, 0])
TILT_DEG = 62.0
FX = RenderEffects(blur_px=0.6, noise=2.0, ramp=0.15)


def _pair(quad, rng):
    return [render_view(cam, [quad], FX, rng) for cam in TRUTH.cameras]


def _on_table(dx, dy, turn_deg):
    return board_quad(SPEC, R=exp_map(np.radians(turn_deg) * np.array([0, 0, 1.0])), t=np.array([dx, dy, 0.0]))


def _tilted(rng):
    """The board lifted 10 cm and tilted TILT_DEG about world x, towards the cameras."""
    w, h = SPEC.size_m
    c = np.array([w / 2, -h / 2, 0.0])
    R = exp_map(np.radians(TILT_DEG) * np.array([1.0, 0, 0]))
    return board_quad(SPEC, R=R, t=c + [0, 0, 0.1] - R @ c)


def _write(folder, pairs):
    for cam in ("cam0", "cam1"):
        (folder / cam).mkdir(parents=True)
    for i, (a, b) in enumerate(pairs):
        cv2.imwrite(str(folder / "cam0" / f"{i:02d}.png"), a)
        cv2.imwrite(str(folder / "cam1" / f"{i:02d}.png"), b)
    (folder / "board.json").write_text(json.dumps({"format": "cchp.board", "version": 1, **SPEC.to_dict()}))


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """views/: 00-02 the board lying on the table (moved, turned), 03-10 held up, 11 tilted 62 deg, 12 blank."""
    rng = np.random.default_rng(4)
    pairs = [_pair(_on_table(dx, dy, turn), rng) for dx, dy, turn in ((0, 0, 0), (0.04, 0.03, 8), (-0.03, 0.05, -6))]
    a, b = charuco_views(TRUTH, SPEC, 9, rng, FX, distance_m=(0.55, 0.8))
    pairs += list(zip(a[1:], b[1:]))
    pairs.append(_pair(_tilted(rng), rng))
    pairs.append(tuple(np.full((480, 640), 110, np.uint8) for _ in range(2)))
    views = tmp_path_factory.mktemp("session") / "views"
    _write(views, pairs)
    return views


def _cli(*args):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(args))
    return code, out.getvalue(), err.getvalue()


def _calibrate(views, out, *extra):
    return _cli("collect", "calibrate", "--cam0", str(views / "cam0"), "--cam1", str(views / "cam1"), "-o", str(out),
                *extra)


def _hashes(folder):
    return {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*")) if p.is_file()}


def _refused(views, out, *extra, code=1):
    """Run in a subprocess: exit ``code``, one clean line, no output file, no input file changed."""
    before = _hashes(views)
    r = subprocess.run([sys.executable, "-m", "cchp.cli", "collect", "calibrate", "--cam0", str(views / "cam0"),
                        "--cam1", str(views / "cam1"), "-o", str(out), *extra], capture_output=True, text=True,
                       timeout=300)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == code, r.stderr
    assert len(lines) == 1 and lines[0].startswith("cchp: error:") and "Traceback" not in r.stderr, r.stderr
    assert not out.exists() and _hashes(views) == before
    return lines[0]


def test_first_view_is_the_world_and_is_confirmed_level(session, tmp_path):
    code, out, err = _calibrate(session, tmp_path / "c.json", "--json")
    assert code == 0, err
    m = json.loads(out)
    wv = m["world_view"]
    assert (wv["index"], wv["name"], wv["verdict"]) == (0, "00.png", "level")
    assert wv["table_views"] == ["01.png", "02.png"] and wv["tilt_deg"] == 0.0
    assert m["board_source"] == str(session / "board.json")
    assert m["views_without_board"] == {"cam0": ["12.png"], "cam1": ["12.png"]}
    cal = Calibration.load(tmp_path / "c.json")
    assert abs(cal.baseline_m - TRUTH.baseline_m) < 0.002
    for est, ref in zip(cal.cameras, TRUTH.cameras):
        assert np.linalg.norm(est.center - ref.center) < 0.005


def test_the_summary_names_the_board_the_world_view_and_unused_views(session, tmp_path):
    code, out, err = _calibrate(session, tmp_path / "c.json")
    assert code == 0, err
    assert f"board {session / 'board.json'}: 7x5 squares of 40.0 mm" in out
    assert "world view 0 (00.png): level, the board lies in one plane with 01.png, 02.png" in out
    assert "views with no board found: cam0: 12.png; cam1: 12.png" in out


def test_a_world_view_tilted_62_deg_from_the_table_is_refused(session, tmp_path):
    line = _refused(session, tmp_path / "c.json", "--world-view", "11")
    assert "the world view 11.png is tilted" in line and "from the table" in line and "--world-view N" in line
    tilt = float(line.split("is tilted ")[1].split(" deg")[0])
    assert abs(tilt - TILT_DEG) < 1.5


def test_accepting_a_tilted_world_warns_and_records_it(session, tmp_path):
    code, out, err = _calibrate(session, tmp_path / "c.json", "--world-view", "11", "--accept-tilted-world", "--json")
    assert code == 0, err
    assert err.startswith("cchp: warning: the world view 11.png is tilted") and "--accept-tilted-world" in err
    wv = json.loads(out)["world_view"]
    assert wv["verdict"] == "tilted" and wv["accepted_anyway"] and abs(wv["tilt_deg"] - TILT_DEG) < 1.5
    assert wv["table_views"] == ["00.png", "01.png", "02.png"]


def test_a_held_world_view_without_table_views_is_refused_as_facing_the_cameras(tmp_path):
    rng = np.random.default_rng(0)
    a, b = charuco_views(TRUTH, SPEC, 10, rng, FX, distance_m=(0.55, 0.8))
    views = tmp_path / "views"
    _write(views, list(zip(a, b)))
    from collect.calibrate import CalibrationConfig, calibrate_stereo

    cal = calibrate_stereo(a, b, SPEC, CalibrationConfig(accept_tilted_world=True))
    assert cal.metrics["world_view"]["verdict"] == "unconfirmed"
    assert cal.metrics["world_view"]["facing_deg"] == pytest.approx(45, abs=2)  # the rig looks 45 deg down
    facing = {i: calibrate_stereo(a, b, SPEC, CalibrationConfig(world_view=i, accept_tilted_world=True))
              .metrics["world_view"]["facing_deg"] for i in range(1, 10)}
    held = min(facing, key=facing.get)
    line = _refused(views, tmp_path / "c.json", "--world-view", str(held))
    assert f"the board in the world view {held:02d}.png faces the cameras" in line


def test_the_board_is_never_guessed(session, tmp_path):
    bare = tmp_path / "bare"
    bare.mkdir()
    for cam in ("cam0", "cam1"):
        (bare / cam).symlink_to(session / cam)
    line = _refused(bare, tmp_path / "c.json", code=2)
    assert "calibrate needs the printed board: --board board.json" in line
    line = _refused(bare, tmp_path / "c.json", "--square-mm", "40", code=2)
    assert "missing --squares, --marker-mm, --dictionary" in line and "wrong scale" in line
    line = _refused(session, tmp_path / "c.json", "--board", str(session / "board.json"), "--squares", "7x5", code=2)
    assert "give the board once" in line
    code, out, err = _cli("collect", "calibrate", "--cam0", str(bare / "cam0"), "--cam1", str(bare / "cam1"),
                          "-o", str(tmp_path / "c.json"), "--squares", "7x5", "--square-mm", "40", "--marker-mm", "30",
                          "--dictionary", "DICT_5X5_100", "--json")
    assert code == 0, err
    assert json.loads(out)["board_source"] == "options"


def test_bad_world_view_values(session, tmp_path):
    assert "--world-view takes N" in _refused(session, tmp_path / "c.json", "--world-view", "middle", code=2)
    assert "beyond the 13 view pairs" in _refused(session, tmp_path / "c.json", "--world-view", "40")
    assert "does not show the board" in _refused(session, tmp_path / "c.json", "--world-view", "last")


def test_fixed_and_given_intrinsics(session, tmp_path):
    code, out, err = _calibrate(session, tmp_path / "pp.json", "--fix-principal-point", "--zero-tangent", "--json")
    assert code == 0, err
    assert json.loads(out)["fixed"] == ["k3", "principal_point", "p1_p2"]
    for cam in Calibration.load(tmp_path / "pp.json").cameras:
        assert cam.K[0, 2] == pytest.approx(319.5, abs=0.5) and cam.K[1, 2] == pytest.approx(239.5, abs=0.5)
        assert cam.dist[2] == cam.dist[3] == cam.dist[4] == 0.0
    code, out, err = _calibrate(session, tmp_path / "pin.json", "--no-distortion", "--max-rms", "5",
                                "--max-epipolar", "5", "--json")
    assert code == 0, err
    assert all(not np.any(c.dist) for c in Calibration.load(tmp_path / "pin.json").cameras)
    given = Calibration.load(tmp_path / "pp.json")
    code, out, err = _calibrate(session, tmp_path / "k.json", "--intrinsics", str(tmp_path / "pp.json"), "--json")
    assert code == 0, err
    assert json.loads(out)["fixed"] == ["intrinsics"]
    for est, ref in zip(Calibration.load(tmp_path / "k.json").cameras, given.cameras):
        np.testing.assert_array_equal(est.K, ref.K)
        np.testing.assert_array_equal(est.dist, ref.dist)
    line = _refused(session, tmp_path / "x.json", "--intrinsics", str(tmp_path / "pp.json"), "--no-distortion", code=2)
    assert "--intrinsics keeps K and dist as given" in line


def test_world_index_names_and_indices():
    """world_index takes first, last or an index; any other name is refused by the config itself."""
    from cchp.core.errors import DataError
    from collect.calibrate import CalibrationConfig

    assert CalibrationConfig(world_view="first").world_index(4) == 0
    assert CalibrationConfig(world_view="last").world_index(4) == 3
    assert CalibrationConfig(world_view=2).world_index(4) == 2
    with pytest.raises(DataError, match="beyond the 4 view pairs"):
        CalibrationConfig(world_view=5).world_index(4)
    with pytest.raises(DataError, match="world_view must be"):
        CalibrationConfig(world_view="middle")
