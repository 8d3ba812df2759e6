"""Time `annotate.derive` on one 5-minute recording, on one core.

Without ``--recording`` it writes a 5-minute, 30 Hz recording (40 cues of
5 s with 2 s rests; hand keypoints, box track with noise and drops, cues)
with the annotate tests' recording writer, then derives it. Prints the wall
and CPU time of deriving (reading the MCAP included) and the twist RMSE against the
inline truth.

    .venv/bin/python bench/bench_derive.py [--recording REC.mcap]

With ``--synthetic DIR --truth DATASET`` (the recordings and the clip data
set written by the synthetic-user generator, ``collect.synth.generate`` with
``keep_truth`` and ``annotate.truth``) it derives every ``DIR/*.mcap`` and prints, per user, the
issue's acceptance figures: twist RMSE against ``/truth/twist`` [cm/s, deg/s],
whether the clips match the true clip table (ids, labels, types, start within
one frame, length within one frame), and the estimated handler lag against
the generator's handler delay.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import importlib.util  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402


def _writer():
    path = Path(__file__).resolve().parents[1] / "tests" / "annotate" / "conftest.py"
    spec = importlib.util.spec_from_file_location("annotate_test_recordings", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod.write_recording


def acceptance(rec_dir: Path, truth_root: Path) -> None:
    """Per-user acceptance figures on the synthetic benchmark (see the module docstring)."""
    import json

    from annotate.dataset import ClipDataset
    from annotate.derive import derive_recording
    from collect import open_recording
    from collect.streams import read_truth_style, read_truth_twist

    truth = ClipDataset(truth_root)
    for rec in sorted(rec_dir.glob("*.mcap")):
        c0 = time.process_time()
        d = derive_recording(rec)
        cpu = time.process_time() - c0
        r = open_recording(rec)
        style = read_truth_style(r) or {}
        handler = json.loads(r.metadata.get("synthetic", {}).get("handler", "{}"))
        tt, tw, _, _ = read_truth_twist(r)
        err = np.concatenate([c.y - np.stack([np.interp(c.source["t0_ns"] + np.round(c.t * 1e9), tt, tw[:, i])
                                              for i in range(6)], axis=1) for c in d.clips])
        ids, mine = truth.ids_of(d.user), {c.id: c for c in d.clips}

        def same(i):
            a, b = truth.clip(i), mine.get(i)
            return (b is not None and (a.label, a.type) == (b.label, b.type) and abs(a.n - b.n) <= 1
                    and abs(a.source["t0_ns"] - b.source["t0_ns"]) <= 1e9 / 30 + 1e6)

        match = list(mine) == ids and all(same(i) for i in ids)
        lag = d.report["lag"]
        delay = handler.get("delay_s", float("nan"))
        print(f"{d.user} {style.get('family', '?'):10s} {cpu:5.2f} s CPU | twist RMSE "
              f"{np.sqrt(np.mean(err[:, :3] ** 2)) * 100:.3f} cm/s {np.rad2deg(np.sqrt(np.mean(err[:, 3:] ** 2))):.3f}"
              f" deg/s | clips {len(ids)} match {match} | handler lag {lag['lag_s'] * 1000:4.0f} ms "
              f"(peak {lag['peak']:.2f}, {lag['feature']}, reliable {lag['reliable']}) vs delay {delay * 1000:4.0f} ms"
              f" = {(lag['lag_s'] - delay) * 30:+.1f} frames")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recording", default=None, help="derive this recording instead of a generated one")
    ap.add_argument("--synthetic", default=None, help="folder of synthetic recordings (acceptance mode)")
    ap.add_argument("--truth", default=None, help="the generator's clip data set (acceptance mode)")
    args = ap.parse_args()
    if args.synthetic:
        if not args.truth:
            ap.error("--synthetic needs --truth DATASET")
        acceptance(Path(args.synthetic), Path(args.truth))
        return
    from annotate.derive import derive_recording

    truth = None
    with tempfile.TemporaryDirectory() as tmp:
        rec = args.recording
        if rec is None:
            labels = ["tx+", "ry-", "tz-rx+", "ty+rz-", "rz+", "tx-ry+", "ty-", "rx-"] * 5
            t0 = time.perf_counter()
            truth = _writer()(Path(tmp) / "five-minutes.mcap", labels=labels, duration_s=5.0, rest_s=2.0)
            rec = truth.path
            print(f"wrote {truth.t_ns.size} frames ({(truth.t_ns[-1] - truth.t_ns[0]) * 1e-9:.0f} s) "
                  f"in {time.perf_counter() - t0:.1f} s")
        t0, c0 = time.perf_counter(), time.process_time()
        d = derive_recording(rec)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        print(f"derive {Path(rec).name}: {cpu:.2f} s CPU, {wall:.2f} s wall for {len(d.clips)} clips "
              f"(target < 5 s, one core; wall time counts other users of a shared machine); "
              f"lag {d.report['lag']['lag_s'] * 1000:.0f} ms")
        if truth is not None:
            err_v, err_w = [], []
            for c in d.clips:
                t_abs = c.source["t0_ns"] + np.round(c.t * 1e9).astype(np.int64)
                ref = np.stack([np.interp(t_abs, truth.t_ns, truth.box_twist[:, i]) for i in range(6)], axis=1)
                err_v.append(c.y[:, :3] - ref[:, :3])
                err_w.append(c.y[:, 3:] - ref[:, 3:])
            print(f"twist RMSE vs truth: {np.sqrt(np.mean(np.concatenate(err_v) ** 2)) * 100:.2f} cm/s, "
                  f"{np.rad2deg(np.sqrt(np.mean(np.concatenate(err_w) ** 2))):.2f} deg/s; "
                  f"true lag {truth.lag_s * 1000:.0f} ms")


if __name__ == "__main__":
    main()
