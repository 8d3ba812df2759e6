"""Every schema: valid JSON Schema, Foxglove layouts, hypothesis round trips through a file (NaN included)."""

import json
import os
import tempfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from cchp.core.errors import DataError
from collect import RecordingWriter, open_recording, streams
from collect import foxglove_messages as fox
from collect import messages as M
from collect import schemas
from collect.geometry import CameraModel
from collect.protocol import default_protocol
from collect.mcap_writer import encode_message

FOXGLOVE = ("foxglove.CompressedImage", "foxglove.CameraCalibration", "foxglove.FrameTransform",
            "foxglove.PoseInFrame", "foxglove.SceneUpdate", "foxglove.ImageAnnotations")
PROJECT = ("cchp.HandKeypoints2D", "cchp.HandKeypoints3D", "cchp.ArucoDetections", "cchp.BoxTrack", "cchp.Cue",
           "cchp.Health", "cchp.TruthTwist", "cchp.TruthHand", "cchp.TruthStyle", "cchp.JointState")
SETTINGS = settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])

finite = st.floats(-1e3, 1e3, allow_nan=False, width=64)
maybe_nan = st.one_of(finite, st.just(float("nan")))
times = st.integers(0, 2**62)


def kp(dim):
    return arrays(np.float64, (21, dim), elements=maybe_nan)


def conf():
    return arrays(np.float64, (21,), elements=st.one_of(st.floats(0, 1), st.just(float("nan"))))


_TMP = tempfile.TemporaryDirectory(prefix="cchp-schemas-")


def _round_trip(topic, schema_name, msgs):
    """Write ``msgs`` [(t, dict)] to a fresh file; return the decoded messages after validating each."""
    fd, path = tempfile.mkstemp(suffix=".mcap", dir=_TMP.name)
    os.close(fd)
    with RecordingWriter(path, overwrite=True) as w:
        for t, m in msgs:
            w.write(topic, schema_name, m, t)
    rec = open_recording(path)
    out = list(rec.messages())
    for m in out:
        schemas.validate(m.schema_name, m.data)
    return rec, out


def _missing_rows(a):
    a = a.copy()
    a[~np.isfinite(a).all(axis=-1)] = np.nan
    return a


def test_registry_has_every_schema_and_they_are_valid():
    import jsonschema

    assert set(FOXGLOVE + PROJECT) <= set(schemas.names())
    for name in schemas.names():
        sch = schemas.schema(name)
        jsonschema.Draft202012Validator.check_schema(sch)
        assert sch["title"] == name
    with pytest.raises(DataError, match="unknown schema"):
        schemas.schema("foxglove.Nope")


def test_foxglove_field_layouts():
    props = {n: set(schemas.schema(n)["properties"]) for n in FOXGLOVE}
    assert props["foxglove.CompressedImage"] == {"timestamp", "frame_id", "data", "format"}
    assert props["foxglove.CameraCalibration"] == {"timestamp", "frame_id", "width", "height", "distortion_model",
                                                   "D", "K", "R", "P"}
    assert props["foxglove.FrameTransform"] == {"timestamp", "parent_frame_id", "child_frame_id", "translation",
                                                "rotation"}
    assert props["foxglove.PoseInFrame"] == {"timestamp", "frame_id", "pose"}
    assert props["foxglove.SceneUpdate"] == {"deletions", "entities"}
    assert props["foxglove.ImageAnnotations"] == {"timestamp", "circles", "points", "texts", "metadata"}
    entity = schemas.schema("foxglove.SceneUpdate")["properties"]["entities"]["items"]["properties"]
    assert {"timestamp", "frame_id", "id", "lifetime", "frame_locked", "metadata", "arrows", "cubes", "spheres",
            "cylinders", "lines", "triangles", "texts", "models"} == set(entity)
    line = entity["lines"]["items"]["properties"]
    assert {"type", "pose", "thickness", "scale_invariant", "points", "color", "colors", "indices"} == set(line)


def test_project_schemas_are_strict():
    m = M.health_message(1, "cam0", "drop")
    schemas.validate("cchp.Health", m)
    with pytest.raises(DataError, match="version"):
        schemas.validate("cchp.Health", {**m, "version": 2})
    with pytest.raises(DataError):
        schemas.validate("cchp.Health", {**m, "extra": 1})
    with pytest.raises(DataError, match="kind"):
        schemas.validate("cchp.Health", {**m, "kind": "meltdown"})
    h = M.hand3d_message(1, np.zeros((21, 3)), np.ones(21))
    with pytest.raises(DataError, match="keypoints"):
        schemas.validate("cchp.HandKeypoints3D", {**h, "keypoints": h["keypoints"][:20]})


@SETTINGS
@given(st.lists(st.tuples(times, kp(3), conf(), arrays(np.float64, (21,), elements=maybe_nan)), min_size=1,
                max_size=4))
def test_hand3d_round_trip(frames):
    rec, _ = _round_trip("/hand/keypoints", "cchp.HandKeypoints3D",
                         [(t, M.hand3d_message(t, x, c, r)) for t, x, c, r in frames])
    t_ns, xyz, cc = streams.read_hand3d(rec)
    order = np.argsort([f[0] for f in frames], kind="stable")
    np.testing.assert_array_equal(t_ns, np.array([frames[i][0] for i in order]))
    np.testing.assert_array_equal(xyz, np.stack([_missing_rows(frames[i][1]) for i in order]))
    np.testing.assert_array_equal(cc, np.stack([frames[i][2] for i in order]))
    assert xyz.dtype == np.float64 and xyz.shape == (len(frames), 21, 3)
    for t, x, c, r in frames:
        fast = json.loads(M.hand3d_message_json(t, x, c, r))
        assert fast == json.loads(encode_message(M.hand3d_message(t, x, c, r)))
        assert json.loads(M.hand3d_message_json(t, x, c)) == json.loads(encode_message(M.hand3d_message(t, x, c)))


@SETTINGS
@given(times, kp(2), conf(), st.sampled_from(["cam0", "cam1"]))
def test_hand2d_round_trip(t, uv, c, cam):
    rec, out = _round_trip(f"/{cam}/hand2d", "cchp.HandKeypoints2D", [(t, M.hand2d_message(t, cam, uv, c, "det"))])
    t_ns, uv2, c2 = streams.read_hand2d(rec, cam)
    np.testing.assert_array_equal(uv2[0], _missing_rows(uv))
    np.testing.assert_array_equal(c2[0], c)
    assert out[0].data["frame_id"] == cam and out[0].data["detector"] == "det"


@SETTINGS
@given(times, kp(3))
def test_truth_hand_round_trip(t, xyz):
    rec, _ = _round_trip("/truth/hand", "cchp.TruthHand", [(t, M.truth_hand_message(t, xyz))])
    _, x2, c2 = streams.read_truth_hand(rec)
    np.testing.assert_array_equal(x2[0], _missing_rows(xyz))
    np.testing.assert_array_equal(c2[0], np.ones(21))


@SETTINGS
@given(times, st.lists(st.integers(0, 249), max_size=5))
def test_aruco_round_trip(t, ids):
    corners = np.arange(len(ids) * 8, dtype=float).reshape(-1, 4, 2) + 0.25
    _, out = _round_trip("/cam0/aruco", "cchp.ArucoDetections", [(t, M.aruco_message(t, "cam0", ids, corners))])
    got = out[0].data["markers"]
    assert [m["id"] for m in got] == ids
    np.testing.assert_array_equal(np.array([m["corners"] for m in got]).reshape(-1, 4, 2), corners)


quats = arrays(np.float64, (4,), elements=st.floats(-1, 1)).filter(lambda q: np.linalg.norm(q) > 0.1)


@SETTINGS
@given(st.lists(st.tuples(times, arrays(np.float64, (3,), elements=finite), quats, st.booleans(),
                          st.integers(0, 8), maybe_nan), min_size=1, max_size=5))
def test_box_track_round_trip(frames):
    msgs = [(t, M.box_track_message(t, p if ok else None, q / np.linalg.norm(q) if ok else None, n, r,
                                    [] if ok else ["lost"]))
            for t, p, q, ok, n, r in frames]
    rec, _ = _round_trip("/box/track", "cchp.BoxTrack", msgs)
    b = streams.read_box_track(rec)
    order = np.argsort([f[0] for f in frames], kind="stable")
    for k, i in enumerate(order):
        t, p, q, ok, n, r = frames[i]
        assert b.valid[k] == ok and b.n_markers[k] == n
        if ok:
            np.testing.assert_array_equal(b.position[k], p)
            np.testing.assert_allclose(b.quat_xyzw[k], q / np.linalg.norm(q), rtol=0, atol=1e-15)
        else:
            assert np.isnan(b.position[k]).all() and np.isnan(b.quat_xyzw[k]).all()
            assert b.flags[k] == ("lost",)
        assert (np.isnan(b.reproj_px[k]) and np.isnan(r)) or b.reproj_px[k] == r


@SETTINGS
@given(times, st.sampled_from(["countdown", "start", "end"]), st.integers(0, 71))
def test_cue_round_trip(t, event, i):
    proto = default_protocol()
    rec, _ = _round_trip("/cue", "cchp.Cue", [(t, M.cue_message(t, event, proto.cues[i], proto))])
    (c,) = streams.read_cues(rec)
    assert (c.t_ns, c.event, c.index, c.label) == (t, event, i, proto.cues[i].label)
    assert c.type == proto.cues[i].motion.type and c.duration_s == proto.cues[i].duration_s


@SETTINGS
@given(times, st.sampled_from(M.HEALTH_KINDS), st.integers(0, 10**6), st.text(max_size=30))
def test_health_round_trip(t, kind, count, detail):
    m = M.health_message(t, "cam1", kind, count, detail)
    _, out = _round_trip("/health", "cchp.Health", [(t, m)])
    assert out[0].data == m


@SETTINGS
@given(times, arrays(np.float64, (6,), elements=finite), arrays(np.float64, (3,), elements=finite), quats)
def test_truth_twist_round_trip(t, tw, p, q):
    q = q / np.linalg.norm(q)
    rec, _ = _round_trip("/truth/twist", "cchp.TruthTwist", [(t, M.truth_twist_message(t, tw, p, q))])
    t2, tw2, p2, q2 = streams.read_truth_twist(rec)
    assert t2[0] == t
    np.testing.assert_array_equal(tw2[0], tw)
    np.testing.assert_array_equal(p2[0], p)
    np.testing.assert_array_equal(q2[0], q)


@SETTINGS
@given(times, st.dictionaries(st.text(min_size=1, max_size=8), st.one_of(finite, st.text(max_size=5)), max_size=4),
       st.floats(0, 1), st.booleans())
def test_truth_style_round_trip(t, params, lag, consistent):
    rec, _ = _round_trip("/truth/style", "cchp.TruthStyle",
                         [(t, M.truth_style_message(t, "U03", "mirror", params, lag, consistent))])
    d = streams.read_truth_style(rec)
    assert d["params"] == params and d["lag_s"] == lag and d["consistent"] is consistent and d["t_ns"] == t


@SETTINGS
@given(times, st.integers(1, 9).flatmap(lambda n: st.tuples(
    st.lists(st.text(min_size=1, max_size=12), min_size=n, max_size=n),
    arrays(np.float64, (n,), elements=finite), arrays(np.float64, (n,), elements=finite))), st.text(max_size=10))
def test_joint_state_round_trip(t, joints, clip):
    names, q, qd = joints
    m = M.joint_state_message(t, clip, names, q, qd)
    _, out = _round_trip("/sim/joint_states", "cchp.JointState", [(t, m)])
    d = out[0].data
    assert d == m and out[0].publish_time_ns == t and M.stamp_ns(d["timestamp"]) == t
    np.testing.assert_array_equal(d["position"], q)
    np.testing.assert_array_equal(d["velocity"], qd)
    assert d["name"] == names and d["clip"] == clip and d["frame_id"] == "base_link"


def test_joint_state_schema_is_strict_and_builder_checks_inputs():
    m = M.joint_state_message(5, "c0", ["j1", "j2"], np.array([0.1, -0.2]), np.array([0.0, 1.5]))
    schemas.validate("cchp.JointState", m)
    for broken in ({**m, "extra": 1}, {k: v for k, v in m.items() if k != "clip"}, {**m, "name": []},
                   {**m, "position": [0.1, None]}, {**m, "version": 2}):
        with pytest.raises(DataError, match="cchp.JointState"):
            schemas.validate("cchp.JointState", broken)
    with pytest.raises(DataError, match=r"shape \(2,\)"):
        M.joint_state_message(0, "c0", ["j1", "j2"], np.zeros(3), np.zeros(2))
    with pytest.raises(DataError, match="finite"):
        M.joint_state_message(0, "c0", ["j1", "j2"], np.zeros(2), np.array([0.0, np.nan]))
    with pytest.raises(DataError, match="at least one"):
        M.joint_state_message(0, "c0", [], np.zeros(0), np.zeros(0))


@SETTINGS
@given(times, kp(3))
def test_scene_update_round_trip(t, xyz):
    _, out = _round_trip("/hand/scene", "foxglove.SceneUpdate", [(t, fox.hand_scene_update(t, xyz))])
    ent = out[0].data["entities"][0]
    ok = np.isfinite(xyz).all(axis=1)
    assert len(ent["spheres"]) == ok.sum()
    got = np.array([[s["pose"]["position"][k] for k in "xyz"] for s in ent["spheres"]]).reshape(-1, 3)
    np.testing.assert_array_equal(got, xyz[ok])
    n_bones = sum(1 for i, j in fox.BONES if ok[i] and ok[j])
    fast = json.loads(fox.hand_scene_update_json(t, xyz))
    assert fast == json.loads(encode_message(fox.hand_scene_update(t, xyz)))
    schemas.validate("foxglove.SceneUpdate", fast)
    assert sum(len(line["points"]) for line in ent["lines"]) == 2 * n_bones


@SETTINGS
@given(times, kp(2))
def test_image_annotations_round_trip(t, uv):
    _, out = _round_trip("/cam0/annotations", "foxglove.ImageAnnotations", [(t, fox.hand_image_annotations(t, uv))])
    pts = out[0].data["points"][1]["points"]
    np.testing.assert_array_equal(np.array([[p["x"], p["y"]] for p in pts]).reshape(-1, 2),
                                  uv[np.isfinite(uv).all(axis=1)])


@SETTINGS
@given(times, arrays(np.float64, (3,), elements=finite), quats)
def test_pose_and_transform_round_trip(t, p, q):
    q = q / np.linalg.norm(q)
    _, a = _round_trip("/box/pose", "foxglove.PoseInFrame", [(t, fox.box_pose_in_frame(t, p, q))])
    _, b = _round_trip("/tf", "foxglove.FrameTransform", [(t, fox.box_frame_transform(t, p, q))])
    pose = a[0].data["pose"]
    np.testing.assert_allclose([pose["position"][k] for k in "xyz"], p, rtol=0, atol=0)
    tr = b[0].data
    assert (tr["parent_frame_id"], tr["child_frame_id"]) == ("world", "box")
    np.testing.assert_allclose([tr["rotation"][k] for k in "xyzw"], q, atol=1e-15)


@SETTINGS
@given(times, st.binary(max_size=200))
def test_compressed_image_round_trip(t, data):
    import base64

    _, out = _round_trip("/cam0/image", "foxglove.CompressedImage", [(t, fox.compressed_image(t, "cam0", data))])
    assert base64.b64decode(out[0].data["data"]) == data and out[0].data["format"] == "jpeg"


def test_camera_calibration_and_transform_match_the_model():
    from scipy.spatial.transform import Rotation

    R = Rotation.from_euler("xyz", [0.3, -1.2, 2.5]).as_matrix()
    cam = CameraModel("cam0", 640, 480, np.array([[600.0, 0, 320], [0, 610, 240], [0, 0, 1]]), R=R,
                      t=np.array([0.1, -0.2, 1.5]), dist=np.array([0.1, -0.05, 0.001, 0.002, 0.01]))
    cal = fox.camera_calibration(7, cam)
    schemas.validate("foxglove.CameraCalibration", cal)
    assert cal["K"] == cam.K.ravel().tolist() and cal["D"] == cam.dist.tolist() and len(cal["P"]) == 12
    tf = fox.camera_transform(7, cam)
    q = [tf["rotation"][k] for k in "xyzw"]
    np.testing.assert_allclose(Rotation.from_quat(q).as_matrix(), R.T, atol=1e-12)
    np.testing.assert_allclose([tf["translation"][k] for k in "xyz"], cam.center, atol=1e-12)


def test_builders_reject_bad_shapes():
    with pytest.raises(DataError, match=r"\(21, 3\)"):
        M.hand3d_message(0, np.zeros((20, 3)), np.ones(21))
    with pytest.raises(DataError, match="unit"):
        M.box_track_message(0, np.zeros(3), np.array([0, 0, 0, 3.0]), 1, 0.0)
    with pytest.raises(DataError, match="event"):
        M.cue_message(0, "begin", default_protocol().cues[0], default_protocol())
    with pytest.raises(DataError, match=">= 0"):
        M.stamp(-1)
    assert json.loads(json.dumps(M.hand3d_message(0, np.full((21, 3), np.nan), np.ones(21))))["keypoints"] == [None] * 21
