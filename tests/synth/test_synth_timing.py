"""The generator's timing conventions: hand and box poses are the continuous motions at the frame times.

The hand reads the intent ``lag`` late, the box follows it ``lag + delay``
late; neither may carry a half-sample offset from its integration rule or a
rounded return onset, so that the box's motion trails the hand's by exactly
the handler's delay. Pointing hands sweep at a bounded speed.
"""

from __future__ import annotations

import numpy as np

from collect.protocol import Protocol, default_protocol
from collect.synth import SimulatedUser, UserSpec
from collect.synth.handler import HandlerSpec, _lowpass, box_motion
from collect.synth.motions import session_timeline
from collect.synth.noise import DisturbanceSpec
from collect.synth.rig import BOX_HOME
from collect.synth.styles import POINT_EXTEND_RATE, POINT_TURN_RATE, hand_command

DT = 1 / 30
QUIET = DisturbanceSpec(tremor_m=0.0, tremor_rad=0.0, jerk_rate_hz=0.0, drift_m=0.0, drift_rad=0.0)


def _min_jerk_position(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def _translation_protocol(n: int = 2) -> Protocol:
    p = default_protocol(seed=0)
    cues = tuple(c for c in p.cues if c.motion.type == 1 and np.any(c.motion.direction()[:3]))[:n]
    return Protocol(name="translations", cues=cues, lin_amplitude_m=p.lin_amplitude_m,
                    ang_amplitude_rad=p.ang_amplitude_rad, seed=p.seed, countdown_s=p.countdown_s)


def test_first_order_lag_delays_a_ramp_by_tau_exactly():
    tau = 0.12
    t = np.arange(300) * DT
    y = _lowpass(t[:, None].copy(), DT, tau)[:, 0]
    # after the transient the output is the ramp tau late (a discrete filter with a hold would add dt / 2)
    np.testing.assert_allclose(y[200:], t[200:] - tau, atol=1e-9)


def test_mimic_hand_is_the_exact_integral_of_the_late_intent():
    p = _translation_protocol(1)
    tl = session_timeline(p)
    spec = UserSpec(id="U01", family="mimic", lag_s=0.2, disturbance=QUIET)
    hand = SimulatedUser(spec, seed=0).perform(tl.t, tl.intent)
    w = tl.cues[0]
    amp = p.lin_amplitude_m * w.cue.motion.direction()[:3]
    expected = (_min_jerk_position((tl.t - 0.2 - w.start_s) / w.cue.duration_s)
                - _min_jerk_position((tl.t - 0.2 - w.return_start_s) / (w.return_end_s - w.return_start_s)))
    # an inclusive running sum would put the wrist half a sample early: ~1 mm off at mid-motion
    np.testing.assert_allclose(hand.wrist - hand.wrist[0], expected[:, None] * amp, atol=5e-5)


def test_box_return_starts_at_its_exact_time():
    p = _translation_protocol(2)
    tl = session_timeline(p)
    spec = HandlerSpec(delay_s=0.217, tau_s=0.01, gain_sd=0.0, wobble_lin=0.0, wobble_ang=0.0)
    lag = 0.13
    box = box_motion(tl, spec, lag, np.random.default_rng(0))
    late = lag + spec.delay_s
    for w in tl.cues:
        r0, r1 = w.return_start_s + late, w.return_end_s + late
        k_start = int(np.searchsorted(tl.t, r0 - 0.15))
        p_start = box.position[k_start]
        inside = (tl.t >= r0 - 0.15) & (tl.t <= r1 + 0.1)
        model = BOX_HOME + (p_start - BOX_HOME) * (1 - _min_jerk_position((tl.t[inside] - r0) / (r1 - r0)))[:, None]
        # a return started on the next frame after r0 is up to ~8 mm off mid-return
        np.testing.assert_allclose(box.position[inside], model, atol=2e-4)


def test_box_motion_trails_the_hand_by_the_handler_delay():
    p = _translation_protocol(2)
    tl = session_timeline(p)
    user = UserSpec(id="U01", family="mimic", lag_s=0.1, disturbance=QUIET)
    hand = SimulatedUser(user, seed=0).perform(tl.t, tl.intent)
    spec = HandlerSpec(delay_s=0.25, tau_s=0.01, gain_sd=0.0, wobble_lin=0.0, wobble_ang=0.0)
    box = box_motion(tl, spec, user.lag_s, np.random.default_rng(0))
    hand_d = hand.wrist - hand.wrist[0]
    box_d = box.position - box.position[0]
    shifts = np.arange(0.20, 0.30, 0.001)
    err = [np.abs(np.stack([np.interp(tl.t - s, tl.t, hand_d[:, k]) for k in range(3)], 1) - box_d).max()
           for s in shifts]
    best = shifts[int(np.argmin(err))]
    # tau = 10 ms on the followed part; the returns are exact: within 0.1 frame of delay + tau / 2
    assert abs(best - 0.25) < 0.012 + 0.1 * DT


def test_pointing_finger_sweeps_at_a_bounded_rate():
    p = _translation_protocol(2)
    tl = session_timeline(p)
    user = UserSpec(id="U01", family="pointing", lag_s=0.1, disturbance=QUIET)
    hand = SimulatedUser(user, seed=0).perform(tl.t, tl.intent)
    step = np.linalg.norm(np.diff(hand.keypoints, axis=0), axis=-1).max()
    # the fast returns home (0.25 m/s) used to swing the index tip ~10 cm in a frame
    assert step < 0.05
    # the rate limit holds the turn and the extension; it leaves a slow command alone
    c = np.zeros((200, 6))
    c[:, 1] = np.linspace(0.0, 0.3, 200)
    kw = dict(gain_lin=1.0, rate_k_s=1.0, d0=np.array([1.0, 0.0, 0.0]), lateral=np.array([0.0, -1.0, 0.0]))
    fast = hand_command("pointing", c, np.zeros_like(c), dt=np.full(200, DT), **kw)
    free = hand_command("pointing", c, np.zeros_like(c), **kw)
    turn = np.linalg.norm(np.diff(fast.theta, axis=0), axis=1)
    assert turn.max() <= POINT_TURN_RATE * DT + 1e-12
    ext = np.abs(np.diff(fast.fingers[:, 1, 1], axis=0)) / 1.35
    assert ext.max() <= POINT_EXTEND_RATE * DT + 1e-12
    assert np.allclose(fast.theta[-1], free.theta[-1]) and fast.state.shape == (4,)
    slow = hand_command("pointing", c / 20, np.zeros_like(c), dt=np.full(200, DT), **kw)
    np.testing.assert_allclose(slow.theta, hand_command("pointing", c / 20, np.zeros_like(c), **kw).theta)


def test_online_pointing_continues_from_its_state():
    user = UserSpec(id="U01", family="pointing", lag_s=0.0, disturbance=QUIET, consistency=1.0)
    tl = session_timeline(_translation_protocol(2))
    stream = SimulatedUser(user, seed=0).stream(DT)
    out = np.stack([stream.step(u) for u in tl.intent])
    assert np.linalg.norm(np.diff(out, axis=0), axis=-1).max() < 0.05
