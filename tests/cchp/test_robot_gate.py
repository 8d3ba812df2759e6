"""The receiver's decisions (:class:`LinkGate`) on a simulated clock: its own limits, its own deadman, one
session at a time, no replays; and a fuzz of 12,000 mutated datagrams through the gate and 10,000 through a
real socket, in which nothing with a bad checksum or beyond the limits is commanded and the deadman holds."""

from __future__ import annotations

import math
import random
import socket
import struct
import threading
import time
import zlib

import pytest

from cchp.robot.datagram import TwistDatagram, encode
from cchp.robot.udp import (GEN3_MAX_ANGULAR_RAD_S, GEN3_MAX_LINEAR_M_S, LimitsError, LinkGate, ReceiverLimits,
                            TwistReceiver)
from cchp.policy.safety import KINOVA_MAX_ANG_RAD_S, KINOVA_MAX_LIN_M_S

MOVE = (0.05, 0.0, -0.02, 0.0, 0.1, 0.0)
ZERO = (0.0,) * 6
DT = 1 / 30


def raw(seq, twist=MOVE, session=7, flags=0, max_age_us=100_000, crc=True) -> bytes:
    """A datagram packed by hand from docs/robot-link.md's table (not by the module under test)."""
    body = struct.pack("<4sBBHIIqq6fI", b"CCHP", 2, flags, 0, seq % 2**32, session, 0, 0, *twist, max_age_us)
    return body + struct.pack("<I", zlib.crc32(body) if crc else zlib.crc32(body) ^ 1)


def test_the_receivers_defaults_are_the_gen3s_limits():
    assert (GEN3_MAX_LINEAR_M_S, GEN3_MAX_ANGULAR_RAD_S) == (KINOVA_MAX_LIN_M_S, KINOVA_MAX_ANG_RAD_S)
    lim = ReceiverLimits()
    assert (lim.max_linear, lim.max_angular, lim.deadman_s) == (0.5, 1.74, 0.2)
    for bad in (dict(max_linear=0), dict(max_angular=math.inf), dict(deadman_s=5.0), dict(deadman_s=math.nan)):
        with pytest.raises(LimitsError):
            ReceiverLimits(**bad)


@pytest.mark.parametrize("speed", [0.6, 100.0, 1e30])
def test_a_twist_beyond_the_limits_stops_the_arm_and_ends_the_session(speed):
    g = LinkGate()
    assert g.take(raw(0), 0.0) == (pytest.approx(MOVE), g.stats.last)
    assert g.take(raw(1, (speed, 0, 0, 0, 0, 0)), DT) == (ZERO, None) and g.stats.why == "over_limit"
    assert g.stats.over_limit == 1 and not g.stats.moving
    assert g.take(raw(2), 2 * DT) is None and g.stats.foreign == 1  # the session is over, the arm stays still
    assert g.take(raw(0, session=8), 3 * DT)[0] == pytest.approx(MOVE)  # a new session may drive it


def test_the_norm_is_limited_and_float32_rounding_at_the_limit_passes():
    g = LinkGate(ReceiverLimits(max_linear=0.25, max_angular=0.8))
    assert g.take(raw(0, (0.25, 0, 0, 0, 0, 0.8)), 0.0) is not None
    assert g.take(raw(1, (0.2, 0.2, 0, 0, 0, 0)), DT) == (ZERO, None)  # |v| 0.28 > 0.25, each part below


def test_a_duplicate_of_the_newest_is_not_commanded():
    g = LinkGate()
    g.take(raw(5), 0.0)
    assert g.take(raw(5, (0.1, 0, 0, 0, 0, 0)), 0.01) is None and g.take(raw(4), 0.02) is None
    assert g.stats.stale == 2 and g.stats.received == 1


def test_a_datagram_may_shorten_the_deadman_never_lengthen_it():
    for max_age_us, stops_after in ((2**32 - 1, 0.2), (50_000, 0.05)):
        g = LinkGate()
        g.take(raw(0, max_age_us=max_age_us), 0.0)
        t = 0.0
        while g.tick(t) is None:
            t += 0.001
        assert t == pytest.approx(stops_after, abs=0.0015) and g.stats.deadman_stops == 1


def test_a_far_ahead_sequence_number_does_not_lock_the_sender_out():
    g = LinkGate()
    for i in range(5):
        g.take(raw(i), i * DT)
    assert g.take(raw(2**30), 5 * DT) is None and g.stats.stale == 1
    assert g.take(raw(5, (0.01, 0, 0, 0, 0, 0)), 6 * DT)[0][0] == pytest.approx(0.01)
    # after a second's silence the same session may resume up to 1000 + 1000/s ahead, not 2^30
    assert g.take(raw(2**30), 40 * DT) is None and g.take(raw(1500), 41 * DT) is not None


def test_a_restarted_sender_takes_the_link_once_the_old_session_is_silent_or_stopped():
    g = LinkGate()
    g.take(raw(100, session=1), 0.0)
    assert g.take(raw(0, session=2), 0.05) is None and g.stats.foreign == 1  # the old one is live
    assert g.tick(0.15) == (ZERO, None)  # its deadman (0.1 s)
    assert g.take(raw(1, session=2), 0.16)[0] == pytest.approx(MOVE) and g.stats.received == 2
    assert g.take(raw(101, session=1), 0.17) is None  # the old session never comes back (a replay, a stray)
    g.take(raw(2, ZERO, session=2, flags=1), 0.2)  # stop: the link is free at once
    assert g.take(raw(0, session=3), 0.21)[0] == pytest.approx(MOVE)


def test_zero_twists_hold_the_link():
    g = LinkGate()
    g.take(raw(0, ZERO, session=1), 0.0)  # cchp live waiting for a hand: zero twists, not stop
    assert g.take(raw(0, session=2), 0.05) is None and g.stats.foreign == 1


def _mutations(rng: random.Random, valid: list[bytes]):
    """(bytes, kind) of one mutated datagram: bit flips, truncations, extensions, field swaps (each with the
    checksum left or recomputed), replays, and well-checksummed datagrams beyond the limits, far ahead or
    of a stranger's session."""
    base = bytearray(rng.choice(valid))
    seq, session = struct.unpack_from("<II", base, 8)
    kind = rng.choice(["flip", "flip_recrc", "truncate", "extend", "swap", "swap_recrc", "replay", "over",
                       "ahead", "foreign"])
    if kind == "replay":
        return bytes(base), kind
    if kind == "over":  # the session's next datagram, beyond the limits
        seq, session = struct.unpack_from("<II", valid[-1], 8)
        v = rng.choice([0.51, 2.0, 100.0, 1e30])
        return raw(seq + 1, (v, 0, 0, 0, 0, 0) if rng.random() < 0.5 else (0, 0, 0, 0, 0, v * 4), session), kind
    if kind == "ahead":
        return raw(seq + rng.randint(2**20, 2**31), session=session), kind
    if kind == "foreign":
        return raw(rng.randrange(2**32), session=rng.randint(2**16, 2**32 - 1)), kind
    if kind == "truncate":
        return bytes(base[:rng.randrange(64)]), kind
    if kind == "extend":
        return bytes(base) + bytes(rng.randrange(256) for _ in range(rng.randint(1, 8))), kind
    if kind.startswith("flip"):
        for _ in range(rng.randint(1, 8)):
            base[rng.randrange(64)] ^= 1 << rng.randrange(8)
    else:
        a, b = rng.sample([8, 12, 16, 24, 32, 36, 40, 44, 48, 52, 56], 2)
        n = 4 if max(a, b) >= 32 or rng.random() < 0.5 else 8
        base[a:a + n], base[b:b + n] = base[b:b + n], base[a:a + n]
    if kind.endswith("recrc"):
        struct.pack_into("<I", base, 60, zlib.crc32(bytes(base[:60])))
    return bytes(base), kind


def _checksum_ok(data: bytes) -> bool:
    return len(data) == 64 and struct.unpack_from("<I", data, 60)[0] == zlib.crc32(data[:60])


def _within(twist, lim: ReceiverLimits) -> bool:
    return math.hypot(*twist[:3]) <= lim.max_linear * 1.000001 and math.hypot(*twist[3:]) <= lim.max_angular * 1.000001


def test_fuzz_the_gate_with_12000_mutated_datagrams():
    rng, lim = random.Random(31), ReceiverLimits()
    g, t, seq, session, valid, commanded = LinkGate(lim), 0.0, 0, 7, [], set()
    last_twist, last_accept, deadman, mutated, restart = ZERO, -1.0, 0.1, 0, False

    def apply(out, data):
        nonlocal last_twist, last_accept, deadman
        if out is None:
            return
        twist, d = out
        if any(twist):  # what moves the arm: a good checksum, inside the limits, its own, never twice
            assert d is not None and _checksum_ok(data) and _within(twist, lim) and twist == d.twist
            assert (d.session, d.seq) not in commanded
            commanded.add((d.session, d.seq))
        last_twist = twist
        if d is not None:
            last_accept, deadman = t, min(lim.deadman_s, d.max_age_s)

    while mutated < 12_000:
        twist = tuple(rng.uniform(-0.3, 0.3) for _ in range(3)) + tuple(rng.uniform(-1.0, 1.0) for _ in range(3))
        valid.append(raw(seq, twist, session, max_age_us=rng.choice([50_000, 100_000, 200_000, 2**32 - 1])))
        data, seq = valid[-1], seq + 1
        for _ in range(rng.randint(0, 4)):
            apply(g.tick(t), None)
            over = g.stats.over_limit
            m, kind = _mutations(rng, valid[-50:])
            apply(g.take(m, t), m)
            mutated += 1
            restart = restart or g.stats.over_limit > over  # that ended the session: a real sender stops
        apply(g.take(data, t), data)
        step = DT if rng.random() > 0.02 else rng.uniform(0.05, 0.5)  # now and then a silence
        for t in [t + k * 0.005 for k in range(1, int(step / 0.005) + 1)]:
            apply(g.tick(t), None)
            assert not any(last_twist) or t - last_accept <= deadman + 1e-9  # the deadman holds
        if restart or rng.random() < 0.01:  # the sender restarts now and then: a new session
            seq, session, restart, valid = 0, rng.randint(1, 2**32 - 1), False, valid[-5:]
    st = g.stats
    assert st.bad_checksum > 2000 and st.malformed > st.bad_checksum and st.over_limit > 50  # every kind met
    assert st.stale > 500 and st.foreign > 1000 and st.deadman_stops > 30 and st.received > 2000


def test_fuzz_a_real_receiver_with_10000_mutated_datagrams():
    rng, sent_ok = random.Random(310), {}
    log, lock = [], threading.Lock()

    def arm(twist, d):
        with lock:
            log.append((time.monotonic(), tuple(twist), d))

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    with TwistReceiver(arm) as rx:
        valid, session = [], 7
        for i in range(2500):
            d = TwistDatagram(i, time.time_ns(), time.time_ns(), tuple(rng.uniform(-0.2, 0.2) for _ in range(6)),
                              session=session)
            valid.append(encode(d))
            kinds = set()
            for m, kind in [(valid[-1], "valid")] + [_mutations(rng, valid[-50:]) for _ in range(4)]:
                sock.sendto(m, ("127.0.0.1", rx.port))
                kinds.add(kind)
                if _checksum_ok(m):  # what may move the arm if it is within the limits
                    seq, session_, *twist = struct.unpack_from("<II16x6f", m, 8)
                    sent_ok.setdefault((session_, seq, tuple(twist)), m)
            if "over" in kinds:  # that ends the session: the sender starts a new one
                session, valid = session + 1, []
            time.sleep(0.001)
        time.sleep(0.5)
        with lock:
            moves = [(t, tw, d) for t, tw, d in log if any(tw)]
            end = log[-1]
    sock.close()
    assert len(moves) > 200 and rx.stats.malformed > 1000 and rx.stats.over_limit > 50
    keys = [(d.session, d.seq) for _, _, d in moves]
    assert len(set(keys)) == len(keys)  # never twice
    assert all((d.session, d.seq, tw) in sent_ok and _within(tw, ReceiverLimits()) for _, tw, d in moves)
    assert end[1] == ZERO and rx.stats.deadman_stops >= 1  # silence ends at a standstill
