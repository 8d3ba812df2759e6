"""Speed of annotate.filtering.rts_smooth against filterpy on 63 series x 3000 steps.

63 = 21 keypoints x 3 coordinates, the size of one hand track; 3000 steps are
100 s at 30 Hz. Constant-velocity model, 5 % missed measurements. Prints both
times, the ratio and the largest difference (must be < 1e-9).

    .venv/bin/python bench/bench_rts.py [--series 63] [--steps 3000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--series", type=int, default=63)
    ap.add_argument("--steps", type=int, default=3000)
    args = ap.parse_args()
    from filterpy.kalman import KalmanFilter

    from annotate.filtering import constant_velocity

    rng = np.random.default_rng(0)
    b, n = args.series, args.steps
    m = constant_velocity(1 / 30, q=0.5, r=1e-4, p0=10.0)
    zs = np.cumsum(rng.normal(0, 0.01, (b, n, 1)), axis=1)
    zs[rng.random((b, n)) < 0.05] = np.nan

    t0 = time.perf_counter()
    xs, Ps = m.smooth(zs)
    t_ours = time.perf_counter() - t0

    t0 = time.perf_counter()
    worst = 0.0
    for i in range(b):
        kf = KalmanFilter(dim_x=2, dim_z=1)
        kf.F, kf.H, kf.Q, kf.R, kf.x, kf.P = m.F, m.H, m.Q, m.R, m.x0.copy(), m.P0.copy()
        mu, cov, _, _ = kf.batch_filter([None if np.isnan(z[0]) else z for z in zs[i]])
        rx, rP, _, _ = kf.rts_smoother(mu, cov)
        worst = max(worst, float(np.abs(rx - xs[i]).max()), float(np.abs(rP - Ps[i]).max()))
    t_ref = time.perf_counter() - t0
    print(f"rts_smooth {b} series x {n} steps: ours {t_ours:.3f} s, filterpy {t_ref:.3f} s, "
          f"speed-up {t_ref / t_ours:.1f}x, max |diff| {worst:.2e}")


if __name__ == "__main__":
    main()
