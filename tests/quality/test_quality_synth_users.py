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


@pytest.fixture(scope="module")
def generated15(tmp_path_factory):
    """The full generator (sensing, triangulation, drops) for the paper's 15 x 72 layout."""
    from annotate.truth import write_truth_dataset
    from collect.synth.generate import generate

    root = tmp_path_factory.mktemp("gen15")
    return ClipDataset(write_truth_dataset(generate(root / "rec", keep_truth=True, viewer_topics=False, progress=False),
                                           root / "ds"))


@pytest.mark.slow
def test_generated_15_user_set_vetted_as_its_manifest(generated15):
    report = vet_dataset(generated15)
    for user, facts in generated15.users.items():
        assert (report.verdicts[user].status == "accepted") == facts["consistent"], (user, facts)


@pytest.mark.slow
def test_split_rules_on_the_generated_set(generated15):
    from collections import Counter

    from quality.splits import SplitConfig, make_split

    ds = generated15
    s = make_split(ds, SplitConfig(include_rejected=True))
    assert len(s.in_sample_users) == 10 and len(s.out_sample_users) == 5
    for user in s.in_sample_users:
        tr = [i for i in s.train if ds.entries[i]["user"] == user]
        te = [i for i in s.test_in_sample if ds.entries[i]["user"] == user]
        for typ, half in ((1, 12), (2, 24)):
            n_tr, n_te = (sum(ds.entries[i]["type"] == typ for i in ids) for ids in (tr, te))
            assert n_tr == half == n_te
        labels = {ds.entries[i]["label"] for i in tr}
        t2 = [i for i in te if ds.entries[i]["type"] == 2]
        assert sum(ds.entries[i]["label"] in labels for i in t2) == 12
        every = Counter(ds.entries[i]["label"] for i in ds.ids_of(user))
        assert Counter(ds.entries[i]["label"] for i in tr + te) == every
    assert sorted(s.test_out_sample) == sorted(i for u in s.out_sample_users for i in ds.ids_of(u))
