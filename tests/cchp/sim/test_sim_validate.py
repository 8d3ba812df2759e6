"""The validator: replay of predicted twists, per-clip reports, pose errors against the true motion."""

import numpy as np
import pytest

from annotate.dataset import ClipDataset
from cchp.core.errors import DataError
from cchp.sim import gen3
from cchp.sim.bullet import Gen3Sim
from cchp.sim.control import ControllerConfig
from cchp.core.so3 import exp_map
from cchp.sim.replay import ReplayConfig, integrate_twists, pose_errors, replay_twists
from cchp.sim.validate import ValidateConfig, context_picker, split_clips, top_fraction, validate_clips

from .conftest import ContextMeanModel, WristVelocityModel, make_clip  # noqa: TID252

RATE = 30.0


def test_integrate_twists_constant_rotation_and_translation():
    tw = np.tile([0.1, 0.0, -0.05, 0.0, 0.0, 0.5], (60, 1))
    T = integrate_twists(np.eye(4), tw, 1 / 30)
    np.testing.assert_allclose(T[-1, :3, 3], [0.2, 0.0, -0.1], atol=1e-12)
    np.testing.assert_allclose(T[-1, :3, :3], exp_map(np.array([0, 0, 1.0])), atol=1e-12)


def test_replay_of_label_twist_follows_true_motion():
    clip = make_clip("U01-000", "U01", "tx+ry-")
    cfg = ReplayConfig(controller=ControllerConfig(dt=1 / RATE))
    with Gen3Sim(cfg.box) as sim:
        rep = replay_twists(clip.y, cfg, sim)
    truth = integrate_twists(rep.box[0], clip.y, 1 / RATE)
    dp, dr = pose_errors(rep.box, truth)
    assert dp.max() < 0.005 and np.rad2deg(dr.max()) < 0.5  # the arm does what the label says
    assert rep.q.shape == (151, 7) and rep.box.shape == (151, 4, 4)
    assert not rep.collision.any() and not rep.outside.any()


def test_validate_perfect_model_has_small_errors_and_no_hits(tiny_dataset):
    ds = ClipDataset(tiny_dataset)
    clips, split = split_clips(ds, "s0", "train", limit=3)  # translation-only clips
    model = WristVelocityModel()
    with Gen3Sim() as sim:
        res = validate_clips(model, clips, context_picker(ds, split, model), ValidateConfig(), RATE, sim)
    assert res.summary["n_clips"] == 3 and not res.summary["unsafe_clips"]
    for r in res.clips:
        assert r["prediction_vs_label"]["trans_rmse_cm_s"] < 0.5
        assert r["model_cum_trans_err_cm"] < 0.5 and r["cum_rot_err_deg"] < 0.5
        assert r["commanded_vs_achieved"]["trans_rmse_cm_s"] < 0.5
        assert r["window_s"] == pytest.approx(5.0)


def test_validate_reports_rotation_error_of_a_rotation_blind_model(tiny_dataset):
    ds = ClipDataset(tiny_dataset)
    clips, split = split_clips(ds, "s0", "test_out_sample")
    model = WristVelocityModel()  # never rotates: every rotation clip ends 60 deg off
    res = validate_clips(model, clips, context_picker(ds, split, model), ValidateConfig(), RATE, None)
    by = {r["label"]: r for r in res.clips}
    assert by["rz+"]["model_cum_rot_err_deg"] == pytest.approx(60.0, abs=1.0)
    assert by["rz+"]["cum_rot_err_deg"] == pytest.approx(60.0, abs=1.0)
    assert by["tx+"]["cum_rot_err_deg"] < 0.5
    top = res.summary["top_cum_rot_err_deg"]
    assert top["count"] == 1 and top["max"] == pytest.approx(60.0, abs=1.0)


def test_over_limit_predictions_are_clipped_and_counted(tiny_dataset):
    ds = ClipDataset(tiny_dataset)
    clips, split = split_clips(ds, "s0", "test_in_sample", limit=1)
    model = WristVelocityModel(gain=30.0, rot_gain=60.0)  # far beyond 0.5 m/s and 1.74 rad/s at the peak
    cfg = ValidateConfig(ReplayConfig(controller=ControllerConfig(max_linear=0.25)))
    res = validate_clips(model, clips, context_picker(ds, split, model), cfg, RATE, None)
    rep, r = res.replays[0], res.clips[0]
    assert r["limit_hits"]["linear_clipped"] > 0 and r["limit_hits"]["angular_clipped"] > 0
    assert np.all(np.linalg.norm(rep.achieved[:, :3], axis=1) <= 0.25 + 1e-6)
    assert np.all(np.linalg.norm(rep.achieved[:, 3:], axis=1) <= gen3.MAX_ANGULAR_SPEED + 1e-6)
    assert r["max_joint_speed_fraction"] <= 1.0 + 1e-12


def test_context_model_gets_the_users_train_clips(tiny_dataset):
    ds = ClipDataset(tiny_dataset)
    clips, split = split_clips(ds, "s0", "test_in_sample")
    model = ContextMeanModel()
    validate_clips(model, clips, context_picker(ds, split, model), ValidateConfig(), RATE, None)
    assert model.seen == [4, 4]  # U01's four train clips
    clips, _ = split_clips(ds, "s0", "test_out_sample")
    model = ContextMeanModel()
    validate_clips(model, clips[:2], context_picker(ds, split, model), ValidateConfig(), RATE, None)
    assert model.seen == [5, 5]  # out-of-sample: the user's other clips, the clip itself left out


def test_workspace_exit_is_reported():
    cfg = ReplayConfig(controller=ControllerConfig(dt=1 / RATE), workspace_max=(0.95, 0.75, 0.5))
    rep = replay_twists(np.tile([0, 0, 0.2, 0, 0, 0], (60, 1)), cfg, None)
    assert rep.outside[-1] and not rep.outside[0]


def test_start_pose_is_configurable():
    cfg = ReplayConfig(start_position=(0.5, 0.1, 0.3))
    np.testing.assert_allclose(gen3.link_poses(cfg.start_q(), cfg.box.tool())[9][:3, 3], [0.5, 0.1, 0.3], atol=1e-4)


def test_world_yaw_turns_the_commanded_axes():
    cfg = ReplayConfig(controller=ControllerConfig(dt=1 / RATE), world_yaw_deg=90.0)
    rep = replay_twists(np.tile([0.05, 0, 0, 0, 0, 0], (30, 1)), cfg, None)
    d = rep.box[-1, :3, 3] - rep.box[0, :3, 3]
    assert d[1] > 0.03 and abs(d[0]) < 0.003  # world x is base y


def test_top_fraction_and_bad_inputs(tiny_dataset):
    t = top_fraction(list(range(20)), 0.1)
    assert t["count"] == 2 and t["threshold"] == 18 and t["mean"] == 18.5
    with pytest.raises(DataError):
        ValidateConfig(window_s=0)
    with pytest.raises(DataError):
        split_clips(ClipDataset(tiny_dataset), "s0", "nope")
    with pytest.raises(DataError):
        replay_twists(np.zeros((5, 3)), ReplayConfig(), None)


def test_online_replay_goes_through_the_live_policy(tiny_dataset):
    from cchp.model import MotionCloning

    ds = ClipDataset(tiny_dataset)
    clips, split = split_clips(ds, "s0", "train", limit=1)
    model = MotionCloning.fit(ds.clips(split.train))
    offline = validate_clips(model, clips, lambda c: None, ValidateConfig(), RATE, None)
    online = validate_clips(model, clips, lambda c: None, ValidateConfig(), RATE, None, online=True)
    a, b = offline.predictions[0], online.predictions[0]
    assert a.shape == b.shape == (150, 6) and np.all(np.isfinite(b))
    assert np.linalg.norm(b[:, :3], axis=1).max() <= gen3.MAX_LINEAR_SPEED  # the safety filter's limits
    np.testing.assert_allclose(b, a, atol=1e-6)  # MC's stepper equals its whole-clip prediction here


def test_nonfinite_predictions_are_counted_and_not_executed(tiny_dataset):
    class NaNModel(WristVelocityModel):
        def predict(self, x, context=None):
            out = super().predict(x)
            out[10:20] = np.nan
            return out

    ds = ClipDataset(tiny_dataset)
    clips, split = split_clips(ds, "s0", "train", limit=1)
    res = validate_clips(NaNModel(), clips, lambda c: None, ValidateConfig(), RATE, None)
    r = res.clips[0]
    assert r["nonfinite_predictions"] == 10 and r["limit_hits"]["nonfinite"] == 10 and not r["safe"]
    assert np.isfinite(r["cum_trans_err_cm"]) and np.isfinite(r["model_cum_trans_err_cm"])
    assert np.all(np.isfinite(res.replays[0].q))
    assert res.summary["unsafe_clips"] == [clips[0].id]
