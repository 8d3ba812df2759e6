"""Tiny generated clip sets for the model tests (no files, a few seconds to train on).

Each toy user moves a rigid hand so that its twist is a user-specific
orthogonal map (mirror or not) and gain of the box twist, which follows the
cue's minimum-jerk profile. Load from a test with :func:`load` (the tests run
with --import-mode=importlib, so this helper is loaded by path).
"""

from __future__ import annotations

import numpy as np

from annotate.dataset import Clip, Split, write_dataset
from collect.protocol import Motion, all_type1, all_type2, cue_twist

RATE = 30.0


def _hand_template(rng: np.random.Generator) -> np.ndarray:
    base = np.zeros((21, 3))
    for f in range(5):
        ang = np.deg2rad(-30 + 15 * f)
        d = np.array([np.cos(ang), np.sin(ang), 0.0])
        for j in range(4):
            base[1 + 4 * f + j] = d * (0.03 + 0.025 * j) + np.array([0, 0, 0.005 * f])
    return base + rng.normal(0, 0.002, base.shape)


def _rodrigues(w: np.ndarray) -> np.ndarray:
    th = np.linalg.norm(w)
    if th < 1e-12:
        return np.eye(3)
    k = w / th
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * kx + (1 - np.cos(th)) * kx @ kx


def make_clip(user: str, idx: int, label: str, q: np.ndarray, gain: float, template: np.ndarray,
              rng: np.random.Generator, n: int = 45) -> Clip:
    t = np.arange(n) / RATE
    y = cue_twist(Motion.parse(label), t, n / RATE, 0.2, np.deg2rad(60))
    v_hand = (y[:, :3] @ q) / gain
    w_hand = (y[:, 3:] @ q) / gain
    p = np.array([0.3, 0.0, 0.2])
    R = np.eye(3)
    xs = []
    for i in range(n):
        xs.append(template @ R.T + p)
        p = p + v_hand[i] / RATE
        R = _rodrigues(w_hand[i] / RATE) @ R
    x = np.array(xs) + rng.normal(0, 5e-4, (n, 21, 3))
    return Clip(f"{user}-{idx:03d}", user, label, Motion.parse(label).type, x.astype(np.float32),
                np.ones((n, 21), np.float32), y.astype(np.float32), t)


def make_clips(n_users: int = 4, clips_per_user: int = 12, seed: int = 0, n: int = 45) -> list[Clip]:
    rng = np.random.default_rng(seed)
    motions = [m.label for m in all_type1()] + [m.label for m in all_type2()[:6]]
    clips = []
    template = _hand_template(rng)
    for u in range(n_users):
        q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        gain = float(rng.uniform(1.5, 3.0))
        labels = [motions[i % len(motions)] for i in rng.permutation(clips_per_user)]
        labels = (labels[: clips_per_user // 2]) * 2
        for i, lab in enumerate(labels):
            clips.append(make_clip(f"U{u:02d}", i, lab, q, gain, template, rng, n))
    return clips


def make_dataset(root, n_users: int = 4, clips_per_user: int = 12, seed: int = 0, n: int = 45,
                 out_users: int = 1) -> tuple:
    """Write a toy data set with a split 'toy' (last ``out_users`` users out-of-sample); returns (root, split)."""
    from annotate.dataset import ClipDataset

    clips = make_clips(n_users, clips_per_user, seed, n)
    write_dataset(root, clips, rate_hz=RATE)
    users = sorted({c.user for c in clips})
    ins, outs = users[: len(users) - out_users], users[len(users) - out_users:]
    train, test_in = [], []
    for u in ins:
        own = [c for c in clips if c.user == u]
        half = len(own) // 2
        train += [c.id for c in own[:half]]
        test_in += [c.id for c in own[half:]]
    test_out = [c.id for c in clips if c.user in outs]
    split = Split("toy", seed, tuple(ins), tuple(outs), tuple(train), tuple(test_in), tuple(test_out))
    ClipDataset(root).save_split(split)
    return root, split


# tiny networks with random weights and a random normaliser (the step-kernel tests) ------------------

TINY_NET = dict(hidden=16, d_z=4, f_hand=(16, 8), f_phi=(16,), f_y=(16, 8), key_dim=8)


def random_net_model(make, seed: int = 0, **over):
    """``make`` (cchp.model.CCHP or RANP) of TINY_NET sizes (``over`` on top), a non-zero ridge prior map and a
    random normaliser, so that every term of the step matters."""
    import torch

    from cchp.features.clips import Normaliser
    from cchp.features.hand import N_FEATURES
    from cchp.model import CCHPConfig

    torch.manual_seed(seed)
    m = make(CCHPConfig(**{**TINY_NET, **over}))
    if m.net.ridge_w0 is not None:  # a learned prior map (zeros at init would test nothing)
        with torch.no_grad():
            m.net.ridge_w0.normal_(0.0, 0.3)
    rng = np.random.default_rng(seed)
    m.norm = Normaliser(rng.normal(0, 0.1, N_FEATURES).astype(np.float32),
                        rng.uniform(0.05, 2.0, N_FEATURES).astype(np.float32),
                        rng.uniform(0.05, 0.3, 6).astype(np.float32), clip=3.0)
    return m


def walk(rng: np.random.Generator, n: int) -> np.ndarray:
    """A hand (n, 21, 3) m drifting by a random walk."""
    base = rng.normal([0.3, 0.0, 0.2], 0.05, (1, 21, 3))
    return (base + np.cumsum(rng.normal(0, 0.01, (n, 1, 3)), 0)).astype(np.float32)


def random_context(rng: np.random.Generator, k: int = 3, n: int = 20) -> list:
    """k (x (n, 21, 3), y (n, 6)) clips of random walks and twists."""
    return [(walk(rng, n), rng.normal(0, 0.1, (n, 6)).astype(np.float32)) for _ in range(k)]


# version 1 checkpoints (cchp.checkpoint.migrations documents the layout) -----------------------------

def as_v1(doc: dict) -> dict:
    """A current checkpoint dict (``cchp.checkpoint.read``) written back in the version 1 layout, as the code
    before the model registry wrote it: the fixture of the migration tests."""
    v1 = {"format": doc["format"], "version": 1, "model": doc["model"], "rate_hz": doc["rate_hz"],
          "train_state": doc["train_state"], "meta": {k: v for k, v in doc["meta"].items() if k != "recipe"}}
    train = v1["meta"].get("train")
    if isinstance(train, dict) and "sampler" in train:  # the flat TrainConfig of version 1
        model = dict(train.get("model") or {})
        name = model.pop("name", doc["model"])
        v1["meta"]["train"] = {"model": name, **train["train"], **train["sampler"], "model_overrides": model}
    if doc["model"] == "mc":
        v1.update(mc=doc["config"], config=None, normaliser=None, state_dict=None,
                  feature_version=doc["feature_version"])
    else:
        v1.update(mc=None, config=doc["config"], state_dict=doc["weights"],
                  normaliser={**doc["normaliser"], "feature_version": doc["feature_version"]})
    return v1
