"""Table I on a clip data set: train every row (or resume it), evaluate, print the table and the times.

The recipe behind the Table I figures of issue #7 and docs/model.md, with the
toolkit's own commands (`cchp train`, `cchp eval`) run in this process. A row
whose checkpoint in MODELS is finished is kept; an unfinished one resumes
(`--resume`), so the script can be stopped and run again.

    .venv/bin/python bench/bench_table1.py DATASET --split paper --models models15 \\
        [--rows mc lstm ranp cchp] [--ablation-steps 1500] [--threads 1] [--out report15]

Rows: mc lstm ranp cchp cchp_pm0.1 cchp_pm1.0 cchp_tf0.1 cchp_tf0.5 cchp_tf0.9. The ablations
train the default config with their one change; ``--ablation-steps`` caps their step count
(printed beside the table, so a shortened ablation is never mistaken for a full one).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from cchp.model import REGISTRY, ROWS


def train_args(row: str, dataset: str, split: str, ckpt: Path, threads: int, ablation_steps: int | None) -> list[str]:
    """The `cchp train` command line of a Table I row (a registry name: an ablation brings its recipe)."""
    args = ["train", dataset, "--split", split, "--model", row, "-o", str(ckpt), "--threads", str(threads)]
    if REGISTRY[row].recipe != "default" and ablation_steps:
        args += ["--steps", str(ablation_steps)]
    return args


def finished(ckpt: Path) -> dict | None:
    """The training summary of a finished checkpoint, else None."""
    if not ckpt.exists():
        return None
    from cchp.checkpoint import read

    doc = read(ckpt)
    state = doc.get("train_state") or {}
    if not REGISTRY[doc["model"]].trains:
        return {"steps": 0, "stopped": "fitted"}
    return {"steps": state.get("step"), "stopped": "finished"} if state.get("finished") else None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--split", default="paper")
    ap.add_argument("--models", required=True, help="folder of <row>.pt checkpoints")
    ap.add_argument("--rows", nargs="+", default=list(ROWS[:4]), choices=ROWS)
    ap.add_argument("--ablation-steps", type=int, default=None)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default=None, help="eval output folder (table.json, table.md, figures)")
    args = ap.parse_args()
    from cchp.cli import main as cchp

    models = Path(args.models)
    models.mkdir(parents=True, exist_ok=True)
    times = {}
    for row in args.rows:
        ckpt = models / f"{row}.pt"
        if finished(ckpt):
            print(f"{row}: kept {ckpt}", flush=True)
            continue
        cmd = train_args(row, args.dataset, args.split, ckpt, args.threads, args.ablation_steps)
        t0 = time.perf_counter()
        code = cchp(cmd + (["--resume"] if ckpt.exists() else []))
        if code != 0:
            raise SystemExit(f"{row}: cchp {' '.join(cmd)} exited {code}")
        times[row] = time.perf_counter() - t0
        print(f"{row}: trained in {times[row] / 60:.1f} min (load average {os.getloadavg()[0]:.1f})", flush=True)
    out = Path(args.out or models / "eval")
    t0 = time.perf_counter()
    code = cchp(["eval", args.dataset, "--split", args.split, "--out", str(out), "--threads", str(args.threads)]
                + [f"--checkpoint={row}={models / f'{row}.pt'}" for row in args.rows])
    if code != 0:
        raise SystemExit(f"cchp eval exited {code}")
    print(f"eval: {time.perf_counter() - t0:.0f} s")
    print((out / "table.md").read_text())
    from cchp.checkpoint import read

    for row in args.rows:
        doc = read(models / f"{row}.pt")
        st = doc.get("train_state") or {}
        hist = st.get("history") or []
        best = min(hist, key=lambda h: h["val_mse"]) if hist else None
        print(f"{row}: {st.get('step', 0)} steps" + (f", best validation MSE {best['val_mse']:.3f} at step "
                                                     f"{best['step']}" if best else ""))
    (out / "train_times.json").write_text(json.dumps({r: round(s, 1) for r, s in times.items()}, indent=1))


if __name__ == "__main__":
    main()
