"""Fixture factories for the quality tests: hand clips built directly as arrays (no recorder needed).

A fake user moves the wrist along the label's translation and turns the hand
about the wrist for its rotation, with a minimum-jerk profile. A consistent
user maps each label to the same gesture every time; an inconsistent one
draws a random gesture for every clip.
"""

from __future__ import annotations

import numpy as np
import pytest

from annotate.dataset import Clip, write_dataset
from collect.protocol import Motion, default_protocol

RATE_HZ = 30.0


def _rotation(rotvec: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-12:
        return np.eye(3)
    k = rotvec / angle
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx


def _hand_shape(rng: np.random.Generator) -> np.ndarray:
    offsets = np.zeros((21, 3))
    for f in range(5):
        spread = (f - 2) * 0.02
        for j in range(4):
            offsets[1 + 4 * f + j] = [spread, 0.03 + 0.025 * j, 0.0]
    return offsets + rng.normal(0, 0.002, size=(21, 3))


def fake_x(label: str, rng: np.random.Generator, consistent: bool = True, n: int = 150,
           noise_m: float = 0.004) -> np.ndarray:
    """(n, 21, 3) float32 keypoints of one gesture for ``label`` [m, world frame]."""
    direction = Motion.parse(label).direction()
    if not consistent:
        direction = rng.permutation(direction) * rng.choice([-1, 1], size=6)
    s = np.linspace(0, 1, n)
    disp = 10 * s**3 - 15 * s**4 + 6 * s**5
    shape = _hand_shape(np.random.default_rng(7))
    base = np.array([0.3, 0.0, 0.2])
    x = np.empty((n, 21, 3))
    for i in range(n):
        rot = _rotation(0.9 * disp[i] * direction[3:])
        x[i] = base + 0.15 * disp[i] * direction[:3] + shape @ rot.T
    x += rng.normal(0, noise_m, size=x.shape)
    return x.astype(np.float32)


def make_clip(user: str, k: int, label: str, x: np.ndarray) -> Clip:
    n = x.shape[0]
    return Clip(f"{user}-{k:03d}", user, label, Motion.parse(label).type, x,
                np.ones((n, 21), np.float32), np.zeros((n, 6), np.float32), np.arange(n) / RATE_HZ)


def user_clips(user: str, labels: list[str], rng: np.random.Generator, consistent: bool = True,
               n: int = 150) -> list[Clip]:
    return [make_clip(user, k, lab, fake_x(lab, rng, consistent, n + int(rng.integers(-8, 9))))
            for k, lab in enumerate(labels)]


def build_dataset(root, n_users: int = 4, inconsistent: tuple[str, ...] = (), labels: list[str] | None = None,
                  n: int = 60, seed: int = 0):
    """Write ``n_users`` fake users (default protocol labels) to ``root``; returns the path."""
    rng = np.random.default_rng(seed)
    labels = labels or [c.label for c in default_protocol().cues]
    clips, users = [], {}
    for u in range(n_users):
        uid = f"U{u + 1:02d}"
        ok = uid not in inconsistent
        clips += user_clips(uid, labels, rng, consistent=ok, n=n)
        users[uid] = {"consistent": ok}
    return write_dataset(root, clips, users=users, rate_hz=RATE_HZ)


@pytest.fixture
def fake_dataset(tmp_path):
    """Factory: ``fake_dataset(n_users, inconsistent=(...), labels=None, n=60)`` -> data set path."""

    def build(n_users: int = 4, inconsistent: tuple[str, ...] = (), labels: list[str] | None = None,
              n: int = 60, seed: int = 0, name: str = "ds"):
        return build_dataset(tmp_path / name, n_users, inconsistent, labels, n, seed)

    return build


@pytest.fixture(scope="session")
def ds15_master(tmp_path_factory):
    """A 15 x 72 default-protocol data set (U04 and U11 inconsistent), built once; copy before changing it."""
    return build_dataset(tmp_path_factory.mktemp("ds15") / "ds", 15, ("U04", "U11"), n=12)


@pytest.fixture
def fakes():
    """The array factories above, for tests (conftest cannot be imported under --import-mode=importlib)."""
    from types import SimpleNamespace

    return SimpleNamespace(RATE_HZ=RATE_HZ, fake_x=fake_x, make_clip=make_clip, user_clips=user_clips)
