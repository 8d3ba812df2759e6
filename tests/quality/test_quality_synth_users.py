"""The synthetic users of collect.synth: inconsistent ones are rejected, consistent ones accepted."""

import numpy as np
import pytest

from annotate.dataset import Clip, ClipDataset, write_dataset
from collect.protocol import default_protocol
from collect.synth.users import SimulatedUser, sample_users
from quality.vetting import vet_dataset


def _gesture_dataset(root, specs, duration_s=2.0):
    p = default_protocol(0)
    clips = []
    for spec in specs:
        sim = SimulatedUser(spec, seed=0)
        for cue in p.cues:
            t = np.arange(int(duration_s * 30)) / 30.0
            y = p.twist(cue, t * cue.duration_s / duration_s)
            clips.append(Clip(f"{spec.id}-{cue.index:03d}", spec.id, cue.label, cue.motion.type,
                              sim.gesture(y, 1 / 30.0), np.ones((t.size, 21)), y, t))
    return write_dataset(root, clips, {s.id: {"consistent": s.consistent} for s in specs})


def test_simulated_users_vetted_as_their_truth(tmp_path):
    users = sample_users(15, seed=0)
    pick = [u for u in users if not u.consistent][:1] + [u for u in users if u.consistent][:2]
    report = vet_dataset(ClipDataset(_gesture_dataset(tmp_path / "d", pick)))
    for spec in pick:
        v = report.verdicts[spec.id]
        assert (v.status == "accepted") == spec.consistent, (spec.id, spec.family, v.p_value)


@pytest.mark.slow
def test_generated_15_user_set_vetted_as_its_manifest(tmp_path):
    """The full generator (sensing, triangulation, drops) for 15 x 72: the manifest's facts decide."""
    from collect.synth.generate import generate

    res = generate(tmp_path / "rec", clips_out=tmp_path / "ds", viewer_topics=False, progress=False)
    ds = ClipDataset(res.dataset)
    report = vet_dataset(ds)
    for user, facts in ds.users.items():
        assert (report.verdicts[user].status == "accepted") == facts["consistent"], (user, facts)
