"""quality.dtw: equality with dtaidistance, NaN handling, windows, features."""

import numpy as np
import pytest
from dtaidistance import dtw_ndim

from cchp.core.errors import DataError
from quality.dtw import FeatureConfig, clip_features, distance_matrix, fill_nan, used_keypoints


def _seqs(n=6, d=3, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.normal(size=(int(rng.integers(5, 25)), d)) for _ in range(n)]


def _brute_dtw(a, b, window=None):
    la, lb = len(a), len(b)
    acc = np.full((la + 1, lb + 1), np.inf)
    acc[0, 0] = 0.0
    for i in range(1, la + 1):
        for j in range(1, lb + 1):
            if window is not None and abs(i - j) >= window + abs(la - lb):
                continue
            cost = float(np.sum((a[i - 1] - b[j - 1]) ** 2))
            acc[i, j] = cost + min(acc[i - 1, j], acc[i, j - 1], acc[i - 1, j - 1])
    return np.sqrt(acc[la, lb])


def test_equals_dtaidistance_pairwise_and_brute_force():
    seqs = _seqs()
    m = distance_matrix(seqs)
    assert m.shape == (6, 6)
    assert np.allclose(m, m.T) and np.all(np.diag(m) == 0)
    for i in range(6):
        for j in range(i + 1, 6):
            assert m[i, j] == pytest.approx(dtw_ndim.distance(seqs[i], seqs[j]), rel=1e-12)
            assert m[i, j] == pytest.approx(_brute_dtw(seqs[i], seqs[j]), rel=1e-10)


def test_sakoe_chiba_window_matches_definition():
    seqs = _seqs(n=4, seed=1)
    m = distance_matrix(seqs, window=3)
    full = distance_matrix(seqs)
    assert np.all(m >= full - 1e-12)
    assert m[0, 1] == pytest.approx(_brute_dtw(seqs[0], seqs[1], window=3), rel=1e-10)


def test_one_dimensional_sequences_accepted():
    m = distance_matrix([np.array([0.0, 1.0, 2.0]), np.array([0.0, 2.0])])
    assert m[0, 1] == pytest.approx(1.0)


def test_nan_frames_interpolated_before_kernel():
    a = np.linspace(0, 1, 11)[:, None] * np.ones((1, 2))
    holes = a.copy()
    holes[3:6] = np.nan
    m = distance_matrix([a, holes])
    assert m[0, 1] == pytest.approx(0.0, abs=1e-12)  # linear data: interpolation restores it exactly


def test_nan_frames_dropped_on_request():
    a = np.arange(6, dtype=float)[:, None]
    b = a.copy()
    b[2] = np.nan
    assert fill_nan(b, "drop").shape == (5, 1)
    assert np.isfinite(distance_matrix([a, b], nan_policy="drop")).all()


def test_all_nan_or_empty_sequences_are_named():
    good = np.zeros((4, 2))
    with pytest.raises(DataError, match="sequence 1.*every frame"):
        distance_matrix([good, np.full((4, 2), np.nan)])
    with pytest.raises(DataError, match="sequence 0: empty"):
        distance_matrix([np.zeros((0, 2)), good])
    with pytest.raises(DataError, match="same number of features"):
        distance_matrix([np.zeros((3, 2)), np.zeros((3, 3))])
    with pytest.raises(DataError, match="window"):
        distance_matrix([good, good], window=0)


def test_tiny_inputs():
    assert distance_matrix([]).shape == (0, 0)
    assert distance_matrix([np.zeros((3, 2))]).tolist() == [[0.0]]


def test_clip_features_shapes_and_origins():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(20, 21, 3)) + 5.0
    f = clip_features(x, 30.0, FeatureConfig(frame_step=1))
    assert f.shape == (20, 18)
    assert np.allclose(f[0, :3], 0.0)  # clip_start origin: the first wrist is the origin
    w = clip_features(x, 30.0, FeatureConfig(origin="wrist", keypoints=(0, 8)))
    assert np.allclose(w[:, :3], 0.0)
    v = clip_features(x, 30.0, FeatureConfig(velocity=True, keypoints=tuple(range(21)), origin="world",
                                             frame_step=1))
    assert v.shape == (20, 126)
    assert np.allclose(v[:, :63], x.reshape(20, 63))
    assert np.allclose(v[5, 63:] / 0.2, (x[6] - x[4]).ravel() * 15.0)


def test_clip_features_fill_missing_keypoints():
    x = np.ones((10, 21, 3))
    x[4, 0] = np.nan
    assert np.isfinite(clip_features(x, 30.0)).all()


@pytest.mark.parametrize("kwargs", [{"keypoints": ()}, {"keypoints": (0, 0)}, {"keypoints": (21,)},
                                    {"origin": "camera"}, {"velocity_scale_s": 0.0}])
def test_feature_config_rejects_bad_values(kwargs):
    with pytest.raises(DataError):
        FeatureConfig(**kwargs)


def test_frame_step_keeps_every_nth_frame():
    x = np.random.default_rng(1).normal(size=(11, 21, 3))
    full = clip_features(x, 30.0, FeatureConfig(frame_step=1))
    assert np.array_equal(clip_features(x, 30.0, FeatureConfig(frame_step=2)), full[::2])
    assert clip_features(x, 30.0, FeatureConfig(frame_step=3)).shape == (4, 18)
    with pytest.raises(DataError, match="frame_step"):
        FeatureConfig(frame_step=0)


def test_cli_defaults_are_the_config_defaults():
    import quality.cli as qcli
    from cchp.cli import build_parser
    from quality.vet import VetConfig

    for argv in (["quality", "vet", "DS"], ["context", "new-user", "--simulate", "-o", "ctx"]):
        args = build_parser().parse_args(argv)
        assert qcli._vet_config(args) == VetConfig()
    # quality.config, which the command line reads, imports no numpy
    import ast
    from pathlib import Path

    import quality.config
    tree = ast.parse(Path(quality.config.__file__).read_text())
    assert not any(isinstance(n, (ast.Import, ast.ImportFrom)) and "numpy" in ast.dump(n) for n in ast.walk(tree))


def test_keypoints_outside_the_feature_set_may_be_missing_throughout():
    x = np.random.default_rng(2).normal(size=(12, 21, 3))
    x[:, 18] = np.nan  # a little-finger joint never seen
    f = clip_features(x, 30.0, FeatureConfig(keypoints=(0, 8), frame_step=1))
    assert np.isfinite(f).all() and f.shape == (12, 6)
    with pytest.raises(DataError, match="every frame"):
        clip_features(x, 30.0, FeatureConfig(keypoints=(0, 18)))
    assert used_keypoints(FeatureConfig(keypoints=(8,))) == (0, 8)
    assert used_keypoints(FeatureConfig(keypoints=(8,), origin="world")) == (8,)
