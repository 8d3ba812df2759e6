"""Two review sessions editing one data set's annotations at once: how many edits survive.

Starts two processes, each an ``AnnotationStore`` on the same
``annotations.json`` (as two ``cchp annotate serve`` sessions or two browser
tabs would be), each making ``--edits`` edits to its own clips, interleaved
in time. Prints how many of the 2 x N edits the file keeps, beside the same
run with whole-file saves from a session's own copy (how the store saved
before: the last save wins).

    .venv/bin/python bench/bench_review_writers.py [--edits 18]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def session(path: str, user: str, n: int, naive: bool, start: float) -> None:
    """One reviewer: reject clip ``<user>-<i>`` for i < n, one edit every 5 ms."""
    from annotate.review.store import AnnotationStore
    from cchp.core.files import atomic_write_json

    store = AnnotationStore(path, {"kind": "dataset"})
    while time.time() < start:
        time.sleep(0.001)
    for i in range(n):
        if naive:  # edit the session's own copy, save the whole file
            store.clips[f"{user}-{i:03d}"] = {"status": "rejected", "start_s": None, "end_s": None, "label": None,
                                              "note": ""}
            atomic_write_json(Path(path), {"format": "cchp.annotations", "version": 1, "source": store.source,
                                           "clips": store.clips, "undo": []})
        else:
            store.edit(f"{user}-{i:03d}", status="rejected")
        time.sleep(0.005)


def run(n: int, naive: bool) -> tuple[int, float]:
    """Edits kept out of 2 n, and the wall time (s)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "annotations.json")
        start = time.time() + 1.5
        procs = [subprocess.Popen([sys.executable, __file__, "--session", path, u, str(n), str(int(naive)),
                                   repr(start)]) for u in ("U01", "U02")]
        for p in procs:
            if p.wait(timeout=60) != 0:
                raise SystemExit("a review session failed")
        kept = len(json.loads(Path(path).read_text())["clips"])
        return kept, time.time() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--edits", type=int, default=18, help="edits per session (default 18)")
    ap.add_argument("--session", nargs=5, metavar=("PATH", "USER", "N", "NAIVE", "START"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.session:  # one of the two reviewer processes
        path, user, n, naive, start = args.session
        session(path, user, int(n), bool(int(naive)), float(start))
        return
    import os

    kept, wall = run(args.edits, naive=False)
    old, _ = run(args.edits, naive=True)
    print(f"two sessions x {args.edits} edits: {kept} of {2 * args.edits} kept with the locked read-modify-write "
          f"({wall:.2f} s); {old} of {2 * args.edits} with whole-file saves of a session's own copy; "
          f"load {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
