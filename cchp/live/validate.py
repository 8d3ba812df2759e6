"""``cchp validate LIVE.mcap``: check a ``cchp live`` recording after the session (docs/live.md).

A live session has no labels (no cues, no handler), so validating it means checking what the loop did
against what the recording itself holds. Three parts:

1. **sent** (``/live/step``, ``/live/twist``, ``/health``): how many twists were sent, the flags, the
   latency frame arrival -> sent, the faults, whether the session ended with the robot stopped, and every
   twist sent (stops excluded) against the session's limits: speed within ``max_linear``/``max_angular``
   and the change between two consecutive twists within the safety filter's acceleration limits
   (``|dv| <= max_linear_acc dt``, dt the capture interval);
2. **arm** (``/live/twist_base``): the twists sent, in ``base_link``, replayed on the simulated Gen3 of
   ``cchp validate`` from the start pose, one resolved-rate control step per step (dt = the model's frame
   period), the controller limited to the session's speeds: tracking (commanded vs achieved), the
   controller's limit hits, self-collisions, workspace exits, manipulability, joint speeds. On a
   ``--robot sim`` recording the replayed joint angles are compared with ``/sim/joint_states``: the same
   controller ran live, so they must agree;
3. **policy** (``/hand/keypoints``): the policy re-run on the recorded hand at each step's capture time
   (the session's checkpoint, context and limits, or those given), against ``/live/twist`` on every step
   that was not a stop: the loop must have sent what the policy computes from what it saw.

:func:`validate_live` returns the report (JSON-ready) and the :class:`cchp.sim.replay.Replay`.
"""

from __future__ import annotations

import json
import math
import time
from collections import Counter
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from cchp.core.errors import DataError
from cchp.live.messages import JOINT_STATES, STEP, TWIST, TWIST_BASE

#: what a live recording must hold
LIVE_TOPICS = (TWIST, TWIST_BASE, STEP)
#: a replayed joint angle this close to the recorded one agrees (rad)
JOINT_TOLERANCE_RAD = 1e-6
#: a re-run twist this close to the recorded one agrees (m/s, rad/s)
TWIST_TOLERANCE = 1e-6


@dataclass
class LiveSteps:
    """A live recording's steps as arrays: capture times ``t_ns`` (n,) int64; ``world`` and ``base`` (n, 6)
    twists; per step its ``status``, ``flags`` (frozensets) and ``latency_ns`` (None: nothing sent)."""

    t_ns: np.ndarray
    world: np.ndarray
    base: np.ndarray
    status: list[str]
    flags: list[frozenset[str]]
    latency_ns: list[int | None]

    @property
    def n(self) -> int:
        return int(self.t_ns.size)

    @property
    def stopped(self) -> np.ndarray:
        """(n,) bool: steps flagged ``stop`` (a fault or the end: zero twist, not the policy's)."""
        return np.array(["stop" in f for f in self.flags], bool)


def _twists(rec, topic: str) -> tuple[np.ndarray, np.ndarray]:
    t, tw = [], []
    for m in rec.messages(topics=[topic]):
        d = m.data
        t.append(int(m.publish_time_ns))
        tw.append([float(d["linear"][k]) for k in "xyz"] + [float(d["angular"][k]) for k in "xyz"])
    return np.asarray(t, np.int64), np.asarray(tw, np.float64).reshape(-1, 6)


def open_live(path: str | Path):
    """The recording (:class:`collect.Recording`) and its ``live`` metadata; DataError (one line) when the file
    is not a ``cchp live`` recording (or is cut or corrupt: ``collect.RecordingError``)."""
    from collect import open_recording

    rec = open_recording(path)
    topics = rec.topics()
    missing = [t for t in LIVE_TOPICS if t not in topics]
    if missing or "live" not in rec.metadata:
        what = f"no {', '.join(missing)}" if missing else "no 'live' metadata record"
        raise DataError(f"{path} is not a cchp live recording ({what}); cchp validate takes a clip data set "
                        "folder (manifest.json) or a recording written by cchp live")
    return rec, dict(rec.metadata["live"])


def read_steps(rec) -> LiveSteps:
    """The steps of a live recording, checked to line up (one twist in each frame and one step per pair)."""
    t, world = _twists(rec, TWIST)
    tb, base = _twists(rec, TWIST_BASE)
    steps = [(int(m.publish_time_ns), m.data) for m in rec.messages(topics=[STEP])]
    if not steps:
        raise DataError(f"{rec.path} holds no live step (the session ended before the first frame pair)")
    ts = np.asarray([s[0] for s in steps], np.int64)
    if not (np.array_equal(t, tb) and np.array_equal(t, ts)):
        raise DataError(f"{rec.path}: /live/twist, /live/twist_base and /live/step do not hold one message per "
                        f"frame pair each ({t.size}, {tb.size}, {ts.size}); the file is cut or was edited")
    return LiveSteps(t, world, base, [str(d["policy_status"]) for _, d in steps],
                     [frozenset(d["flags"]) for _, d in steps], [d["latency_ns"] for _, d in steps])


def _float(meta: dict, key: str, default: float) -> float:
    try:
        v = float(meta[key])
    except (KeyError, TypeError, ValueError):
        return default
    return v if math.isfinite(v) else default


#: SafetyConfig's field names before the release cut (recordings written before it carry them)
_OLD_NAMES = {"max_lin": "max_linear", "max_ang": "max_angular", "max_lin_acc": "max_linear_acc",
              "max_ang_acc": "max_angular_acc"}


def session_safety(meta: dict, rate_hz: float | None = None):
    """The session's :class:`cchp.policy.SafetyConfig` from its ``live`` metadata (``safety``, else the
    recorded speed limits with the filter's defaults)."""
    from cchp.policy.safety import SafetyConfig

    fields = {}
    if "safety" in meta:
        try:
            fields = {_OLD_NAMES.get(k, k): float(v) for k, v in json.loads(meta["safety"]).items()}
        except (TypeError, ValueError) as e:
            raise DataError(f"the recording's 'live' metadata has an unreadable safety record ({e})") from e
    fields.setdefault("max_linear", _float(meta, "max_linear_m_s", SafetyConfig.max_linear))
    fields.setdefault("max_angular", _float(meta, "max_angular_rad_s", SafetyConfig.max_angular))
    if rate_hz is not None:
        fields["rate_hz"] = float(rate_hz)
    known = {k: v for k, v in fields.items() if k in SafetyConfig.__dataclass_fields__}
    return SafetyConfig(**known)


def step_rate(steps: LiveSteps, meta: dict) -> float:
    """The session's frame rate (Hz): recorded (``rate_hz``), else from the median capture interval."""
    rate = _float(meta, "rate_hz", 0.0)
    if rate > 0:
        return rate
    if steps.n < 2:
        return 30.0
    return float(1e9 / np.median(np.diff(steps.t_ns)))


# -- 1. what was sent ---------------------------------------------------------------------------------

def sent_report(rec, steps: LiveSteps, safety) -> dict:
    """Twists sent, flags, latency, faults, the end, and the limits held by every twist sent."""
    from cchp.live.session import latency_figures
    from collect import topics

    sent = [lat for lat in steps.latency_ns if lat is not None]
    faults = [m.data["detail"] if "detail" in m.data else str(m.data)
              for m in rec.messages(topics=[topics.HEALTH]) if m.data.get("source") == "live"] \
        if topics.HEALTH in rec.topics() else []
    moving = ~steps.stopped
    w = steps.world
    speed, turn = np.linalg.norm(w[:, :3], axis=1), np.linalg.norm(w[:, 3:], axis=1)
    over_speed = moving & ((speed > safety.max_linear * (1 + 1e-9)) | (turn > safety.max_angular * (1 + 1e-9)))
    # the filter's dt is the difference of the float capture times in s: the same arithmetic here
    t_s = steps.t_ns.astype(np.float64) * 1e-9
    dt = np.diff(t_s)
    pair = moving[1:] & moving[:-1]
    dv = np.linalg.norm(np.diff(w[:, :3], axis=0), axis=1)
    dw = np.linalg.norm(np.diff(w[:, 3:], axis=0), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        acc_v, acc_w = dv / dt, dw / dt
    over_acc = pair & ((dv > safety.max_linear_acc * dt * (1 + 1e-6) + 1e-12)
                       | (dw > safety.max_angular_acc * dt * (1 + 1e-6) + 1e-12))
    flags = Counter(f for fl in steps.flags for f in fl)
    return {
        "steps": steps.n, "twists_sent": len(sent), "flags": dict(sorted(flags.items())),
        "latency_ms": latency_figures(sent), "faults": faults,
        "end": {k: rec.metadata.get("end", {}).get(k) for k in ("status", "detail")},
        "max_speed_m_s": float(speed[moving].max()) if moving.any() else 0.0,
        "max_turn_rad_s": float(turn[moving].max()) if moving.any() else 0.0,
        "max_linear_acceleration_m_s2": float(acc_v[pair].max()) if pair.any() else 0.0,
        "max_angular_acceleration_rad_s2": float(acc_w[pair].max()) if pair.any() else 0.0,
        "speed_over_limit_steps": int(over_speed.sum()), "acceleration_over_limit_steps": int(over_acc.sum()),
        "limits": {"max_linear_m_s": safety.max_linear, "max_angular_rad_s": safety.max_angular,
                   "max_linear_acceleration_m_s2": safety.max_linear_acc,
                   "max_angular_acceleration_rad_s2": safety.max_angular_acc},
    }


# -- 2. the arm ---------------------------------------------------------------------------------------

def replay_config(base_cfg, safety, rate_hz: float):
    """``base_cfg`` (:class:`cchp.sim.replay.ReplayConfig` of the command line) for a live recording: the
    twists are in ``base_link`` already (no world yaw), one control step per frame, the controller limited
    to the lower of its own speeds and the session's."""
    ctl = replace(base_cfg.controller, dt=1.0 / rate_hz,
                  max_linear=min(base_cfg.controller.max_linear, safety.max_linear),
                  max_angular=min(base_cfg.controller.max_angular, safety.max_angular))
    return replace(base_cfg, controller=ctl, world_yaw_deg=0.0)


def arm_report(rec, steps: LiveSteps, cfg, sim=None, compare_joints: bool = True):
    """Replay the twists sent on the simulated Gen3; (report, replay)."""
    from cchp.sim.replay import replay_twists
    from cchp.sim.validate import twist_errors

    rep = replay_twists(steps.base, cfg, sim)
    dt = rep.dt
    first_out = np.flatnonzero(rep.outside)
    first_hit = np.flatnonzero(rep.collision)
    doc = {
        "steps": rep.n, "dt_s": dt,
        "commanded_vs_achieved": twist_errors(rep.commanded, rep.achieved),
        "limit_hits": {k: int(v.sum()) for k, v in rep.flags.items()},
        "self_collision_steps": int(rep.collision.sum()),
        "first_self_collision_s": float(first_hit[0] * dt) if first_hit.size else None,
        "self_collision_pairs": sorted("/".join(p) for p in rep.collision_pairs),
        "workspace_exit_steps": int(rep.outside.sum()),
        "first_workspace_exit_s": float(first_out[0] * dt) if first_out.size else None,
        "manipulability_min": float(rep.manipulability.min()),
        "max_joint_speed_fraction": float(np.max(np.abs(rep.qd) / cfg.controller.joint_velocity_limits)),
        "recorded_arm": None,
    }
    doc["safe"] = bool(not rep.collision.any() and not rep.outside.any())
    if compare_joints and JOINT_STATES in rec.topics():
        index = {int(t): k for k, t in enumerate(steps.t_ns)}
        errs = []
        for m in rec.messages(topics=[JOINT_STATES]):
            k = index.get(int(m.publish_time_ns))
            if k is not None:
                errs.append(float(np.max(np.abs(np.asarray(m.data["position"], float) - rep.q[k + 1]))))
        doc["recorded_arm"] = {"states": len(errs), "max_joint_error_rad": max(errs) if errs else None,
                               "agrees": bool(errs) and max(errs) <= JOINT_TOLERANCE_RAD}
    return doc, rep


# -- 3. the policy ------------------------------------------------------------------------------------

def rerun_policy(rec, steps: LiveSteps, policy) -> dict:
    """Step ``policy`` (a fresh :class:`cchp.policy.OnlinePolicy`) over the recorded hand at each step's
    capture time, as the loop did; compare with the recorded twists on the steps that were not stops."""
    from collect import read_hand3d

    t_hand, xyz, _ = read_hand3d(rec)
    at = {int(t): i for i, t in enumerate(t_hand)}
    missing = [int(t) for t in steps.t_ns if int(t) not in at]
    if missing:
        raise DataError(f"{rec.path}: {len(missing)} live steps have no /hand/keypoints message of their capture "
                        f"time (first at {missing[0]} ns); the file is cut or was edited")
    policy.reset()
    out = np.zeros((steps.n, 6))
    status = []
    for k, t in enumerate(steps.t_ns):
        try:
            out[k] = np.asarray(policy.step(xyz[at[int(t)]], t_s=int(t) * 1e-9), np.float64).reshape(6)
            status.append(policy.status)
        except Exception:  # the loop's policy_error: it sent a stop
            status.append("raised")
    moving = ~steps.stopped
    d = np.abs(out - steps.world)
    dv = np.linalg.norm(out[:, :3] - steps.world[:, :3], axis=1)
    dw = np.linalg.norm(out[:, 3:] - steps.world[:, 3:], axis=1)
    differ = moving & (d.max(axis=1) > TWIST_TOLERANCE)
    status_diff = [k for k in range(steps.n) if status[k] != steps.status[k]]
    first = np.flatnonzero(differ)
    return {"checked": True, "steps_compared": int(moving.sum()),
            "max_linear_difference_m_s": float(dv[moving].max()) if moving.any() else 0.0,
            "max_angular_difference_rad_s": float(dw[moving].max()) if moving.any() else 0.0,
            "steps_differing": int(differ.sum()),
            "first_differing_t_ns": int(steps.t_ns[first[0]]) if first.size else None,
            "status_mismatches": len(status_diff),
            "reproduced": bool(not differ.any() and not status_diff)}


# -- the whole check ----------------------------------------------------------------------------------

def validate_live(path: str | Path, replay_cfg, policy_factory=None, sim=None) -> tuple:
    """Validate the live recording ``path``; (report, replay, the replay's config, the steps).

    ``replay_cfg``: the command line's :class:`cchp.sim.replay.ReplayConfig` (start pose, controller limits,
    collision checks); ``policy_factory(meta, safety) -> (OnlinePolicy, checkpoint) | (None, why)``: the
    policy to re-run (None: not re-run); ``sim``: a :class:`cchp.sim.bullet.Gen3Sim` for self-collisions.
    """
    t0 = time.perf_counter()
    rec, meta = open_live(path)
    steps = read_steps(rec)
    rate = step_rate(steps, meta)
    safety = session_safety(meta, rate)
    cfg = replay_config(replay_cfg, safety, rate)
    same_start = replay_cfg.start_position is None and replay_cfg.start_rotvec is None
    sent = sent_report(rec, steps, safety)
    arm, rep = arm_report(rec, steps, cfg, sim, compare_joints=same_start and meta.get("robot") == "sim")
    policy_doc: dict = {"checked": False, "why": "not asked (--no-policy)"}
    if policy_factory is not None:
        policy, what = policy_factory(meta, replace(safety, rate_hz=rate))
        if policy is None:
            policy_doc = {"checked": False, "why": what}
        else:
            policy_doc = rerun_policy(rec, steps, policy) | {"checkpoint": what}
    recorded = arm["recorded_arm"]
    ok = (arm["safe"] and sent["speed_over_limit_steps"] == 0 and sent["acceleration_over_limit_steps"] == 0
          and (recorded is None or recorded["agrees"])
          and (not policy_doc["checked"] or policy_doc["reproduced"]))
    doc = {"format": "cchp.validate-live", "version": 1, "recording": str(path),
           "robot": meta.get("robot"), "model": meta.get("model"), "checkpoint": meta.get("checkpoint"),
           "steps": steps.n, "duration_s": float((steps.t_ns[-1] - steps.t_ns[0]) * 1e-9), "rate_hz": rate,
           "ok": bool(ok), "sent": sent, "arm": arm, "policy": policy_doc,
           "replay": {"start_position": replay_cfg.start_position, "start_rotvec": replay_cfg.start_rotvec,
                      "max_linear": cfg.controller.max_linear,
                      "max_angular": cfg.controller.max_angular,
                      "check_collisions": cfg.check_collisions},
           "wall_s": time.perf_counter() - t0}
    return doc, rep, cfg, steps


def text(doc: dict) -> str:
    """The report as a few lines for the terminal."""
    s, a, p = doc["sent"], doc["arm"], doc["policy"]
    lat = s["latency_ms"]
    lines = [f"validated live recording {doc['recording']}: {doc['steps']} steps in {doc['duration_s']:.1f} s "
             f"(robot {doc['robot']}, model {doc['model']}): {'OK' if doc['ok'] else 'NOT OK'}",
             f"  sent: {s['twists_sent']} twists, flags " + (", ".join(f"{k} {v}" for k, v in s["flags"].items())
                                                             or "none")
             + ("" if not lat["n"] else f", latency p50 {lat['p50']:.1f} ms p99 {lat['p99']:.1f} ms"),
             f"  limits: max {s['max_speed_m_s']:.3f} m/s {s['max_turn_rad_s']:.3f} rad/s "
             f"(limits {s['limits']['max_linear_m_s']:g}, {s['limits']['max_angular_rad_s']:g}); over speed "
             f"{s['speed_over_limit_steps']}, over acceleration {s['acceleration_over_limit_steps']} steps",
             f"  arm replay: commanded vs achieved {a['commanded_vs_achieved']['trans_rmse_cm_s']:.2f} cm/s, "
             f"{a['commanded_vs_achieved']['rot_err_deg_s']:.2f} deg/s; self-collision steps "
             f"{a['self_collision_steps']}, workspace exits {a['workspace_exit_steps']}, min manipulability "
             f"{a['manipulability_min']:.4f}",
             "  controller limit hits (steps): " + ", ".join(f"{k} {v}" for k, v in a["limit_hits"].items())]
    if a["recorded_arm"] is not None:
        r = a["recorded_arm"]
        err = "-" if r["max_joint_error_rad"] is None else f"{r['max_joint_error_rad']:.2g} rad"
        lines.append(f"  recorded arm: {r['states']} joint states, max difference {err}: "
                     f"{'agrees' if r['agrees'] else 'DIFFERS'}")
    if p["checked"]:
        lines.append(f"  policy re-run ({p['checkpoint']}): {p['steps_compared']} steps compared, max difference "
                     f"{p['max_linear_difference_m_s']:.2g} m/s {p['max_angular_difference_rad_s']:.2g} rad/s, "
                     f"{p['steps_differing']} differ, {p['status_mismatches']} status mismatches: "
                     f"{'reproduced' if p['reproduced'] else 'NOT REPRODUCED'}")
    else:
        lines.append(f"  policy not re-run: {p['why']}")
    lines += [f"  fault: {f}" for f in s["faults"]]
    lines += [f"  {k}: {v}" for k, v in doc.get("outputs", {}).items()]
    return "\n".join(lines)
