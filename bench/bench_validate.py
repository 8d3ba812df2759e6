"""Validator speed: 100 clips of 5 s (30 Hz) replayed on the Gen3 with self-collision checks, one core.

Target (issue #8): under 60 s on one core. Both wall and process CPU time
are printed; on a shared machine the CPU time is the figure (the wall time
includes waiting for a core). The model here is a fixed rule (twist = wrist
velocity, so prediction cost is ~0); the figure is the validator's own cost:
resolved-rate control, kinematics, PyBullet collision queries, reports.
Also prints PyBullet's own FK call time against ours (the reference).

    .venv/bin/python bench/bench_validate.py [--clips 100]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from annotate.dataset import Clip  # noqa: E402
from cchp.sim import gen3  # noqa: E402
from cchp.sim.bullet import Gen3Sim  # noqa: E402
from cchp.sim.validate import ValidateConfig, validate_clips  # noqa: E402
from collect.protocol import default_protocol  # noqa: E402

RATE = 30.0


class WristRule:
    name, uses_context = "wrist-rule", False

    def predict(self, x, context=None):
        v = np.gradient(np.asarray(x, np.float64)[:, 0, :], 1 / RATE, axis=0)
        return np.concatenate([v, 3.0 * v[:, [1, 0, 2]]], axis=1)


def clips(n: int) -> list[Clip]:
    proto = default_protocol()
    out, rng = [], np.random.default_rng(0)
    t = np.arange(int(5 * RATE)) / RATE
    for i in range(n):
        cue = proto.cues[i % len(proto.cues)]
        y = proto.twist(cue, t)
        x = 0.3 + np.cumsum(y[:, :3], 0)[:, None, :] / RATE + rng.normal(0, 0.002, (len(t), 21, 3))
        out.append(Clip(f"B-{i:03d}", "B", cue.label, cue.motion.type, x, np.ones((len(t), 21)), y, t))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--clips", type=int, default=100)
    a = ap.parse_args()
    data = clips(a.clips)
    with Gen3Sim(ValidateConfig().replay.box) as sim:
        t0, c0 = time.perf_counter(), time.process_time()
        res = validate_clips(WristRule(), data, lambda c: None, ValidateConfig(), RATE, sim, keep=False)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        q = np.random.default_rng(1).uniform(-2, 2, (2000, 7))
        t1 = time.perf_counter()
        for qi in q:
            gen3.forward_kinematics(qi)
        ours = (time.perf_counter() - t1) / len(q)
        t1 = time.perf_counter()
        for qi in q:
            sim.set_q(qi)
            sim.link_pose(gen3.EE_LINK)
        ref = (time.perf_counter() - t1) / len(q)
    steps = sum(r["n"] for r in res.clips)
    ok = cpu < 60 * a.clips / 100
    print(f"validate: {a.clips} clips x 5 s ({steps} control steps, collisions checked): wall {wall:.2f} s, "
          f"CPU {cpu:.2f} s ({1e3 * cpu / steps:.3f} ms/step); target < 60 s on one core: {'PASS' if ok else 'FAIL'}")
    print(f"unsafe clips {len(res.summary['unsafe_clips'])}, top-10% cumulative rotation error "
          f"{res.summary['top_cum_rot_err_deg']['mean']:.1f} deg")
    print(f"FK: ours {1e6 * ours:.1f} us/call, PyBullet set+getLinkState {1e6 * ref:.1f} us/call "
          f"(ratio ours/PyBullet {ours / ref:.2f})")


if __name__ == "__main__":
    main()
