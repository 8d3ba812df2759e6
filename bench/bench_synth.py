"""Time the synthetic benchmark generator: the 15 x 72 default (no images) on this machine, or this tree against
another git revision.

Usage: ``python bench/bench_synth.py [--users 15] [--clips-per-user 72] [--seed 0] [--processes 2]
[--no-viewer-topics] [--vet] [--keep DIR]``. Prints the wall time, the CPU
time of this process and its workers (``getrusage``: on a shared host the
steadier figure, preemption does not enter it), their ratio (cores used),
the per-user and per-frame cost, the output size and the load average
before and after; with ``--vet`` also runs the consistency filter
(``quality.vetting.vet_dataset``, DTW + one-sided Welch t-test, p < 1e-4) on the
generated clips and prints each user's verdict next to the generator's truth.

``--against REV`` checks REV out into a temporary git worktree and runs the
same generation (recordings and truth clips) with each revision's own code
in alternating subprocesses, ``--rounds`` each, so that the host's drift hits
both alike; it prints every run and the median wall and CPU time of each,
with their ratio (REV / now). Run it alone: other jobs on the machine inflate
both figures (CPU time too, where cores are shared).

There is no reference library for this figure (the target is < 120 s).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _load() -> str:
    return "/".join(f"{v:.1f}" for v in os.getloadavg())


def _cpu_s() -> float:
    import resource

    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def generate_once(base: Path, args) -> tuple[object, dict]:
    """Recordings into ``base/rec`` and their truth clips into ``base/clips``; returns the result and the
    figures (wall s, CPU s of this process and its workers, load average before and after)."""
    from annotate.truth import write_truth_dataset
    from collect.synth.generate import generate

    load0 = _load()
    t0, cpu0 = time.perf_counter(), _cpu_s()
    res = generate(base / "rec", args.users, args.clips_per_user, args.seed, keep_truth=True,
                   processes=args.processes, viewer_topics=not args.no_viewer_topics, progress=False)
    write_truth_dataset(res, base / "clips")
    wall, cpu = time.perf_counter() - t0, _cpu_s() - cpu0
    return res, {"wall_s": wall, "cpu_s": cpu, "load_before": load0, "load_after": _load()}


def worker(tree: str, args) -> None:
    """One timed generation with the packages of ``tree``; prints its figures as JSON."""
    sys.path.insert(0, tree)
    import collect

    if not Path(collect.__file__).resolve().is_relative_to(Path(tree).resolve()):
        raise SystemExit(f"imported {collect.__file__}, not the tree {tree}")
    with tempfile.TemporaryDirectory(prefix="bench-synth-") as tmp:
        _, fig = generate_once(Path(tmp), args)
    print(json.dumps(fig))


def _run(tree: str, args) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", tree, "--users", str(args.users),
           "--clips-per-user", str(args.clips_per_user), "--seed", str(args.seed), "--processes",
           str(args.processes)] + (["--no-viewer-topics"] if args.no_viewer_topics else [])
    done = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "PYTHONPATH": tree}, cwd=tree)
    if done.returncode != 0:
        raise SystemExit(f"bench_synth: the run of {tree} failed: "
                         f"{(done.stderr.strip().splitlines() or ['no output'])[-1]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def against(args) -> int:
    """This tree against ``args.against`` in alternating subprocesses (see the module docstring)."""
    tmp = Path(tempfile.mkdtemp()) / "against"
    added = subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tmp), args.against],
                           capture_output=True, text=True)
    if added.returncode != 0:
        raise SystemExit(f"bench_synth: cannot check out {args.against!r}: "
                         f"{(added.stderr.strip().splitlines() or ['git failed'])[-1]}")
    try:
        runs: dict[str, list[dict]] = {args.against: [], "now": []}
        print(f"synth {args.users} users x {args.clips_per_user} clips, seed {args.seed}, {args.processes} "
              f"processes, viewer topics {'off' if args.no_viewer_topics else 'on'}; {os.cpu_count()} CPUs, "
              f"load average {_load()}")
        for r in range(args.rounds):
            for name, tree in ((args.against, str(tmp)), ("now", str(ROOT))):
                f = _run(tree, args)
                runs[name].append(f)
                print(f"  round {r + 1} {name}: {f['wall_s']:.1f} s wall, {f['cpu_s']:.1f} s CPU "
                      f"(x{f['cpu_s'] / f['wall_s']:.2f}); load average {f['load_before']} -> {f['load_after']}",
                      flush=True)
        for key, what in (("wall_s", "wall"), ("cpu_s", "CPU")):
            med = {k: statistics.median(f[key] for f in v) for k, v in runs.items()}
            print(f"median {what}: {args.against} {med[args.against]:.1f} s, now {med['now']:.1f} s, "
                  f"ratio {med[args.against] / med['now']:.2f}")
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tmp)], capture_output=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--users", type=int, default=15)
    ap.add_argument("--clips-per-user", type=int, default=72)
    ap.add_argument("--processes", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-viewer-topics", action="store_true")
    ap.add_argument("--vet", action="store_true", help="vet the generated clips with quality's filter")
    ap.add_argument("--keep", metavar="DIR", default=None, help="write into DIR and keep the files")
    ap.add_argument("--against", metavar="REV", default=None, help="git revision to compare with")
    ap.add_argument("--rounds", type=int, default=1, help="with --against: runs of each, alternating")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        worker(args.worker, args)
        return 0
    if args.against:
        return against(args)
    with tempfile.TemporaryDirectory(prefix="bench-synth-") as tmp:
        base = Path(args.keep) if args.keep else Path(tmp)
        res, fig = generate_once(base, args)
        wall, cpu = fig["wall_s"], fig["cpu_s"]
        size = sum(p.stat().st_size for p in res.recordings)
        frames = sum(_frames(p) for p in res.recordings[:1]) * len(res.recordings)
        print(f"synth {args.users} users x {args.clips_per_user} clips, seed {args.seed}, {args.processes} processes, "
              f"viewer topics {'off' if args.no_viewer_topics else 'on'}: {wall:.1f} s wall "
              f"({wall / args.users:.2f} s/user, {1e3 * wall * args.processes / max(frames, 1):.2f} ms/frame/core), "
              f"{size / 2**20:.0f} MiB; target < 120 s")
        print(f"CPU time {cpu:.1f} s in all (this process and its workers; {cpu / args.users:.2f} s/user), "
              f"x{cpu / wall:.2f} of the wall time: on {args.processes} otherwise idle cores the wall time would "
              f"be about {cpu / args.processes:.1f} s")
        print(f"load average (1/5/15 min) {fig['load_before']} before, {fig['load_after']} after, "
              f"on {os.cpu_count()} CPUs")
        from collect import open_recording

        for p in res.recordings:
            open_recording(p).verify()
        print(f"the recording reader opened and verified all {len(res.recordings)} files")
        if args.vet:
            _vet(base / "clips")
    return 0


def _vet(clips: Path) -> None:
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


def _frames(path: Path) -> int:
    from collect import open_recording

    return open_recording(path).topics()["/truth/twist"][1]


if __name__ == "__main__":
    sys.exit(main())
