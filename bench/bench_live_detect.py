"""Live recording with the built-in hand detector: sustained frame pairs a second and latency (issue #29,
goal >= 15 pairs/s with the lite model on the 2-core machine).

Renders two 640x480 30 Hz video files (not timed): the box moving and Zidane's pointing hand (a patch of
ultralytics' zidane.jpg, fetched by tests/photos.py from its pinned wheel; never committed) moving in each
view. Replays them as cameras (``realtime``: a reader thread each, frames no faster than 30 Hz) through
:func:`collect.recorder.record` with the box tracked and ``--detector mediapipe:MODEL`` as ``collect record``
opens it (:class:`collect.detectors.pool.DetectorPool`: a detector process per camera, fed as frames arrive).
Prints per model: pairs a second over the run's wall time (and those with a triangulated hand: a hand needs
both cameras' detections), frames dropped by the camera queues and by the
detector processes, the fraction of pairs with a triangulated hand, and the latency from a pair's later
frame arriving to its hand being written (``on_pair``; p50 / p99 / max, ms), plus the load average.

    .venv/bin/python bench/bench_live_detect.py [--seconds 10] [--models lite full] [--max-hands 2 1]
                                                [--load-procs N]

``--load-procs N`` runs N busy-loop processes beside it (bench_live.py's ``Load``: what a training does to
the scheduler) and prints the CPU share they got.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from bench_detect import scene_frames  # noqa: E402


def make_videos(folder: Path, seconds: float):
    import cv2

    from collect.render import stereo_rig

    calib = stereo_rig(baseline_m=0.36, distance_m=0.8, height_m=0.4, target=(0.0, 0.0, 0.2))
    paths = [folder / f"cam{c}.avi" for c in (0, 1)]
    writers = [cv2.VideoWriter(str(p), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (640, 480)) for p in paths]
    for c, _, img in scene_frames(calib, int(seconds * 30)):
        writers[c].write(img)
    for w in writers:
        w.release()
    calib.save(folder / "calib.json")
    return calib, paths


def run(folder: Path, calib, paths, model: str, hands: int = 2, paired: bool = True) -> dict:
    from collect.box import default_box
    from collect.cameras import VideoFileSource
    from collect.detectors.pool import DetectorPool
    from collect.recorder import RecorderConfig, record

    t0 = time.time_ns()
    srcs = tuple(VideoFileSource(p, c, start_ns=t0, realtime=True) for p, c in zip(paths, ("cam0", "cam1")))
    lat: list[float] = []

    def on_pair(pr, writer) -> None:
        lat.append((time.monotonic_ns() - pr.arrival_ns) / 1e6)

    det = DetectorPool(f"mediapipe:{model}", ["cam0", "cam1"], hand="left", num_hands=hands, paired=paired)
    try:
        start = time.monotonic()
        s = record(folder / f"{model}-{hands}-{time.time_ns()}.mcap", srcs, calib, default_box(), det, None, RecorderConfig("U", "H"),
                   on_pair=on_pair)
        wall = time.monotonic() - start
        stats = det.stats()
    finally:
        det.close()
    cam_drops = sum(v for k, v in s.health.items() if k.endswith(".drop") and ".detector" not in k)
    det_drops = {c: v["drops"] for c, v in stats.items()}
    a = np.array(lat[30:] or lat)  # after the first second (the worker processes warming up)
    return {"pairs_per_s": s.pairs / wall, "pairs": s.pairs, "wall_s": wall, "camera_drops": cam_drops,
            "detector_drops": det_drops, "hand": s.hand_seen_fraction, "box": s.box_valid_fraction,
            "p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--models", nargs="+", default=["lite", "full"], choices=["lite", "full"])
    p.add_argument("--max-hands", nargs="+", type=int, default=[2, 1], help="--max-hands values to run (2 1)")
    p.add_argument("--load-procs", type=int, default=0)
    p.add_argument("--unpaired", action="store_true",
                   help="also run each case with each camera dropping on its own (DetectorPool(paired=False))")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        calib, paths = make_videos(Path(tmp), args.seconds)
        load = None
        if args.load_procs:
            from bench_live import Load

            load = Load(args.load_procs)
            load.__enter__()
            time.sleep(2.0)
        try:
            cases = [(m, h, pr) for h in args.max_hands for m in args.models
                     for pr in ([True, False] if args.unpaired else [True])]
            for model, hands, paired in cases:
                la = os.getloadavg()
                r = run(Path(tmp), calib, paths, model, hands, paired)
                print(f"{model:4s} --max-hands {hands}{'' if paired else ' unpaired'}: {r['pairs_per_s']:5.1f} pairs/s ({r['pairs']} pairs in {r['wall_s']:.1f} s), "
                      f"with a hand {r['pairs_per_s'] * r['hand']:5.1f}/s, camera drops {r['camera_drops']}, detector drops {r['detector_drops']}, "
                      f"hand {100 * r['hand']:.0f}% box {100 * r['box']:.0f}% of pairs, arrival -> hand written "
                      f"p50 {r['p50']:.0f} p99 {r['p99']:.0f} max {r['max']:.0f} ms; load before {la[0]:.2f}"
                      + (f"; {args.load_procs} load procs" if load else ""))
        finally:
            if load is not None:
                share = load.cpu_share() if hasattr(load, "cpu_share") else None
                load.__exit__(None, None, None)
                if share is not None:
                    print(f"load processes' CPU share: {share}")


if __name__ == "__main__":
    main()
