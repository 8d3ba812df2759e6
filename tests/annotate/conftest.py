"""Fixtures for the annotate tests: small recordings written with inline ground truth.

The user's hand follows each cue's commanded twist (wrist translation plus a
rotation of the whole hand about the wrist); the box follows the same twist
``lag_s`` later, seen with pose noise and dropped frames. Nothing here reads
the synthetic-user generator: the truth is built in this file.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from cchp.core import so3
from collect.protocol import CueSpec, Protocol

#: hand keypoints relative to the wrist (m), a flat open hand in the box frame
_OFFSETS = np.array([[0, 0, 0]] + [[0.02 * f - 0.04, 0.03 + 0.022 * j, 0.005 * j]
                                   for f in range(5) for j in range(4)], dtype=float)


@dataclass
class Truth:
    """Inline ground truth of a written recording."""

    path: Path
    protocol: Protocol
    t_ns: np.ndarray  # (n,) frame times
    box_twist: np.ndarray  # (n, 6) true box twist at t_ns
    lag_s: float
    cue_times: dict  # index -> (start_ns, end_ns)


def _twist_at(protocol: Protocol, starts: dict, t_ns: np.ndarray) -> np.ndarray:
    tw = np.zeros((t_ns.size, 6))
    for cue in protocol.cues:
        s = (t_ns - starts[cue.index]) * 1e-9
        sel = (s >= 0) & (s <= cue.duration_s)
        tw[sel] += protocol.twist(cue, s[sel])
    return tw


def write_recording(path: Path, *, labels=("tx+", "ry-", "tz-rx+", "ty+rz-"), duration_s=2.0, rest_s=1.5,
                    lag_s=0.25, rate_hz=30.0, seed=0, user="U07", pose_noise_m=0.001, cues=True, box=True,
                    hand_gap=None, box_gap=None, t0_ns=1_700_000_000_000_000_000, backwards_at=None,
                    glitch=None) -> Truth:
    """Write a small recording; returns its truth. ``hand_gap``/``box_gap``: (start_s, end_s) to blank;
    ``glitch``: (start_s, n_messages, metres): that many hand messages from start_s put keypoint 8 that far out."""
    from collect import frame_messages
    from collect.recording import RecordingWriter

    rng = np.random.default_rng(seed)
    protocol = Protocol("test", tuple(CueSpec(i, lab, duration_s, rest_s) for i, lab in enumerate(labels)),
                        lin_amplitude_m=0.2, ang_amplitude_rad=float(np.deg2rad(60)), countdown_s=0.5)
    starts, t = {}, 1.0
    for c in protocol.cues:
        starts[c.index] = t0_ns + int(t * 1e9)
        t += c.duration_s + c.rest_s
    total = t + 0.5
    n = int(total * rate_hz)
    t_ns = t0_ns + np.round((np.arange(n) / rate_hz) * 1e9).astype(np.int64) + rng.integers(-1_000_000, 1_000_000, n)
    t_ns[0] = t0_ns
    dt = np.diff(t_ns, prepend=t_ns[0]) * 1e-9
    hand_tw = _twist_at(protocol, starts, t_ns)
    box_tw = _twist_at(protocol, starts, t_ns - int(lag_s * 1e9))
    wrist = np.array([0.3, 0.0, 0.2]) + np.cumsum(hand_tw[:, :3] * dt[:, None], axis=0)
    q_hand = so3.integrate(np.array([0, 0, 0, 1.0]), hand_tw[:, 3:], dt[1:])
    hand = wrist[:, None, :] + np.einsum("nij,kj->nki", so3.to_matrix(q_hand), _OFFSETS)
    box_p = np.array([0.6, 0.0, 0.1]) + np.cumsum(box_tw[:, :3] * dt[:, None], axis=0)
    box_q = so3.integrate(np.array([0, 0, 0, 1.0]), box_tw[:, 3:], dt[1:])
    meta = {"session": {"user_id": user, "handler_id": "H1", "protocol": protocol.name, "synthetic": "true",
                        "software_version": "test", "camera_serials": "a,b", "recording_id": path.stem,
                        "started_utc": "2026-01-01T00:00:00Z"}}
    rel = (t_ns - t0_ns) * 1e-9
    with RecordingWriter(path, metadata=meta, protocol=protocol) as w:
        if cues:
            from collect.messages import cue_message

            for c in protocol.cues:
                for ev, tt in (("countdown", starts[c.index] - int(0.5e9)), ("start", starts[c.index]),
                               ("end", starts[c.index] + int(c.duration_s * 1e9))):
                    w.write("/cue", "cchp.Cue", cue_message(tt, ev, c, protocol), tt)
        for k in range(n):
            tk = int(t_ns[k]) if backwards_at is None or rel[k] < backwards_at else int(t_ns[k]) - int(5e9)
            xyz = hand[k] + rng.normal(0, 0.002, (21, 3))
            if hand_gap is not None and hand_gap[0] <= rel[k] < hand_gap[1]:
                xyz[:] = np.nan
            if glitch is not None and 0 <= k - int(np.searchsorted(rel, glitch[0])) < glitch[1]:
                xyz[8] = glitch[2]
            w.write_all(frame_messages.hand_messages(tk, xyz, np.full(21, 0.9), scene=False), tk, int(t_ns[k]))
            if not box:
                continue
            ok = rng.random() > 0.03 and not (box_gap is not None and box_gap[0] <= rel[k] < box_gap[1])
            qn = so3.multiply(so3.from_rotvec(rng.normal(0, np.deg2rad(0.3), 3)), box_q[k])
            w.write_all(frame_messages.box_messages(tk, box_p[k] + rng.normal(0, pose_noise_m, 3) if ok else None,
                                                    qn * rng.choice([-1, 1]) if ok else None, 4 if ok else 0,
                                                    0.5 if ok else None, viz_topics=False), tk, int(t_ns[k]))
    ends = {i: (s, s + int(protocol.cues[i].duration_s * 1e9)) for i, s in starts.items()}
    return Truth(path, protocol, t_ns, box_tw, lag_s, ends)


@pytest.fixture(scope="session")
def small_recording(tmp_path_factory) -> Truth:
    return write_recording(tmp_path_factory.mktemp("rec") / "u07.mcap")


@pytest.fixture()
def recording_factory(tmp_path):
    def make(name="r.mcap", **kw) -> Truth:
        return write_recording(tmp_path / name, **kw)
    return make
