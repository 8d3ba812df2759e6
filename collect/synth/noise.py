"""Human motion disturbances as deterministic functions of time: tremor, spasmodic jerks, drift.

Each process is drawn once from a seed and then evaluated at any times, so
that a whole clip (offline) and a step-by-step stream give the same values
for the same seed. Times are seconds; outputs are metres (positions),
radians (rotation vectors and finger angles), world frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cchp.core.errors import DataError

_CHUNK_S = 60.0  # jerk events are drawn per chunk of time, seeded by (seed, chunk)


@dataclass(frozen=True)
class DisturbanceSpec:
    """``tremor_hz`` in [8, 12]; ``tremor_m`` / ``tremor_rad`` amplitudes; ``jerk_rate_hz`` mean jerks a second,
    each ``jerk_m`` / ``jerk_rad`` large over ``jerk_s``; ``drift_m`` / ``drift_rad`` RMS slow drift with periods
    ``drift_period_s`` and longer."""

    tremor_hz: float = 10.0
    tremor_m: float = 0.001
    tremor_rad: float = 0.01
    jerk_rate_hz: float = 0.03
    jerk_m: float = 0.02
    jerk_rad: float = 0.15
    jerk_s: float = 0.18
    drift_m: float = 0.01
    drift_rad: float = 0.05
    drift_period_s: float = 40.0

    def __post_init__(self) -> None:
        if not 8.0 <= self.tremor_hz <= 12.0:
            raise DataError(f"tremor frequency {self.tremor_hz} Hz outside the physiological 8-12 Hz")
        vals = (self.tremor_m, self.tremor_rad, self.jerk_rate_hz, self.jerk_m, self.jerk_rad, self.drift_m,
                self.drift_rad)
        if min(vals) < 0 or not self.jerk_s > 0 or not self.drift_period_s > 0:
            raise DataError("disturbance amplitudes and rates must be >= 0, durations > 0")


class Disturbance:
    """Evaluate a user's disturbances: ``pos(t) (n, 3)`` m, ``rot(t) (n, 3)`` rad, ``fingers(t) (n, 5, 4)`` rad."""

    def __init__(self, spec: DisturbanceSpec, seed: int) -> None:
        self.spec = spec
        self.seed = int(seed)
        rng = np.random.default_rng([self.seed, 7])
        # tremor: 6 channels (3 pos, 3 rot), frequency wander +-0.4 Hz, amplitude modulation
        self._tr_phase = rng.uniform(0, 2 * np.pi, 6)
        self._tr_wander = rng.uniform(0.05, 0.2, 6), rng.uniform(0, 2 * np.pi, 6)
        self._tr_am = rng.uniform(0.05, 0.3, 6), rng.uniform(0, 2 * np.pi, 6)
        # drift and slow finger variation: 4 sinusoids per channel
        self._dr_f = rng.uniform(0.25, 1.0, (4, 6)) / spec.drift_period_s
        self._dr_ph = rng.uniform(0, 2 * np.pi, (4, 6))
        self._dr_a = rng.normal(0, 1, (4, 6)) / np.sqrt(2.0)  # RMS ~ 1 per channel
        self._fi_f = rng.uniform(0.05, 0.4, (3, 20))
        self._fi_ph = rng.uniform(0, 2 * np.pi, (3, 20))
        self._fi_a = rng.normal(0, 0.03, (3, 20))
        self._chunks: dict[int, tuple[np.ndarray, ...]] = {}

    def _tremor(self, t: np.ndarray) -> np.ndarray:
        s = self.spec
        wf, wph = self._tr_wander
        af, aph = self._tr_am
        # frequency wander of 0.4 Hz integrates to a phase term 0.4 / wf * sin(...)
        phase = (2 * np.pi * s.tremor_hz * t[:, None] + self._tr_phase
                 + 0.4 / wf * np.sin(2 * np.pi * wf * t[:, None] + wph))
        amp = 1.0 + 0.4 * np.sin(2 * np.pi * af * t[:, None] + aph)
        return amp * np.sin(phase) * np.array([s.tremor_m] * 3 + [s.tremor_rad] * 3)

    def _drift(self, t: np.ndarray) -> np.ndarray:
        s = self.spec
        x = np.einsum("kc,nkc->nc", self._dr_a, np.sin(2 * np.pi * self._dr_f * t[:, None, None] + self._dr_ph))
        return x * np.array([s.drift_m] * 3 + [s.drift_rad] * 3)

    def _events(self, chunk: int) -> tuple[np.ndarray, ...]:
        if chunk not in self._chunks:
            s = self.spec
            rng = np.random.default_rng([self.seed, 11, chunk + (1 << 20)])
            k = rng.poisson(s.jerk_rate_hz * _CHUNK_S)
            times = chunk * _CHUNK_S + rng.uniform(0, _CHUNK_S, k)
            dirs = rng.normal(size=(k, 6))
            dirs[:, :3] /= np.linalg.norm(dirs[:, :3], axis=1, keepdims=True)
            dirs[:, 3:] /= np.linalg.norm(dirs[:, 3:], axis=1, keepdims=True)
            amps = rng.uniform(0.5, 1.5, (k, 1)) * np.array([s.jerk_m] * 3 + [s.jerk_rad] * 3)
            durs = s.jerk_s * rng.uniform(0.7, 1.3, k)
            self._chunks[chunk] = (times, dirs * amps, durs)
        return self._chunks[chunk]

    def _jerks(self, t: np.ndarray) -> np.ndarray:
        out = np.zeros((t.size, 6))
        if self.spec.jerk_rate_hz == 0 or t.size == 0:
            return out
        first = int(np.floor((t.min() - 1.0) / _CHUNK_S))
        last = int(np.floor(t.max() / _CHUNK_S))
        for chunk in range(first, last + 1):
            for te, vec, d in zip(*self._events(chunk)):
                s = (t - te) / d
                inside = (s > 0) & (s < 1)
                if inside.any():  # out and back: sin^2 bump of the displacement
                    out[inside] += np.sin(np.pi * s[inside])[:, None] ** 2 * vec
        return out

    def pose(self, t: np.ndarray) -> np.ndarray:
        """(n,) s -> (n, 6): position (m) and rotation-vector (rad) offsets, world frame."""
        t = np.asarray(t, dtype=float).ravel()
        return self._tremor(t) + self._drift(t) + self._jerks(t)

    def fingers(self, t: np.ndarray) -> np.ndarray:
        """(n,) s -> (n, 5, 4) finger angle offsets, rad (slow variation plus tremor)."""
        t = np.asarray(t, dtype=float).ravel()
        slow = np.einsum("kc,nkc->nc", self._fi_a, np.sin(2 * np.pi * self._fi_f * t[:, None, None] + self._fi_ph))
        trem = 0.3 * self.spec.tremor_rad * np.sin(2 * np.pi * self.spec.tremor_hz * t[:, None] + self._fi_ph[0])
        return (slow + trem).reshape(-1, 5, 4)
