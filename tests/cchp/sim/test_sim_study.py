"""The simulated user study: paired statistics against SciPy, the user's intent law, effort, episodes."""

import numpy as np
import pytest
import scipy.stats

from cchp.core.errors import DataError
from cchp.core.so3 import exp_map
from cchp.sim.paired import mean_ci, t_ppf, ttest_rel
from cchp.sim.study import (PerUserMotionCloning, StudyConfig, Task, context_clips, hand_effort, run_episode,
                            run_study, sample_tasks, user_intent, write_population)
from collect.synth.users import SimulatedUser, sample_users


class ZeroModel:
    """Contract double: never moves the box."""

    name, uses_context = "zero", False

    def predict(self, x, context=None):
        return np.zeros((len(x), 6))

    def stepper(self, context=None):
        class S:
            def reset(self):
                pass

            def step(self, frame):
                assert frame.shape == (21, 3)
                return np.zeros(6)

        return S()


@pytest.mark.parametrize("alt", ["two-sided", "less", "greater"])
def test_ttest_rel_matches_scipy(alt):
    rng = np.random.default_rng(4)
    for n in (2, 5, 10, 40):
        a = rng.normal(size=n)
        b = a + rng.normal(0.3, 0.7, size=n)
        stat, p, df = ttest_rel(a, b, alt)
        ref = scipy.stats.ttest_rel(a, b, alternative=alt)
        assert stat == pytest.approx(ref.statistic, rel=1e-10) and p == pytest.approx(ref.pvalue, rel=1e-8)
        assert df == n - 1


def test_t_ppf_and_ci_match_scipy():
    for df in (1, 3, 9, 30, 200):
        for q in (0.6, 0.9, 0.975, 0.999):
            assert t_ppf(q, df) == pytest.approx(scipy.stats.t.ppf(q, df), rel=1e-9)
    x = np.random.default_rng(1).normal(2.0, 1.5, size=12)
    lo, hi = scipy.stats.t.interval(0.95, 11, loc=x.mean(), scale=scipy.stats.sem(x))
    ci = mean_ci(x)
    assert ci["lo"] == pytest.approx(lo, rel=1e-9) and ci["hi"] == pytest.approx(hi, rel=1e-9)


def test_paired_bad_inputs():
    with pytest.raises(DataError):
        ttest_rel([1, 2, 3], [1, 2])
    with pytest.raises(DataError):
        ttest_rel([1, 2], [1, 2], "both")
    assert np.isnan(ttest_rel([1.0], [2.0])[1])


def test_user_intent_points_to_goal_and_is_bounded():
    cfg = StudyConfig()
    T, G = np.eye(4), np.eye(4)
    G[:3, 3] = [0.3, 0.0, 0.0]
    G[:3, :3] = exp_map(np.array([0.0, 0.0, 1.0]))
    u = user_intent(T, G, cfg)
    np.testing.assert_allclose(u[:3], [cfg.user_speed, 0, 0], atol=1e-12)
    np.testing.assert_allclose(u[3:], [0, 0, cfg.user_rate], atol=1e-12)
    G2 = np.eye(4)
    G2[0, 3] = 0.01  # inside the 2 cm tolerance
    assert not user_intent(T, G2, cfg).any()


def test_hand_effort_of_a_straight_slide_and_a_turn():
    kp = np.zeros((31, 21, 3))
    kp[:, 5] = [0.05, 0.0, 0.0]
    kp[:, 17] = [-0.05, 0.0, 0.0]
    kp[:, 9] = [0.0, 0.1, 0.0]
    slide = kp + np.linspace(0, 0.3, 31)[:, None, None] * np.array([1.0, 0, 0])
    trans, rot = hand_effort(slide)
    assert trans == pytest.approx(0.3) and rot == pytest.approx(0.0, abs=1e-9)
    turn = np.stack([k @ exp_map(np.array([0, 0, a])).T for k, a in zip(kp, np.linspace(0, np.pi / 2, 31))])
    assert hand_effort(turn)[1] == pytest.approx(90.0, abs=1e-6)


def test_zero_policy_times_out_with_the_task_error():
    cfg = StudyConfig(n_users=2, n_tasks=1, timeout_s=2.0)
    user = SimulatedUser(sample_users(1, n_inconsistent=0)[0], seed=0)
    r = run_episode(user, ZeroModel(), None, Task((0.1, 0.0, 0.0), (0.0, 0.0, 0.0)), cfg)
    assert not r["success"] and r["time_s"] == pytest.approx(2.0)
    assert r["final_err_cm"] == pytest.approx(10.0, abs=1e-6)
    assert r["hand_translation_m"] > 0.05  # the user kept gesturing


def test_context_policy_reaches_an_easy_target():
    cfg = StudyConfig(n_users=2, n_tasks=1, timeout_s=8.0, n_context=12)
    spec = sample_users(1, n_inconsistent=0)[0]
    ctx = [(c.x, c.y) for c in context_clips(SimulatedUser(spec, seed=9), cfg)]
    r = run_episode(SimulatedUser(spec, seed=0), PerUserMotionCloning(), ctx, Task((0.06, 0.0, 0.0), (0, 0, 0)), cfg)
    assert r["success"] and r["time_s"] < 8.0 and r["final_err_cm"] < 2.0


def test_run_study_reports_both_policies_with_cis_and_paired_tests():
    cfg = StudyConfig(n_users=2, n_tasks=1, timeout_s=1.0, n_context=2)
    doc = run_study({"a": (ZeroModel(), True), "b": (ZeroModel(), False)}, cfg)
    s = doc["summary"]
    assert set(s["policies"]) == {"a", "b"} and len(doc["episodes"]["a"]) == 2
    for m in ("hand_translation_m", "hand_rotation_deg", "time_s"):
        assert s["policies"]["a"][m]["n"] == 2 and "lo" in s["policies"]["a"][m]
        assert s["paired_tests"][m]["df"] == 1
    # same users, same seeds, same (zero) policy: identical efforts
    assert [e["hand_translation_m"] for e in doc["episodes"]["a"]] == [e["hand_translation_m"]
                                                                      for e in doc["episodes"]["b"]]


def test_tasks_are_seeded_and_sized():
    cfg = StudyConfig(n_tasks=5)
    a, b = sample_tasks(cfg), sample_tasks(cfg)
    assert a == b
    for t in a:
        assert 0.08 <= np.linalg.norm(t.translation) <= 0.20
        assert 15 <= np.rad2deg(np.linalg.norm(t.rotvec)) <= 45


def test_study_config_validates():
    with pytest.raises(DataError):
        StudyConfig(n_users=1)
    with pytest.raises(DataError):
        StudyConfig(tol_m=0)


def test_write_population_is_a_trainable_data_set(tmp_path):
    from annotate.dataset import ClipDataset

    root = write_population(tmp_path / "pop", StudyConfig(), n_users=2, n_clips=3)
    ds = ClipDataset(root)
    split = ds.load_split("population")
    assert len(ds) == 6 and len(split.train) == 6 and set(split.in_sample_users) == set(ds.user_ids())
    assert set(ds.user_ids()) == {"P01", "P02"}
    clip = ds.clip(split.train[0])
    assert clip.x.shape == (150, 21, 3) and np.isfinite(clip.x).all()
    study_user = SimulatedUser(sample_users(2, seed=0, n_inconsistent=0)[0], seed=1)
    assert not np.allclose(clip.x, context_clips(study_user, StudyConfig(), 1)[0].x)  # other people
