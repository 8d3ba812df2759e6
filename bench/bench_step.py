"""Wall time of one whole CCHP training step, this tree against another git revision, at a given thread count.

A step as ``cchp train`` runs it: draw a batch (features of the noisy
keypoints), loss and backward (split over two threads where the revision's net
has ``backward_in_parts``), gradient clipping, Adam. It times the wall
clock, so it shows what several threads buy, and it runs each revision's
whole ``cchp`` package: ``--against`` is checked out into a temporary git
worktree. The two run in alternating subprocesses (``--rounds`` each,
``--steps`` timed steps after one warm-up step), so the host's drift hits
both alike; it prints each run, the median seconds per step of each and
their ratio, in wall time and in process CPU time (with one thread on a
shared host the CPU time is the steadier: preemption does not enter it).
The worker reads any layout of the package: the release cut's
(``cchp.features``, ``cchp.data.split``), the model
registry's (``cchp.training``, since the redesign) or the one before it
(``cchp.train`` and ``cchp.data``).

    .venv/bin/python bench/bench_step.py DATASET --against 0526f0f [--threads 2] [--p-tf 0.9] [--rounds 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from revisions import ROOT, alternate, print_medians, worktree


def worker(tree: str, dataset: str, split: str, threads: int, p_tf: float, steps: int) -> None:
    """Time ``steps`` training steps of the ``cchp`` package in ``tree``; print {"s_per_step": ...}."""
    sys.path.insert(0, tree)
    import torch

    import cchp
    try:  # the model side in packages (since the release cut)
        from cchp.data.split import load_split_data
        from cchp.features.clips import Normaliser
    except ImportError:  # before it
        from cchp.data import Normaliser, load_split_data
    from cchp.model import CCHPConfig, CCHPNet

    if not Path(cchp.__file__).resolve().is_relative_to(Path(tree).resolve()):
        raise SystemExit(f"imported {cchp.__file__}, not the tree {tree}")
    try:  # the registry's layout: the sampler's config is part of the run's
        from cchp.training import ContextSampler, TrainConfig

        cfg = TrainConfig()  # this revision's own defaults
        scfg = cfg.sampler
    except ImportError:  # before it: the sampler's fields were TrainConfig's own
        from cchp.data import ContextSampler, SamplerConfig
        from cchp.train import TrainConfig

        cfg = TrainConfig()
        fields = {f.name for f in dataclasses.fields(SamplerConfig)}
        want = {"p_match": cfg.p_match, "context_clips": cfg.context_clips, "batch_size": cfg.batch_size,
                "noise_var": cfg.noise_var, "remap_p": cfg.remap_p, "match_self": getattr(cfg, "match_self", False)}
        scfg = SamplerConfig(**{k: v for k, v in want.items() if k in fields})
    torch.set_num_threads(threads)
    data = load_split_data(dataset, split)
    sampler = ContextSampler(data.train, data.train, Normaliser.fit(data.train), scfg, seed=0)
    torch.manual_seed(0)
    net = CCHPNet(CCHPConfig())
    net.train()
    opt = torch.optim.Adam(net.parameters(), cfg.lr)
    gen = torch.Generator().manual_seed(1)
    t0 = c0 = 0.0
    for k in range(steps + 1):
        if k == 1:
            t0, c0 = time.perf_counter(), time.process_time()
        opt.zero_grad(set_to_none=True)
        if hasattr(net, "backward_in_parts"):  # the batch split over two threads (since 2026-12-24)
            net.backward_in_parts(sampler.batch(), p_tf, gen)
        else:
            net.loss(sampler.batch(), p_tf, gen)[0].backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.grad_clip)
        opt.step()
    print(json.dumps({"s_per_step": (time.perf_counter() - t0) / steps,
                      "cpu_s_per_step": (time.process_time() - c0) / steps}))


def run_one(tree: str, args) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), args.dataset, "--worker", tree, "--split", args.split,
           "--threads", str(args.threads), "--p-tf", str(args.p_tf), "--steps", str(args.steps)]
    env = {**os.environ, "PYTHONPATH": tree}
    done = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tree)
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise SystemExit(f"bench_step: the run of {tree} failed: {last}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset")
    ap.add_argument("--split", default="paper")
    ap.add_argument("--against", default="0526f0f", help="git revision to compare with (the model code before "
                                                         "the registry)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--p-tf", type=float, default=0.9)
    ap.add_argument("--steps", type=int, default=8, help="timed steps per run")
    ap.add_argument("--rounds", type=int, default=3, help="runs of each, alternating")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        return worker(args.worker, str(Path(args.dataset).resolve()), args.split, args.threads, args.p_tf, args.steps)
    args.dataset = str(Path(args.dataset).resolve())
    print(f"{args.threads} threads, p_TF {args.p_tf}, {args.steps} steps a run; "
          f"load average {os.getloadavg()[0]:.1f}")
    with worktree(args.against, "bench_step") as tmp:
        runs = alternate(args.rounds, {args.against: tmp, "now": ROOT}, lambda tree: run_one(tree, args))
    print_medians(runs, args.against)

if __name__ == "__main__":
    main()
