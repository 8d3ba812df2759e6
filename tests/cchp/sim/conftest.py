"""Test doubles for the simulator tests: small clip data sets and models that honour cchp.model.contract."""

import numpy as np
import pytest

from annotate.dataset import Clip, Split, write_dataset
from collect.protocol import Motion, cue_twist

RATE = 30.0


class WristVelocityModel:
    """A contract double: twist = finite-difference wrist velocity times ``gain`` (no rotation)."""

    name = "mc"
    uses_context = False

    def __init__(self, gain: float = 1.0, rot_gain: float = 0.0) -> None:
        self.gain, self.rot_gain = gain, rot_gain

    def predict(self, x, context=None):
        w = np.asarray(x, dtype=np.float64)[:, 0, :]
        v = np.gradient(w, 1.0 / RATE, axis=0) if len(w) > 1 else np.zeros_like(w)
        out = np.zeros((len(w), 6))
        out[:, :3] = self.gain * v
        out[:, 5] = self.rot_gain * v[:, 0]
        return out

    def stepper(self, context=None):
        raise AssertionError("not used")


class ContextMeanModel(WristVelocityModel):
    """A context double: predicts the mean label twist of the context (constant in time)."""

    name = "cchp"
    uses_context = True

    def __init__(self) -> None:
        super().__init__()
        self.seen = []

    def predict(self, x, context=None):
        assert context, "context expected"
        self.seen.append(len(context))
        m = np.mean(np.concatenate([y for _, y in context]), axis=0)
        return np.tile(m, (len(x), 1))


def make_clip(cid: str, user: str, label: str, n: int = 150, seed: int = 0) -> Clip:
    """A clip whose hand moves like the box: wrist position = integral of the cue twist."""
    t = np.arange(n) / RATE
    y = cue_twist(Motion.parse(label), t, n / RATE, 0.2, np.deg2rad(60.0)).astype(np.float32)
    rng = np.random.default_rng(seed)
    base = np.array([0.4, 0.0, 0.3]) + rng.normal(0, 0.05, size=(21, 3))
    wrist = np.cumsum(y[:, :3], axis=0) / RATE
    x = (base[None] + wrist[:, None, :]).astype(np.float32)
    return Clip(cid, user, label, Motion.parse(label).type, x, np.ones((n, 21), np.float32), y, t)


@pytest.fixture
def tiny_dataset(tmp_path):
    labels = ["tx+", "ty-", "tz+", "rz+", "tx-ry+", "ty+rx-"]
    clips = [make_clip(f"{u}-{i:03d}", u, lab, seed=i) for u in ("U01", "U02") for i, lab in enumerate(labels)]
    root = write_dataset(tmp_path / "ds", clips, rate_hz=RATE)
    ids = [c.id for c in clips]
    split = Split("s0", 0, ("U01",), ("U02",), tuple(ids[:4]), tuple(ids[4:6]), tuple(ids[6:]))
    from annotate.dataset import ClipDataset

    ClipDataset(root).save_split(split)
    return root
