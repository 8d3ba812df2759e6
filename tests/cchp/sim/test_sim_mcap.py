"""sim.mcap as written by ``cchp.sim.mcap_out``: a toolkit recording whose every message fits its schema."""

import hashlib
import json

import numpy as np
import pytest

from cchp.core.errors import DataError
from cchp.sim import gen3
from cchp.sim.mcap_out import write_sim_mcap
from cchp.sim.replay import ReplayConfig, replay_twists
from collect import schemas
from collect.info import recording_info
from collect import open_recording

from .conftest import make_clip  # noqa: TID252


@pytest.fixture(scope="module")
def sim_inputs():
    cfg = ReplayConfig(check_collisions=False)
    clips = [make_clip("c0", "U01", "tx+", n=40, seed=0), make_clip("c1", "U01", "rz-", n=25, seed=1)]
    replays = [replay_twists(c.y, cfg) for c in clips]
    return [c.id for c in clips], replays, [c.y for c in clips], cfg


@pytest.fixture(scope="module")
def sim_file(sim_inputs, tmp_path_factory):
    ids, replays, labels, cfg = sim_inputs
    path = tmp_path_factory.mktemp("simmcap") / "sim.mcap"
    return write_sim_mcap(path, ids, replays, labels, cfg, {"model": "mc"})


def test_every_message_validates_against_its_registered_schema(sim_file):
    rec = open_recording(sim_file)
    rec.verify()
    seen = set()
    for m in rec.messages():
        assert schemas.is_registered(m.schema_name), m.schema_name
        schemas.validate(m.schema_name, m.data)
        seen.add(m.schema_name)
    assert seen == {"cchp.JointState", "foxglove.FrameTransform", "foxglove.PoseInFrame", "foxglove.SceneUpdate"}


def test_file_holds_topics_metadata_and_attachment(sim_inputs, sim_file):
    ids, replays, _, _ = sim_inputs
    rec = open_recording(sim_file)
    steps = sum(r.n + 1 for r in replays)
    topics = rec.topics()
    assert topics["/sim/joint_states"] == ("cchp.JointState", steps)
    assert topics["/tf"] == ("foxglove.FrameTransform", 10 * steps)
    assert topics["/sim/box/pose"] == ("foxglove.PoseInFrame", steps)
    assert topics["/sim/robot"] == ("foxglove.SceneUpdate", 1)
    meta = rec.metadata["validate"]
    starts = json.loads(meta["clip_start_ns"])
    dt_ns = int(round(replays[0].dt * 1e9))
    assert json.loads(meta["clips"]) == ids and meta["model"] == "mc"
    assert starts == {"c0": 0, "c1": replays[0].n * dt_ns + 1_000_000_000}
    assert rec.metadata["end"]["status"] == "ok"
    assert rec.metadata["end"]["messages"] == str(sum(n for _, n in topics.values()))
    assert b"<robot" in rec.attachments["gen3.urdf"] and rec.attachment_types["gen3.urdf"] == "application/xml"
    assert rec.library.startswith("cobot-handling/")


def test_joint_states_are_the_replay_in_radians(sim_inputs, sim_file):
    ids, replays, _, _ = sim_inputs
    rec = open_recording(sim_file)
    js = [m.data for m in rec.messages(topics=["/sim/joint_states"])]
    first = [d for d in js if d["clip"] == "c1"]
    assert len(first) == replays[1].n + 1
    np.testing.assert_array_equal(np.array([d["position"] for d in first]), replays[1].q)
    np.testing.assert_array_equal(np.array([d["velocity"] for d in first[:-1]]), replays[1].qd)
    assert first[0]["name"] == [j.name for j in gen3.JOINTS] and first[0]["frame_id"] == "base_link"


def test_same_replays_give_the_same_bytes(sim_inputs, sim_file, tmp_path):
    again = write_sim_mcap(tmp_path / "again.mcap", *sim_inputs, {"model": "mc"})
    assert hashlib.sha256(again.read_bytes()).digest() == hashlib.sha256(sim_file.read_bytes()).digest()


def test_info_reads_the_file(sim_file, capsys):
    from cchp.cli import main

    assert "/sim/joint_states" in json.dumps(recording_info(sim_file))
    assert main(["collect", "info", str(sim_file), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert "/sim/joint_states" in json.dumps(doc)


def test_rejects_mismatched_inputs(sim_inputs, tmp_path):
    ids, replays, labels, cfg = sim_inputs
    with pytest.raises(DataError, match="one entry per clip"):
        write_sim_mcap(tmp_path / "x.mcap", ids[:1], replays, labels, cfg)


def test_nonfinite_joint_state_is_refused(sim_inputs, tmp_path):
    ids, replays, labels, cfg = sim_inputs
    import dataclasses

    bad = dataclasses.replace(replays[0], q=replays[0].q.copy())
    bad.q[3, 2] = np.nan
    with pytest.raises(DataError, match="finite"):
        write_sim_mcap(tmp_path / "bad.mcap", ids[:1], [bad], labels[:1], cfg)
    assert open_recording(tmp_path / "bad.mcap").metadata["end"]["status"] == "error"
