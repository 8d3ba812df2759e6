"""Online policy timing: one thread, default (paper-sized) CCHP, a 9000-step (five-minute) context.

Prints the context-encoding time and the p50 / p99 of ``OnlinePolicy.step``
(safety filter included), plus the same step through torch for reference.
Targets (issue #7): encoding <= 0.5 s, p50 <= 0.35 ms, p99 <= 0.8 ms.

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_policy.py [--checkpoint m.pt] [--steps 3000]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", help="trained model (default: an untrained paper-sized CCHP)")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--context-steps", type=int, default=9000)
    ap.add_argument("--clip-len", type=int, default=150, help="context clip length (5 s at 30 Hz)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    from cchp.checkpoint import load_model
    from cchp.model import CCHP
    from cchp.policy import OnlinePolicy

    model = load_model(args.checkpoint) if args.checkpoint else CCHP()
    rng = np.random.default_rng(0)
    base = rng.normal([0.3, 0.0, 0.2], 0.04, (21, 3))
    n_clips = args.context_steps // args.clip_len
    walk = lambda n: (base[None] + np.cumsum(rng.normal(0, 0.002, (n, 1, 3)), 0)).astype(np.float32)  # noqa: E731
    ctx = [(walk(args.clip_len), rng.normal(0, 0.1, (args.clip_len, 6)).astype(np.float32)) for _ in range(n_clips)]
    t0 = time.perf_counter()
    policy = OnlinePolicy(model, ctx)
    enc = time.perf_counter() - t0
    frames = walk(args.steps + 100)
    for f in frames[:100]:
        policy.step(f)
    ts = np.empty(args.steps)
    for i, f in enumerate(frames[100:]):
        t = time.perf_counter()
        policy.step(f)
        ts[i] = time.perf_counter() - t
    p50, p99 = np.percentile(ts * 1e3, [50, 99])
    print(f"context: {n_clips} clips x {args.clip_len} = {n_clips * args.clip_len} steps; "
          f"encoding {enc:.3f} s (target <= 0.5 s)")
    print(f"OnlinePolicy.step (numpy kernel + safety): p50 {p50:.3f} ms, p99 {p99:.3f} ms "
          f"(targets 0.35 / 0.8 ms)")
    ref = _torch_step_ms(model, ctx, frames[:300]) if hasattr(model, "net") and model.uses_context else None
    if ref is not None:
        print(f"reference, the same step through torch modules: p50 {ref:.3f} ms "
              f"(numpy kernel is {ref / p50:.1f}x faster)")


def _torch_step_ms(model, ctx, frames) -> float:
    """p50 of a decoder step through the torch modules (the path ``predict`` uses), for comparison."""
    from cchp.features import FeatureStream

    net, norm = model.net, model.norm
    with torch.no_grad():
        enc = model.encode(ctx)
        z = enc.prior[0]
        state = (torch.zeros(1, net.config.hidden), torch.zeros(1, net.config.hidden))
        y_prev = torch.zeros(1, 6)
        stream = FeatureStream(model.rate_hz)
        ts = []
        for f in frames:
            t = time.perf_counter()
            feat = torch.from_numpy(norm.feat(stream.push(f)))[None]
            state = net.cell_step(net.feat_proj(feat), y_prev, state)
            r, _ = net.attend(net.keys_of(state[0]), enc)
            y_prev, _ = net.head(r, state[0], z)
            ts.append(time.perf_counter() - t)
    return float(np.percentile(np.array(ts) * 1e3, 50))


if __name__ == "__main__":
    main()
