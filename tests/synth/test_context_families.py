"""The context families: each user's own map is drawn from a continuous distribution (no population map),
the default families are unchanged, and the synth command and the split take them."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cchp.cli import main
from cchp.core.errors import DataError
from collect.synth.styles import CONTEXT_FAMILIES, FAMILIES, context_axes, random_rotation
from collect.synth.users import SimulatedUser, UserSpec, sample_users


def test_default_users_are_unchanged_and_carry_no_axes():
    assert sample_users(10, seed=4) == sample_users(10, seed=4, families=FAMILIES)
    for u in sample_users(10, seed=4):
        assert u.axes is None and "axes" not in u.params()


@pytest.mark.parametrize("family", CONTEXT_FAMILIES)
def test_context_users_round_trip_and_share_no_map(family):
    users = sample_users(300, seed=1, families=(family,))
    assert {u.family for u in users} == {family}
    for u in users[:5]:
        assert np.asarray(u.axes).shape == (6, 6)
        assert UserSpec.from_params(json.loads(json.dumps(u.params()))) == u
    maps = np.array([u.axes for u in users])
    scale = np.abs(maps).max(axis=(1, 2)).mean()
    # the population's average map is near zero: what the other users do says nothing about a new one
    assert np.abs(maps.mean(axis=0)).max() < 0.2 * scale
    assert len({tuple(np.round(m, 6).ravel()) for m in maps}) == len(maps)


def test_context_axes_structure():
    rng = np.random.default_rng(0)
    r = random_rotation(rng)
    assert np.allclose(r @ r.T, np.eye(3)) and np.isclose(np.linalg.det(r), 1.0)
    remap, cross = context_axes("remap", rng), context_axes("cross", rng)
    assert np.allclose(remap[:3, 3:], 0) and np.allclose(remap[3:, :3], 0)
    assert np.allclose(remap[:3, :3] @ remap[:3, :3].T, np.eye(3))
    assert np.allclose(cross[:3, :3], 0) and np.allclose(cross[3:, 3:], 0)
    rate = context_axes("remap_rate", rng)
    assert np.abs(rate[:3, 3:]).max() > 0 and np.abs(rate[3:, :3]).max() > 0
    with pytest.raises(ValueError):
        context_axes("mimic", rng)


def test_own_clips_follow_the_users_map():
    spec = sample_users(3, seed=2, families=("cross",))[0]
    t = np.arange(200) / 30.0
    u = np.tile([0.04, -0.02, 0.01, 0.1, 0.0, -0.2], (200, 1))
    c = SimulatedUser(spec, seed=0).perform(t, u).command
    base = np.array([spec.gain_lin] * 3 + [spec.gain_ang] * 3) * np.asarray(spec.axis_gain)
    assert np.allclose(c[100:], np.asarray(spec.axes) @ (u[0] * base))  # past the lag: the user's own map


def test_a_fingers_user_codes_the_command_with_the_fingers_alone():
    spec = sample_users(1, seed=3, families=("fingers",))[0]
    user = SimulatedUser(spec, seed=0)
    t = np.arange(120) / 30.0
    still = user.perform(t, np.zeros((120, 6)))
    moving = user.perform(t, np.tile([0.05, 0.0, 0.0, 0.0, 0.2, 0.0], (120, 1)))
    wrist_moved = np.linalg.norm(moving.wrist - still.wrist, axis=1).max()
    tips = [4, 8, 12, 16, 20]
    rel = lambda tr: tr.keypoints[:, tips] - tr.keypoints[:, :1]  # noqa: E731
    tip_moved = np.linalg.norm(rel(moving) - rel(still), axis=2).max()
    assert wrist_moved < 1e-9 and tip_moved > 0.02  # the wrist rests (same disturbances), fingertips move cm


def test_axes_are_given_exactly_for_context_families():
    spec = sample_users(1, seed=0, families=("remap",))[0]
    with pytest.raises(DataError, match="axes"):
        UserSpec.from_params({**spec.params(), "family": "mimic"})
    bad = {**spec.params()}
    del bad["axes"]
    with pytest.raises(DataError, match="axes"):
        UserSpec.from_params(bad)
    with pytest.raises(DataError, match="unknown style families"):
        sample_users(3, families=("mimic", "nope"))


def test_synth_command_takes_families(tmp_path, capsys):
    out, clips = tmp_path / "rec", tmp_path / "clips"
    code = main(["datasets", "synth", "-o", str(out), "--users", "4", "--clips-per-user", "1", "--seed", "3",
                 "--families", "context", "--clips-out", str(clips), "--processes", "1", "--no-viewer-topics",
                 "--json"])
    assert code == 0
    res = json.loads(capsys.readouterr().out)
    assert sorted(u["family"] for u in res["users"]) == sorted(CONTEXT_FAMILIES)
    manifest = json.loads((clips / "manifest.json").read_text())
    assert sorted(m["family"] for m in manifest["users"].values()) == sorted(CONTEXT_FAMILIES)
    assert main(["datasets", "synth", "-o", str(tmp_path / "x"), "--families", "mimic,bogus"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--families" in err[0]
