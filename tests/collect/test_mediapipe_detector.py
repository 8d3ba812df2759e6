"""The MediaPipe backend's choices (which hand, gaps, bad frames) on MediaPipe results made up here, and the
--detector option that names it."""

from __future__ import annotations

import sys
from types import SimpleNamespace

import numpy as np
import pytest

from cchp.core.errors import UsageError
from collect.detectors.base import DetectorUnavailable
from collect.cli_rig import detector_from_spec
from collect.detectors import DetectorError
from collect.detectors.mediapipe import MediaPipeDetector

W, H = 640, 480


def _hand(side: str, score: float, wrist_px, scale: float = 40.0):
    """A made-up MediaPipe hand: landmarks around ``wrist_px`` (normalised), its handedness category."""
    offs = np.linspace(0, 1, 21)[:, None] * [scale, -scale]
    pts = (np.asarray(wrist_px, float) + offs + 0.5) / [W, H]
    marks = [SimpleNamespace(x=x, y=y, z=0.0) for x, y in pts]
    return marks, [SimpleNamespace(category_name=side.capitalize(), score=score)]


def _result(*hands):
    return SimpleNamespace(hand_landmarks=[h[0] for h in hands], handedness=[h[1] for h in hands])


@pytest.fixture
def fake(monkeypatch):
    """A lite detector tracking two hands whose MediaPipe results come from ``fake.results`` (one per call)."""
    det = MediaPipeDetector("lite", num_hands=2)
    queue: list = []
    monkeypatch.setattr(det, "raw", lambda cam, t_ns, image, search=False: queue.pop(0))
    det.results = queue
    yield det
    det.close()


IMG = np.zeros((H, W, 3), np.uint8)


def test_reports_the_commanding_hand_in_pixels_with_the_handedness_score_as_conf(fake):
    fake.results.append(_result(_hand("left", 0.97, (100, 300)), _hand("right", 0.8, (400, 200))))
    kp = fake.detect("cam0", 0, 0, IMG)
    np.testing.assert_allclose(kp.uv[0], [400, 200], atol=1e-6)
    np.testing.assert_allclose(kp.conf, 0.8)


def test_no_hand_of_that_side_is_a_gap(fake):
    fake.results += [_result(_hand("left", 0.97, (100, 300))), _result()]
    for i in range(2):
        kp = fake.detect("cam0", i, i * 33_000_000, IMG)
        assert not kp.seen and np.all(np.isnan(kp.uv)) and np.all(kp.conf == 0)


def test_two_right_hands_keep_the_one_followed_frame_to_frame(fake):
    a, b = (150, 240), (480, 240)
    fake.results.append(_result(_hand("right", 0.90, a)))  # one person's hand first
    for i in range(5):  # then a second right hand, more confident, alternating in MediaPipe's order
        hands = [_hand("right", 0.99, (b[0] + i, b[1])), _hand("right", 0.85, (a[0] + 2 * i, a[1]))]
        fake.results.append(_result(*(hands if i % 2 else hands[::-1])))
    xs = [fake.detect("cam0", i, i * 33_000_000, IMG).uv[0, 0] for i in range(6)]
    np.testing.assert_allclose(xs, [150, 150, 152, 154, 156, 158], atol=1e-6)


def test_tracking_one_hand_that_is_the_other_one_searches_the_frame_for_both(monkeypatch):
    det = MediaPipeDetector("lite", num_hands=1)
    calls = []

    def raw(cam, t_ns, image, search=False):
        calls.append(search)
        left = _hand("left", 0.95, (100, 300))
        return _result(left, _hand("right", 0.9, (420, 250))) if search else _result(left)

    monkeypatch.setattr(det, "raw", raw)
    kp = det.detect("cam0", 0, 0, IMG)
    np.testing.assert_allclose(kp.uv[0], [420, 250], atol=1e-6)
    assert calls == [False, True]
    monkeypatch.setattr(det, "raw", lambda cam, t_ns, image, search=False: calls.append(search) or _result())
    assert not det.detect("cam0", 1, 33_000_000, IMG).seen and calls[-1] is False  # no hand at all: no search
    det.close()


def test_mirrored_camera_swaps_the_sides(monkeypatch):
    det = MediaPipeDetector("lite", mirrored=True)
    monkeypatch.setattr(det, "raw", lambda *a, **k: _result(_hand("left", 0.9, (300, 300))))
    assert det.detect("cam0", 0, 0, IMG).seen
    det.close()


@pytest.mark.parametrize("image", [None, np.zeros((0, 0, 3), np.uint8), "not an image"])
def test_a_missing_or_empty_frame_raises_detector_error(image):
    det = MediaPipeDetector("lite")
    with pytest.raises(DetectorError, match="no image"):
        det.detect("cam0", 0, 0, image)
    det.close()


def test_each_camera_has_its_own_tracker_and_repeated_times_still_run():
    det = MediaPipeDetector("lite")
    for t in (0, 0, 5, 40_000_000):  # VIDEO mode needs increasing timestamps; repeated ones are bumped
        for cam in ("cam0", "cam1"):
            assert not det.detect(cam, 0, t, IMG).seen
    assert set(det._landmarkers) == {("cam0", False), ("cam1", False)}
    det.close()
    assert det._landmarkers == {}


def test_grey_and_bgra_frames_are_taken():
    det = MediaPipeDetector("full", mode="image")
    assert not det.detect("c", 0, 0, np.zeros((H, W), np.uint8)).seen
    assert not det.detect("c", 1, 1, np.zeros((H, W, 4), np.uint8)).seen
    with pytest.raises(DetectorError, match="8-bit"):
        det.detect("c", 2, 2, np.zeros((H, W, 3), np.float32))
    det.close()


@pytest.mark.parametrize("spec,model", [("mediapipe", "lite"), ("mediapipe:lite", "lite"), ("mediapipe:full", "full")])
def test_detector_spec_names_the_model(spec, model):
    det = detector_from_spec(spec, None, live=False, hand="left")
    assert isinstance(det, MediaPipeDetector) and det.model == model and det.hand == "left"
    assert det.name == f"mediapipe:{model}"
    det.close()


@pytest.mark.parametrize("spec,match", [("mediapipe:huge", "mediapipe:full"), ("mp", "mediapipe")])
def test_bad_detector_spec_is_a_usage_error(spec, match):
    with pytest.raises(UsageError, match=match):
        detector_from_spec(spec, None, live=False)


def test_without_the_package_the_error_gives_the_install_line(monkeypatch):
    monkeypatch.setitem(sys.modules, "mediapipe", None)  # import mediapipe -> ImportError
    with pytest.raises(UsageError) as e:
        detector_from_spec("mediapipe", None, live=False)
    msg = str(e.value)
    assert "\n" not in msg and 'pip install "mediapipe==0.10.31"' in msg and "mediapipe_setup" in msg


def test_without_the_models_the_error_says_how_to_build_them(tmp_path, monkeypatch):
    monkeypatch.setenv("CCHP_MEDIAPIPE_MODELS", str(tmp_path))
    with pytest.raises(DetectorUnavailable, match="python -m collect.detectors.mediapipe_setup"):
        MediaPipeDetector("lite")
    with pytest.raises(UsageError, match="--detector mediapipe: .*python -m collect.detectors.mediapipe_setup"):
        detector_from_spec("mediapipe", None, live=False)  # the command line names the option
    (tmp_path / "hand_landmarker_lite.task").write_bytes(b"not a zip")
    with pytest.raises(DetectorUnavailable, match="not a usable MediaPipe model"):
        MediaPipeDetector("lite")


def test_the_installed_models_are_the_pinned_ones_and_a_changed_one_is_refused(tmp_path, monkeypatch):
    import zipfile

    from collect.detectors.mediapipe_setup import VARIANTS, models_dir, model_path

    for variant in VARIANTS:
        assert model_path(variant).parent == models_dir()  # built by make venv, sha256 checked
    assert "Apache License" in (models_dir() / "LICENSE").read_text()
    src = model_path("lite")
    bad = tmp_path / src.name
    with zipfile.ZipFile(src) as z, zipfile.ZipFile(bad, "w") as out:
        for name in z.namelist():
            data = bytearray(z.read(name))
            if name == "hand_detector.tflite":
                data[len(data) // 2] ^= 0xFF
            out.writestr(name, bytes(data))
    monkeypatch.setenv("CCHP_MEDIAPIPE_MODELS", str(tmp_path))
    with pytest.raises(DetectorUnavailable, match="does not match the pinned model"):
        MediaPipeDetector("lite")


def test_a_mistyped_detector_is_told_before_anything_is_opened(cli, tmp_path):
    r = cli("collect", "record", "--cam0", "0", "--cam1", "1", "--calibration", tmp_path / "missing.json",
            "--user", "U", "--handler", "H", "--detector", "mediapipe:huge", "-o", tmp_path / "x.mcap")
    assert r.code == 2 and r.err_lines == ["cchp: error: unknown --detector 'mediapipe:huge': use 'mediapipe', "
                                           "'mediapipe:lite' or 'mediapipe:full'"]
