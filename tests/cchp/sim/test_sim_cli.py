"""``cchp validate`` end to end on a tiny data set, and its one-line errors."""

import json

import numpy as np

from cchp.cli import main
from collect import open_recording


def test_validate_mc_writes_report_figures_and_mcap(tiny_dataset, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["validate", str(tiny_dataset), "--split", "s0", "--checkpoint", "mc", "-o", str(out), "--json"])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["summary"]["n_clips"] == 2 and doc["model"] == "mc"
    assert json.loads((out / "report.json").read_text())["summary"]["n_clips"] == 2
    assert (out / "cumulative_rotation_error.png").stat().st_size > 1000
    assert (out / "worst_clip.png").stat().st_size > 1000
    rec = open_recording(out / "sim.mcap")
    topics = rec.topics()
    assert topics["/sim/joint_states"] == ("cchp.JointState", 2 * 151)
    assert topics["/tf"][0] == "foxglove.FrameTransform" and topics["/tf"][1] == 2 * 151 * 10
    first = next(iter(rec.messages(topics=["/sim/joint_states"])))
    assert len(first.data["position"]) == 7 and first.data["clip"] == doc["clips"][0]["id"]
    tf = [m.data for m in rec.messages(topics=["/tf"])][:10]
    q = np.array([[t["rotation"][k] for k in "xyzw"] for t in tf])
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-9)
    assert json.loads(rec.metadata["validate"]["clips"]) == [c["id"] for c in doc["clips"]]
    from collect import schemas

    scene = next(iter(rec.messages(topics=["/sim/robot"]))).data
    schemas.validate("foxglove.SceneUpdate", scene)
    assert {e["frame_id"] for e in scene["entities"]} >= {"base_link", "bracelet_link", "box_link"}
    for name in ("/tf", "/sim/box/pose"):
        m = next(iter(rec.messages(topics=[name])))
        schemas.validate(m.schema_name, m.data)
    assert b"<robot" in rec.attachments["gen3.urdf"]


def test_validate_text_output_and_no_extras(tiny_dataset, tmp_path, capsys):
    out = tmp_path / "o2"
    assert main(["validate", str(tiny_dataset), "--split", "s0", "--checkpoint", "mc", "--subset", "test_out_sample",
                 "--limit", "1", "--no-mcap", "--no-figures", "--no-collisions", "-o", str(out)]) == 0
    captured = capsys.readouterr()
    assert "validated 1 clips" in captured.out and "cumulative rotation error" in captured.out
    assert not (out / "sim.mcap").exists()


def test_validate_bad_inputs_one_line(tiny_dataset, tmp_path, capsys):
    assert main(["validate", str(tmp_path / "missing"), "--split", "s0", "--checkpoint", "mc"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "manifest" in err[0]
    assert main(["validate", str(tiny_dataset), "--split", "nosuch", "--checkpoint", "mc"]) == 1
    assert "no split" in capsys.readouterr().err
    assert main(["validate", str(tiny_dataset), "--split", "s0", "--checkpoint", "mc", "--max-linear", "0.9",
                 "-o", str(tmp_path / "x")]) == 2
    assert "--max-linear must be in (0, 0.5] m/s" in capsys.readouterr().err
    assert main(["validate", str(tiny_dataset), "--split", "s0", "--checkpoint", "mc", "--start", "3", "0", "0",
                 "-o", str(tmp_path / "y")]) == 1
    assert "reach" in capsys.readouterr().err
    assert main(["validate", str(tiny_dataset), "--split", "s0"]) == 2
    assert "--checkpoint is required" in capsys.readouterr().err


def test_study_command_writes_json(tmp_path, capsys):
    out = tmp_path / "st"
    code = main(["study", "--checkpoint", "mc-context", "--users", "2", "--tasks", "1", "--timeout", "1",
                 "--context-clips", "2", "-o", str(out), "--json"])
    assert code == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert set(doc["summary"]["policies"]) == {"mc-context (context)", "mc"}
    assert json.loads((out / "study.json").read_text())["summary"]["paired_tests"]["time_s"]["df"] == 1


def test_study_refuses_bad_checkpoints(tmp_path, capsys):
    assert main(["study", "--users", "2"]) == 2
    assert "one --checkpoint under test" in capsys.readouterr().err
    assert main(["study", "--checkpoint", "mc-context", "--checkpoint", "other=x.pt"]) == 2
    assert "baseline=PATH" in capsys.readouterr().err
