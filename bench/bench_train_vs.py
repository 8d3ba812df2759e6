"""Seconds a step of ``cchp.training.train`` (the whole trainer: batches, steps, validation), this tree against
another git revision, in alternating subprocesses at a given thread count.

Unlike ``bench_step.py`` (one step as a loop of its own), this times what ``cchp train`` runs, so it sees
what the trainer changes around the step (the process's BLAS threads, validation). Each run trains the
default recipe's model for ``--steps`` steps (validation every ``--val-every``) from scratch, checks that
both revisions give the same validation history (where they do not, it prints both and their largest
relative difference), and prints each run's wall and process CPU seconds a step, their medians and
ratios, with the load average.

    .venv/bin/python bench/bench_train_vs.py DATASET --against 50b7cda [--split paper] [--threads 2] [--steps 40]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from revisions import ROOT, alternate, print_medians, worktree


def worker(tree: str, dataset: str, split: str, threads: int, steps: int, val_every: int) -> None:
    """Train ``steps`` steps with the package in ``tree``; print seconds a step and the validation history."""
    sys.path.insert(0, tree)
    import cchp
    from cchp.data.split import load_split_data
    from cchp.training import train
    from cchp.training.recipe import resolve_config

    if not Path(cchp.__file__).resolve().is_relative_to(Path(tree).resolve()):
        raise SystemExit(f"imported {cchp.__file__}, not the tree {tree}")
    given = {"train": {"max_steps": steps, "val_every": val_every, "threads": threads}, "sampler": {}, "model": {}}
    cfg, row, recipe = resolve_config("cchp", None, None, given, [])
    data = load_split_data(dataset, split)
    t0, c0 = time.perf_counter(), time.process_time()
    res = train(data, cfg, None, show_progress=False, row=row, recipe=recipe)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    history = [{k: v for k, v in h.items() if k != "seconds"} for h in res.history]
    print(json.dumps({"s_per_step": wall / res.steps, "cpu_s_per_step": cpu / res.steps, "history": history}))


def run_one(tree: str, args) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), args.dataset, "--worker", tree, "--split", args.split,
           "--threads", str(args.threads), "--steps", str(args.steps), "--val-every", str(args.val_every)]
    done = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "PYTHONPATH": tree}, cwd=tree)
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise SystemExit(f"bench_train_vs: the run of {tree} failed: {last}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--split", default="paper")
    ap.add_argument("--against", help="git revision to compare with (required)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--val-every", type=int, default=20)
    ap.add_argument("--rounds", type=int, default=2, help="runs of each, alternating")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        return worker(args.worker, str(Path(args.dataset).resolve()), args.split, args.threads, args.steps,
                      args.val_every)
    if not args.against:
        ap.error("--against REV is required")
    args.dataset = str(Path(args.dataset).resolve())
    print(f"{args.threads} threads, {args.steps} steps a run; load average {os.getloadavg()[0]:.1f}")
    with worktree(args.against, "bench_train_vs") as tmp:
        runs = alternate(args.rounds, {args.against: tmp, "now": ROOT}, lambda tree: run_one(tree, args))
    same = all(x["history"] == runs["now"][0]["history"] for v in runs.values() for x in v)
    print(f"validation histories identical across runs and revisions: {same}")
    if not same:
        print(history_difference(runs[args.against][0]["history"], runs["now"][0]["history"], args.against))
    print_medians(runs, args.against)


def history_difference(old: list[dict], new: list[dict], name: str) -> str:
    """Each validation's MSE in both revisions and the largest relative difference of any logged term."""
    rows = [f"  step {a['step']}: val_mse {name} {a['val_mse']:.6g}, now {b['val_mse']:.6g}" for a, b in zip(old, new)]
    worst = max((abs(a[k] - b[k]) / max(abs(a[k]), 1e-12) for a, b in zip(old, new) for k in a
                 if isinstance(a.get(k), float) and isinstance(b.get(k), float)), default=0.0)
    return "\n".join([*rows, f"  largest relative difference of a logged term: {worst:.2e}"])

if __name__ == "__main__":
    main()
