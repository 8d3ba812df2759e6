"""The twist datagram: what ``cchp live --robot udp://HOST:PORT`` sends for every camera frame.

One UDP datagram per frame, 64 bytes, little-endian, no padding (version 2)::

    offset  size  type      field
    0       4     bytes     magic b"CCHP"
    4       1     uint8     version (2)
    5       1     uint8     flags (bit set = true, see FLAGS)
    6       2     uint16    reserved (0)
    8       4     uint32    seq: +1 per datagram, from 0 (wraps at 2^32)
    12      4     uint32    session: a random non-zero id the sender draws when it starts
    16      8     int64     capture_ns: capture time of the frame the twist answers (ns, Unix epoch)
    24      8     int64     send_ns: when it was sent (ns, Unix epoch)
    32      24    float32x6 twist: vx vy vz [m/s], wx wy wz [rad/s], robot base frame
    56      4     uint32    max_age_us: the sender asks the receiver to stop the arm after this long
                            without a datagram (us); the receiver's own deadman caps it
    60      4     uint32    crc32 of bytes 0-59 (CRC-32/ISO-HDLC, zlib's and PNG's)

A twist is always finite and within the sender's safety limits; a datagram
with the ``stop`` flag carries a zero twist. :func:`decode` refuses, with the
reason, every datagram that is not exactly this: another size, magic or
version, a reserved field that is not 0, a bad checksum, a non-finite number,
a session or ``max_age_us`` of 0, or ``stop`` with motion. What a receiver
does with a well-formed datagram (limits, sessions, the deadman) is
:mod:`cchp.robot.udp`'s :class:`~cchp.robot.udp.LinkGate`.

This module uses the standard library only, so a lab can port it with the receiver.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass

__all__ = ["FLAGS", "SIZE", "VERSION", "BadDatagram", "TwistDatagram", "decode", "encode"]

MAGIC = b"CCHP"
VERSION = 2
_STRUCT = struct.Struct("<4sBBHIIqq6fI")  # everything but the checksum
SIZE = _STRUCT.size + 4  # 64
#: flag name -> bit
FLAGS = {"stop": 0, "hand_lost": 1, "camera_stalled": 2, "policy_error": 3, "limited": 4, "braking": 5}
_ALL_BITS = sum(1 << b for b in FLAGS.values())


class BadDatagram(ValueError):
    """A datagram that is not well formed; ``reason`` is one of size, magic, version, reserved, checksum,
    session, not_finite, max_age, flags, stop_moving."""

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


@dataclass(frozen=True)
class TwistDatagram:
    """One decoded datagram (see the module docstring for units and frames).

    ``max_age_s`` is sent in whole microseconds; ``session`` is 1 .. 2^32 - 1."""

    seq: int
    capture_ns: int
    send_ns: int
    twist: tuple[float, float, float, float, float, float]
    flags: frozenset[str] = frozenset()
    max_age_s: float = 0.1
    session: int = 1


def encode(d: TwistDatagram) -> bytes:
    """The 64 bytes of ``d``; ValueError for a non-finite twist, an unknown flag, a stop with motion,
    a ``max_age_s`` outside (0, 4294 s] or a session outside 1 .. 2^32 - 1."""
    if len(d.twist) != 6 or not all(math.isfinite(v) for v in d.twist):
        raise ValueError(f"a twist is 6 finite numbers, got {d.twist!r}")
    unknown = set(d.flags) - set(FLAGS)
    if unknown:
        raise ValueError(f"unknown flags {sorted(unknown)}")
    if "stop" in d.flags and any(d.twist):
        raise ValueError("a stop datagram carries a zero twist")
    max_age_us = round(d.max_age_s * 1e6) if math.isfinite(d.max_age_s) else 0
    if not 0 < max_age_us < 2**32:
        raise ValueError(f"max_age_s must be in (0, 4294] s, got {d.max_age_s}")
    if not 0 < d.session < 2**32:
        raise ValueError(f"a session is 1 .. 2^32 - 1, got {d.session}")
    bits = sum(1 << FLAGS[f] for f in d.flags)
    try:
        body = _STRUCT.pack(MAGIC, VERSION, bits, 0, d.seq % 2**32, d.session, int(d.capture_ns), int(d.send_ns),
                            *map(float, d.twist), max_age_us)
    except OverflowError as e:
        raise ValueError(f"the twist {d.twist!r} overflows float32") from e
    return body + struct.pack("<I", zlib.crc32(body))


def decode(data: bytes) -> TwistDatagram:
    """The datagram in ``data``; :class:`BadDatagram` (with its reason) when it is not well formed."""
    if len(data) != SIZE:
        raise BadDatagram("size", f"{len(data)} bytes, not {SIZE}")
    body = data[:-4]
    magic, version, bits, reserved, seq, session, capture_ns, send_ns, *rest = _STRUCT.unpack(body)
    twist, max_age_us = tuple(rest[:6]), rest[6]
    if magic != MAGIC:
        raise BadDatagram("magic")
    if version != VERSION:
        raise BadDatagram("version", f"version {version}, this receiver reads {VERSION}")
    if struct.unpack("<I", data[-4:])[0] != zlib.crc32(body):
        raise BadDatagram("checksum")
    if reserved or bits & ~_ALL_BITS:
        raise BadDatagram("reserved" if reserved else "flags")
    if not session:
        raise BadDatagram("session", "session 0")
    if not all(math.isfinite(v) for v in twist):
        raise BadDatagram("not_finite")
    if not max_age_us:
        raise BadDatagram("max_age", "max_age_us 0")
    flags = frozenset(name for name, bit in FLAGS.items() if bits >> bit & 1)
    if "stop" in flags and any(twist):
        raise BadDatagram("stop_moving")
    return TwistDatagram(seq, capture_ns, send_ns, twist, flags, max_age_us / 1e6, session)
