"""Vetting time of a 15 x 72 data set (target < 30 s) and of the new-user context (target < 2 s).

Without DATASET, builds the paper-sized set from the synthetic users of
``collect.synth`` (their gestures for the default protocol's commanded
twists, 30 Hz, 150 frames a clip; 3 of 15 users inconsistent) in a temporary
folder. Prints the vetting time (DTW + t-tests, no HTML), the HTML report
time, each user's p-value next to the manifest's ``consistent`` fact, and
the vetting time of a 32-clip new-user context.

    .venv/bin/python bench/bench_vet.py [DATASET] [--frame-step 2]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from annotate.dataset import Clip, ClipDataset, write_dataset
from collect.protocol import default_protocol
from quality.dtw import FeatureConfig
from quality.vet import ClipInput, VetConfig, vet_user
from quality.vetting import vet_dataset


def build(root: Path, n_users: int = 15, seed: int = 0) -> Path:
    from collect.synth.users import SimulatedUser, sample_users

    p = default_protocol(seed)
    clips, facts = [], {}
    for spec in sample_users(n_users, seed):
        sim = SimulatedUser(spec, seed=seed)
        for cue in p.cues:
            t = np.arange(int(cue.duration_s * 30)) / 30.0
            y = p.twist(cue, t)
            x = sim.gesture(y, 1 / 30.0)
            clips.append(Clip(f"{spec.id}-{cue.index:03d}", spec.id, cue.label, cue.motion.type, x,
                              np.ones((len(t), 21)), y, t))
        facts[spec.id] = {"family": spec.family, "consistent": spec.consistent}
    return write_dataset(root, clips, facts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", nargs="?")
    ap.add_argument("--frame-step", type=int, default=2)
    args = ap.parse_args()
    cfg = VetConfig(features=FeatureConfig(frame_step=args.frame_step))
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.dataset) if args.dataset else build(Path(tmp) / "ds")
        ds = ClipDataset(root)
        print(f"load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
        t0, c0 = time.perf_counter(), time.process_time()
        report = vet_dataset(ds, cfg)
        vet_s, vet_cpu = time.perf_counter() - t0, time.process_time() - c0
        from quality.report import write_html

        t0 = time.perf_counter()
        write_html(report, Path(tmp) / "vetting.html")
        html_s = time.perf_counter() - t0
        n = len(ds)
        print(f"vetting {len(report.verdicts)} users / {n} clips (frame_step {args.frame_step}): wall {vet_s:.2f} s "
              f"(target < 30 s), CPU {vet_cpu:.2f} s over all threads; HTML report {html_s:.2f} s")
        print(f"load average after: {os.getloadavg()[0]:.1f}")
        for u, v in report.verdicts.items():
            truth = ds.users.get(u, {}).get("consistent")
            print(f"  {u}  consistent={truth!s:5}  {v.status:8}  p = {v.p_value:.3g}  (log10 p = {v.log10_p:.1f})")
        user = ds.user_ids()[0]
        clips = [ds.clip(i) for i in ds.ids_of(user)]
        by_label: dict[str, list] = {}
        for c in clips:
            by_label.setdefault(c.label, []).append(c)
        ctx = [c for cs in list(by_label.values()) if len(cs) >= 2 for c in cs[:2]][:32]
        t0, c0 = time.perf_counter(), time.process_time()
        vet_user(user, [ClipInput(c.id, c.label, c.x) for c in ctx], ds.rate_hz, cfg)
        print(f"new-user context vetting ({len(ctx)} clips): wall {time.perf_counter() - t0:.3f} s "
              f"(target < 2 s), CPU {time.process_time() - c0:.3f} s")


if __name__ == "__main__":
    main()
