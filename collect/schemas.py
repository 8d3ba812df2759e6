"""The schema registry of a recording: JSON Schemas for every message type.

Two families, both written into each MCAP file with encoding ``jsonschema``:

- Foxglove well-known schemas under their exact names, field layouts and
  required fields (``foxglove.CompressedImage``, ``foxglove.CameraCalibration``,
  ``foxglove.FrameTransform``, ``foxglove.PoseInFrame``,
  ``foxglove.SceneUpdate``, ``foxglove.ImageAnnotations``), so that a
  recording opens in Foxglove without conversion. They are the JSON schemas
  Foxglove publishes (``@foxglove/schemas``, checked against a vendored copy
  in the tests) less their descriptions: a field Foxglove requires is
  required here (a SceneEntity carries every primitive array, empty or not).
- Project schemas ``cchp.<Name>``: every field required unless listed in
  :data:`OPTIONAL` (fields added later; older files lack them), no extra
  fields, ``"version": 1``. A change of meaning bumps the version.

Missing numbers are JSON ``null`` (JSON has no NaN); readers turn them into
NaN. Times are ``{"sec": int, "nsec": int}`` (nanoseconds split, Foxglove
layout). Validation (:func:`validate`) uses ``jsonschema`` and is meant for
tests and checks, not for every write.
"""

from __future__ import annotations

import json
from functools import lru_cache
from typing import Any

from cchp.core.errors import DataError

#: Message encoding and schema encoding of every channel we write.
MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"

_NUM = {"type": "number"}
_NUM_OR_NULL = {"type": ["number", "null"]}
_INT = {"type": "integer"}
_STR = {"type": "string"}
_BOOL = {"type": "boolean"}


def _obj(props: dict, title: str | None = None, strict: bool = False, required: bool | tuple = False) -> dict:
    """An object schema; ``strict``: every field required and no other allowed; ``required``: every field
    required (True) or the fields named; ``additionalProperties`` is left open unless ``strict``."""
    out: dict[str, Any] = {"type": "object", "properties": props}
    if title:
        out["title"] = title
    if strict or required is True:
        out["required"] = list(props)
    elif required:
        out["required"] = list(required)
    if strict:
        out["additionalProperties"] = False
    return out


def _fox(props: dict, title: str | None = None, optional: tuple[str, ...] = ()) -> dict:
    """A Foxglove object: every field required except ``optional`` (Foxglove's later additions)."""
    return _obj(props, title, required=tuple(k for k in props if k not in optional))


def _arr(items: dict, n: int | None = None) -> dict:
    out: dict[str, Any] = {"type": "array", "items": items}
    if n is not None:
        out["minItems"] = out["maxItems"] = n
    return out


# ---- Foxglove building blocks ------------------------------------------------
TIME = _obj({"sec": {"type": "integer", "minimum": 0},
             "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}, "time")
DURATION = _obj({"sec": _INT, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}, "duration")
VECTOR3 = _fox({"x": _NUM, "y": _NUM, "z": _NUM}, "foxglove.Vector3")
POINT3 = _fox({"x": _NUM, "y": _NUM, "z": _NUM}, "foxglove.Point3")
POINT2 = _fox({"x": _NUM, "y": _NUM}, "foxglove.Point2")
QUATERNION = _fox({"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM}, "foxglove.Quaternion")
POSE = _fox({"position": VECTOR3, "orientation": QUATERNION}, "foxglove.Pose")
COLOR = _fox({"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM}, "foxglove.Color")
KEY_VALUE = _fox({"key": _STR, "value": _STR}, "foxglove.KeyValuePair")
_BYTES = {"type": "string", "contentEncoding": "base64"}


def _enum(title: str, values: dict[str, int]) -> dict:
    return {"title": title, "oneOf": [{"title": k, "const": v} for k, v in values.items()]}


def _primitives() -> dict[str, dict]:
    """The SceneEntity primitive arrays' item schemas, by field name."""
    idx = _arr({"type": "integer", "minimum": 0})
    return {
        "arrows": _fox({"pose": POSE, "shaft_length": _NUM, "shaft_diameter": _NUM, "head_length": _NUM,
                        "head_diameter": _NUM, "color": COLOR}, "foxglove.ArrowPrimitive"),
        "cubes": _fox({"pose": POSE, "size": VECTOR3, "color": COLOR}, "foxglove.CubePrimitive"),
        "spheres": _fox({"pose": POSE, "size": VECTOR3, "color": COLOR}, "foxglove.SpherePrimitive"),
        "cylinders": _fox({"pose": POSE, "size": VECTOR3, "bottom_scale": _NUM, "top_scale": _NUM, "color": COLOR},
                          "foxglove.CylinderPrimitive"),
        "lines": _fox({"type": _enum("foxglove.LineType", {"LINE_STRIP": 0, "LINE_LOOP": 1, "LINE_LIST": 2}),
                       "pose": POSE, "thickness": _NUM, "scale_invariant": _BOOL, "points": _arr(POINT3),
                       "color": COLOR, "colors": _arr(COLOR), "indices": idx}, "foxglove.LinePrimitive"),
        "triangles": _fox({"pose": POSE, "points": _arr(POINT3), "color": COLOR, "colors": _arr(COLOR),
                           "indices": idx}, "foxglove.TriangleListPrimitive"),
        "texts": _fox({"pose": POSE, "billboard": _BOOL, "font_size": _NUM, "scale_invariant": _BOOL,
                       "color": COLOR, "text": _STR}, "foxglove.TextPrimitive"),
        "models": _fox({"pose": POSE, "scale": VECTOR3, "color": COLOR, "override_color": _BOOL, "url": _STR,
                        "media_type": _STR, "data": _BYTES}, "foxglove.ModelPrimitive"),
    }


def _scene_update() -> dict:
    entity = _fox({"timestamp": TIME, "frame_id": _STR, "id": _STR, "lifetime": DURATION, "frame_locked": _BOOL,
                   "metadata": _arr(KEY_VALUE), **{k: _arr(v) for k, v in _primitives().items()}},
                  "foxglove.SceneEntity")
    deletion = _fox({"timestamp": TIME, "type": _enum("foxglove.SceneEntityDeletionType",
                                                      {"MATCHING_ID": 0, "ALL": 1}), "id": _STR},
                    "foxglove.SceneEntityDeletion")
    return _fox({"deletions": _arr(deletion), "entities": _arr(entity)})


def _image_annotations() -> dict:
    meta = _arr(KEY_VALUE)
    circle = _fox({"timestamp": TIME, "position": POINT2, "diameter": _NUM, "thickness": _NUM,
                   "fill_color": COLOR, "outline_color": COLOR, "metadata": meta}, "foxglove.CircleAnnotation",
                  optional=("metadata",))
    points = _fox({"timestamp": TIME,
                   "type": _enum("foxglove.PointsAnnotationType",
                                 {"UNKNOWN": 0, "POINTS": 1, "LINE_LOOP": 2, "LINE_STRIP": 3, "LINE_LIST": 4}),
                   "points": _arr(POINT2), "outline_color": COLOR, "outline_colors": _arr(COLOR),
                   "fill_color": COLOR, "thickness": _NUM, "metadata": meta}, "foxglove.PointsAnnotation",
                  optional=("metadata",))
    text = _fox({"timestamp": TIME, "position": POINT2, "text": _STR, "font_size": _NUM,
                 "text_color": COLOR, "background_color": COLOR, "metadata": meta}, "foxglove.TextAnnotation",
                optional=("metadata",))
    return _fox({"timestamp": TIME, "circles": _arr(circle), "points": _arr(points), "texts": _arr(text),
                 "metadata": meta}, optional=("timestamp", "metadata"))


def _foxglove() -> dict[str, dict]:
    return {
        "foxglove.CompressedImage": _fox({"timestamp": TIME, "frame_id": _STR, "data": _BYTES, "format": _STR}),
        "foxglove.CameraCalibration": _fox({
            "timestamp": TIME, "frame_id": _STR, "width": {"type": "integer", "minimum": 0},
            "height": {"type": "integer", "minimum": 0}, "distortion_model": _STR, "D": _arr(_NUM),
            "K": _arr(_NUM, 9), "R": _arr(_NUM, 9), "P": _arr(_NUM, 12)}),
        "foxglove.FrameTransform": _fox({"timestamp": TIME, "parent_frame_id": _STR, "child_frame_id": _STR,
                                         "translation": VECTOR3, "rotation": QUATERNION}),
        "foxglove.PoseInFrame": _fox({"timestamp": TIME, "frame_id": _STR, "pose": POSE}),
        "foxglove.SceneUpdate": _scene_update(),
        "foxglove.ImageAnnotations": _image_annotations(),
    }


# ---- project schemas -----------------------------------------------------------
_VERSION = {"const": 1}
_STIME = _obj({"sec": {"type": "integer", "minimum": 0},
               "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}, "time", strict=True)
_XYZ = _obj({"x": _NUM, "y": _NUM, "z": _NUM}, strict=True)
_XYZW = _obj({"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM}, strict=True)
_KP2 = _arr({"type": ["array", "null"], "items": _NUM, "minItems": 2, "maxItems": 2}, 21)
_KP3 = _arr({"type": ["array", "null"], "items": _NUM, "minItems": 3, "maxItems": 3}, 21)
_CONF = _arr(_NUM_OR_NULL, 21)
_HEALTH_KINDS = ["drop", "duplicate", "late", "stall", "detector_error", "tracking_lost", "other"]


def _project() -> dict[str, dict]:
    hand3d = {"timestamp": _STIME, "frame_id": _STR, "keypoints": _KP3, "confidence": _CONF,
              "reprojection_error_px": _CONF, "version": _VERSION}
    truth_hand = {k: v for k, v in hand3d.items() if k != "reprojection_error_px"}
    return {
        "cchp.HandKeypoints2D": {"timestamp": _STIME, "frame_id": _STR, "keypoints": _KP2, "confidence": _CONF,
                                 "detector": _STR, "version": _VERSION},
        "cchp.HandKeypoints3D": hand3d,
        "cchp.TruthHand": truth_hand,
        "cchp.ArucoDetections": {
            "timestamp": _STIME, "frame_id": _STR,
            "markers": _arr(_obj({"id": {"type": "integer", "minimum": 0},
                                  "corners": _arr(_arr(_NUM, 2), 4)}, strict=True)),
            "version": _VERSION},
        "cchp.BoxTrack": {"timestamp": _STIME, "frame_id": _STR, "valid": _BOOL,
                          "position": {"oneOf": [_XYZ, {"type": "null"}]},
                          "orientation": {"oneOf": [_XYZW, {"type": "null"}]},
                          "n_markers": {"type": "integer", "minimum": 0},
                          "reprojection_error_px": _NUM_OR_NULL, "flags": _arr(_STR), "version": _VERSION,
                          "n_markers_rejected": {"type": "integer", "minimum": 0}},
        "cchp.Cue": {"timestamp": _STIME, "event": {"enum": ["countdown", "start", "end"]},
                     "index": {"type": "integer", "minimum": 0}, "label": {"type": "string", "minLength": 3},
                     "type": {"enum": [1, 2]}, "duration_s": _NUM, "protocol": _STR,
                     "lin_amplitude_m": _NUM, "ang_amplitude_rad": _NUM, "version": _VERSION},
        "cchp.Health": {"timestamp": _STIME, "source": _STR, "kind": {"enum": _HEALTH_KINDS},
                        "count": {"type": "integer", "minimum": 0}, "detail": _STR, "version": _VERSION},
        "cchp.TruthTwist": {"timestamp": _STIME, "linear": _XYZ, "angular": _XYZ, "position": _XYZ,
                            "orientation": _XYZW, "version": _VERSION},
        "cchp.TruthStyle": {"timestamp": _STIME, "user": _STR, "family": _STR, "params": {"type": "object"},
                            "lag_s": _NUM, "consistent": _BOOL, "version": _VERSION},
        "cchp.JointState": {"timestamp": _STIME, "frame_id": _STR, "clip": _STR,
                            "name": {**_arr(_STR), "minItems": 1}, "position": _arr(_NUM), "velocity": _arr(_NUM),
                            "version": _VERSION},
        "cchp.Twist": {"timestamp": _STIME, "frame_id": _STR, "linear": _XYZ, "angular": _XYZ, "version": _VERSION},
        "cchp.LiveStep": {"timestamp": _STIME, "seq": {"type": "integer", "minimum": 0},
                          "policy_status": _STR, "flags": _arr(_STR),
                          "latency_ns": {"type": ["integer", "null"], "minimum": 0}, "version": _VERSION},
    }


#: project fields a message may leave out (added after version 1 was first written; readers default them)
OPTIONAL = {"cchp.BoxTrack": ("n_markers_rejected",)}

_DESCRIPTIONS = {
    "cchp.HandKeypoints2D": "21 hand keypoints in one camera image, pixels (null = not detected)",
    "cchp.HandKeypoints3D": "21 triangulated hand keypoints, metres, world frame (null = missing)",
    "cchp.TruthHand": "true 21 hand keypoints of a synthetic user, metres, world frame",
    "cchp.ArucoDetections": "ArUco marker corners in one camera image, pixels",
    "cchp.BoxTrack": "fused box pose in the world frame with quality flags (null pose when lost)",
    "cchp.Cue": "cue display event: countdown, start or end of a cued motion",
    "cchp.Health": "recorder health event: dropped, duplicated or late frames, stalls, errors",
    "cchp.TruthTwist": "true box twist [m/s, rad/s] and pose, world frame (synthetic only)",
    "cchp.TruthStyle": "the synthetic user's style parameters (synthetic only)",
    "cchp.JointState": "joint angles [rad] and rates [rad/s] of the (simulated) arm, ROS JointState layout",
    "cchp.Twist": "a commanded twist: linear [m/s] and angular [rad/s] velocity in frame_id",
    "cchp.LiveStep": "one step of cchp live: policy status, the datagram flags sent, frame arrival -> sent [ns]",
}


@lru_cache(maxsize=1)
def _registry() -> dict[str, dict]:
    reg: dict[str, dict] = {}
    for name, sch in _foxglove().items():
        reg[name] = {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": name, **sch}
    for name, props in _project().items():
        sch = _obj(props, strict=True)
        sch["required"] = [k for k in props if k not in OPTIONAL.get(name, ())]
        reg[name] = {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": name,
                     "description": _DESCRIPTIONS[name], **sch}
    return reg


def names() -> tuple[str, ...]:
    """Every registered schema name, Foxglove ones first."""
    return tuple(_registry())


def is_registered(name: str) -> bool:
    return name in _registry()


def schema(name: str) -> dict:
    """The JSON Schema (a fresh copy) of ``name``; raises DataError for unknown names."""
    if name not in _registry():
        raise DataError(f"unknown schema {name!r}; known schemas: {', '.join(names())}")
    return json.loads(schema_bytes(name))


@lru_cache(maxsize=None)
def schema_bytes(name: str) -> bytes:
    """The schema as the UTF-8 JSON bytes stored in the MCAP Schema record."""
    if name not in _registry():
        raise DataError(f"unknown schema {name!r}; known schemas: {', '.join(names())}")
    return json.dumps(_registry()[name], separators=(",", ":"), sort_keys=True).encode()


@lru_cache(maxsize=None)
def _validator(name: str) -> Any:
    import jsonschema

    sch = schema(name)
    cls = jsonschema.validators.validator_for(sch)
    cls.check_schema(sch)
    return cls(sch)


def validate(name: str, message: Any) -> None:
    """Check ``message`` (decoded JSON) against schema ``name``; raises DataError naming the first problem."""
    errors = sorted(_validator(name).iter_errors(message), key=lambda e: list(e.absolute_path))
    if errors:
        e = errors[0]
        where = "/".join(str(p) for p in e.absolute_path) or "<root>"
        raise DataError(f"{name} message invalid at {where}: {e.message}")
