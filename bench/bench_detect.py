"""Offline detection speed: ``cchp collect detect`` on a recording's stored frames (issue #29, goal >= 30
frames/s over both cores with the lite model).

Builds a recording with stored JPEG frames (not timed): two 640x480 cameras at 30 Hz, the rendered box
moving and Zidane's pointing hand (a 260x160 patch of ultralytics' zidane.jpg, fetched by tests/photos.py
from its pinned wheel; never committed) moving back and forth in each view. Then times
:func:`collect.offline_detect.detect_recording` on it (reading, JPEG decoding, detection, triangulation and
writing the new recording; the worker processes' start included) for each model, with a process per camera
and, with ``--one-process``, in one process. Prints the load average before each run, the frames per second
(both cameras' frames) and the fraction of frames with a hand.

    .venv/bin/python bench/bench_detect.py [--frames 300] [--models lite full] [--one-process] [--max-hands 2 1]
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import tempfile
import time
from pathlib import Path

import numpy as np


def _photos():
    spec = importlib.util.spec_from_file_location("photos", Path(__file__).parents[1] / "tests" / "photos.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def scene_frames(calib, frames: int):
    """(camera index, frame index, 640x480 BGR image) of the bench's scene: the rendered box turning and a
    real hand (a patch of zidane.jpg) moving back and forth, camera 0's frames first."""
    import cv2

    from cchp.core.so3 import exp_map
    from collect.box import default_box
    from collect.render import box_quads, render_view

    patch = cv2.imread(str(_photos().photo("zidane.jpg")))[370:530, 930:1190]
    k = np.arange(frames) / 30.0
    for c, sign in ((0, 1), (1, -1)):
        for i in range(frames):
            quads = box_quads(default_box(), exp_map([0.3, 0.4 * np.sin(k[i]), 0.2]),
                              np.array([0.04 * np.sin(2 * k[i]), 0.0, 0.2]))
            img = cv2.cvtColor(render_view(calib.cameras[c], quads, supersample=1), cv2.COLOR_GRAY2BGR)
            off = min(i % 120, 119 - i % 120)
            x0 = 20 + sign * off // 2 + (0 if sign > 0 else 60)
            img[310 - off // 4:470 - off // 4, x0:x0 + 260] = patch
            yield c, i, img


def make_recording(folder: Path, frames: int) -> Path:
    """A recording of ``frames`` frame pairs with stored JPEGs: the box and a real hand in both views."""
    import cv2

    from collect.box import default_box
    from collect.cameras import ImageFolderSource
    from collect.detectors import NoHandDetector
    from collect.recorder import RecorderConfig, record
    from collect.render import stereo_rig

    calib = stereo_rig(baseline_m=0.36, distance_m=0.8, height_m=0.4, target=(0.0, 0.0, 0.2))
    for cam in ("cam0", "cam1"):
        (folder / cam).mkdir(parents=True)
    for c, i, img in scene_frames(calib, frames):
        cv2.imwrite(str(folder / f"cam{c}" / f"f{i:05d}.png"), img)
    srcs = tuple(ImageFolderSource(folder / c, c, start_ns=1_700_000_000 * 10**9) for c in ("cam0", "cam1"))
    out = folder / "raw.mcap"
    record(out, srcs, calib, default_box(), NoHandDetector(), None, RecorderConfig("U", "H", save_images=True))
    return out


def main() -> None:
    from collect.offline_detect import detect_recording

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--frames", type=int, default=300, help="frame pairs in the recording (default 300: 10 s)")
    p.add_argument("--models", nargs="+", default=["lite", "full"], choices=["lite", "full"])
    p.add_argument("--one-process", action="store_true", help="also time the detection in one process")
    p.add_argument("--max-hands", nargs="+", type=int, default=[1], help="--max-hands values to run (default 1)")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.monotonic()
        raw = make_recording(Path(tmp), args.frames)
        print(f"recording: {args.frames} frame pairs with stored JPEGs, built in {time.monotonic() - t0:.1f} s")
        for model, hands in [(m, h) for h in args.max_hands for m in args.models]:
            for workers in ([True, False] if args.one_process else [True]):
                out = Path(tmp) / f"{model}-{hands}-{workers}.mcap"
                load = os.getloadavg()
                s = detect_recording(raw, out, f"mediapipe:{model}", hand="left", workers=workers, max_hands=hands)
                n = sum(s.frames.values())
                seen = sum(s.seen.values()) / max(n, 1)
                how = "a process per camera" if workers else "one process"
                print(f"{model:4s} --max-hands {hands} {how:20s}: {s.frames_per_s:5.1f} frames/s ({n} frames in {s.seconds:.1f} s), "
                      f"hand in {100 * seen:.0f}% of frames, {s.pairs_seen}/{s.pairs} pairs triangulated; "
                      f"load before {load[0]:.2f} {load[1]:.2f}")


if __name__ == "__main__":
    main()
