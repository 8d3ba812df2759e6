"""The robot link over UDP: :class:`TwistSender` (the toolkit's side) and :class:`TwistReceiver`, the
reference receiver a lab adapts to its arm's API (its ``command`` callback is the only arm-specific part).

The receiver is safe on its own: it commands zero twist when no valid
datagram arrives for the sender's ``max_age_s`` (the deadman, 0.1 s by
default), so a sender that is killed, hangs or loses the network leaves the
arm at a standstill. Datagrams that are malformed or older than the newest
seen are ignored and counted; they never reset the deadman.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from cchp.robot.datagram import SIZE, TwistDatagram, decode, encode

__all__ = ["ReceiverStats", "TwistReceiver", "TwistSender", "parse_udp_url"]

ZERO = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def parse_udp_url(url: str) -> tuple[str, int]:
    """``udp://HOST:PORT`` -> (host, port); ValueError naming the expected form."""
    if not url.startswith("udp://") or ":" not in url[6:]:
        raise ValueError(f"a robot address is udp://HOST:PORT, got {url!r}")
    host, _, port = url[6:].rpartition(":")
    if not port.isdigit() or not 0 < int(port) < 65536 or not host:
        raise ValueError(f"a robot address is udp://HOST:PORT with a port 1..65535, got {url!r}")
    return host.strip("[]"), int(port)


class TwistSender:
    """Sends one datagram per call of :meth:`send`; :meth:`stop` sends zero twists flagged ``stop``."""

    def __init__(self, host: str, port: int, max_age_s: float = 0.1) -> None:
        self.address = (host, int(port))
        self.max_age_s = float(max_age_s)
        self.seq = 0
        self._sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)

    def send(self, twist, capture_ns: int, flags: frozenset[str] | set[str] = frozenset()) -> TwistDatagram:
        """Send ``twist`` (6,) (m/s, rad/s, base frame) for the frame captured at ``capture_ns``."""
        d = TwistDatagram(self.seq, int(capture_ns), time.time_ns(), tuple(float(v) for v in twist),
                          frozenset(flags), self.max_age_s)
        self._sock.sendto(encode(d), self.address)
        self.seq += 1
        return d

    def stop(self, capture_ns: int | None = None, repeats: int = 3) -> None:
        """Zero twist flagged ``stop``, ``repeats`` times (a datagram may be lost)."""
        for _ in range(repeats):
            self.send(ZERO, time.time_ns() if capture_ns is None else capture_ns, {"stop"})

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> "TwistSender":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass
class ReceiverStats:
    """What the receiver saw: valid datagrams, ignored ones (malformed, stale), deadman stops."""

    received: int = 0
    malformed: int = 0
    stale: int = 0
    deadman_stops: int = 0
    last: TwistDatagram | None = None
    moving: bool = False
    events: list = field(default_factory=list)


class TwistReceiver:
    """Receives datagrams on ``host:port`` and calls ``command(twist (6,), datagram | None)`` for each
    valid one, and ``command(ZERO, None)`` when the deadman fires. Use as a context manager.

    ``command`` is where a lab calls its arm (e.g. Kinova's twist command);
    it runs on the receiver's thread and must return quickly.
    """

    def __init__(self, command: Callable[[tuple, TwistDatagram | None], None], host: str = "127.0.0.1",
                 port: int = 0, poll_s: float = 0.01) -> None:
        self.command = command
        self.stats = ReceiverStats()
        self._sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((host, port))
        self._sock.settimeout(poll_s)
        self.port = self._sock.getsockname()[1]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="twist-receiver", daemon=True)
        self._last_valid = 0.0
        self._max_age = 0.1

    def __enter__(self) -> "TwistReceiver":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Stop receiving; the arm is commanded to zero first."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self.command(ZERO, None)
        self._sock.close()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                data = self._sock.recv(SIZE + 1)
            except TimeoutError:
                data = None
            except OSError:
                return
            if data is not None:
                self._take(data)
            if self.stats.moving and time.monotonic() - self._last_valid > self._max_age:
                self.stats.moving = False
                self.stats.deadman_stops += 1
                self.stats.events.append(("deadman", time.monotonic()))
                self.command(ZERO, None)

    def _take(self, data: bytes) -> None:
        d = decode(data)
        if d is None:
            self.stats.malformed += 1
            return
        last = self.stats.last
        if last is not None and 0 < (last.seq - d.seq) % 2**32 < 2**31:  # older than the newest seen
            self.stats.stale += 1
            return
        self.stats.received += 1
        self.stats.last = d
        self._last_valid, self._max_age = time.monotonic(), d.max_age_s
        stopping = "stop" in d.flags or not any(d.twist)
        self.stats.moving = not stopping
        if "stop" in d.flags:
            self.stats.events.append(("stop", time.monotonic()))
        self.command(ZERO if stopping else d.twist, d)
