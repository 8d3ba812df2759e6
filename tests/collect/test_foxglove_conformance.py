"""Every Foxglove-named message the toolkit writes validates against Foxglove's own published JSON schemas.

The reference is the vendored copy of ``@foxglove/schemas`` 2.1.0 in ``foxglove_schemas/`` (see its
README), never a copy of ours: the builders of ``collect.foxglove_messages``, a real recording made by the recorder
(camera topics, images, box pose, hand scene) and the simulator's ``sim.mcap`` are checked message by
message, and the schemas stored in our files must say what Foxglove's say.
"""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from collect import foxglove_messages as fox, schemas
from collect import open_recording

HERE = Path(__file__).parent / "foxglove_schemas"
PUBLISHED = {p.name[:-5]: json.loads(p.read_text()) for p in sorted(HERE.glob("foxglove.*.json"))}


def _validator(name: str):
    return jsonschema.Draft202012Validator(PUBLISHED[name])


def _problems(name: str, message) -> list[str]:
    return [f"{'/'.join(map(str, e.absolute_path)) or '<root>'}: {e.message}"
            for e in _validator(name).iter_errors(message)]


def _strip(s):
    """A schema without its prose (descriptions, comments, the $schema URI)."""
    if isinstance(s, dict):
        return {k: _strip(v) for k, v in s.items() if k not in ("description", "$comment", "$schema")}
    if isinstance(s, list):
        return [_strip(v) for v in s]
    return s


def test_the_vendored_schemas_are_the_six_we_write():
    foxglove = {n for n in schemas.names() if n.startswith("foxglove.")}
    assert set(PUBLISHED) == foxglove
    for name, sch in PUBLISHED.items():
        jsonschema.Draft202012Validator.check_schema(sch)
        assert sch["title"] == name


@pytest.mark.parametrize("name", sorted(PUBLISHED))
def test_the_schemas_in_our_files_say_what_foxglove_says(name):
    assert _strip(schemas.schema(name)) == _strip(PUBLISHED[name])


def _builder_messages():
    from collect.render import stereo_rig

    cam = stereo_rig().cameras[0]
    xyz = np.random.default_rng(0).uniform(-0.2, 0.2, (21, 3))
    holes = xyz.copy()
    holes[[0, 5, 9]] = np.nan
    uv = np.random.default_rng(1).uniform(0, 600, (21, 2))
    q = np.array([0.1, -0.2, 0.3, 0.9])
    return [("foxglove.SceneUpdate", fox.hand_scene_update(7, xyz)),
            ("foxglove.SceneUpdate", fox.hand_scene_update(7, holes)),
            ("foxglove.SceneUpdate", fox.hand_scene_update(7, np.full((21, 3), np.nan))),
            ("foxglove.SceneUpdate", json.loads(fox.hand_scene_update_json(7, holes))),
            ("foxglove.SceneUpdate", json.loads(fox.hand_scene_update_json(7, np.full((21, 3), np.nan)))),
            ("foxglove.ImageAnnotations", fox.hand_image_annotations(7, uv)),
            ("foxglove.CompressedImage", fox.compressed_image(7, "cam0", b"\xff\xd8jpeg")),
            ("foxglove.CameraCalibration", fox.camera_calibration(7, cam)),
            ("foxglove.FrameTransform", fox.camera_transform(7, cam)),
            ("foxglove.FrameTransform", fox.box_frame_transform(7, np.zeros(3), q)),
            ("foxglove.PoseInFrame", fox.box_pose_in_frame(7, np.ones(3), q))]


def test_every_viz_builder_validates():
    for name, msg in _builder_messages():
        assert _problems(name, msg) == [], name


def test_a_scene_update_without_the_required_arrays_does_not_validate():
    """The check has teeth: Foxglove requires every primitive array of an entity (empty is fine)."""
    msg = fox.hand_scene_update(7, np.zeros((21, 3)))
    del msg["entities"][0]["arrows"]
    assert any("'arrows' is a required property" in p for p in _problems("foxglove.SceneUpdate", msg))


def _foxglove_messages(path) -> dict[str, int]:
    """Validate every foxglove.* message of a recording against the published schema; count them by schema."""
    seen: dict[str, int] = {}
    for m in open_recording(path).messages():
        if m.schema_name.startswith("foxglove."):
            assert _problems(m.schema_name, m.data) == [], (m.topic, m.schema_name)
            seen[m.schema_name] = seen.get(m.schema_name, 0) + 1
    return seen


def test_a_recorded_session_validates(tmp_path):
    from cchp.core.so3 import exp_map
    from collect.box import default_box
    from collect.cameras import VideoFileSource
    from collect.detectors import SyntheticDetector
    from collect.recorder import RecorderConfig, record
    from collect.render import stereo_rig, write_videos

    calib = stereo_rig(baseline_m=0.36, distance_m=0.8, height_m=0.4, target=(0.0, 0.0, 0.2))
    model, n = default_box(), 8
    R = np.stack([exp_map([0.3, 0.05 * k, 0.2]) for k in range(n)])
    t = np.tile([0.0, 0.0, 0.2], (n, 1))
    paths = write_videos(calib, model, R, t, tmp_path, supersample=1)
    hand = np.array([-0.15, 0.0, 0.25]) + np.random.default_rng(0).uniform(-0.08, 0.08, (n, 21, 3))
    hand[:, 3] = np.nan
    srcs = tuple(VideoFileSource(p, c, start_ns=10**18) for p, c in zip(paths, ("cam0", "cam1")))
    record(tmp_path / "rec.mcap", srcs, calib, model, SyntheticDetector(calib, hand), None,
           RecorderConfig("U", "H", save_images=True))
    seen = _foxglove_messages(tmp_path / "rec.mcap")
    assert seen["foxglove.SceneUpdate"] == n and seen["foxglove.CompressedImage"] == 2 * n
    assert seen["foxglove.PoseInFrame"] == n and seen["foxglove.CameraCalibration"] == 2
    assert seen["foxglove.FrameTransform"] == 2 + n


def test_the_simulators_file_validates(tmp_path):
    from cchp.sim.mcap_out import write_sim_mcap
    from cchp.sim.replay import ReplayConfig, replay_twists

    cfg = ReplayConfig(check_collisions=False)
    y = np.zeros((12, 6))
    y[:, 0] = 0.05
    path = write_sim_mcap(tmp_path / "sim.mcap", ["c0"], [replay_twists(y, cfg)], [y], cfg)
    seen = _foxglove_messages(path)
    assert set(seen) == {"foxglove.FrameTransform", "foxglove.PoseInFrame", "foxglove.SceneUpdate"}
