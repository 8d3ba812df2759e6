"""The live loop's latency on a replay in real time: frame arrival -> twist sent (issue #12, goal p99 <= 10 ms).

Renders the box moving before two 640x480 cameras (30 Hz video files), replays them as cameras
(``realtime``: one reader thread each, frames no faster than 30 Hz), and runs ``cchp live``'s loop
(:func:`cchp.live.run_live`) on them with a known moving hand (the synthetic detector projects it: the
hand detector is excluded; ``--detector mediapipe`` puts a real hand in the videos and runs the built-in
detector, a process per camera, in the loop) and an untrained paper-sized CCHP with a six-clip context (or motion cloning),
once to the UDP link (a reference receiver in this process) and once to the simulated Gen3. The safety
filter caps the speeds at 0.05 m/s and 0.2 rad/s (``CAPS``) so that the untrained model keeps the simulated
box in reach on long runs (at the default 0.25 m/s a 20 s run can drive it out of the workspace, a
``robot_error`` that ends the run); the limits do not change the work per step.

Timestamps are the loop's own (``time.monotonic_ns``): arrival of a pair's later frame (the camera reader
thread), the loop being called by the recorder, and right after the send. Prints the load average, then
per robot the p50 / p99 / max of arrival -> sent, and its two parts: the recorder's (ArUco markers of the
later frame, pairing, triangulation, the hand written; the box is fitted after the twist is sent) and the loop's (policy, safety filter, send).

    .venv/bin/python bench/bench_live.py [--seconds 6] [--model cchp|mc] [--robot udp sim]
                                         [--detector synthetic|mediapipe|mediapipe:full [--max-hands 1|2]]
                                         [--load-procs N [--load-warmup S]]

``--load-procs N`` runs N busy-loop processes (pure Python, normal priority: what a training beside the
session does to the scheduler) from ``--load-warmup`` seconds before the first measurement to the end, and
prints per run the load average, the mean number of runnable tasks seen during the run (``/proc/loadavg``'s
fourth field, sampled every 0.1 s, the sampling thread itself included, so 1 on an idle machine: the load the run actually had, which the 1-minute average only
approaches after a minute) and the CPU share the load processes got.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from collect.cli_rig import Rig  # noqa: E402

RATE = 30.0
#: the safety filter's speed limits in the bench (m/s, rad/s): an untrained model keeps the simulated box in reach
CAPS = (0.05, 0.2)


def _busy(stop) -> None:
    """A busy loop until ``stop`` is set (one load process)."""
    x = 0
    while not stop.is_set():
        for _ in range(100_000):
            x += 1


class Load:
    """``n`` busy-loop processes while in the context; ``cpu_share()``: their CPU time over wall time, each."""

    def __init__(self, n: int) -> None:
        import multiprocessing as mp

        self.n, self._ctx = n, mp.get_context("spawn")
        self._stop = self._ctx.Event()
        self._procs = []

    def __enter__(self) -> "Load":
        self._t0 = time.monotonic()
        self._procs = [self._ctx.Process(target=_busy, args=(self._stop,), daemon=True) for _ in range(self.n)]
        for p in self._procs:
            p.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        for p in self._procs:
            p.join(timeout=5)
            if p.is_alive():
                p.terminate()

    def cpu_s(self) -> float:
        """CPU seconds (user + system) the load processes have used so far, all together."""
        total = 0.0
        tick = os.sysconf("SC_CLK_TCK")
        for p in self._procs:
            try:
                fields = Path(f"/proc/{p.pid}/stat").read_text().rsplit(")", 1)[1].split()
                total += (int(fields[11]) + int(fields[12])) / tick
            except (OSError, IndexError, ValueError):
                pass
        return total


class Runnable:
    """Samples ``/proc/loadavg``'s runnable-task count every 0.1 s in a thread while in the context."""

    def __init__(self) -> None:
        import threading

        self.samples: list[int] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.wait(0.1):
            try:
                self.samples.append(int(Path("/proc/loadavg").read_text().split()[3].split("/")[0]))
            except (OSError, ValueError, IndexError):
                return

    def __enter__(self) -> "Runnable":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=1)

    def mean(self) -> float | None:
        return float(np.mean(self.samples)) if self.samples else None


def _loadavg() -> str:
    return "{:.2f} {:.2f} {:.2f}".format(*os.getloadavg())



def render(folder: Path, n: int):
    """Video files of the box over n frames, the calibration, and a moving hand (n, 21, 3) m world."""
    from cchp.core.so3 import exp_map
    from collect.box import default_box
    from collect.render import stereo_rig, write_videos

    calib = stereo_rig(baseline_m=0.36, distance_m=0.8, height_m=0.4, target=(0.0, 0.0, 0.2))
    box = default_box()
    s = np.arange(n) / RATE
    t = np.stack([0.05 * np.sin(s), 0.03 * np.sin(0.7 * s), 0.2 + 0 * s], axis=1)
    R = np.stack([exp_map([0.3, 0.3 * np.sin(v), 0.2]) for v in s])
    paths = write_videos(calib, box, R, t, folder, fps=RATE, supersample=1)
    rng = np.random.default_rng(0)
    base = rng.normal([-0.15, 0.0, 0.25], 0.04, (21, 3))
    hand = base[None] + np.stack([0.05 * np.sin(np.pi * s), 0.02 * np.sin(2 * s), 0.03 * np.cos(np.pi * s)], 1)[:, None]
    return calib, box, paths, hand


def policy(kind: str):
    """An untrained paper-sized CCHP with a context of six 5 s random-walk clips, or motion cloning."""
    import torch

    from cchp.model.contract import CONTEXT_CLIPS
    from cchp.model import CCHP, MotionCloning, MotionCloningParams
    from cchp.policy.online import OnlinePolicy
    from cchp.policy.safety import SafetyConfig

    torch.set_num_threads(1)
    safety = SafetyConfig(max_linear=CAPS[0], max_angular=CAPS[1])
    if kind == "mc":
        eye = tuple(map(tuple, np.eye(3)))
        return OnlinePolicy(MotionCloning(MotionCloningParams(eye, 1.0, eye, 1.0)), None, safety)
    rng = np.random.default_rng(1)
    def walk(n: int) -> np.ndarray:
        return rng.normal([-0.15, 0, 0.25], 0.04, (1, 21, 3)) + np.cumsum(rng.normal(0, 0.002, (n, 1, 3)), 0)

    ctx = [(walk(150).astype(np.float32), rng.normal(0, 0.1, (150, 6)).astype(np.float32))
           for _ in range(CONTEXT_CLIPS)]
    return OnlinePolicy(CCHP(), ctx, safety)


def render_with_hand(folder: Path, n: int):
    """``--detector mediapipe``: the videos of bench_live_detect.py (the box and a real hand patch in view)."""
    import sys

    from collect.box import default_box

    sys.path.insert(0, str(Path(__file__).parent))
    from bench_live_detect import make_videos

    calib, paths = make_videos(folder, n / RATE)
    return calib, default_box(), paths, None


def run(robot_kind: str, scene, pol, out: Path, seconds: float, detector: str = "synthetic", max_hands: int = 1):
    from cchp.live import LiveConfig, SimRobot, UdpRobot, run_live
    from cchp.robot.udp import TwistReceiver
    from collect.cameras import VideoFileSource
    from collect.detectors import DetectorPool, SyntheticDetector

    calib, box, paths, hand = scene
    start = time.time_ns()
    det = (SyntheticDetector(calib, hand, noise_px=0.5) if detector == "synthetic"
           else DetectorPool(detector, ["cam0", "cam1"], hand="left", num_hands=max_hands))
    rig = Rig(calib, box, tuple(VideoFileSource(p, f"cam{i}", start_ns=start, realtime=True)
                                for i, p in enumerate(paths)), det)
    cfg = LiveConfig(stall_timeout_s=0.2, max_seconds=seconds)
    pol.reset()
    cpu0 = time.process_time()
    try:
        if robot_kind == "udp":
            with TwistReceiver(lambda twist, d: None) as rx, UdpRobot("127.0.0.1", rx.port, max_age_s=0.2) as robot:
                s = run_live(out, rig, pol, robot, cfg, keep_steps=True)
        else:
            with SimRobot() as robot:
                s = run_live(out, rig, pol, robot, cfg, keep_steps=True)
    finally:
        det.close()
    return s, time.process_time() - cpu0


def report(robot_kind: str, s, cpu_s: float) -> None:
    steps = [st for st in s.loop.steps if st.sent_ns is not None]
    ms = lambda a: np.asarray(a, dtype=np.float64) / 1e6  # noqa: E731
    total = ms([st.sent_ns - st.arrival_ns for st in steps])
    rec = ms([st.entry_ns - st.arrival_ns for st in steps])
    loop = ms([st.sent_ns - st.entry_ns for st in steps])

    def fig(a) -> str:
        return f"p50 {np.percentile(a, 50):5.2f}  p99 {np.percentile(a, 99):6.2f}  max {a.max():6.2f} ms"

    drops = sum(v for k, v in s.recording["health"].items() if k.endswith(".drop"))
    print(f"{robot_kind}: {len(steps)} twists sent of {s.pairs} pairs in {s.duration_s:.1f} s, {drops} frames dropped, "
          f"{1000 * cpu_s / max(s.pairs, 1):.1f} ms process CPU per pair (readers included), "
          f"fault: {f'{s.fault.kind} ({s.fault.reason})' if s.fault else 'none'}")
    print(f"  arrival -> sent      {fig(total)}   (goal p99 <= 10 ms)")
    print(f"    recorder's part    {fig(rec)}   (ArUco of the later frame, pairing, triangulation, the hand written)")
    print(f"    loop's part        {fig(loop)}   (policy + safety filter + send)")


def main() -> None:
    import contextlib

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=6.0, help="capture time per run (s)")
    ap.add_argument("--model", choices=("cchp", "mc"), default="cchp")
    ap.add_argument("--robot", nargs="+", choices=("udp", "sim"), default=["udp", "sim"])
    ap.add_argument("--load-procs", type=int, default=0, metavar="N",
                    help="run N busy-loop processes beside the measurement (default 0)")
    ap.add_argument("--load-warmup", type=float, default=30.0, metavar="S",
                    help="with --load-procs: seconds the load runs before the first measurement (default 30)")
    ap.add_argument("--detector", choices=("synthetic", "mediapipe", "mediapipe:full"), default="synthetic",
                    help="synthetic (default: the known hand projected, the detector excluded) or the built-in "
                         "detector on a real hand in the video (a detector process per camera)")
    ap.add_argument("--max-hands", type=int, choices=(1, 2), default=1, help="with --detector mediapipe")
    args = ap.parse_args()
    if not 1.0 <= args.seconds <= 60.0:
        ap.error("--seconds must be in [1, 60]")
    if not 0 <= args.load_procs <= 16 or args.load_warmup < 0:
        ap.error("--load-procs must be in [0, 16] and --load-warmup >= 0")
    print(f"load average (1, 5, 15 min): {_loadavg()}", flush=True)
    with tempfile.TemporaryDirectory(prefix="bench-live-") as d:
        t0 = time.perf_counter()
        scene = (render if args.detector == "synthetic" else render_with_hand)(Path(d), int(args.seconds * RATE) + 15)
        pol = policy(args.model)
        print(f"rendered {int(args.seconds * RATE) + 15} frames per camera (640x480) and built the {args.model} policy in "
              f"{time.perf_counter() - t0:.1f} s", flush=True)
        with Load(args.load_procs) if args.load_procs else contextlib.nullcontext() as load:
            if load is not None:
                print(f"{args.load_procs} busy-loop process(es) started; warming up {args.load_warmup:.0f} s", flush=True)
                time.sleep(args.load_warmup)
            for k in args.robot:
                cpu_load0, w0 = (load.cpu_s() if load else 0.0), time.monotonic()
                with Runnable() as runnable:
                    s, cpu = run(k, scene, pol, Path(d) / f"{k}.mcap", args.seconds, args.detector, args.max_hands)
                report(k, s, cpu)
                share = "" if load is None else (f", the load processes got {(load.cpu_s() - cpu_load0) / (time.monotonic() - w0) / args.load_procs:.0%} "
                                                 "of a core each")
                mean = runnable.mean()
                print(f"  load average after the run (1, 5, 15 min): {_loadavg()}; runnable tasks during the run: "
                      f"mean {mean:.2f}" + share if mean is not None else "", flush=True)
    print(f"load average (1, 5, 15 min): {_loadavg()}")


if __name__ == "__main__":
    main()
