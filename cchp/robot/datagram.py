"""The twist datagram: what ``cchp live --robot udp://HOST:PORT`` sends for every camera frame.

One UDP datagram per frame, 64 bytes, little-endian, no padding::

    offset  size  type      field
    0       4     bytes     magic b"CCHP"
    4       1     uint8     version (1)
    5       1     uint8     flags (bit set = true, see FLAGS)
    6       2     uint16    reserved (0)
    8       4     uint32    seq: +1 per datagram, from 0 (wraps at 2^32)
    12      4     uint32    reserved (0)
    16      8     int64     capture_ns: capture time of the frame the twist answers (ns, Unix epoch)
    24      8     int64     send_ns: when it was sent (ns, Unix epoch)
    32      24    float32x6 twist: vx vy vz [m/s], wx wy wz [rad/s], robot base frame
    56      8     float64   max_age_s: the receiver stops the arm when no datagram arrives for this long

A twist is always finite and within the safety filter's limits; a datagram
with the ``stop`` flag carries a zero twist. A receiver ignores datagrams
that are malformed (size, magic, version, a non-finite number) or older than
the newest it has seen (``seq``), and commands zero twist when no valid
datagram arrived for ``max_age_s`` (the deadman; 0.1 s by default).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

__all__ = ["FLAGS", "SIZE", "TwistDatagram", "decode", "encode"]

MAGIC = b"CCHP"
VERSION = 1
_STRUCT = struct.Struct("<4sBBHIIqq6fd")
SIZE = _STRUCT.size  # 64
#: flag name -> bit
FLAGS = {"stop": 0, "hand_lost": 1, "camera_stalled": 2, "policy_error": 3, "limited": 4, "braking": 5}


@dataclass(frozen=True)
class TwistDatagram:
    """One decoded datagram (see the module docstring for units and frames)."""

    seq: int
    capture_ns: int
    send_ns: int
    twist: tuple[float, float, float, float, float, float]
    flags: frozenset[str] = frozenset()
    max_age_s: float = 0.1


def encode(d: TwistDatagram) -> bytes:
    """The 64 bytes of ``d``; ValueError for a non-finite twist, an unknown flag or a stop with motion."""
    if len(d.twist) != 6 or not all(math.isfinite(v) for v in d.twist):
        raise ValueError(f"a twist is 6 finite numbers, got {d.twist!r}")
    unknown = set(d.flags) - set(FLAGS)
    if unknown:
        raise ValueError(f"unknown flags {sorted(unknown)}")
    if "stop" in d.flags and any(d.twist):
        raise ValueError("a stop datagram carries a zero twist")
    if not (math.isfinite(d.max_age_s) and d.max_age_s > 0):
        raise ValueError("max_age_s must be > 0")
    bits = sum(1 << FLAGS[f] for f in d.flags)
    return _STRUCT.pack(MAGIC, VERSION, bits, 0, d.seq % 2**32, 0, int(d.capture_ns), int(d.send_ns),
                        *map(float, d.twist), float(d.max_age_s))


def decode(data: bytes) -> TwistDatagram | None:
    """The datagram in ``data``, or None when it is malformed (a receiver ignores it)."""
    if len(data) != SIZE:
        return None
    magic, version, bits, _, seq, _, capture_ns, send_ns, *rest = _STRUCT.unpack(data)
    twist, max_age_s = tuple(rest[:6]), rest[6]
    if magic != MAGIC or version != VERSION or not all(math.isfinite(v) for v in twist):
        return None
    if not (math.isfinite(max_age_s) and max_age_s > 0):
        return None
    flags = frozenset(name for name, bit in FLAGS.items() if bits >> bit & 1)
    if "stop" in flags and any(twist):
        return None
    return TwistDatagram(seq, capture_ns, send_ns, twist, flags, max_age_s)
