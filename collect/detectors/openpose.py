"""OpenPose JSON backend: ``<prefix>_<frame:012d>_keypoints.json`` files, one per frame and camera.

OpenPose (``--write_json DIR --hand``) writes ``{"people": [{"hand_right_keypoints_2d": [x0, y0, c0, ...
x20, y20, c20], ...}]}`` per frame. The person whose right hand has the highest mean confidence is taken;
a keypoint with confidence 0 is missing. Each camera has its own folder. In live mode (OpenPose still
running), a frame's file is waited for up to ``timeout_s``, and a half-written file is read again until it
parses or the timeout passes.
"""

from __future__ import annotations

import json
import re
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from collect.detectors.base import N_KEYPOINTS, DetectorError, HandDetector, Keypoints2D

_FRAME = re.compile(r"(\d+)_keypoints\.json$")


def parse_openpose_json(text: str, source: str = "") -> Keypoints2D:
    """Right-hand keypoints from one OpenPose JSON document; raises DetectorError when malformed."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise DetectorError(f"malformed OpenPose JSON {source}: {e.msg} at line {e.lineno}") from e
    if not isinstance(doc, dict) or not isinstance(doc.get("people"), list):
        raise DetectorError(f"malformed OpenPose JSON {source}: no 'people' list")
    best, best_score = Keypoints2D.missing(), -1.0
    for person in doc["people"]:
        flat = person.get("hand_right_keypoints_2d") if isinstance(person, dict) else None
        if flat is None or flat == []:
            continue
        try:
            arr = np.asarray(flat, dtype=np.float64)
        except (TypeError, ValueError) as e:
            raise DetectorError(f"malformed OpenPose JSON {source}: non-numeric hand keypoints") from e
        if arr.shape != (3 * N_KEYPOINTS,):
            raise DetectorError(f"malformed OpenPose JSON {source}: hand_right_keypoints_2d has {arr.size} "
                                f"values, expected {3 * N_KEYPOINTS}")
        kp = Keypoints2D(arr.reshape(N_KEYPOINTS, 3)[:, :2], arr.reshape(N_KEYPOINTS, 3)[:, 2])
        score = float(kp.conf.mean())
        if score > best_score:
            best, best_score = kp, score
    return best


def index_folder(folder: Path) -> dict[int, Path]:
    """``{frame index: file}`` of the ``*_keypoints.json`` files in ``folder``."""
    out = {}
    for p in folder.glob("*_keypoints.json"):
        m = _FRAME.search(p.name)
        if m:
            out[int(m.group(1))] = p
    return out


class OpenPoseJsonDetector(HandDetector):
    """Reads OpenPose output folders, one per camera: ``folders = {"cam0": DIR0, "cam1": DIR1}``.

    ``live``: the folders are being written while recording; wait up to ``timeout_s`` per frame.
    ``index_offset``: OpenPose's frame number of stream index 0 (usually 0).
    """

    name = "openpose"

    def __init__(self, folders: Mapping[str, str | Path], live: bool = False, timeout_s: float = 1.0,
                 index_offset: int = 0) -> None:
        self.folders = {cam: Path(p) for cam, p in folders.items()}
        for cam, p in self.folders.items():
            if not p.is_dir():
                raise DetectorError(f"OpenPose folder for {cam} not found: {p}")
        self.live, self.timeout_s, self.index_offset = bool(live), float(timeout_s), int(index_offset)
        self._index = {cam: index_folder(p) for cam, p in self.folders.items()}
        if not live:
            for cam, idx in self._index.items():
                if not idx:
                    raise DetectorError(f"no *_keypoints.json files in {self.folders[cam]} (OpenPose --write_json)")

    def _path(self, cam: str, frame: int) -> Path | None:
        p = self._index[cam].get(frame)
        if p is None and self.live:
            self._index[cam] = index_folder(self.folders[cam])
            p = self._index[cam].get(frame)
        return p

    def detect(self, cam, index, t_ns, image=None) -> Keypoints2D:
        if cam not in self.folders:
            raise DetectorError(f"no OpenPose folder for camera {cam}")
        frame = int(index) + self.index_offset
        deadline = time.monotonic() + (self.timeout_s if self.live else 0.0)
        while True:
            p = self._path(cam, frame)
            if p is not None:
                try:
                    return parse_openpose_json(p.read_text(), p.name)
                except DetectorError:
                    if time.monotonic() >= deadline:
                        raise
                except OSError as e:
                    if time.monotonic() >= deadline:
                        raise DetectorError(f"cannot read {p}: {e.strerror}") from e
            elif time.monotonic() >= deadline:
                if self.live:
                    raise DetectorError(f"OpenPose wrote no keypoints for {cam} frame {frame} within "
                                        f"{self.timeout_s:.1f} s")
                return Keypoints2D.missing()
            time.sleep(0.01)
