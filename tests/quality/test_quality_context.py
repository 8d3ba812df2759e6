"""The five-minute new-user flow: protocol, recording, immediate vetting, single-clip redo, context file."""

import json
from collections import Counter

import numpy as np
import pytest

from cchp.cli import main
from cchp.core.errors import DataError
from collect.protocol import Protocol
from collect.synth.users import sample_users
from quality.context import (ContextConfig, RecordedClip, SimulatedSource, load_context, new_user_protocol,
                             run_new_user)


def test_default_protocol_fits_five_minutes_with_rests():
    p = new_user_protocol()
    assert len(p.cues) == 32 and p.total_s == pytest.approx(240.0) and p.total_s <= 300 - 60
    counts = Counter(c.label for c in p.cues)
    assert set(counts.values()) == {2} and sum(c.motion.type == 1 for c in p.cues) == 24
    assert all(a.label != b.label for a, b in zip(p.cues, p.cues[1:]))
    assert all(c.rest_s > 0 for c in p.cues)
    assert [c.index for c in p.cues] == list(range(32))
    assert new_user_protocol(seed=1).cues != p.cues


@pytest.mark.parametrize("kwargs", [{"n_type2": 20}, {"repeats": 1}, {"duration_s": 8.0}])
def test_protocol_that_cannot_fit_is_refused(kwargs):
    with pytest.raises(DataError):
        new_user_protocol(**kwargs)


def _short(seed=0, n_type2=0):
    return new_user_protocol(seed=seed, n_type2=n_type2, duration_s=2.5)


class FakeSource:
    """Consistent array gestures; cues in ``bad_first`` come out lost (all NaN) on their first attempt."""

    def __init__(self, fakes, bad_first=(), missing=()):
        self.user, self.fakes, self.bad_first, self.missing = "NEW01", fakes, set(bad_first), set(missing)
        self.calls = Counter()
        self.rng = np.random.default_rng(0)

    def record(self, cue, protocol, attempt):
        self.calls[cue.index] += 1
        if cue.index in self.missing and attempt == 0:
            raise DataError("camera stalled")
        x = self.fakes.fake_x(cue.label, self.rng, n=40)
        if cue.index in self.bad_first and attempt == 0:
            x[:] = np.nan
        t = np.arange(40) / 30.0
        return RecordedClip(t, x, np.ones((40, 21), np.float32), None, 0.2, {"fake": True})


def test_single_bad_clip_is_recorded_again(tmp_path, fakes):
    src = FakeSource(fakes, bad_first={3})
    p = _short()
    r = run_new_user(src, p, tmp_path / "ctx")
    assert r.verdict.status == "accepted"
    assert src.calls[3] == 2 and all(src.calls[i] == 1 for i in range(len(p.cues)) if i != 3)
    assert r.rounds[0]["redone"] == ["NEW01-003"] and r.still_to_redo == []
    m = json.loads((tmp_path / "ctx" / "manifest.json").read_text())
    by_id = {c["id"]: c for c in m["clips"]}
    assert by_id["NEW01-003"]["source"]["attempt"] == 1 and by_id["NEW01-000"]["source"]["attempt"] == 0
    assert r.session_s == pytest.approx(p.total_s + p.countdown_s + p.cues[3].duration_s + p.cues[3].rest_s)
    assert not (tmp_path / "ctx" / "redo-protocol.json").exists()


def test_context_file_loads_as_x_y_clips_with_cue_twist_labels(tmp_path, fakes):
    p = _short()
    run_new_user(FakeSource(fakes), p, tmp_path / "ctx")
    ctx = load_context(tmp_path / "ctx", accepted_only=True)
    assert len(ctx) == len(p.cues)
    x, y = ctx[5]
    assert x.shape == (40, 21, 3) and y.shape == (40, 6) and x.dtype == np.float32
    t = np.arange(40) / 30.0
    assert np.allclose(y, p.twist(p.cues[5], t - 0.2), atol=1e-6)
    assert Protocol.load(tmp_path / "ctx" / "protocol.json") == p
    assert json.loads((tmp_path / "ctx" / "vetting.json").read_text())["users"]["NEW01"]["status"] == "accepted"


def test_missing_cue_ends_in_redo_protocol_when_source_cannot_repeat(tmp_path, fakes):
    src = FakeSource(fakes, missing={4})
    r = run_new_user(src, _short(), tmp_path / "ctx", ContextConfig(max_rounds=0))
    assert r.still_to_redo == ["NEW01-004"]
    redo = Protocol.load(tmp_path / "ctx" / "redo-protocol.json")
    assert [c.index for c in redo.cues] == [4] and redo.cues[0].label == _short().cues[4].label
    assert any("cue 4" in m and "camera stalled" in m for m in r.verdict.messages)


def test_simulated_consistent_user_accepted_inconsistent_rejected(tmp_path):
    good, bad = (sample_users(1, seed=s, n_inconsistent=k)[0] for s, k in ((2, 0), (2, 1)))
    p = _short(n_type2=2)
    rg = run_new_user(SimulatedSource(good, seed=0), p, tmp_path / "good")
    rb = run_new_user(SimulatedSource(bad, seed=0), p, tmp_path / "bad", ContextConfig(max_rounds=1))
    assert rg.verdict.status == "accepted" and rg.verdict.p_value < 1e-4
    assert rb.verdict.status == "rejected" and rb.rounds and rb.session_s <= 300.0
    assert rb.still_to_redo and (tmp_path / "bad" / "redo-protocol.json").exists()
    with pytest.raises(DataError, match="not accepted"):
        load_context(tmp_path / "bad", accepted_only=True)


def test_load_context_needs_one_user(fake_dataset):
    root = fake_dataset(n_users=2, labels=["tx+", "ty+"], n=12)
    with pytest.raises(DataError, match="2 users"):
        load_context(root)
    assert len(load_context(root, user="U02")) == 2


def test_cli_new_user_simulated(tmp_path, capsys):
    proto = tmp_path / "short.json"
    _short().save(proto)
    out = tmp_path / "ctx"
    assert main(["context", "new-user", "--simulate", "--sim-seed", "4", "--protocol", str(proto),
                 "--out", str(out), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["n_clips"] == 24 and r["status"] in ("accepted", "rejected") and r["wall_s"] > 0
    assert (out / "manifest.json").exists()
    capsys.readouterr()
    assert main(["context", "new-user", "--write-protocol", "-o", str(tmp_path / "p.json")]) == 0
    assert len(Protocol.load(tmp_path / "p.json").cues) == 32
    assert main(["context", "new-user", "-o", str(out)]) == 2


@pytest.fixture(scope="module")
def short_recording(tmp_path_factory):
    """A synthetic MCAP session (collect.synth) of a 4-cue protocol, written as the recorder would."""
    import numpy as np

    from collect.protocol import CueSpec
    from collect.synth.handler import sample_handler
    from collect.synth.rig import default_rig
    from collect.synth.sensing import SensingSpec
    from collect.synth.session import simulate_session
    from collect.synth.writer import write_session

    p = Protocol("tiny", tuple(CueSpec(i, lab, 2.0, 1.0) for i, lab in enumerate(["tx+", "rz-", "tx+", "rz-"])))
    spec = sample_users(1, seed=5, n_inconsistent=0)[0]
    s = simulate_session(spec, sample_handler(np.random.default_rng(1)), p, default_rig(), SensingSpec(), seed=0,
                         t0_ns=1_767_225_600 * 10**9)
    path = tmp_path_factory.mktemp("rec") / "NEW02.mcap"
    write_session(path, s, recording_id="t", generator={}, viewer_topics=False)
    return path, p


@pytest.mark.slow
def test_recording_source_cue_and_box_labels(short_recording):
    from quality.context import RecordingSource

    path, p = short_recording
    cue = RecordingSource([path], labels="cue")
    box = RecordingSource([path], labels="box")
    assert cue.protocol == p and sorted(cue.clips) == [0, 1, 2, 3]
    rc = cue.clips[1]
    from annotate.clips import ClipConfig

    assert rc.x.shape[1:] == (21, 3) and rc.y is None
    assert rc.cue_start_s == pytest.approx(ClipConfig().margin_before_s, abs=0.04)
    rb = box.clips[1]
    assert rb.y is not None and rb.y.shape == (rb.t.shape[0], 6)
    peak = p.twist(p.cues[1], np.array([1.0]))[0]  # rz- at mid-cue
    assert np.sign(rb.y[np.argmax(np.abs(rb.y[:, 5])), 5]) == np.sign(peak[5])


@pytest.mark.slow
def test_new_user_from_recording_cli(short_recording, tmp_path, capsys):
    path, _ = short_recording
    out = tmp_path / "ctx"
    assert main(["context", "new-user", "--recording", str(path), "--labels", "cue", "--out", str(out),
                 "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["n_clips"] == 4 and r["user"] == sample_users(1, seed=5)[0].id
    assert r["rounds"] == []  # a recording cannot repeat a cue: clips to redo go to redo-protocol.json
    assert len(load_context(out)) == 4


def test_context_never_overwrites_another_data_set(fake_dataset, fakes):
    root = fake_dataset(n_users=1, labels=["tx+", "ty+"], n=12)
    before = (root / "manifest.json").read_bytes()
    src = FakeSource(fakes)
    with pytest.raises(DataError, match="not NEW01's context"):
        run_new_user(src, _short(), root)
    assert (root / "manifest.json").read_bytes() == before
    assert not src.calls  # refused before anything was recorded


def test_simulated_source_goes_through_the_cameras():
    spec = sample_users(1, seed=2, n_inconsistent=0)[0]
    cue = _short().cues[0]
    sensed = SimulatedSource(spec, seed=0).record(cue, _short(), 0)
    clean = SimulatedSource(spec, seed=0, sensing=False).record(cue, _short(), 0)
    assert sensed.x.shape == clean.x.shape and sensed.source["sensing"] and not clean.source["sensing"]
    missing = ~np.isfinite(sensed.x).all(axis=2)
    assert 0.01 < missing.mean() < 0.5 and np.all(sensed.conf[missing] == 0)
    assert np.isfinite(clean.x).all() and np.all(clean.conf == 1)
    err = np.linalg.norm(sensed.x - clean.x, axis=2)[~missing]
    assert 0.001 < np.median(err) < 0.02  # triangulated from noisy pixels: millimetres off, not centimetres
    again = SimulatedSource(spec, seed=0).record(cue, _short(), 0)
    np.testing.assert_array_equal(again.x, sensed.x)
