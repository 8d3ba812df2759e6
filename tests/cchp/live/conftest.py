"""Fixtures of the live-loop tests: a rendered two-camera scene (30 Hz video files of the box, a known moving
hand), OpenPose JSON folders of that hand, a motion-cloning checkpoint, and a robot-side recorder."""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from cchp.core.so3 import exp_map
from collect.box import default_box
from collect.render import stereo_rig, write_videos
from collect.cli_rig import Rig

N = 60  # frames: 2 s at 30 Hz
CALIB = stereo_rig(baseline_m=0.36, distance_m=0.8, height_m=0.4, target=(0.0, 0.0, 0.2))
MODEL = default_box()


def _hand(n: int) -> np.ndarray:
    """(n, 21, 3) m, world: a rigid open hand moving back and forth (0.05 m, 0.5 Hz) in x and z."""
    rng = np.random.default_rng(0)
    base = np.zeros((21, 3))
    for f in range(5):
        a = np.deg2rad(-30 + 15 * f)
        for j in range(4):
            base[1 + 4 * f + j] = np.array([np.cos(a), np.sin(a), 0.0]) * (0.03 + 0.025 * j)
    base += rng.normal(0, 0.002, base.shape) + np.array([-0.15, 0.0, 0.25])
    s = np.arange(n) / 30.0
    shift = np.stack([0.05 * np.sin(np.pi * s), 0 * s, 0.03 * np.sin(np.pi * s)], axis=1)
    return base[None] + shift[:, None]


@dataclass
class Scene:
    """The rendered scene: video paths (cam0, cam1), the saved calibration (and ``calib``, the object), the
    hand (N, 21, 3) m world, and OpenPose folders: ``openpose`` the hand in every frame, ``openpose_lost`` the
    hand until frame ``lost_at``."""

    videos: tuple[Path, Path]
    calibration: Path
    hand: np.ndarray
    openpose: tuple[Path, Path]
    openpose_lost: tuple[Path, Path]
    calib: object = CALIB
    lost_at: int = 36


LOST_AT = Scene.lost_at  # the hand leaves the cameras' view at this frame (openpose_lost)


def _write_openpose(folder: Path, hand: np.ndarray, until: int) -> tuple[Path, Path]:
    dirs = []
    for cam in CALIB.cameras[:2]:
        d = folder / cam.name
        d.mkdir(parents=True)
        for i, xyz in enumerate(hand):
            people = []
            if i < until:
                uv = cam.project(xyz)
                people = [{"hand_right_keypoints_2d": np.concatenate([uv, np.full((21, 1), 0.9)], 1).ravel().tolist()}]
            (d / f"live_{i:012d}_keypoints.json").write_text(json.dumps({"people": people}))
        dirs.append(d)
    return tuple(dirs)


@pytest.fixture(scope="session")
def scene(tmp_path_factory) -> Scene:
    d = tmp_path_factory.mktemp("live-scene")
    k = np.arange(N) / 30.0
    t = np.stack([0.04 * np.sin(2 * k), 0.02 * k, 0.2 + 0 * k], axis=1)
    R = np.stack([exp_map([0.3, 0.3 * np.sin(v), 0.2]) for v in k])
    paths = write_videos(CALIB, MODEL, R, t, d, supersample=1)
    CALIB.save(d / "calib.json")
    hand = _hand(N)
    return Scene(tuple(paths), d / "calib.json", hand, _write_openpose(d / "op", hand, N),
                 _write_openpose(d / "op_lost", hand, LOST_AT))


@pytest.fixture(scope="session")
def mc_checkpoint(tmp_path_factory) -> Path:
    """Motion cloning that mirrors the hand's twist one to one (gain 1, identity frames)."""
    from cchp.checkpoint import save
    from cchp.model import MotionCloning, MotionCloningParams

    eye = tuple(map(tuple, np.eye(3)))
    return save(tmp_path_factory.mktemp("live-model") / "mc.pt", MotionCloning(MotionCloningParams(eye, 1.0, eye, 1.0)))



@pytest.fixture
def make_rig(scene):
    """``make_rig(detector=None, source=VideoFileSource)``: a fresh rig over the scene's videos, replayed in
    real time (as cameras); the default detector sees the scene's hand in every frame."""
    from collect.cameras import VideoFileSource
    from collect.detectors import SyntheticDetector

    def make(detector=None, source=VideoFileSource) -> Rig:
        start = time.time_ns()
        srcs = tuple(source(p, f"cam{i}", start_ns=start, realtime=True) for i, p in enumerate(scene.videos))
        return Rig(CALIB, MODEL, srcs, detector or SyntheticDetector(CALIB, scene.hand, noise_px=0.5))

    return make


class Arm:
    """The robot side of a test: every twist commanded, with ``time.monotonic_ns()`` of each command."""

    def __init__(self) -> None:
        self.log: list[tuple[int, tuple]] = []
        self.lock = threading.Lock()

    def __call__(self, twist, datagram=None) -> None:
        with self.lock:
            self.log.append((time.monotonic_ns(), tuple(float(v) for v in twist)))

    def moved(self) -> bool:
        with self.lock:
            return any(any(tw) for _, tw in self.log)

    def first_zero_after(self, t_ns: int) -> int | None:
        """When the arm was first commanded zero twist at or after ``t_ns`` (monotonic ns; None: never)."""
        with self.lock:
            return next((ts for ts, tw in self.log if ts >= t_ns and not any(tw)), None)

    def last(self) -> tuple | None:
        with self.lock:
            return self.log[-1][1] if self.log else None


@pytest.fixture
def arm() -> Arm:
    return Arm()
