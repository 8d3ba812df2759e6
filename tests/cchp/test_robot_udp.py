"""The robot link: the datagram's layout, and the reference receiver's deadman (zero twist within 0.25 s)."""

from __future__ import annotations

import math
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
import zlib

import pytest

from cchp.robot.datagram import SIZE, BadDatagram, TwistDatagram, decode, encode
from cchp.robot.udp import TwistReceiver, TwistSender, parse_udp_url

pytestmark = pytest.mark.realtime  # paced by the wall clock: no other test runs beside it (tests/conftest.py)

MOVE = (0.05, 0.0, -0.02, 0.0, 0.1, 0.0)


class Arm:
    """Records what the receiver commands, with the time of each command."""

    def __init__(self) -> None:
        self.log: list[tuple[float, tuple]] = []
        self.lock = threading.Lock()

    def __call__(self, twist, datagram) -> None:
        with self.lock:
            self.log.append((time.monotonic(), tuple(twist)))

    def last(self) -> tuple:
        with self.lock:
            return self.log[-1][1] if self.log else None

    def first_zero_after(self, t: float) -> float | None:
        with self.lock:
            return next((ts for ts, tw in self.log if ts >= t and not any(tw)), None)


def test_the_datagram_is_64_bytes_little_endian_and_round_trips():
    d = TwistDatagram(7, 1_700_000_000_123_456_789, 1_700_000_000_200_000_000, MOVE, frozenset({"limited"}), 0.1,
                      session=0xDEADBEEF)
    raw = encode(d)
    assert len(raw) == SIZE == 64 and raw[:4] == b"CCHP" and raw[4] == 2 and raw[5] == 1 << 4
    assert struct.unpack_from("<I", raw, 8)[0] == 7 and struct.unpack_from("<I", raw, 12)[0] == 0xDEADBEEF
    assert struct.unpack_from("<q", raw, 16)[0] == d.capture_ns and struct.unpack_from("<I", raw, 56)[0] == 100_000
    assert struct.unpack_from("<I", raw, 60)[0] == zlib.crc32(raw[:60])
    back = decode(raw)
    assert back.seq == 7 and back.flags == {"limited"} and back.max_age_s == 0.1 and back.session == 0xDEADBEEF
    assert back.twist == pytest.approx(MOVE, abs=1e-7)


def _recrc(raw: bytearray) -> bytes:
    struct.pack_into("<I", raw, 60, zlib.crc32(bytes(raw[:60])))
    return bytes(raw)


@pytest.mark.parametrize("damage, reason", [
    ("short", "size"), ("long", "size"), ("magic", "magic"), ("version1", "version"), ("flip", "checksum"),
    ("sign", "checksum"), ("reserved", "reserved"), ("flags", "flags"), ("session0", "session"),
    ("nan", "not_finite"), ("stop_moving", "stop_moving"), ("age0", "max_age")])
def test_malformed_datagrams_are_refused_with_their_reason(damage, reason):
    raw = bytearray(encode(TwistDatagram(1, 0, 0, MOVE)))
    if damage == "short":
        raw = raw[:-1]
    elif damage == "long":
        raw += b"\0"
    elif damage == "magic":
        raw[0:4] = b"XXXX"
    elif damage == "version1":
        raw[4] = 1
    elif damage == "flip":
        raw[33] ^= 0x10
    elif damage == "sign":  # vx 0.05 -> -0.05: what a bit flip did to a version 1 datagram
        raw[35] ^= 0x80
    else:  # well-formed checksums over bad content (a sender's bug)
        if damage == "reserved":
            raw[6] = 1
        elif damage == "flags":
            raw[5] = 0x80
        elif damage == "session0":
            struct.pack_into("<I", raw, 12, 0)
        elif damage == "nan":
            struct.pack_into("<f", raw, 32, math.nan)
        elif damage == "stop_moving":
            raw[5] = 1
        elif damage == "age0":
            struct.pack_into("<I", raw, 56, 0)
        raw = bytearray(_recrc(raw))
    with pytest.raises(BadDatagram) as e:
        decode(bytes(raw))
    assert e.value.reason == reason


def test_encode_refuses_what_must_never_be_sent():
    for bad in (TwistDatagram(0, 0, 0, (math.nan,) * 6), TwistDatagram(0, 0, 0, MOVE, frozenset({"stop"})),
                TwistDatagram(0, 0, 0, MOVE, frozenset({"jump"})), TwistDatagram(0, 0, 0, MOVE, max_age_s=1e9),
                TwistDatagram(0, 0, 0, MOVE, max_age_s=0.0), TwistDatagram(0, 0, 0, MOVE, session=0),
                TwistDatagram(0, 0, 0, (1e39, 0, 0, 0, 0, 0))):
        with pytest.raises(ValueError):
            encode(bad)


def test_addresses():
    assert parse_udp_url("udp://192.0.2.7:9870") == ("192.0.2.7", 9870)
    assert parse_udp_url("udp://[::1]:9870") == ("::1", 9870)
    for bad in ("tcp://a:1", "udp://host", "udp://h:0", "udp://:80"):
        with pytest.raises(ValueError):
            parse_udp_url(bad)


def test_twists_reach_the_arm_and_the_deadman_stops_it_within_a_quarter_second():
    arm = Arm()
    with TwistReceiver(arm) as rx, TwistSender("127.0.0.1", rx.port) as tx:
        for _ in range(20):
            tx.send(MOVE, time.time_ns())
            silent = time.monotonic()  # the last datagram
            time.sleep(1 / 60)
        time.sleep(0.02)
        assert arm.last() == pytest.approx(MOVE, abs=1e-7) and rx.stats.received == 20
        time.sleep(0.4)
        stopped = arm.first_zero_after(silent)
        assert stopped is not None and 0.09 <= stopped - silent <= 0.25
        assert rx.stats.deadman_stops == 1


def test_garbage_and_stale_datagrams_do_not_keep_the_arm_moving():
    arm = Arm()
    with TwistReceiver(arm) as rx, TwistSender("127.0.0.1", rx.port) as tx:
        tx.send(MOVE, time.time_ns())
        tx.send(MOVE, time.time_ns())
        old = encode(TwistDatagram(0, 0, 0, MOVE, session=tx.session))  # seq 0: older than the newest seen
        raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 0.3:
            raw.sendto(b"not a datagram", ("127.0.0.1", rx.port))
            raw.sendto(old, ("127.0.0.1", rx.port))
            time.sleep(0.01)
        stopped = arm.first_zero_after(t0)
        assert stopped is not None and stopped - t0 <= 0.25
        assert rx.stats.malformed > 10 and rx.stats.stale > 10


def test_a_stop_datagram_stops_at_once():
    arm = Arm()
    with TwistReceiver(arm) as rx, TwistSender("127.0.0.1", rx.port) as tx:
        tx.send(MOVE, time.time_ns())
        time.sleep(0.02)
        t = time.monotonic()
        tx.stop()
        time.sleep(0.03)
        assert arm.first_zero_after(t) - t < 0.03 and rx.stats.deadman_stops == 0


SENDER = """
import sys, time
from cchp.robot.udp import TwistSender
tx = TwistSender("127.0.0.1", int(sys.argv[1]))
print("sending", flush=True)
while True:
    tx.send((0.05, 0, 0, 0, 0, 0), time.time_ns())
    time.sleep(1 / 30)
"""


def test_a_killed_sender_leaves_the_arm_stopped_by_the_deadman():
    arm = Arm()
    with TwistReceiver(arm) as rx:
        proc = subprocess.Popen([sys.executable, "-c", SENDER, str(rx.port)], stdout=subprocess.PIPE, text=True)
        assert proc.stdout.readline().strip() == "sending"
        time.sleep(0.3)
        assert arm.last()[0] == pytest.approx(0.05)
        killed = time.monotonic()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        time.sleep(0.4)
        stopped = arm.first_zero_after(killed)
        assert stopped is not None and stopped - killed <= 0.25 and arm.last() == (0.0,) * 6


def test_the_reference_receiver_command(cli):
    import json

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "cchp.cli", "robot", "receive", "--port", str(port),
                             "--seconds", "2", "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(1.0)
    with TwistSender("127.0.0.1", port) as tx:
        for _ in range(5):
            tx.send(MOVE, time.time_ns())
            time.sleep(0.02)
    out, err = proc.communicate(timeout=20)
    lines = [json.loads(ln) for ln in out.splitlines()]
    assert proc.returncode == 0 and [ln["why"] for ln in lines] == ["twist"] * 5 + ["deadman", "closing"]
    assert "received 5 datagrams" in err
    for flag, value in (("--port", "70000"), ("--max-linear", "0"), ("--max-angular", "nan"), ("--deadman", "5")):
        bad = cli("robot", "receive", flag, value)
        assert bad.code == 2 and len(bad.err_lines) == 1 and flag in bad.err
