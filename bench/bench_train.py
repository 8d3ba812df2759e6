"""Training time of the default CCHP config on a clip data set (issue #7: <= 30 min on 2 cores).

Runs :func:`cchp.training.train` with the default :class:`TrainConfig` (Adam 5e-4,
batch 32, 1500 steps, early stopping) and prints the wall time, steps, seconds
per step and why it stopped. ``--steps N`` times only N steps and projects the
full run from the measured rate. For CCHP a step may cost a little more or
less by how much teacher forcing it has (the no-grad pass that makes the
fed-back twists, :func:`cchp.model.decoder_step.fed_twists`, skips the heads at steps
where every row is fed the truth), so ``--steps N`` times N steps at the
schedule's start (p_TF 0.9) and N more at p_TF = 0, and projects the run by
summing, over the schedule, the per-step cost interpolated linearly in p_TF
between the two. The two phases run one after the other, so the host's
drift between them enters the projection; the start-up (loading, the
normalisation fit) is counted in each phase's rate, which overstates short
runs.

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

    from cchp.data.split import load_split_data
    from cchp.training import TrainConfig, train

    torch.set_num_threads(args.threads)
    data = load_split_data(args.dataset, args.split)
    full = TrainConfig(model=args.model, threads=args.threads)
    print(f"{args.model} on {args.dataset} ({len(data.train)} train clips), {args.threads} threads")
    per = {}
    phases = [(full.p_tf_start, {})]
    if args.steps and args.model == "cchp" and full.p_tf_end != full.p_tf_start:
        phases.append((full.p_tf_end, {"p_tf_start": full.p_tf_end, "p_tf_end": full.p_tf_end}))
    for p_tf, over in phases:
        cfg = TrainConfig(model=args.model, threads=args.threads, max_steps=args.steps or full.max_steps, **over)
        t0 = time.perf_counter()
        res = train(data, cfg, args.out)
        wall = time.perf_counter() - t0
        per[p_tf] = wall / max(res.steps, 1)
        print(f"p_TF {p_tf:.2f} at the start: {res.steps} steps in {wall / 60:.1f} min ({per[p_tf]:.2f} s/step), "
              f"stopped: {res.stopped}, best validation MSE {res.best_val:.4g}, "
              f"load average {os.getloadavg()[0]:.1f}")
    if args.steps:
        total = sum(_step_cost(per, full.p_tf(k)) for k in range(full.max_steps))
        print(f"projected default run ({full.max_steps} steps, no early stop): {total / 60:.1f} min "
              f"(target <= 30 min)")


def _step_cost(per: dict[float, float], p_tf: float) -> float:
    """Seconds of a step at teacher forcing ``p_tf``, linear between the two measured rates (or the one)."""
    if len(per) == 1:
        return next(iter(per.values()))
    (p0, c0), (p1, c1) = sorted(per.items())
    return c0 + (c1 - c0) * (p_tf - p0) / (p1 - p0)


if __name__ == "__main__":
    main()
