"""The box model (``cchp.box`` file): which ArUco marker sits on which face of the box, and how it is turned.

Frames: the box frame has its origin at the box centre; each face carries one
square marker whose own frame (OpenCV ArUco convention) has its origin at the
marker centre, x to the right, y up and z out of the face. A marker's corners
in its own frame are, in detection order, top-left, top-right, bottom-right,
bottom-left: ``(-s/2, s/2, 0), (s/2, s/2, 0), (s/2, -s/2, 0), (-s/2, -s/2, 0)``
for marker side ``s`` (metres). A face pose ``R`` (3, 3), ``t`` (3,) maps marker
coordinates to box coordinates: ``X_b = R X_m + t``.

A cube (:func:`cube_box`) names its faces by the box axis their outward
normal points along (``+x -x +y -y +z -z``); on each face the marker's "up"
(its y axis) is by default box +z on the four side faces, +y on the top face
(``+z``) and -y on the bottom face (``-z``), and may be turned by a multiple of
90 degrees, counter-clockwise as seen from outside the box.

Every model is checked when it is built or loaded: a known dictionary, marker
ids inside it and distinct, positive sizes, each marker smaller than its
face, rotation matrices (DataError naming the file and the field otherwise).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cchp.core.errors import DataError
from cchp.core.files import atomic_write_bytes, read_json

#: ArUco dictionaries a box may use and how many marker ids each holds (ids 0 .. size - 1)
DICTIONARY_SIZES = {"DICT_4X4_50": 50, "DICT_4X4_100": 100, "DICT_4X4_250": 250, "DICT_5X5_50": 50,
                    "DICT_5X5_100": 100, "DICT_6X6_50": 50, "DICT_6X6_100": 100, "DICT_ARUCO_ORIGINAL": 1024,
                    "DICT_APRILTAG_36h11": 587}
#: the faces of a cube, in the order of the default layout (ids 0..5)
CUBE_FACES = ("+x", "-x", "+y", "-y", "+z", "-z")
_E = np.eye(3)
#: face -> (outward normal, marker up before any turn), box frame
_CUBE = {"+x": (_E[0], _E[2]), "-x": (-_E[0], _E[2]), "+y": (_E[1], _E[2]), "-y": (-_E[1], _E[2]),
         "+z": (_E[2], _E[1]), "-z": (-_E[2], -_E[1])}


@dataclass(frozen=True, eq=False)
class BoxFace:
    """One face: marker ``marker_id`` with pose ``R`` (3, 3), ``t`` (3,) metres, marker frame -> box frame."""

    name: str
    marker_id: int
    R: np.ndarray
    t: np.ndarray

    def __post_init__(self) -> None:
        R = np.asarray(self.R, dtype=float)
        t = np.asarray(self.t, dtype=float)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise DataError(f"face {self.name}: R must be a finite 3 x 3 rotation (marker -> box), got shape {R.shape}")
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise DataError(f"face {self.name}: t must be 3 finite numbers (marker centre, metres), got {t.shape}")
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise DataError(f"face {self.name}: R is not a rotation matrix (orthonormal, determinant +1)")
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", t)


@dataclass(frozen=True, eq=False)
class BoxModel:
    """Marker dictionary name, marker side (m), box size (m, along box x y z) and the faces."""

    dictionary: str
    marker_size_m: float
    size_m: tuple[float, float, float]
    faces: tuple[BoxFace, ...]

    def __post_init__(self) -> None:
        if self.dictionary not in DICTIONARY_SIZES:
            raise DataError(f"dictionary {self.dictionary!r} is not one of {', '.join(DICTIONARY_SIZES)}")
        size = np.asarray(self.size_m, dtype=float)
        if size.shape != (3,) or not np.all(np.isfinite(size)) or not np.all(size > 0):
            raise DataError(f"size_m must be 3 positive lengths in metres (box x, y, z), got {list(self.size_m)}")
        if not (np.isfinite(self.marker_size_m) and 0 < self.marker_size_m < 1):
            raise DataError(f"marker_size_m must be in (0, 1) metres, got {self.marker_size_m}")
        object.__setattr__(self, "size_m", tuple(float(s) for s in size))
        _check_faces(self)

    @property
    def marker_ids(self) -> tuple[int, ...]:
        return tuple(f.marker_id for f in self.faces)

    def to_dict(self) -> dict:
        return {"format": "cchp.box", "version": 1, "dictionary": self.dictionary,
                "marker_size_m": self.marker_size_m, "size_m": list(self.size_m),
                "faces": [{"name": f.name, "marker_id": f.marker_id, "R": f.R.tolist(), "t": f.t.tolist()}
                          for f in self.faces]}

    @classmethod
    def from_dict(cls, d: Mapping) -> "BoxModel":
        if not isinstance(d, Mapping) or d.get("format") != "cchp.box":
            raise DataError("not a box model file (format must be 'cchp.box')")
        if d.get("version") != 1:
            raise DataError(f"unsupported box model version {d.get('version')!r} (this toolkit reads 1)")
        try:
            faces = tuple(BoxFace(str(f["name"]), _int(f["marker_id"], f"faces[{k}].marker_id"),
                                  np.array(f["R"], float), np.array(f["t"], float)) for k, f in enumerate(d["faces"]))
            return cls(str(d["dictionary"]), float(d["marker_size_m"]), tuple(d["size_m"]), faces)
        except KeyError as e:
            raise DataError(f"malformed box model: field {e} is missing") from e
        except (TypeError, ValueError) as e:
            raise DataError(f"malformed box model: {e}") from e

    def save(self, path: str | Path) -> None:
        atomic_write_bytes(path, json.dumps(self.to_dict(), indent=2).encode())

    @classmethod
    def load(cls, path: str | Path) -> "BoxModel":
        """Read and check a box model file; every problem is one DataError naming ``path`` and the field."""
        d = read_json(path, "box model")
        try:
            return cls.from_dict(d)
        except DataError as e:
            raise DataError(f"box model {path}: {e}") from e


def _int(v, field: str) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or int(v) != v:
        raise DataError(f"{field} must be an integer, got {v!r}")
    return int(v)


def _check_faces(model: BoxModel) -> None:
    """Marker ids inside the dictionary and distinct; each marker smaller than the face it sits on."""
    if not model.faces:
        raise DataError("faces is empty: a box model needs at least one marker")
    n_ids = DICTIONARY_SIZES[model.dictionary]
    seen: dict[int, int] = {}
    size = np.asarray(model.size_m)
    for k, f in enumerate(model.faces):
        if not 0 <= f.marker_id < n_ids:
            raise DataError(f"faces[{k}] ({f.name}): marker_id {f.marker_id} is not in {model.dictionary} "
                            f"(ids 0..{n_ids - 1})")
        if f.marker_id in seen:
            raise DataError(f"faces[{seen[f.marker_id]}] and faces[{k}] ({f.name}) both carry marker id "
                            f"{f.marker_id}: every marker must be distinct")
        seen[f.marker_id] = k
        width, height = (float(np.abs(f.R[:, a]) @ size) for a in (0, 1))  # the box's extent along the marker axes
        if model.marker_size_m >= min(width, height) - 1e-9:
            raise DataError(f"faces[{k}] ({f.name}): the {model.marker_size_m * 1000:.1f} mm marker does not fit "
                            f"on the {width * 1000:.1f} x {height * 1000:.1f} mm face (marker_size_m vs size_m)")


def _turn(R: np.ndarray, deg: float) -> np.ndarray:
    """``R`` turned by ``deg`` about the marker's own z (counter-clockwise as seen from outside)."""
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return R @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def cube_box(side_m: float = 0.12, marker_size_m: float = 0.09, ids: Mapping[str, int | None] | None = None,
             turns_deg: Mapping[str, float] | None = None, dictionary: str = "DICT_4X4_50") -> BoxModel:
    """A cube of side ``side_m`` (m) with ``marker_size_m`` (m) markers.

    ``ids`` maps each of :data:`CUBE_FACES` to its marker id, or None for a face without a marker
    (default: ids 0..5 on ``+x -x +y -y +z -z``); ``turns_deg`` turns a face's marker counter-clockwise
    as seen from outside, in multiples of 90 degrees (default 0: the module's upright layout).
    """
    ids = dict(zip(CUBE_FACES, range(6))) if ids is None else dict(ids)
    turns = dict(turns_deg or {})
    unknown = sorted((set(ids) | set(turns)) - set(CUBE_FACES))
    if unknown:
        raise DataError(f"unknown cube face(s) {', '.join(unknown)}: the faces are {' '.join(CUBE_FACES)}")
    if not side_m > 0 or not 0 < marker_size_m < side_m:
        raise DataError(f"the marker ({marker_size_m * 1000:.1f} mm) must be smaller than the cube face "
                        f"({side_m * 1000:.1f} mm), both positive")
    faces = []
    for name in CUBE_FACES:
        marker = ids.get(name)
        if marker is None:
            continue
        n, up = _CUBE[name]
        R = _turn(np.stack([np.cross(up, n), up, n], axis=1), turns.get(name, 0.0))
        faces.append(BoxFace(name, int(marker), np.round(R, 12) + 0.0, n * side_m / 2))
    return BoxModel(dictionary, marker_size_m, (side_m, side_m, side_m), tuple(faces))


def default_box(side_m: float = 0.12, marker_size_m: float = 0.09) -> BoxModel:
    """The default cube: one DICT_4X4_50 marker per face, ids 0..5 on +x -x +y -y +z -z, upright (see module).

    The synthetic users' box uses this layout (``collect.synth``).
    """
    return cube_box(side_m, marker_size_m)


def _axis_name(v: np.ndarray) -> str:
    """``+x`` ... ``-z`` when ``v`` is a box axis, else the rounded vector."""
    k = int(np.argmax(np.abs(v)))
    if abs(abs(v[k]) - 1) < 1e-6:
        return ("+" if v[k] > 0 else "-") + "xyz"[k]
    return "(" + ", ".join(f"{x:.2f}" for x in v) + ")"


def face_turn_deg(face: BoxFace) -> float | None:
    """How far the marker of a cube face is turned from the upright layout (degrees, counter-clockwise
    seen from outside, in [0, 360)); None when the face's normal is not a box axis."""
    n = face.R[:, 2]
    name = _axis_name(n)
    if name not in _CUBE:
        return None
    up, y = _CUBE[name][1], face.R[:, 1]
    deg = float(np.degrees(np.arctan2(np.cross(up, y) @ n, up @ y))) % 360.0
    return 0.0 if abs(deg - 360.0) < 1e-6 else deg


def describe(model: BoxModel) -> list[str]:
    """One line per face for people: name, marker id, the way its top points and its turn."""
    lines = []
    for f in model.faces:
        turn = face_turn_deg(f)
        turned = "" if turn is None or abs(turn) < 1e-6 else f", turned {turn:.0f} deg"
        lines.append(f"face {f.name:<3} marker id {f.marker_id:>3}, marker top towards box {_axis_name(f.R[:, 1])}"
                     f"{turned}")
    return lines
