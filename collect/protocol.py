"""Motion labels and the cue protocol shared by capture, synthesis and the new-user flow.

A motion label is one or two signed components of ``tx ty tz rx ry rz``
(``tx+``, ``ry-``, ``tx+ry-``). Type 1 has one component (one axis of
translation or rotation), type 2 one translation and one rotation.

The cue's commanded twist follows a minimum-jerk displacement profile: over a
cue of duration ``T`` the box moves ``A`` along each component with velocity
``v(t) = A / T * 30 s^2 (1 - s)^2`` where ``s = t / T`` (peak ``1.875 A / T``).
Units: metres and radians for amplitudes, seconds, m/s and rad/s.
"""

from __future__ import annotations

import json
import random
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from cchp.core.errors import DataError
from cchp.core.files import atomic_write_bytes, read_json

AXES: tuple[str, ...] = ("tx", "ty", "tz", "rx", "ry", "rz")


@dataclass(frozen=True)
class Motion:
    """A signed motion: ``components`` is a tuple of ``(axis_index, sign)`` with sign +-1."""

    components: tuple[tuple[int, int], ...]

    def __post_init__(self) -> None:
        axes = [a for a, _ in self.components]
        if not 1 <= len(axes) <= 2 or len(set(axes)) != len(axes):
            raise DataError(f"a motion has one or two distinct components, got {self.components}")
        if len(axes) == 2 and not (axes[0] < 3 <= axes[1]):
            raise DataError("a two-component motion is one translation then one rotation (e.g. 'tx+ry-')")
        if any(s not in (-1, 1) for _, s in self.components):
            raise DataError("component signs are +1 or -1")

    @classmethod
    def parse(cls, label: str) -> "Motion":
        """Parse ``'tx+'``, ``'ry-'`` or ``'tx+ry-'``; raises DataError with the accepted form."""
        text = label.strip()
        if len(text) not in (3, 6):
            raise DataError(f"bad motion label {label!r}: expected e.g. 'tx+', 'ry-' or 'tx+ry-'")
        comps = []
        for i in range(0, len(text), 3):
            axis, sign = text[i:i + 2], text[i + 2]
            if axis not in AXES or sign not in "+-":
                raise DataError(f"bad motion label {label!r}: components are tx ty tz rx ry rz with + or -")
            comps.append((AXES.index(axis), 1 if sign == "+" else -1))
        return cls(tuple(sorted(comps)))

    @property
    def label(self) -> str:
        return "".join(AXES[a] + ("+" if s > 0 else "-") for a, s in self.components)

    @property
    def type(self) -> int:
        return len(self.components)

    def direction(self) -> np.ndarray:
        """(6,) float64 vector of component signs (0 elsewhere), order vx vy vz wx wy wz."""
        d = np.zeros(6)
        for a, s in self.components:
            d[a] = s
        return d


def all_type1() -> list[Motion]:
    """The 12 signed single-axis motions."""
    return [Motion(((a, s),)) for a in range(6) for s in (1, -1)]


def all_type2() -> list[Motion]:
    """The 36 signed (translation, rotation) pairs."""
    return [Motion(((a, s), (b, r))) for a in range(3) for s in (1, -1) for b in range(3, 6) for r in (1, -1)]


def min_jerk_velocity(s: np.ndarray) -> np.ndarray:
    """Normalised minimum-jerk velocity ``30 s^2 (1-s)^2`` on s in [0, 1] (0 outside); integrates to 1."""
    s = np.asarray(s, dtype=float)
    v = 30.0 * s**2 * (1.0 - s) ** 2
    return np.where((s >= 0) & (s <= 1), v, 0.0)


@dataclass(frozen=True)
class CueSpec:
    """One cued clip: ``label`` performed for ``duration_s`` then ``rest_s`` of rest."""

    index: int
    label: str
    duration_s: float = 5.0
    rest_s: float = 2.0

    def __post_init__(self) -> None:
        Motion.parse(self.label)
        if not (self.duration_s > 0 and self.rest_s >= 0):
            raise DataError(f"cue {self.index}: duration must be > 0 and rest >= 0")

    @property
    def motion(self) -> Motion:
        return Motion.parse(self.label)


@dataclass(frozen=True)
class Protocol:
    """An ordered list of cues plus the motion amplitudes the cue display shows.

    ``lin_amplitude_m`` / ``ang_amplitude_rad``: total displacement per cue
    along each commanded component.
    """

    name: str
    cues: tuple[CueSpec, ...]
    lin_amplitude_m: float = 0.20
    ang_amplitude_rad: float = float(np.deg2rad(60.0))
    seed: int = 0
    countdown_s: float = 1.0
    extra: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.cues:
            raise DataError(f"protocol {self.name!r} has no cues")

    def twist(self, cue: CueSpec, t: np.ndarray) -> np.ndarray:
        """Commanded twist (n, 6) [m/s, rad/s], world frame, at times ``t`` (s) since the cue start."""
        return cue_twist(cue.motion, t, cue.duration_s, self.lin_amplitude_m, self.ang_amplitude_rad)

    @property
    def total_s(self) -> float:
        return sum(c.duration_s + c.rest_s + self.countdown_s for c in self.cues)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["format"], d["version"] = "cchp.protocol", 1
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Protocol":
        try:
            if d.get("format") != "cchp.protocol":
                raise DataError("not a protocol file (format must be 'cchp.protocol')")
            cues = tuple(CueSpec(**c) for c in d["cues"])
            keys = ("name", "lin_amplitude_m", "ang_amplitude_rad", "seed", "countdown_s", "extra")
            return cls(cues=cues, **{k: d[k] for k in keys if k in d})
        except (KeyError, TypeError) as e:
            raise DataError(f"malformed protocol: {e}") from e

    def save(self, path: str | Path) -> None:
        atomic_write_bytes(path, json.dumps(self.to_dict(), indent=2).encode())

    @classmethod
    def load(cls, path: str | Path) -> "Protocol":
        return cls.from_dict(read_json(path, "protocol"))


def cue_twist(motion: Motion, t: np.ndarray, duration_s: float, lin_amplitude_m: float,
              ang_amplitude_rad: float) -> np.ndarray:
    """Minimum-jerk commanded twist (n, 6) [m/s, rad/s] of ``motion`` at times ``t`` (s, from cue start)."""
    t = np.asarray(t, dtype=float)
    amp = np.array([lin_amplitude_m] * 3 + [ang_amplitude_rad] * 3)
    speed = min_jerk_velocity(t / duration_s) / duration_s
    return speed[:, None] * (motion.direction() * amp)[None, :]


def default_protocol(seed: int = 0, duration_s: float = 5.0, rest_s: float = 2.0) -> Protocol:
    """The paper's appendix layout: 72 clips, 24 of type 1 and 48 of type 2, seeded random order.

    Type 1: each of the 12 signed axes twice. Type 2: each of the 36
    (translation, rotation) pairs once, plus 12 of them (seeded) a second
    time, so that an even train/test split can put half of the type-2 test
    clips on motions that also appear in train (appendix B).
    """
    rng = random.Random(seed)
    t2 = all_type2()
    repeats = rng.sample(t2, 12)
    motions = all_type1() * 2 + t2 + repeats
    rng.shuffle(motions)
    cues = tuple(CueSpec(i, m.label, duration_s, rest_s) for i, m in enumerate(motions))
    return Protocol(name="paper-72", cues=cues, seed=seed)
