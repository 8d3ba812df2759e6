"""`cchp collect detect`: the built-in detector on a recording's stored frames -> a new recording."""

from __future__ import annotations

import base64
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

cv2 = pytest.importorskip("cv2")

from collect.box import default_box  # noqa: E402
from collect.cameras import ImageFolderSource  # noqa: E402
from collect.detectors import NoHandDetector  # noqa: E402
from collect.offline_detect import detect_recording  # noqa: E402
from collect.protocol import CueSpec, Protocol  # noqa: E402
from collect.recorder import RecorderConfig, record  # noqa: E402
from collect import RecordingWriter, open_recording  # noqa: E402
from collect.render import stereo_rig  # noqa: E402

CALIB = stereo_rig(baseline_m=0.36, distance_m=0.8, height_m=0.4, target=(0.0, 0.0, 0.2))
START = 1_700_000_000 * 10**9
N = 130  # annotate derive estimates the handler's lag: it needs 60+ frames of hand and box


def _photo(name):
    spec = importlib.util.spec_from_file_location("cchp_tests_photos", Path(__file__).parents[1] / "photos.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return cv2.imread(str(mod.photo(name)))


@pytest.fixture(scope="module")
def raw(tmp_path_factory):
    """A recording with stored frames: the rendered box moving, and Zidane's pointing hand (a patch of the
    photo) moving back and forth 1 px a frame in the lower left of both cameras' 640x480 views."""
    from cchp.core.so3 import exp_map
    from collect.render import box_quads, render_view

    d = tmp_path_factory.mktemp("frames")
    patch = _photo("zidane.jpg")[370:530, 930:1190]  # the hand, 260x160
    k = np.arange(N) / 30.0
    for c, (cam, sign) in enumerate((("cam0", 1), ("cam1", -1))):
        (d / cam).mkdir()
        for i in range(N):
            quads = box_quads(default_box(), exp_map([0.3, 0.4 * k[i], 0.2]), np.array([0.04 * k[i], 0.0, 0.2]))
            img = cv2.cvtColor(render_view(CALIB.cameras[c], quads, supersample=1), cv2.COLOR_GRAY2BGR)
            x0 = 20 + sign * min(i % 60, 59 - i % 60) + (0 if sign > 0 else 30)  # back and forth
            img[310:470, x0:x0 + 260] = patch
            cv2.imwrite(str(d / cam / f"f{i:03d}.png"), img)
    srcs = (ImageFolderSource(d / "cam0", "cam0", start_ns=START), ImageFolderSource(d / "cam1", "cam1", start_ns=START))
    proto = Protocol("short", (CueSpec(0, "tx+", 1.6, 0.2), CueSpec(1, "ry-", 1.6, 0.2)), countdown_s=0.1)
    out = d / "raw.mcap"
    record(out, srcs, CALIB, default_box(), NoHandDetector(), proto,
           RecorderConfig("U01", "H01", save_images=True, lead_in_s=0.1, tail_s=0.1))
    return out


def _damaged(raw: Path, out: Path) -> Path:
    """``raw`` with its 3rd cam0 frame an empty JPEG and its 5th one garbage."""
    rec = open_recording(raw)
    n = 0
    with RecordingWriter(out, metadata={k: v for k, v in rec.metadata.items() if k != "end"}) as w:
        for name, data in rec.attachments.items():
            w.add_attachment(name, data, rec.attachment_types[name])
        for topic, schema, m in rec.raw_messages():
            data = m.data
            if topic == "/cam0/image":
                n += 1
                if n in (3, 5):
                    msg = json.loads(data)
                    msg["data"] = base64.b64encode(b"" if n == 3 else b"\xff\xd8garbage").decode()
                    data = json.dumps(msg).encode()
            w.write_encoded(topic, schema, data, m.publish_time, m.log_time)
    return out


def test_detect_writes_a_new_recording_with_the_hands_and_leaves_the_raw_one(raw, tmp_path, digest):
    before = digest(raw)
    out = tmp_path / "hands.mcap"
    s = detect_recording(raw, out, "mediapipe", hand="left")
    assert digest(raw) == before
    new, old = open_recording(out), open_recording(raw)
    n = old.topics()["/cam0/hand2d"][1]  # the protocol's end stops the recording before the last images
    assert n > 100 and s.frames == {"cam0": n, "cam1": n} and s.errors == {"cam0": 0, "cam1": 0}
    assert s.seen["cam0"] >= n - 2 and s.seen["cam1"] >= n - 2
    t_new, t_old = new.topics(), old.topics()
    assert set(t_new) == set(t_old) and all(t_new[t][1] == t_old[t][1] for t in t_old)  # every message, once
    assert new.metadata["detection"]["detector"] == "mediapipe:lite"
    assert new.metadata["session"]["recording_id"] != old.metadata["session"]["recording_id"]
    assert new.metadata["detection"]["source_recording_id"] == old.metadata["session"]["recording_id"]
    assert new.attachments["calibration.json"] == old.attachments["calibration.json"]
    hand2d = [m.data for m in new.messages(["/cam0/hand2d"])]
    assert all(h["detector"] == "mediapipe:lite" for h in hand2d)
    wrist_u = np.array([np.nan if h["keypoints"][0] is None else h["keypoints"][0][0] for h in hand2d])
    assert np.nanmax(np.abs(np.diff(wrist_u))) < 10  # the wrist drifts 1 px a frame: tracked, not jumping
    pairs = [m.data for m in new.messages(["/hand/keypoints"])]
    assert len(pairs) == s.pairs == t_old["/hand/keypoints"][1]
    # the same photo in both views is no real stereo pair: the triangulation keeps the points that agree
    assert s.pairs // 2 <= s.pairs_seen == sum(any(v is not None for v in p["keypoints"]) for p in pairs)


def test_corrupt_and_empty_frames_are_counted_and_skipped_with_health_events(raw, tmp_path):
    bad = _damaged(raw, tmp_path / "bad.mcap")
    s = detect_recording(bad, tmp_path / "hands.mcap", "mediapipe", hand="left", workers=False)
    assert s.errors == {"cam0": 2, "cam1": 0}
    events = [m.data for m in open_recording(tmp_path / "hands.mcap").messages(["/health"])
              if m.data["kind"] == "detector_error"]
    assert len(events) == 2 and all(e["source"] == "cam0" for e in events)
    assert "does not decode" in events[0]["detail"]


def test_annotate_derive_takes_the_new_recording(raw, tmp_path, cli):
    out = tmp_path / "hands.mcap"
    r = cli("collect", "detect", raw, "--detector", "mediapipe", "--hand", "left", "-o", out, "--json")
    assert r.code == 0, r.err
    d = json.loads(r.out)
    assert d["pairs"] > 0 and d["frames_per_s"] > 0
    r = cli("annotate", "derive", out, "-o", tmp_path / "clips")
    assert r.code == 0, r.err


def test_a_recording_without_frames_gets_one_line_saying_what_it_needs(tmp_path, cli):
    rec = tmp_path / "nohands.mcap"
    with RecordingWriter(rec, calibration=CALIB, metadata={"session": {"user_id": "U"}}) as w:
        w.write("/cam0/hand2d", "cchp.HandKeypoints2D", {"x": 1}, START)
    r = cli("collect", "detect", rec, "-o", tmp_path / "x.mcap")
    assert r.code == 1 and len(r.err_lines) == 1
    assert "--save-images" in r.err and "Traceback" not in r.err
    r = cli("collect", "detect", rec, "--detector", "none", "-o", tmp_path / "x.mcap")
    assert r.code == 2 and len(r.err_lines) == 1 and "mediapipe" in r.err


def test_openpose_folders_go_through_the_same_command(raw, tmp_path):
    n = open_recording(raw).topics()["/cam0/hand2d"][1]
    hand = np.array([0.0, 0.0, 0.25]) + np.linspace(-0.03, 0.03, 63).reshape(21, 3)  # a known 3D hand
    for cam in ("cam0", "cam1"):
        (tmp_path / cam).mkdir()
        p = CALIB.camera(cam).project(hand)
        flat = np.concatenate([p, np.full((21, 1), 0.8)], axis=1).ravel().tolist()
        for i in range(n - 5):  # the last five frames have no JSON: gaps
            (tmp_path / cam / f"v_{i:012d}_keypoints.json").write_text(
                json.dumps({"people": [{"hand_right_keypoints_2d": flat}]}))
    s = detect_recording(raw, tmp_path / "op.mcap", f"openpose:{tmp_path / 'cam0'},{tmp_path / 'cam1'}")
    assert s.detector == "openpose" and s.seen == {"cam0": n - 5, "cam1": n - 5}
    pts = [m.data for m in open_recording(tmp_path / "op.mcap").messages(["/hand/keypoints"])]
    got = np.array([p["keypoints"][0] for p in pts if p["keypoints"][0] is not None])
    assert len(got) >= n - 10  # pairs whose two frames both have JSON
    np.testing.assert_allclose(got, np.broadcast_to(hand[0], got.shape), atol=1e-3)  # triangulated back


def test_record_without_a_detector_stores_the_frames_for_later(raw, tmp_path, cli):
    frames = raw.parent
    CALIB.save(tmp_path / "calib.json")
    base = ["collect", "record", "--cam0", frames / "cam0", "--cam1", frames / "cam1", "--calibration",
            tmp_path / "calib.json", "--user", "U", "--handler", "H", "--protocol", "none", "--max-seconds", "0.3"]
    assert cli(*base, "-o", tmp_path / "a.mcap").code == 0
    assert open_recording(tmp_path / "a.mcap").topics()["/cam0/image"][1] > 5
    assert cli(*base, "--no-save-images", "-o", tmp_path / "b.mcap").code == 0
    assert "/cam0/image" not in open_recording(tmp_path / "b.mcap").topics()


def test_a_frame_without_its_image_is_a_counted_gap_and_a_failed_run_leaves_no_file(raw, tmp_path, monkeypatch):
    rec = open_recording(raw)
    src = tmp_path / "fewer.mcap"
    with RecordingWriter(src, metadata={k: v for k, v in rec.metadata.items() if k != "end"}) as w:
        for name, data in rec.attachments.items():
            w.add_attachment(name, data, rec.attachment_types[name])
        dropped = 0
        for topic, schema, m in rec.raw_messages():
            if topic == "/cam1/image" and dropped < 3:
                dropped += 1
                continue
            w.write_encoded(topic, schema, m.data, m.publish_time, m.log_time)
    s = detect_recording(src, tmp_path / "a.mcap", "mediapipe", hand="left", workers=False)
    assert s.no_image == {"cam0": 0, "cam1": 3} and s.errors == {"cam0": 0, "cam1": 0}
    import collect.offline_detect as od

    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(od, "_detect_images", lambda *a, **k: None)  # fast: the failure comes when writing
    monkeypatch.setattr(od, "_write", boom)
    with pytest.raises(KeyboardInterrupt):
        detect_recording(src, tmp_path / "b.mcap", "mediapipe", hand="left", workers=False)
    assert not (tmp_path / "b.mcap").exists() and not (tmp_path / "b.mcap.part").exists()
