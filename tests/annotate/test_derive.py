"""Recording -> clips: twists, lag, clip table, flags and errors on bad recordings."""

from __future__ import annotations

import json

import numpy as np
import pytest

from annotate.clips import ClipConfig, clip_windows
from annotate.dataset import ClipDataset
from annotate.derive import DeriveConfig, derive, derive_recording
from annotate.lag import estimate_lag
from annotate.resample import interp_gaps, resample_keypoints
from cchp.core.errors import DataError
from collect.streams import CueEvent


def test_clips_match_the_cue_table_and_twists_the_truth(small_recording):
    tr = small_recording
    d = derive_recording(tr.path, DeriveConfig(clip=ClipConfig(margin_before_s=0.5, margin_after_s=1.0)))
    assert [c.id for c in d.clips] == ["U07-000", "U07-001", "U07-002", "U07-003"]
    assert [c.label for c in d.clips] == [c.label for c in tr.protocol.cues]
    assert [c.type for c in d.clips] == [1, 1, 2, 2]
    for c in d.clips:
        start, end = tr.cue_times[c.source["cue_index"]]
        assert c.source["t0_ns"] == start - 500_000_000
        assert abs(c.t[-1] - (end - start) * 1e-9 - 1.5) < 1 / 30
        assert c.x.shape == (c.n, 21, 3) and c.y.shape == (c.n, 6)
        assert c.source["recording"] == d.report["hash"] and c.source["recording"].startswith("sha256:")
        t_abs = c.source["t0_ns"] + np.round(c.t * 1e9).astype(np.int64)
        ref = np.stack([np.interp(t_abs, tr.t_ns, tr.box_twist[:, i]) for i in range(6)], axis=1)
        err = c.y - ref
        assert np.sqrt(np.mean(err[:, :3] ** 2)) < 0.01  # m/s
        assert np.rad2deg(np.sqrt(np.mean(err[:, 3:] ** 2))) < 2.0  # deg/s
    assert abs(d.report["lag"]["lag_s"] - tr.lag_s) < 1 / 30


def test_lag_report_has_the_per_cue_spread(small_recording):
    lag = derive_recording(small_recording.path).report["lag"]
    assert lag["n_segments"] == 4 and lag["stderr_s"] < 0.5 / 30 and lag["reliable"]
    assert lag["tau_s"] == 0.0 and lag["fit_peak"] == lag["peak"] > 0.75
    assert abs(lag["box_behind_cue"]["lag_s"] - small_recording.lag_s) < 2 / 30  # the hand follows the cue at once


def test_lag_compensation_shifts_y_onto_the_hand(small_recording):
    tr = small_recording
    comp = derive_recording(tr.path, DeriveConfig(compensate_lag=True))
    lag = comp.report["lag"]["lag_s"]
    for c in comp.clips:
        assert abs(c.source["lag_shift_s"] - lag) < 1e-9
        t_abs = c.source["t0_ns"] + np.round(c.t * 1e9).astype(np.int64)
        # the hand moved lag_s before the box: the compensated label is the box twist lag_s later
        ref = np.stack([np.interp(t_abs + int(tr.lag_s * 1e9), tr.t_ns, tr.box_twist[:, i]) for i in range(6)], 1)
        assert np.sqrt(np.mean((c.y[:, :3] - ref[:, :3]) ** 2)) < 0.01


def test_derive_writes_a_readable_data_set(small_recording, recording_factory, tmp_path):
    second = recording_factory("second.mcap", seed=4)
    out = tmp_path / "ds"
    report = derive([small_recording.path, second.path], out)
    ds = ClipDataset(out)
    assert len(ds) == 8 and report["clips"] == 8
    assert ds.ids[4:] == ["U07-004", "U07-005", "U07-006", "U07-007"]  # the second recording numbers on
    m = json.loads((out / "manifest.json").read_text())
    assert len(m["users"]["U07"]["recordings"]) == 2 and "lag_s" in m["users"]["U07"]
    assert ds.clip("U07-005").source["path"] == "second.mcap"


def test_long_occlusions_are_flagged(recording_factory):
    tr = recording_factory(hand_gap=(1.5, 2.5), box_gap=(5.0, 6.0))
    d = derive_recording(tr.path)
    flags = {c.id: c.extra["flags"] for c in d.clips}
    assert "hand_missing" in flags["U07-000"] and "box_lost" in flags["U07-001"]
    assert flags["U07-003"] == []
    assert np.isnan(d.clips[0].x).any() and np.all(d.clips[0].conf[np.isnan(d.clips[0].x[..., 0])] == 0)
    assert np.all(np.isfinite(d.clips[1].y))


@pytest.mark.parametrize("kw, match", [({"cues": False}, "no cue"), ({"box": False}, "no box poses"),
                                        ({"backwards_at": 6.0}, "backwards")])
def test_bad_recordings_give_clear_errors(recording_factory, kw, match):
    tr = recording_factory(**kw)
    with pytest.raises(DataError, match=match):
        derive_recording(tr.path)


def test_clip_windows_margins_and_missing_end():
    cues = [CueEvent(10**9, "countdown", 0, "tx+", 1, 2.0), CueEvent(2 * 10**9, "start", 0, "tx+", 1, 2.0),
            CueEvent(4 * 10**9, "end", 0, "tx+", 1, 2.0), CueEvent(6 * 10**9, "start", 1, "tx+rz-", 2, 1.0)]
    w = clip_windows(cues, ClipConfig(margin_before_s=0.2, margin_after_s=0.3, rate_hz=10))
    assert [x.index for x in w] == [0, 1] and w[1].flags == ("no_end_event",)
    assert w[0].t_ns[0] == 1_800_000_000 and w[0].t_ns[-1] == 4_300_000_000 and w[0].t_ns.size == 26
    assert w[1].end_ns == 7 * 10**9 and w[1].type == 2
    with pytest.raises(DataError, match="no cue"):
        clip_windows([])
    with pytest.raises(DataError):
        ClipConfig(margin_before_s=-1)


def test_interp_bridges_short_gaps_and_flags_long_ones():
    t = np.arange(20) * 0.1
    v = np.stack([t * 2.0, t * -1.0], axis=1)
    v[5:7, 0] = np.nan  # 0.3 s gap in column 0
    v[10:16, 1] = np.nan  # 0.7 s gap in column 1
    out, gap = interp_gaps(t, v, np.array([0.55, 1.25, 3.0]), max_gap_s=0.35)
    np.testing.assert_allclose(out[:2, 0], [1.1, 2.5])
    assert np.isnan(out[1, 1]) and gap[1, 1] and gap[2].all() and not gap[0].any()


def test_resample_keypoints_shapes_and_conf():
    t_ns = np.arange(30, dtype=np.int64) * 33_000_000
    xyz = np.random.default_rng(0).normal(size=(30, 21, 3))
    xyz[10:20, 4] = np.nan
    grid = np.arange(0, 29 * 33_000_000, 20_000_000, dtype=np.int64)
    x, c, gap = resample_keypoints(t_ns, xyz, np.full((30, 21), 0.8), grid, max_gap_s=0.1)
    assert x.shape == (grid.size, 21, 3) and c.shape == gap.shape == (grid.size, 21)
    assert gap[:, 4].any() and not gap[:, 3].any()
    assert np.all(c[gap] == 0) and np.allclose(c[~gap], 0.8)
    with pytest.raises(DataError):
        resample_keypoints(t_ns, xyz[:, :20], np.ones((30, 20)), grid)


def test_estimate_lag_subsample_accuracy():
    dt = 1 / 30
    t = np.arange(900) * dt
    hand = np.maximum(0, np.sin(t * 1.3)) ** 2 + 0.3 * np.maximum(0, np.sin(t * 0.31))
    box = np.interp(t - 0.37, t, hand)
    est = estimate_lag(hand, box, dt)
    assert abs(est.lag_s - 0.37) < 0.01 and est.peak > 0.99
    with pytest.raises(DataError):
        estimate_lag(np.ones(900), np.ones(900), dt)


def test_a_keypoint_glitch_flags_its_clip_and_costs_nothing_else(recording_factory, tmp_path, cli, digest):
    """One 50 m keypoint in 3 hand messages inside cue 1: every clip is derived, cue 1's flagged with the
    reason, the glitch set missing (and bridged), stderr names the clip; the recording is not changed."""
    rec = recording_factory("g.mcap", glitch=(5.0, 3, 50.0))
    clean = {c.id: c for c in derive_recording(recording_factory("c.mcap").path, DeriveConfig()).clips}
    before = digest(rec.path)
    out = tmp_path / "ds"
    r = cli("annotate", "derive", rec.path, "-o", out, "--json")
    assert r.code == 0 and "Traceback" not in r.err, r.err
    assert digest(rec.path) == before
    report = json.loads(r.out)
    assert report["clips"] == len(rec.protocol.cues) and list(report["glitched"]) == ["U07-001"]
    assert "up to 50 m from the origin in 3 hand messages" in report["glitched"]["U07-001"] and not report["skipped"]
    said = [ln for ln in r.err_lines if "keypoint_glitch" in ln]
    assert len(said) == 1 and said[0].startswith("clip U07-001 flagged keypoint_glitch: keypoints up to 50 m")
    ds = ClipDataset(out)
    m = {e["id"]: e for e in json.loads((out / "manifest.json").read_text())["clips"]}
    assert m["U07-001"]["flags"] == ["keypoint_glitch"] and m["U07-001"]["keypoint_glitch"]["messages"] == 3
    assert all("keypoint_glitch" not in e["flags"] for cid, e in m.items() if cid != "U07-001")
    for c in ds.clips():  # every clip loads; the glitch is gone, bridged like a hand gap of 0.1 s
        assert np.nanmax(np.abs(c.x)) < 1.0 and np.isfinite(c.x[:, 8]).all()
        same = c.x == clean[c.id].x
        assert (same.all() if c.id != "U07-001" else same[:, np.arange(21) != 8].all() and (~same).any())
        np.testing.assert_array_equal(c.y, clean[c.id].y)


def test_derive_leaves_out_a_clip_the_format_refuses_and_says_which(recording_factory, monkeypatch, tmp_path,
                                                                     capsys):
    import annotate.derive as derive_mod
    from cchp.cli import main

    real = derive_mod._clip
    why = "clip U07-002: y has a linear speed of 9 m/s (beyond 5 m/s: ...)"

    def one_bad(w, *args):
        if w.index == 2:
            raise DataError(why)
        return real(w, *args)

    monkeypatch.setattr(derive_mod, "_clip", one_bad)
    rec = recording_factory()
    d = derive_recording(rec.path, DeriveConfig())
    assert [c.source["cue_index"] for c in d.clips] == [0, 1, 3]
    assert d.report["skipped"] == [{"cue_index": 2, "reason": why}]
    assert main(["annotate", "derive", str(rec.path), "-o", str(tmp_path / "ds"), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["skipped"] == {"U07-002": why} and report["clips"] == 3
    assert ClipDataset(tmp_path / "ds").ids == ["U07-000", "U07-001", "U07-003"]
    main(["annotate", "derive", str(rec.path), "-o", str(tmp_path / "ds2")])
    assert f"clip U07-002 left out: {why}" in capsys.readouterr().err
