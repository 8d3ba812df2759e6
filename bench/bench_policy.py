"""Online policy timing: one thread, default (paper-sized) CCHP, a 9000-step (five-minute) context.

Prints the load average, the context-encoding time and, per round, the p50 /
p99 wall time of ``OnlinePolicy.step`` (safety filter included), the mean
wall and CPU time per step over blocks of 1000 untimed steps (CPU time far
below wall time means the step was preempted: a busy machine), the minor
page faults per step, and how much of the step ``FeatureStream.push`` takes;
then the same step through torch modules for reference.
Targets (issue #7): encoding <= 0.5 s, p50 <= 0.35 ms, p99 <= 0.8 ms.

    OMP_NUM_THREADS=1 .venv/bin/python bench/bench_policy.py [--checkpoint m.pt] [--steps 3000] [--rounds 3]
"""

from __future__ import annotations

import argparse
import os
import resource
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

BLOCK = 1000


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", help="trained model (default: an untrained paper-sized CCHP)")
    ap.add_argument("--steps", type=int, default=3000, help="timed steps per round")
    ap.add_argument("--rounds", type=int, default=3, help="timing rounds (the machine is shared: compare the best)")
    ap.add_argument("--context-steps", type=int, default=9000)
    ap.add_argument("--clip-len", type=int, default=150, help="context clip length (5 s at 30 Hz)")
    args = ap.parse_args()
    if args.steps < BLOCK or args.rounds < 1 or args.context_steps < args.clip_len or args.clip_len < 1:
        ap.error(f"need --steps >= {BLOCK}, --rounds >= 1 and --context-steps >= --clip-len >= 1")
    torch.set_num_threads(1)
    from cchp.checkpoint import load_model
    from cchp.model import CCHP
    from cchp.policy.online import OnlinePolicy

    model = load_model(args.checkpoint) if args.checkpoint else CCHP()
    rng = np.random.default_rng(0)
    base = rng.normal([0.3, 0.0, 0.2], 0.04, (21, 3))
    n_clips = args.context_steps // args.clip_len
    walk = lambda n: (base[None] + np.cumsum(rng.normal(0, 0.002, (n, 1, 3)), 0)).astype(np.float32)  # noqa: E731
    ctx = [(walk(args.clip_len), rng.normal(0, 0.1, (args.clip_len, 6)).astype(np.float32)) for _ in range(n_clips)]
    print("load average (1, 5, 15 min): {:.2f} {:.2f} {:.2f}".format(*os.getloadavg()))
    t0 = time.perf_counter()
    policy = OnlinePolicy(model, ctx)
    enc = time.perf_counter() - t0
    print(f"context: {n_clips} clips x {args.clip_len} = {n_clips * args.clip_len} steps; "
          f"encoding {enc:.3f} s (target <= 0.5 s)")
    if model.uses_context:
        t0 = time.perf_counter()
        model.encode(ctx)
        print(f"    of which model.encode (features + torch encoder) {time.perf_counter() - t0:.3f} s when run alone")
    frames = walk(args.steps + 100)
    for f in frames[:100]:
        policy.step(f)
    best = min((_round(k, policy, frames[100:], model.rate_hz) for k in range(args.rounds)), key=lambda r: r[0])
    print(f"best round: p50 {best[0]:.3f} ms, p99 {best[1]:.3f} ms (targets 0.35 / 0.8 ms)")
    ref = _torch_step_ms(model, ctx, frames[:300]) if model.uses_context else None
    if ref is not None:
        p50 = np.percentile(_wall_ms(policy, frames[100:]), 50)
        print(f"reference, the same step through torch modules: p50 {ref:.3f} ms "
              f"(numpy kernel is {ref / p50:.1f}x faster)")


def _wall_ms(policy, frames) -> np.ndarray:
    """Wall time (ms) of each ``policy.step`` over ``frames`` (n, 21, 3)."""
    ts = np.empty(len(frames))
    for i, f in enumerate(frames):
        t = time.perf_counter()
        policy.step(f)
        ts[i] = time.perf_counter() - t
    return ts * 1e3


def _blocks(policy, frames) -> tuple[float, float, float]:
    """Untimed steps in blocks of :data:`BLOCK`: (wall ms, CPU ms, minor page faults) per step, best block."""
    walls, cpus, faults = [], [], []
    for s in range(0, len(frames) - BLOCK + 1, BLOCK):
        f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        w0, c0 = time.perf_counter(), time.process_time()
        for f in frames[s:s + BLOCK]:
            policy.step(f)
        walls.append((time.perf_counter() - w0) * 1e3 / BLOCK)
        cpus.append((time.process_time() - c0) * 1e3 / BLOCK)
        faults.append((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0) / BLOCK)
    best = int(np.argmin(walls))
    return walls[best], cpus[best], faults[best]


def _round(k: int, policy, frames, rate_hz: float) -> tuple[float, float]:
    """One timing round: prints it, returns its (p50, p99) wall time per step (ms)."""
    from cchp.features.hand import FeatureStream

    load = os.getloadavg()[0]
    p50, p99 = np.percentile(_wall_ms(policy, frames), [50, 99])
    wall, cpu, faults = _blocks(policy, frames)
    stream = FeatureStream(rate_hz)
    push = np.percentile(_wall_ms(_Push(stream), frames), 50)
    print(f"round {k + 1} (load {load:.2f}): OnlinePolicy.step (numpy kernel + safety) p50 {p50:.3f} ms, "
          f"p99 {p99:.3f} ms; FeatureStream.push p50 {push:.3f} ms ({100 * push / p50:.0f}% of the step)")
    print(f"    per step over {BLOCK}-step blocks: wall {wall:.3f} ms, CPU {cpu:.3f} ms, "
          f"{faults:.3f} minor page faults")
    return float(p50), float(p99)


class _Push:
    """``FeatureStream.push`` behind a ``step`` method, to time it like the policy."""

    def __init__(self, stream) -> None:
        self.step = stream.push


def _torch_step_ms(model, ctx, frames) -> float:
    """p50 of a decoder step through the one torch definition (cchp.model.decoder_step, the path ``predict`` uses)."""
    from cchp.features.hand import FeatureStream
    from cchp.model import decoder_step as step

    net, norm = model.net, model.norm
    with torch.no_grad():
        enc = model.encode(ctx)
        w = net.step_weights()
        kt, bias = step.attention_parts(enc)
        z = enc.prior[0]
        state = (torch.zeros(1, net.config.hidden), torch.zeros(1, net.config.hidden))
        y_prev = torch.zeros(1, 6)
        stream = FeatureStream(model.rate_hz)
        ts, recent = [], []
        for f in frames:
            t = time.perf_counter()
            feat = torch.from_numpy(norm.feat(stream.push(f)))[None]
            state = step.cell(w, net.feat_proj(feat), y_prev, state)[:2]
            r = step.attend(step.keys(w.key, state[0])[:, None, :], kt, bias, enc.y)[0][:, 0]
            if net.ridge is not None:  # the ridge read-out of the frames it reaches
                recent = (recent + [feat])[-net.config.ridge_reach:]
                r = torch.cat([r, (net.ridge_features(torch.stack(recent, 1)) @ enc.ridge_w)[:, -1]], 1)
            y_prev, _ = step.heads(w, r, state[0], z)
            ts.append(time.perf_counter() - t)
    return float(np.percentile(np.array(ts) * 1e3, 50))


if __name__ == "__main__":
    main()
