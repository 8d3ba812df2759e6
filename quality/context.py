"""The five-minute new-user context: a short cued protocol, immediate vetting, redo of single clips.

Flow (:func:`run_new_user`): every cue of a short protocol
(:func:`new_user_protocol`, 32 cues in 4 min with rests) is recorded by a
:class:`ClipSource`; the clips are vetted at once with the same filter as
``cchp quality vet`` (:func:`quality.vet.vet_user`); clips the vetting names
(per motion) or could not use are recorded again, one by one, while the
five-minute budget lasts; the result is written as a clip data set (the
context file) that ``cchp run --context`` and :func:`load_context` read.

Labels ``y`` (n, 6) [m/s, rad/s], world frame: by default the cue's own
commanded twist profile (:meth:`collect.protocol.Protocol.twist`, no handler
needed); a source with a tracked box supplies the box twist instead.

Sources: :class:`SimulatedSource` (a simulated user of ``collect.synth``)
and :class:`RecordingSource` (clips cut from MCAP recordings of the cued
session, e.g. made live with ``cchp collect record``; a later recording of
redo cues replaces the earlier clips of those cue indices).
"""

from __future__ import annotations

import random
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol as TypingProtocol

import numpy as np

from annotate.dataset import Clip, ClipDataset, write_dataset
from cchp.core.errors import DataError
from collect.protocol import CueSpec, Protocol, all_type1, all_type2
from quality.vet import ClipInput, UserVerdict, VetConfig, vet_user
from quality.vetting import VettingReport, manifest_hash, review_hash, write_vetting

RATE_HZ = 30.0


def new_user_protocol(seed: int = 0, n_type2: int = 4, repeats: int = 2, duration_s: float = 5.0,
                      rest_s: float = 1.5, countdown_s: float = 1.0, budget_s: float = 300.0,
                      redo_reserve_s: float = 60.0) -> Protocol:
    """The short protocol: all 12 type-1 motions and ``n_type2`` seeded type-2 motions, each ``repeats`` times.

    Seeded order with no motion cued twice in a row. Defaults: 32 cues of
    5 s + 1.5 s rest + 1 s countdown = 240 s, leaving ``redo_reserve_s`` of
    the ``budget_s`` five minutes for clips to redo (DataError otherwise).
    """
    if repeats < 2:
        raise DataError("each motion needs at least two clips so that vetting can compare them")
    rng = random.Random(seed)
    motions = all_type1() + rng.sample(all_type2(), n_type2)
    order = [m for _ in range(repeats) for m in rng.sample(motions, len(motions))]
    for i in range(1, len(order)):  # break immediate repeats at the block seams
        if order[i].label == order[i - 1].label and i + 1 < len(order):
            order[i], order[i + 1] = order[i + 1], order[i]
    cues = tuple(CueSpec(i, m.label, duration_s, rest_s) for i, m in enumerate(order))
    p = Protocol(name=f"new-user-{len(cues)}", cues=cues, seed=seed, countdown_s=countdown_s,
                 extra={"budget_s": budget_s, "redo_reserve_s": redo_reserve_s})
    if p.total_s > budget_s - redo_reserve_s:
        raise DataError(f"the new-user protocol takes {p.total_s:.0f} s, more than the {budget_s:.0f} s budget "
                        f"minus {redo_reserve_s:.0f} s for redos; use fewer type-2 motions or shorter rests")
    return p


@dataclass(frozen=True, eq=False)
class RecordedClip:
    """One performed cue: t (n,) s from the clip start; x (n, 21, 3) m world frame; conf (n, 21);
    y (n, 6) box twist [m/s, rad/s] or None (then the cue twist labels it); cue_start_s in clip time."""

    t: np.ndarray
    x: np.ndarray
    conf: np.ndarray
    y: np.ndarray | None
    cue_start_s: float
    source: dict = field(default_factory=dict)


class ClipSource(TypingProtocol):
    """Something that performs a cue and returns the hand (a simulated user, a recording, a live rig)."""

    user: str

    def record(self, cue: CueSpec, protocol: Protocol, attempt: int) -> RecordedClip: ...


def cue_labels(protocol: Protocol, cue: CueSpec, t: np.ndarray, cue_start_s: float) -> np.ndarray:
    """(n, 6) float32 commanded twist of ``cue`` at clip times ``t`` (s); zero outside the cue."""
    return protocol.twist(cue, np.asarray(t, float) - cue_start_s).astype(np.float32)


class SimulatedSource:
    """A simulated user (``collect.synth.users.SimulatedUser``) performing each cue with margins around it.

    The clip spans ``margin_before_s`` before the cue start to
    ``margin_after_s`` after its end, sampled at ``rate_hz`` (default: the cue
    itself, as the annotate stage and the synthetic data sets cut training
    clips). Each attempt is a fresh performance (its own variant;
    inconsistent users improvise). With ``sensing`` (default), the hand goes
    through the synthetic capture rig as the synthetic data sets do
    (``collect.synth.rig.default_rig`` cameras, ``collect.synth.sensing``
    detection noise, misses and occlusions, then
    ``collect.triangulation.triangulate``), so the clip has the keypoint
    noise and NaN gaps of a recorded one; ``sensing=False`` gives the true hand.
    """

    def __init__(self, spec, seed: int = 0, rate_hz: float = RATE_HZ, margin_before_s: float = 0.0,
                 margin_after_s: float = 0.0, sensing: bool = True) -> None:
        from collect.synth.users import SimulatedUser

        self.spec, self.user = spec, spec.id
        self.seed, self.sensing = int(seed), bool(sensing)
        self._sim = SimulatedUser(spec, seed=seed)
        self.rate_hz, self.before, self.after = float(rate_hz), float(margin_before_s), float(margin_after_s)

    def record(self, cue: CueSpec, protocol: Protocol, attempt: int) -> RecordedClip:
        n = int(round((self.before + cue.duration_s + self.after) * self.rate_hz))
        t = np.arange(n) / self.rate_hz
        intent = protocol.twist(cue, t - self.before)
        source = {"simulated": True, "family": self.spec.family, "attempt": attempt, "sensing": self.sensing}
        if not self.sensing:
            x = self._sim.gesture(intent, 1.0 / self.rate_hz)
            return RecordedClip(t, x, np.ones((n, 21), np.float32), None, self.before, source)
        hand = self._sim.perform(t, intent, [(0, n)])
        x, conf = self._sense(hand.keypoints, hand.R_hand, cue.index, attempt)
        return RecordedClip(t, x, conf, None, self.before, source)

    def _sense(self, keypoints: np.ndarray, R_hand: np.ndarray, cue_index: int, attempt: int
               ) -> tuple[np.ndarray, np.ndarray]:
        """True hand (n, 21, 3) m, (n, 3, 3) -> triangulated (n, 21, 3) float32 (NaN = missed), conf (n, 21)."""
        from collect.synth.rig import default_rig
        from collect.synth.sensing import SensingSpec, sense_hand
        from collect.triangulation import triangulate

        cams = default_rig().cameras
        rng = np.random.default_rng([self.seed, self.spec.seed, 31, cue_index, attempt])
        spec = SensingSpec(fps=self.rate_hz)
        uv, conf = sense_hand(cams, keypoints, R_hand, spec, rng)
        tri = triangulate(cams, uv, conf)
        return tri.xyz.astype(np.float32), tri.conf.astype(np.float32)


class RecordingSource:
    """Clips cut from MCAP recordings of the cued session (the recorder's ``/cue`` events and ``/hand/keypoints``).

    ``paths``: the session recording first, then recordings of redo cues;
    a later recording's clip of a cue index replaces the earlier one.
    ``labels``: "cue" (the cue's commanded twist), "box" (the tracked box's
    twist, via :func:`annotate.derive.derive_recording`) or "auto" (box when
    ``/box/track`` has valid poses in most frames). The protocol comes from
    the first recording's ``protocol.json`` attachment unless given.
    """

    def __init__(self, paths: Sequence[str | Path], user: str | None = None, labels: str = "auto",
                 protocol: Protocol | None = None) -> None:
        if labels not in ("auto", "cue", "box"):
            raise DataError(f"labels must be auto, cue or box, got {labels!r}")
        if not paths:
            raise DataError("give at least one recording of the new-user session")
        from annotate.derive import session_user
        from collect import open_recording

        recs = [open_recording(p) for p in paths]
        self.user = session_user(recs[0], user)
        self.protocol = protocol or recs[0].protocol
        if self.protocol is None:
            raise DataError(f"{paths[0]} carries no protocol.json attachment; pass the protocol file")
        self.clips: dict[int, RecordedClip] = {}
        for rec in recs:
            self.clips |= _recording_clips(rec, self.user, labels)

    def record(self, cue: CueSpec, protocol: Protocol, attempt: int) -> RecordedClip:
        if cue.index not in self.clips:
            raise DataError(f"cue {cue.index} ({cue.label}) is not in the recordings; record it "
                            f"(the redo protocol lists it)")
        return self.clips[cue.index]


def _box_usable(rec) -> bool:
    from collect.streams import read_box_track

    bt = read_box_track(rec)
    return bt.t_ns.size > 0 and float(np.mean(bt.valid)) > 0.5


def _recording_clips(rec, user: str, labels: str) -> dict[int, RecordedClip]:
    """Cue index -> clip of one recording (see :class:`RecordingSource`)."""
    from annotate.clips import ClipConfig, clip_windows
    from annotate.resample import resample_keypoints
    from collect.streams import read_cues, read_hand3d

    src = {"recording": rec.content_hash(), "path": Path(rec.path).name}
    if labels == "box" or (labels == "auto" and _box_usable(rec)):
        from annotate.derive import DeriveConfig, derive_recording

        out = {}
        for c in derive_recording(rec.path, DeriveConfig(user=user)).clips:
            idx = int(c.source["cue_index"])
            out[idx] = RecordedClip(c.t, c.x, c.conf, c.y, float(c.source["cue_start_s"]), dict(src))
        return out
    t_h, xyz, conf = read_hand3d(rec)
    if t_h.size == 0:
        raise DataError(f"{rec.path}: no hand keypoints (/hand/keypoints is empty)")
    out = {}
    for w in clip_windows(read_cues(rec), ClipConfig()):
        x, conf_w, _ = resample_keypoints(t_h, xyz, conf, w.t_ns)
        t = (w.t_ns - w.t_ns[0]) * 1e-9
        out[w.index] = RecordedClip(t, x, conf_w, None, (w.start_ns - w.t_ns[0]) * 1e-9, dict(src))
    return out


def _to_clip(user: str, cue: CueSpec, protocol: Protocol, rc: RecordedClip, attempt: int) -> Clip:
    y = rc.y if rc.y is not None else cue_labels(protocol, cue, rc.t, rc.cue_start_s)
    src = dict(rc.source, cue_index=cue.index, cue_start_s=rc.cue_start_s, attempt=attempt,
               labels="box_twist" if rc.y is not None else "cue_twist")
    return Clip(f"{user}-{cue.index:03d}", user, cue.label, cue.motion.type, rc.x, rc.conf, y, rc.t, source=src)


@dataclass
class ContextResult:
    """What the flow did: the final verdict, the redo rounds, times (s) and where the context went."""

    user: str
    path: Path
    verdict: UserVerdict
    rounds: list[dict]
    session_s: float
    elapsed_s: float
    vet_s: list[float]
    clip_ids: list[str]
    still_to_redo: list[str]

    def to_dict(self) -> dict:
        v = self.verdict
        return {"user": self.user, "context": str(self.path), "status": v.status, "p_value": v.p_value,
                "log10_p": v.log10_p, "n_clips": len(self.clip_ids), "rounds": self.rounds,
                "session_s": self.session_s, "elapsed_s": self.elapsed_s, "vet_s": self.vet_s,
                "max_vet_s": max(self.vet_s), "messages": v.messages, "still_to_redo": self.still_to_redo,
                "redo_motions": {m.label: m.redo for m in v.motions if m.redo}, "excluded": v.excluded}


@dataclass(frozen=True)
class ContextConfig:
    """budget_s: session time (s) the flow may spend, redos included; max_rounds: redo rounds at most."""

    budget_s: float = 300.0
    max_rounds: int = 2
    vet: VetConfig = field(default_factory=VetConfig)

    def __post_init__(self) -> None:
        if not self.budget_s > 0 or self.max_rounds < 0:
            raise DataError("budget_s must be > 0 and max_rounds >= 0")


def _cue_cost(cue: CueSpec, protocol: Protocol) -> float:
    return protocol.countdown_s + cue.duration_s + cue.rest_s


def _vet(user: str, clips: dict[int, Clip], cfg: VetConfig) -> tuple[UserVerdict, float]:
    t0 = time.perf_counter()
    v = vet_user(user, [ClipInput(c.id, c.label, c.x) for c in clips.values()], RATE_HZ, cfg)
    return v, time.perf_counter() - t0


def _to_redo(v: UserVerdict, by_id: dict[str, int]) -> list[int]:
    """Cue indices to record again: clips vetting excluded and clips it names per motion."""
    return sorted({by_id[i] for i in list(v.excluded) + v.redo if i in by_id})


def _affordable(redo: list[int], cues: dict[int, CueSpec], protocol: Protocol, session: float,
                budget: float) -> tuple[list[int], float]:
    chosen = []
    for i in redo:
        cost = _cue_cost(cues[i], protocol)
        if session + cost <= budget:
            chosen.append(i)
            session += cost
    return chosen, session


def _record(source: ClipSource, protocol: Protocol, cues: Iterable[CueSpec], attempt: int,
            clips: dict[int, Clip], missing: dict[int, str]) -> None:
    """Record ``cues`` into ``clips`` (replacing earlier attempts); a cue the source cannot give goes to ``missing``."""
    for cue in cues:
        try:
            clips[cue.index] = _to_clip(source.user, cue, protocol, source.record(cue, protocol, attempt), attempt)
            missing.pop(cue.index, None)
        except DataError as e:
            missing[cue.index] = str(e)


def run_new_user(source: ClipSource, protocol: Protocol, out: str | Path, cfg: ContextConfig = ContextConfig(),
                 log: Callable[[str], None] = lambda s: None,
                 wrap: Callable[[Sequence[CueSpec]], Iterable[CueSpec]] | None = None) -> ContextResult:
    """Record every cue, vet, redo the named clips within the budget, write the context data set to ``out``.

    Clips still to redo at the end (budget or rounds spent, or a source that
    cannot record again) are listed in ``out/redo-protocol.json``, a protocol
    of just those cues (same indices) to record and merge.
    """
    t_start = time.perf_counter()
    check_out(Path(out), source.user)
    cues = {c.index: c for c in protocol.cues}
    clips: dict[int, Clip] = {}
    missing: dict[int, str] = {}
    _record(source, protocol, wrap(protocol.cues) if wrap else protocol.cues, 0, clips, missing)
    session = sum(_cue_cost(c, protocol) for c in protocol.cues)
    verdict, dt = _vet(source.user, clips, cfg.vet)
    vet_s, rounds = [dt], []
    log(f"recorded {len(clips)} clips ({session:.0f} s of session, {len(missing)} missing); vetting "
        f"{verdict.status} (p = {verdict.p_value:.2g}) in {dt:.2f} s")
    for k in range(1, cfg.max_rounds + 1):
        redo = sorted(set(_to_redo(verdict, {c.id: i for i, c in clips.items()})) | set(missing))
        chosen, session = _affordable(redo, cues, protocol, session, cfg.budget_s)
        if not chosen:
            log(f"no session time left for the {len(redo)} clip(s) to redo" if redo else "nothing to redo")
            break
        log(f"redo round {k}: " + ", ".join(f"cue {i} ({cues[i].label})" for i in chosen))
        _record(source, protocol, [cues[i] for i in chosen], k, clips, missing)
        verdict, dt = _vet(source.user, clips, cfg.vet)
        vet_s.append(dt)
        rounds.append({"round": k, "redone": [f"{source.user}-{i:03d}" for i in chosen],
                       "status": verdict.status, "p_value": verdict.p_value})
        log(f"  vetting {verdict.status} (p = {verdict.p_value:.2g}) in {dt:.2f} s")
    for i, why in missing.items():
        verdict.messages.append(f"cue {i} ({cues[i].label}) missing: {why}")
    path = write_context(out, clips, protocol, verdict, cfg.vet, session)
    left = sorted(set(_to_redo(verdict, {c.id: i for i, c in clips.items()})) | set(missing))
    write_redo_protocol(path, protocol, left)
    return ContextResult(source.user, path, verdict, rounds, session, time.perf_counter() - t_start, vet_s,
                         [c.id for c in clips.values()], [f"{source.user}-{i:03d}" for i in left])


def write_redo_protocol(root: Path, protocol: Protocol, indices: Sequence[int]) -> Path | None:
    """``root/redo-protocol.json``: the cues of ``indices`` (same indices, same timing); removed when empty."""
    path = root / "redo-protocol.json"
    if not indices:
        path.unlink(missing_ok=True)
        return None
    keep = set(indices)
    redo = Protocol(name=f"{protocol.name}-redo", cues=tuple(c for c in protocol.cues if c.index in keep),
                    lin_amplitude_m=protocol.lin_amplitude_m, ang_amplitude_rad=protocol.ang_amplitude_rad,
                    seed=protocol.seed, countdown_s=protocol.countdown_s, extra={"redo_of": protocol.name})
    redo.save(path)
    return path


def check_out(root: Path, user: str) -> None:
    """DataError when ``root`` holds a data set other than ``user``'s context (checked before recording)."""
    if (root / "manifest.json").exists():
        old = ClipDataset(root)
        if old.manifest.get("kind") != "context" or old.user_ids() not in ([], [user]):
            raise DataError(f"{root} already holds a data set that is not {user}'s context; "
                            f"choose another --out folder")


def write_context(out: str | Path, clips: dict[int, Clip], protocol: Protocol, verdict: UserVerdict,
                  vet_cfg: VetConfig, session_s: float) -> Path:
    """The context as a clip data set (one user) with its protocol and vetting file; returns the folder.

    Refuses (DataError) to write over a folder that holds another data set
    than a context of the same user.
    """
    root = Path(out)
    check_out(root, verdict.user)
    user = verdict.user
    facts = {"context": True, "protocol": protocol.name, "status": verdict.status, "p_value": verdict.p_value,
             "session_s": session_s}
    write_dataset(root, [clips[i] for i in sorted(clips)], users={user: facts}, rate_hz=RATE_HZ,
                  extra={"kind": "context"})
    protocol.save(root / "protocol.json")
    ds = ClipDataset(root)
    write_vetting(ds, VettingReport(str(root), vet_cfg, {user: verdict}, manifest_hash(ds),
                                    review_sha256=review_hash(ds)))
    return root


#: a context clip must see at least this share of its keypoints (an all-NaN clip tells the policy nothing)
MIN_SEEN_FRACTION = 0.25


def load_context(path: str | Path, user: str | None = None, accepted_only: bool = False) -> list[tuple]:
    """A context data set -> list of ``(x (n, 21, 3) float32 m, y (n, 6) float32)`` clips for ``OnlinePolicy``.

    ``user``: which user's clips (default: the only user; DataError when
    several). ``accepted_only``: refuse a context whose vetting did not accept the user.
    """
    ds = ClipDataset(path)
    users = ds.user_ids()
    if user is None:
        if len(users) != 1:
            raise DataError(f"{path} holds clips of {len(users)} users ({users[:5]}); name one with user=...")
        user = users[0]
    ids = ds.ids_of(user)
    if not ids:
        raise DataError(f"{path} has no clips of user {user!r}")
    if accepted_only:
        from quality.vetting import read_vetting

        vet = read_vetting(path) or {}
        status = vet.get("users", {}).get(user, {}).get("status")
        if status != "accepted":
            raise DataError(f"the context of {user} was not accepted by vetting (status {status}); record it again")
    clips = ds.clips(ids)  # each clip checked on load: finite, within the physical range (annotate.dataset)
    blind = [c.id for c in clips if np.mean(np.all(np.isfinite(c.x), axis=2)) < MIN_SEEN_FRACTION]
    if blind:
        raise DataError(f"{path}: {len(blind)} context clips hardly see the hand (under {MIN_SEEN_FRACTION:.0%} of "
                        f"keypoints), e.g. {blind[:3]}; record them again or reject them in `cchp annotate serve`")
    return [(c.x, c.y) for c in clips]
