"""Training time of the default CCHP config on a clip data set (issue #7: <= 30 min on 2 cores).

Runs :func:`cchp.train.train` with the default :class:`TrainConfig` (Adam 5e-4,
batch 32, 1500 steps, early stopping) and prints the wall time, steps, seconds
per step and why it stopped. ``--steps N`` times only N steps and projects the
full run from the measured rate.

    .venv/bin/python bench/bench_train.py DATASET --split paper [--threads 2] [--steps 50] [-o m.pt]
"""

from __future__ import annotations

import argparse
import os
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--split", default="paper")
    ap.add_argument("--model", default="cchp")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=None, help="time only this many steps and project")
    ap.add_argument("-o", "--out", default=None)
    args = ap.parse_args()
    import torch

    from cchp.data import load_split_data
    from cchp.train import TrainConfig, train

    torch.set_num_threads(args.threads)
    data = load_split_data(args.dataset, args.split)
    full = TrainConfig(model=args.model, threads=args.threads)
    cfg = TrainConfig(model=args.model, threads=args.threads, max_steps=args.steps or full.max_steps)
    t0 = time.perf_counter()
    res = train(data, cfg, args.out)
    wall = time.perf_counter() - t0
    per = wall / max(res.steps, 1)
    print(f"{args.model} on {args.dataset} ({len(data.train)} train clips), {args.threads} threads, "
          f"load average {os.getloadavg()[0]:.1f}")
    print(f"{res.steps} steps in {wall / 60:.1f} min ({per:.2f} s/step), stopped: {res.stopped}, "
          f"best validation MSE {res.best_val:.4g}")
    if args.steps:
        print(f"projected default run ({full.max_steps} steps, no early stop): {per * full.max_steps / 60:.1f} min "
              f"(target <= 30 min)")


if __name__ == "__main__":
    main()
