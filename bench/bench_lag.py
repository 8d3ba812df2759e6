"""The handler-lag estimate of `annotate.derive` against the synthetic generator's truth.

For every synthetic recording it runs ``derive_recording`` (which estimates
the lag exactly as ``cchp annotate derive`` does) and prints, per user: the
style family, the true handler delay (``collect.synth.handler``: the box
follows the user's intent ``user lag + delay`` late, so the pure delay of the
box behind the hand is ``delay``), the estimate, the error in frames (30 Hz),
whether the estimate is marked reliable, its correlation peak and per-cue
standard error, the hand feature chosen for most cues (and how many cues
took each, ``annotate.lag.estimate_lag_per_cue``), the cues left out as
outliers, and whether the generator made the user consistent (``C``) or not
(``I``: an improvised mapping in most clips, whose lag should not be
trusted); then a summary: the largest error among the reliable users (the
acceptance: under one frame), how many consistent users are reliable and
how many inconsistent ones are (should be none), and the unreliable count
per family.

A second error column compares with the delay of the box's *motion* behind
the hand's, which is what a tracker can measure. From generator version 2
on (``generator_version`` in the ``synthetic`` metadata) the two truths are
the same: the hand is the continuous-time pose for the intent ``lag`` late
(displacement-coded families integrate by the trapezoid rule), the box
twist is held over each frame step and sampled at its middle, so the
exclusive sum ``p[k+1] = p[k] + v[k] dt`` gives the continuous motion
``lag + delay`` late, and the returns home start at their exact times.
Version 1 recordings (``--recordings``) had the box's motion ``delay + 1``
frame behind displacement-coded hands (mimic, mirror, wrist_only: an
inclusive sum for the hand, an exclusive one for the box), ``delay + 0.5``
frame behind rate and pointing hands, and the returns starting on the first
frame after ``return_start + lag + delay``; the motion column then adds
those offsets.

    .venv/bin/python bench/bench_lag.py                       # generate 10 users x 24 clips, seed 3
    .venv/bin/python bench/bench_lag.py --users 10 --seed 4
    .venv/bin/python bench/bench_lag.py --recordings DIR      # DIR/*.mcap from `cchp datasets synth`
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections import defaultdict  # noqa: E402
from pathlib import Path  # noqa: E402

FRAME_S = 1 / 30


def truth_of(path: Path) -> tuple[str, float, float]:
    """(family, handler delay [s], delay of the box's motion behind the hand's [s]) of one
    synthetic recording (see the module docstring for the second)."""
    return _truth(path)[:3]


def _truth(path: Path) -> tuple[str, float, float, bool]:
    """:func:`truth_of` and whether the user is consistent (``/truth/style``)."""
    import numpy as np

    from collect import open_recording
    from collect.streams import read_truth_style
    from collect.synth.motions import session_timeline

    rec = open_recording(path)
    handler = json.loads(rec.metadata.get("synthetic", {}).get("handler", "{}"))
    style = read_truth_style(rec)
    if "delay_s" not in handler or style is None or rec.protocol is None:
        raise SystemExit(f"{path}: no synthetic truth (handler, style, protocol): not a `cchp datasets synth` "
                         "recording")
    family, delay = style.get("family", "?"), float(handler["delay_s"])
    consistent = bool(style.get("consistent", True))
    if int(rec.metadata.get("synthetic", {}).get("generator_version", "1")) >= 2:
        return family, delay, delay, consistent  # consistent timing conventions: the motion delay is the delay
    late = float(style["lag_s"]) + delay
    r0 = np.array([w.return_start_s for w in session_timeline(rec.protocol, rate_hz=1 / FRAME_S).cues]) + late
    rounding = float(np.mean(np.ceil(r0 / FRAME_S - 1e-9) - r0 / FRAME_S))  # returns start on the next frame
    return family, delay, delay + (_motion_offset(family) + rounding) * FRAME_S, consistent


def _motion_offset(family: str) -> float:
    """Generator version 1: frames by which the box's motion trails the hand's beyond ``delay``, returns'
    rounding aside."""
    return 1.0 if family in ("mimic", "mirror", "wrist_only") else 0.5


def run(rec_dir: Path) -> list[dict]:
    """Per-user rows: family, truth, estimate, error [frames], reliable, peak, stderr."""
    from annotate.derive import derive_recording

    rows = []
    for path in sorted(rec_dir.glob("*.mcap")):
        family, delay, motion, consistent = _truth(path)
        c0 = time.process_time()
        d = derive_recording(path)
        lag = d.report["lag"]
        rows.append({"user": d.user, "family": family, "true_s": delay, "est_s": lag["lag_s"],
                     "err_frames": (lag["lag_s"] - delay) / FRAME_S, "reliable": lag["reliable"],
                     "motion_s": motion, "err_motion_frames": (lag["lag_s"] - motion) / FRAME_S,
                     "peak": lag["peak"], "stderr_frames": (lag["stderr_s"] or float("nan")) / FRAME_S,
                     "feature": lag["feature"], "features": lag.get("features", {}),
                     "consistent": consistent, "outliers": lag.get("n_outliers", 0),
                     "cpu_s": time.process_time() - c0})
        r = rows[-1]
        print(f"{r['user']} {family:10s} {'C' if consistent else 'I'} true {delay * 1e3:5.1f} ms "
              f"(motion {motion * 1e3:5.1f})  "
              f"est {r['est_s'] * 1e3:6.1f} ms  err {r['err_frames']:+6.2f} frames "
              f"(vs motion {r['err_motion_frames']:+6.2f})  reliable {str(r['reliable']):5s}  "
              f"peak {r['peak']:.2f}  se {r['stderr_frames']:5.2f} frames  ({r['feature']} "
              f"{' '.join(f'{k}:{v}' for k, v in r['features'].items())}; {r['outliers']} outlier cues; "
              f"derive {r['cpu_s']:.1f} s CPU)", flush=True)
    return rows


def summary(rows: list[dict]) -> str:
    ok = [r for r in rows if r["reliable"]]
    worst = max((abs(r["err_frames"]) for r in ok), default=float("nan"))
    worst_motion = max((abs(r["err_motion_frames"]) for r in ok), default=float("nan"))
    fams: dict = defaultdict(lambda: [0, 0])
    for r in rows:
        fams[r["family"]][0] += 1
        fams[r["family"]][1] += 0 if r["reliable"] else 1
    per = ", ".join(f"{f} {u}/{n}" for f, (n, u) in sorted(fams.items()))
    same = all(r["motion_s"] == r["true_s"] for r in rows)
    motion = "motion delay = delay (generator >= 2)" if same else f"vs the motion delay: {worst_motion:.2f}"
    fam_worst = defaultdict(float)
    for r in ok:
        fam_worst[r["family"]] = max(fam_worst[r["family"]], abs(r["err_frames"]))
    per_worst = ", ".join(f"{f} {e:.2f}" for f, e in sorted(fam_worst.items()))
    cons = [r for r in rows if r["consistent"]]
    n_bad = sum(1 for r in rows if r["reliable"] and not r["consistent"])
    return (f"summary: {len(ok)}/{len(rows)} reliable (consistent users {sum(r['reliable'] for r in cons)}/"
            f"{len(cons)}, inconsistent {n_bad}/{len(rows) - len(cons)}), "
            f"max |error| of the reliable {worst:.2f} frames "
            f"(acceptance < 1: {'met' if worst < 1 else 'NOT met'}; {motion}); max |error| per family "
            f"(reliable): {per_worst}; unreliable per family: {per}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recordings", default=None, help="folder of synthetic recordings (default: generate)")
    ap.add_argument("--users", type=int, default=10, help="users to generate (default 10: 2 per family)")
    ap.add_argument("--clips-per-user", type=int, default=24, help="cues per user (default 24)")
    ap.add_argument("--seed", type=int, default=3, help="generator seed (default 3)")
    args = ap.parse_args()
    if args.recordings:
        rows = run(Path(args.recordings))
    else:
        from collect.synth.generate import generate

        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            generate(tmp, n_users=args.users, clips_per_user=args.clips_per_user, seed=args.seed,
                     viewer_topics=False, processes=1, progress=False)
            print(f"generated {args.users} users x {args.clips_per_user} clips (seed {args.seed}) "
                  f"in {time.perf_counter() - t0:.0f} s")
            rows = run(Path(tmp))
    if not rows:
        raise SystemExit("no *.mcap recordings found")
    print(summary(rows))


if __name__ == "__main__":
    main()
