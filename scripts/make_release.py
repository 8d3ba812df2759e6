"""Make the model release from trained checkpoints: weights-only files, their record, and a fixed subset.

    python scripts/make_release.py --data DATASET --split paper --models DIR \\
        --synth "cchp datasets synth --users 15 --clips-per-user 72 --seed 0" --walls walls.txt \\
        --name "v2, 24 December 2026" --load "1-minute load while training" --full-table

Writes ``cchp/checkpoint/released/{mc,lstm,ranp,cchp}.pt`` (model, normaliser and settings; no optimiser,
no training state: the validation history moves into ``release.json``), the small fixed subset
``tests/data/release-subset`` (a few clips of two in-sample users and one out-sample user of DATASET's
split, with a split ``release`` of its own), and ``release.json``: per model the file's sha256, the content
hash, the recipe and training settings, the data set's hashes and the command that generated it, the
training wall time, the validation history, and the Table I rows (``cchp eval``) on the fixed subset and
on the full split. ``tests/cchp/test_release.py`` loads each file by name, checks both hashes and
reproduces the subset rows.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import platform
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

ROWS = ("mc", "lstm", "ranp", "cchp")
SUBSET = ROOT / "tests" / "data" / "release-subset"


def weights_only(src: Path, dst: Path) -> dict:
    """Copy a checkpoint without its training state; returns what the release records about it."""
    import torch

    from cchp.checkpoint.file import content_hash, read
    from cchp.core.files import atomic_open

    doc = read(src)
    ts = doc.pop("train_state", None) or {}
    doc["train_state"] = None
    if doc.get("content_sha256") != content_hash(doc):
        raise SystemExit(f"{src}: content hash changed when the training state was dropped")
    buf = io.BytesIO()
    torch.save(doc, buf)
    with atomic_open(dst) as f:
        f.write(buf.getvalue())
    hist = [{k: v for k, v in h.items() if isinstance(v, (int, float, str, type(None)))}
            for h in ts.get("history", [])]
    return {"content_sha256": doc["content_sha256"], "row": doc.get("row"), "model": doc.get("model"),
            "meta": doc.get("meta", {}), "steps": ts.get("step"), "best_val_mse": ts.get("best"),
            "finished": ts.get("finished"), "history": hist}


def write_subset(data: Path, split_name: str, out: Path, seed: int = 0) -> dict:
    """Two in-sample users (7 train + 3 test clips each) and one out-sample user (7 clips) of the split."""
    import random

    from annotate.dataset import ClipDataset, Split, write_dataset
    ds = ClipDataset(data)
    split = ds.load_split(split_name)
    rng = random.Random(seed)
    train, test_in, test_out = set(split.train), set(split.test_in_sample), set(split.test_out_sample)
    keep_train, keep_in, keep_out = [], [], []
    for user in split.in_sample_users[:2]:
        ids = ds.ids_of(user)
        tr = [i for i in ids if i in train]
        te = [i for i in ids if i in test_in]
        chosen = rng.sample(tr, 7)
        labels = {ds.entries[i]["label"] for i in chosen}
        matching = [i for i in te if ds.entries[i]["label"] in labels]
        other = [i for i in te if i not in matching]
        keep_train += chosen
        keep_in += (matching[:2] + other[:1] + matching[2:3])[:3]
    user = split.out_sample_users[0]
    keep_out += rng.sample([i for i in ds.ids_of(user) if i in test_out], 7)
    ids = keep_train + keep_in + keep_out
    if out.exists():
        shutil.rmtree(out)
    clips = ds.clips(ids)
    users = {u: ds.manifest["users"].get(u, {}) for u in {c.user for c in clips}}
    write_dataset(out, clips, users=users, rate_hz=ds.rate_hz, extra={"derived_by": f"scripts/make_release.py "
                                                                           f"from {split_name} of {data.name}"})
    sub = Split("release", seed, tuple(split.in_sample_users[:2]), (user,), tuple(keep_train), tuple(keep_in),
                tuple(keep_out))
    ClipDataset(out).save_split(sub)
    return {"clips": len(ids), "train": len(keep_train), "test_in_sample": len(keep_in),
            "test_out_sample": len(keep_out)}


def table(data: Path, split: str, models: Path, threads: int = 1) -> dict:
    """``cchp eval`` (seed 0, default context) of every model in ``models``: its table.json."""
    from cchp.cli import main

    with tempfile.TemporaryDirectory() as tmp:
        code = main(["eval", str(data), "--split", split, "--checkpoint", str(models), "-o", tmp, "--seed", "0",
                     "--threads", str(threads)])
        if code:
            raise SystemExit(f"cchp eval on {data} exited with {code}")
        return json.loads((Path(tmp) / "table.json").read_text())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--split", default="paper")
    ap.add_argument("--models", type=Path, required=True, help="folder with mc.pt lstm.pt ranp.pt cchp.pt")
    ap.add_argument("--synth", required=True, help="the command that generated the data set's recordings")
    ap.add_argument("--walls", type=Path, help="'ROW SECONDS' lines: each training's wall time")
    ap.add_argument("--name", default="", help="the release's name and date, e.g. 'v2, 24 December 2026' (for the record)")
    ap.add_argument("--load", default="", help="the machine's load while training (for the record)")
    ap.add_argument("--full-table", action="store_true", help="also evaluate the full split (minutes)")
    args = ap.parse_args()

    from annotate.dataset import ClipDataset
    from cchp.checkpoint.release import INDEX, RELEASE_DIR
    from cchp.core.files import file_sha256
    from cchp.core.files import atomic_write_json
    from cchp.core.public import software_version

    RELEASE_DIR.mkdir(parents=True, exist_ok=True)
    walls = {}
    if args.walls and args.walls.exists():
        for line in args.walls.read_text().split("\n"):
            if line.strip():
                row, sec = line.split()
                walls[row] = float(sec)
    ds = ClipDataset(args.data)
    models = {}
    for row in ROWS:
        dst = RELEASE_DIR / f"{row}.pt"
        rec = weights_only(args.models / f"{row}.pt", dst)
        models[row] = {"file": dst.name, "file_sha256": file_sha256(dst), "train_wall_s": walls.get(row), **rec}
    subset = write_subset(args.data, args.split, SUBSET)
    doc = {"format": "cchp.release", "version": 1, "release": args.name,
           "names": {"default": "cchp", **{f"{r}-default": r for r in ROWS}, "released": "(the folder)"},
           "dataset": {"generator": args.synth, "split": args.split, "manifest_clips": len(ds),
                       "users": ds.user_ids(), "software": software_version()},
           "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "load": args.load},
           "models": models,
           "subset": {"path": str(SUBSET.relative_to(ROOT)), "split": "release", **subset,
                      "table": table(SUBSET, "release", RELEASE_DIR)}}
    if args.full_table:
        doc["table_full"] = table(args.data, args.split, RELEASE_DIR, threads=2)
    atomic_write_json(RELEASE_DIR / INDEX, doc)
    print(f"wrote {RELEASE_DIR} ({', '.join(ROWS)}) and {SUBSET}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
