"""Writer throughput: 2 cameras x 30 Hz of keypoints, ArUco, box tracks/poses, SceneUpdates and /tf.

Per frame pair the recorder writes 2 x cchp.HandKeypoints2D, 2 x cchp.ArucoDetections,
cchp.HandKeypoints3D + foxglove.SceneUpdate, cchp.BoxTrack + foxglove.PoseInFrame +
foxglove.FrameTransform (11 messages), plus a cue event every 7 s. The figure is
recorded seconds per second of this process's CPU time (one core; the wall-clock
figure is printed too, and on a shared machine it is lower) (target >= 50x real time),
message building (numpy -> JSON-ready dicts) included. The reference is the bare
mcap Writer (zstd, 1 MiB chunks) writing the same messages already JSON-encoded:
the ratio says what the toolkit's layer costs on top of the library.

    .venv/bin/python bench/bench_writer.py [--seconds 60]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

import numpy as np

from collect import messages as M
from collect import frame_messages, topics
from collect.geometry import Calibration, CameraModel
from collect.protocol import default_protocol
from collect.recording import RecordingWriter

RATE_HZ = 30
CAMS = ("cam0", "cam1")


def _inputs(n: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    xyz = rng.normal(0, 0.05, size=(n, 21, 3)) + np.array([0.0, 0.0, 0.3])
    xyz[rng.uniform(size=(n, 21)) < 0.05] = np.nan
    uv = rng.uniform(0, 640, size=(n, 2, 21, 2))
    uv[rng.uniform(size=(n, 2, 21)) < 0.05] = np.nan
    q = rng.normal(size=(n, 4))
    return {"xyz": xyz, "uv": uv, "conf": rng.uniform(size=(n, 21)), "reproj": rng.uniform(0, 2, size=(n, 21)),
            "pos": rng.normal(size=(n, 3)), "quat": q / np.linalg.norm(q, axis=1, keepdims=True),
            "corners": rng.uniform(0, 640, size=(n, 2, 3, 4, 2))}


def _calibration() -> Calibration:
    K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
    return Calibration((CameraModel("cam0", 640, 480, K), CameraModel("cam1", 640, 480, K, t=np.array([-0.3, 0, 0]))))


def write_toolkit(path: str, data: dict, n: int) -> int:
    """Write ``n`` frame pairs through RecordingWriter; returns the message count."""
    proto = default_protocol()
    with RecordingWriter(path, metadata={"session": {"user_id": "bench"}}, calibration=_calibration(),
                         protocol=proto) as w:
        for i in range(n):
            t = 1_000_000_000 + i * 1_000_000_000 // RATE_HZ
            for c, cam in enumerate(CAMS):
                w.write(topics.per_camera(topics.HAND_2D, cam), "cchp.HandKeypoints2D",
                        M.hand2d_message(t, cam, data["uv"][i, c], data["conf"][i], "bench"), t)
                w.write(topics.per_camera(topics.ARUCO, cam), "cchp.ArucoDetections",
                        M.aruco_message(t, cam, [3, 7, 11], data["corners"][i, c]), t)
            w.write_all(frame_messages.hand_messages(t, data["xyz"][i], data["conf"][i], data["reproj"][i]), t,
                        t + 3_000_000)
            w.write_all(frame_messages.box_messages(t, data["pos"][i], data["quat"][i], 3, 0.4), t, t + 3_000_000)
            if i % (7 * RATE_HZ) == 0:
                cue = proto.cues[(i // (7 * RATE_HZ)) % len(proto.cues)]
                w.write(topics.CUE, "cchp.Cue", M.cue_message(t, "start", cue, proto), t)
        return w.message_count


def write_reference(path: str, encoded: list[tuple[str, bytes, int]]) -> None:
    """The bare mcap Writer writing pre-encoded messages (no message building, no NaN handling)."""
    from mcap.writer import CompressionType, Writer

    with open(path, "wb") as f:
        w = Writer(f, chunk_size=1 << 20, compression=CompressionType.ZSTD)
        w.start()
        sid = w.register_schema("x", "jsonschema", b"{}")
        ch: dict[str, int] = {}
        for topic, data, t in encoded:
            cid = ch.get(topic)
            if cid is None:
                cid = ch[topic] = w.register_channel(topic, "json", sid)
            w.add_message(cid, t, data, t)
        w.finish()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0, help="recorded seconds to simulate")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    n = int(args.seconds * RATE_HZ)
    data = _inputs(n)
    with tempfile.TemporaryDirectory() as d:
        best = best_cpu = float("inf")
        for r in range(args.repeat):
            p = os.path.join(d, f"t{r}.mcap")
            t0, c0 = time.perf_counter(), time.process_time()
            count = write_toolkit(p, data, n)
            best = min(best, time.perf_counter() - t0)
            best_cpu = min(best_cpu, time.process_time() - c0)
        size = os.path.getsize(p)
        from collect import open_recording

        encoded = [(m.topic, json.dumps(m.data, separators=(",", ":")).encode(), m.log_time_ns)
                   for m in open_recording(p).messages()]
        ref = ref_cpu = float("inf")
        for r in range(args.repeat):
            p2 = os.path.join(d, f"r{r}.mcap")
            t0, c0 = time.perf_counter(), time.process_time()
            write_reference(p2, encoded)
            ref = min(ref, time.perf_counter() - t0)
            ref_cpu = min(ref_cpu, time.process_time() - c0)
    print(f"recorded {args.seconds:.0f} s: {count} messages, {size / 1e6:.2f} MB")
    print(f"toolkit writer : {best_cpu:.3f} s CPU -> {args.seconds / best_cpu:.1f}x real time on one core "
          f"({count / best_cpu:.0f} msg/s, target >= 50x); wall {best:.3f} s -> {args.seconds / best:.1f}x")
    print(f"bare mcap      : {ref_cpu:.3f} s CPU -> {args.seconds / ref_cpu:.1f}x real time (pre-encoded bytes); "
          f"wall {ref:.3f} s")
    print(f"ratio toolkit/bare mcap CPU time: {best_cpu / ref_cpu:.2f}")


if __name__ == "__main__":
    main()
