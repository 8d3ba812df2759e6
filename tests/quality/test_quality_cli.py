"""The quality commands end to end: exit codes, JSON, files written, one-line errors."""

import json
import subprocess
import sys

from cchp.cli import main

LABELS = ["tx+", "ty-", "rz+", "tx+ry-"] * 3


def test_vet_json_writes_vetting_file_and_html(fake_dataset, capsys):
    root = fake_dataset(n_users=2, inconsistent=("U02",), labels=LABELS, n=30)
    assert main(["quality", "vet", str(root), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["accepted_users"] == ["U01"] and out["rejected_users"] == ["U02"]
    assert json.loads((root / "vetting.json").read_text())["users"]["U01"]["status"] == "accepted"
    page = (root / "vetting.html").read_text()
    assert "data:image/png;base64," in page and "U02" in page


def test_vet_table_options_and_dry_run(fake_dataset, capsys):
    root = fake_dataset(n_users=2, labels=LABELS, n=30)
    code = main(["quality", "vet", str(root), "--no-html", "--dry-run", "--alpha", "1e-3", "--velocity",
                 "--keypoints", "0,8", "--frame-step", "1", "--window", "10", "--users", "U02"])
    text = capsys.readouterr().out
    assert code == 0 and "U02" in text and "accepted" in text and "U01" not in text.split("\n\n")[0]
    assert not (root / "vetting.json").exists() and not (root / "vetting.html").exists()


def test_split_command(fake_dataset, capsys):
    root = fake_dataset(n_users=3, n=12)
    assert main(["datasets", "split", str(root), "--in-sample", "2", "--out-sample", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n_train"] == 72 and out["n_test_in_sample"] == 72 and out["n_test_out_sample"] == 72
    assert (root / "splits" / "paper.json").exists()


def test_bad_input_is_one_line_without_traceback(tmp_path, capsys):
    proc = subprocess.run([sys.executable, "-m", "cchp.cli", "quality", "vet", str(tmp_path)],
                          capture_output=True, text=True)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr and proc.stderr.count("\n") == 1
    for args, code in ((["datasets", "split", str(tmp_path)], 1),
                       (["quality", "vet", str(tmp_path), "--keypoints", "a,b"], 2),
                       (["quality", "vet", str(tmp_path), "--alpha", "2"], 2),  # a bad option value: usage
                       (["datasets", "split", str(tmp_path), "--name", "a/b"], 2),
                       (["datasets", "split", str(tmp_path), "--in-sample", "-1"], 2)):
        assert main(args) == code, args
        err = capsys.readouterr().err
        assert err.startswith("cchp: error:") and err.count("\n") == 1, err


def test_too_many_users_requested(fake_dataset, capsys):
    root = fake_dataset(n_users=2, labels=LABELS, n=12)
    assert main(["datasets", "split", str(root)]) == 1
    assert "only 2 are eligible" in capsys.readouterr().err
