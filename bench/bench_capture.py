"""Capture acceptance figures on rendered images, and recorder throughput on one core.

    .venv/bin/python bench/bench_capture.py            # all figures (about a minute)
    .venv/bin/python bench/bench_capture.py --quick    # fewer views and frames

Prints: calibration focal error / RMS / baseline error; box pose error at 0.5-1.2 m (median mm, deg) and
the occlusion cases; triangulation error with 1 px noise at 0.8 m, and its speed against
cv2.triangulatePoints; recorder throughput (pairs/s = fps per camera) on two 640x480 video files with ArUco
tracking, triangulation and MCAP writing, pinned to one CPU core (hand detection excluded: the synthetic
backend only projects known keypoints). The rate is given per CPU second of the (single-threaded) process,
which is what one dedicated core sustains, and per wall-clock second, which a shared machine lowers.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from collect.board import BoardSpec
from collect.box import default_box, detect_markers, estimate_box_pose, make_detector
from cchp.core.so3 import exp_map
from collect.calibrate import calibrate_stereo
from collect.render import RenderEffects, box_views, charuco_views, stereo_rig, write_videos
from collect.triangulation import triangulate


def bench_calibration(n_views: int, seeds: list[int]) -> None:
    spec = BoardSpec()
    for seed in seeds:
        truth = stereo_rig(distance_m=0.6, height_m=0.6, target=(0.14, -0.1, 0.0), dist=[-0.12, 0.05, 0, 0, 0])
        a, b = charuco_views(truth, spec, n_views, np.random.default_rng(seed),
                             RenderEffects(blur_px=0.6, noise=2.0, ramp=0.15), distance_m=(0.55, 0.8))
        t0 = time.perf_counter()
        cal = calibrate_stereo(a, b, spec)
        dt = time.perf_counter() - t0
        ferr = max(abs(e.K[i, i] / r.K[i, i] - 1) for e, r in zip(cal.cameras, truth.cameras) for i in (0, 1))
        rms = max(cal.metrics["rms_px"].values())
        berr = abs(cal.baseline_m - truth.baseline_m)
        print(f"calibration seed {seed}: {n_views} views, focal error max {100 * ferr:.3f} % (< 0.5), "
              f"RMS max {rms:.3f} px (< 0.5), baseline error {1000 * berr:.2f} mm (< 2), "
              f"epipolar {cal.metrics['epipolar_px']:.3f} px, {dt:.2f} s")


def _angle(Ra, Rb):
    return np.degrees(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1)))


def bench_box(n_frames: int) -> None:
    calib = stereo_rig(baseline_m=0.36, distance_m=0.8, height_m=0.4, target=(0.0, 0.0, 0.2))
    model = default_box()
    det = make_detector(model)
    rng = np.random.default_rng(0)
    cams = calib.cameras
    mid = 0.5 * (cams[0].center + cams[1].center)
    fwd = np.mean([c.R[2] for c in cams], axis=0)
    fwd /= np.linalg.norm(fwd)
    for lo, hi in ((0.5, 0.8), (0.8, 1.0), (1.0, 1.2)):
        pe, ae, n_valid, t_pose = [], [], 0, 0.0
        for _ in range(n_frames):
            R = exp_map(rng.normal(size=3))
            t = mid + rng.uniform(lo, hi) * fwd + rng.uniform(-0.05, 0.05, 3)
            eff = RenderEffects(blur_px=rng.uniform(0.3, 1.0), noise=rng.uniform(1, 4), gain=rng.uniform(0.7, 1.2),
                                ramp=rng.uniform(-0.3, 0.3))
            dets = [detect_markers(det, im, model.marker_ids) for im in box_views(calib, model, R, t, rng, eff)]
            t0 = time.process_time()
            p = estimate_box_pose(cams, dets, model)
            t_pose += time.process_time() - t0
            if p.valid:
                n_valid += 1
                pe.append(np.linalg.norm(p.position - t))
                ae.append(_angle(p.R, R))
        print(f"box pose {lo:.1f}-{hi:.1f} m: tracked {n_valid}/{n_frames}, median error {1000 * np.median(pe):.2f} mm "
              f"(< 3), {np.median(ae):.3f} deg (< 1); p90 {1000 * np.percentile(pe, 90):.2f} mm; "
              f"fusion {1000 * t_pose / n_frames:.2f} CPU ms/frame")
    R, t = exp_map([0.4, -0.3, 0.6]), np.array([0.0, 0.0, 0.2])
    blocked = RenderEffects(occluders=((320, 240, 400, 300),))
    one = [detect_markers(det, im, model.marker_ids)
           for im in box_views(calib, model, R, t, rng, [RenderEffects(noise=2), blocked])]
    p = estimate_box_pose(cams, one, model)
    print(f"box, camera 1 occluded: valid={p.valid} flags={p.flags} error {1000 * np.linalg.norm(p.position - t):.2f} mm "
          f"{_angle(p.R, R):.2f} deg")
    none = [detect_markers(det, im, model.marker_ids) for im in box_views(calib, model, R, t, rng, blocked)]
    p = estimate_box_pose(cams, none, model)
    print(f"box, all markers occluded: valid={p.valid} flags={p.flags} position={p.position}")


def bench_triangulation() -> None:
    rng = np.random.default_rng(0)
    cams = stereo_rig(distance_m=0.8, height_m=0.0).cameras
    T = 1000
    X = rng.uniform(-0.1, 0.1, (T, 21, 3)) + np.array([0, 0, 0.1])
    uv = np.stack([c.project(X) for c in cams]) + rng.normal(0, 1.0, (2, T, 21, 2))
    conf = np.ones((2, T, 21))
    triangulate(cams, uv[:, :2], conf[:, :2])  # warm-up (imports)
    t0 = time.process_time()
    out = triangulate(cams, uv, conf)
    t_own = time.process_time() - t0
    t0 = time.process_time()
    ref = cv2.triangulatePoints(cams[0].P, cams[1].P, uv[0].reshape(-1, 2).T, uv[1].reshape(-1, 2).T)
    t_cv = time.process_time() - t0
    ref = (ref[:3] / ref[3]).T.reshape(T, 21, 3)
    err = np.linalg.norm(out.xyz - X, axis=-1)
    err_cv = np.linalg.norm(ref - X, axis=-1)
    conf[1, :, 3] = 0
    nan_ok = bool(np.all(np.isnan(triangulate(cams, uv, conf).xyz[:, 3])))
    print(f"triangulation 1 px noise at 0.8 m: median error {1000 * np.median(err):.2f} mm (< 5), "
          f"cv2.triangulatePoints {1000 * np.median(err_cv):.2f} mm; conf 0 in one view -> NaN: {nan_ok}")
    print(f"triangulation speed (CPU time): {T * 21 / t_own / 1e3:.0f} k points/s (with undistortion, reprojection check), "
          f"cv2.triangulatePoints {T * 21 / t_cv / 1e3:.0f} k points/s, ratio own/cv2 time {t_own / t_cv:.1f}")


def bench_throughput(n_frames: int) -> None:
    from collect.cameras import VideoFileSource
    from collect.detectors import SyntheticDetector
    from collect.recorder import RecorderConfig, record

    calib = stereo_rig(baseline_m=0.36, distance_m=0.8, height_m=0.4, target=(0.0, 0.0, 0.2))
    model = default_box()
    k = np.arange(n_frames) / 30.0
    t_seq = np.stack([0.08 * np.sin(k), 0.05 * np.cos(k), 0.2 + 0 * k], axis=1)
    R_seq = np.stack([exp_map([0.3, 0.5 * np.sin(v), 0.2]) for v in k])
    hand = np.array([-0.15, 0.0, 0.25]) + np.random.default_rng(1).uniform(-0.08, 0.08, (n_frames, 21, 3))
    with tempfile.TemporaryDirectory() as d:
        paths = write_videos(calib, model, R_seq, t_seq, Path(d), supersample=1)
        try:
            os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
        except (AttributeError, OSError):
            pass
        cv2.setNumThreads(1)
        for save_images in (False, True):
            srcs = (VideoFileSource(paths[0], "cam0"), VideoFileSource(paths[1], "cam1"))
            det = SyntheticDetector(calib, hand, noise_px=1.0)
            out = Path(d) / f"rec{int(save_images)}.mcap"
            t0, c0 = time.perf_counter(), time.process_time()
            s = record(out, srcs, calib, model, det, None, RecorderConfig("U", "H", save_images=save_images))
            dt, dc = time.perf_counter() - t0, time.process_time() - c0
            print(f"recorder throughput (one core{', --save-images' if save_images else ''}): "
                  f"{s.pairs / dc:.1f} pairs/s per CPU second = fps per camera (>= 30); wall clock "
                  f"{s.pairs / dt:.1f} pairs/s (load average {os.getloadavg()[0]:.1f}); box tracked "
                  f"{100 * s.box_valid_fraction:.0f}%, {out.stat().st_size / 1e6:.1f} MB for {s.pairs} pairs")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    bench_triangulation()
    bench_calibration(12 if args.quick else 20, [0] if args.quick else [0, 1, 2])
    bench_box(10 if args.quick else 40)
    bench_throughput(90 if args.quick else 300)


if __name__ == "__main__":
    main()
