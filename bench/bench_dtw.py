"""Overhead of quality.dtw.distance_matrix over calling dtaidistance's parallel C matrix directly.

One user's 72 clips (default protocol lengths: 150 +- 8 frames at 30 Hz,
18 features), full exact DTW, best of ``--repeat`` interleaved runs each (wall and CPU
time: the machine may be shared). Prints both
times, their ratio, and the largest difference between the two matrices.

    .venv/bin/python bench/bench_dtw.py [--clips 72] [--frames 150] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from dtaidistance import dtw_ndim

from quality.dtw import distance_matrix


def _best(fns, repeat: int) -> list[tuple[float, float, np.ndarray]]:
    """Interleaved runs of ``fns``; per function the best wall and CPU times of ``repeat`` runs and its result."""
    best = [[np.inf, np.inf, None] for _ in fns]
    for _ in range(repeat):
        for b, fn in zip(best, fns):
            t0, c0 = time.perf_counter(), time.process_time()
            b[2] = fn()
            b[0], b[1] = min(b[0], time.perf_counter() - t0), min(b[1], time.process_time() - c0)
    return [tuple(b) for b in best]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", type=int, default=72)
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--dim", type=int, default=18)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    seqs = [np.cumsum(rng.normal(0, 0.01, size=(args.frames + int(rng.integers(-8, 9)), args.dim)), axis=0)
            for _ in range(args.clips)]
    holes = [s.copy() for s in seqs]
    for s in holes:
        s[10:14] = np.nan
    (ref_t, ref_c, ref), (ours_t, ours_c, ours), (nan_t, nan_c, _) = _best(
        [lambda: dtw_ndim.distance_matrix_fast(seqs, ndim=args.dim, parallel=True),
         lambda: distance_matrix(seqs), lambda: distance_matrix(holes)], args.repeat)
    iu = np.triu_indices(args.clips, 1)
    print(f"load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    print(f"{args.clips} clips x ~{args.frames} frames x {args.dim} features, {len(iu[0])} pairs")
    print(f"dtaidistance.dtw_ndim.distance_matrix_fast (parallel): wall {ref_t:.3f} s, CPU {ref_c:.3f} s")
    print(f"quality.dtw.distance_matrix:                         wall {ours_t:.3f} s, CPU {ours_c:.3f} s")
    print(f"ratio ours / dtaidistance:                           wall {ours_t / ref_t:.3f}, CPU {ours_c / ref_c:.3f}")
    print(f"with NaN frames (interpolated first):                wall {nan_t:.3f} s, CPU {nan_c:.3f} s")
    print(f"max |difference| of the upper triangles:             {np.max(np.abs(ours[iu] - ref[iu])):.3g}")


if __name__ == "__main__":
    main()
