"""Time the synthetic benchmark generator: the 15 x 72 default (no images) on this machine.

Usage: ``python bench/bench_synth.py [--users 15] [--clips-per-user 72] [--processes 2]
[--no-viewer-topics] [--vet]``. Prints the wall time, the per-user and per-frame
cost and the output size; with ``--vet`` also runs the consistency filter
(``quality.vetting.vet_dataset``, DTW + one-sided Welch t-test, p < 1e-4) on the
generated clips and prints each user's verdict next to the generator's truth.
There is no reference library for this figure (the target is < 120 s).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--users", type=int, default=15)
    ap.add_argument("--clips-per-user", type=int, default=72)
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-viewer-topics", action="store_true")
    ap.add_argument("--vet", action="store_true", help="vet the generated clips with quality's filter")
    ap.add_argument("--keep", metavar="DIR", default=None, help="write into DIR and keep the files")
    args = ap.parse_args(argv)
    from annotate.truth import write_truth_dataset
    from collect.synth.generate import generate

    with tempfile.TemporaryDirectory(prefix="bench-synth-") as tmp:
        base = Path(args.keep) if args.keep else Path(tmp)
        out, clips = base / "rec", base / "clips"
        t0 = time.perf_counter()
        cpu0 = _cpu_s()
        res = generate(out, args.users, args.clips_per_user, args.seed, keep_truth=True,
                       processes=args.processes, viewer_topics=not args.no_viewer_topics, progress=False)
        write_truth_dataset(res, clips)
        wall = time.perf_counter() - t0
        cpu = _cpu_s() - cpu0
        size = sum(p.stat().st_size for p in res.recordings)
        frames = sum(_frames(p) for p in res.recordings[:1]) * len(res.recordings)
        print(f"synth {args.users} users x {args.clips_per_user} clips, {args.processes} processes, "
              f"viewer topics {'off' if args.no_viewer_topics else 'on'}: {wall:.1f} s wall "
              f"({wall / args.users:.2f} s/user, {1e3 * wall * args.processes / max(frames, 1):.2f} ms/frame/core), "
              f"{size / 2**20:.0f} MiB, load {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs; target < 120 s")
        print(f"CPU time {cpu:.1f} s in all (this process and its workers): on {args.processes} otherwise idle "
              f"cores the wall time would be about {cpu / args.processes:.1f} s")
        from collect.recording import open_recording

        for p in res.recordings:
            open_recording(p).verify()
        print(f"the recording reader opened and verified all {len(res.recordings)} files")
        if args.vet:
            from annotate.dataset import ClipDataset
            from quality.vetting import vet_dataset

            ds = ClipDataset(clips)
            report = vet_dataset(ds)
            agree = 0
            for uid, v in report.verdicts.items():
                facts = ds.users.get(uid, {})
                agree += (v.status == "accepted") == bool(facts.get("consistent"))
                print(json.dumps({"user": uid, "family": facts.get("family"), "status": v.status,
                                  "p_value": v.p_value, "truth_consistent": facts.get("consistent")}))
            print(f"vetting agrees with the generator's truth for {agree}/{len(report.verdicts)} users")
    return 0


def _cpu_s() -> float:
    import resource

    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _frames(path: Path) -> int:
    from collect.recording import open_recording

    return open_recording(path).topics()["/truth/twist"][1]


if __name__ == "__main__":
    sys.exit(main())
