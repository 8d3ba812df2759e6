"""The robot link over UDP: :class:`TwistSender` (the toolkit's side) and :class:`TwistReceiver`, the
reference receiver a lab adapts to its arm's API (its ``command`` callback is the only arm-specific part).

What the receiver commands is decided by :class:`LinkGate`, which holds the receiver's own
:class:`ReceiverLimits` and trusts nothing a datagram says about safety:

- a datagram that is not well formed (:func:`~cchp.robot.datagram.decode`: size, magic, version,
  checksum, ...) is ignored and counted;
- one session holds the link: while it is live, datagrams of another session are ignored (``foreign``);
  when it has fallen silent for the deadman, or has sent ``stop``, another session may take the link
  (a sender that restarts draws a new session id); a session that sent ``stop`` or went over the limits
  never comes back, one that only fell silent may (its newest ``seq`` is kept, so replays stay refused);
- within the session, a datagram whose ``seq`` is not newer than the newest (a duplicate, a reorder,
  a replay) or implausibly far ahead (more than :data:`SEQ_SLACK` plus :data:`MAX_RATE_HZ` per second
  of silence) is ignored (``stale``);
- a twist beyond the receiver's limits (|v| or |w|, the norms) stops the arm at once and ends the
  session (``over_limit``): it is never clamped into motion, and the sender must start a new session;
- the deadman: zero twist when no accepted datagram arrived for ``min(limits.deadman_s, max_age_s)``:
  a datagram may shorten the receiver's deadman, never lengthen it.

This module and :mod:`cchp.robot.datagram` use the standard library only, so a lab can port them.
"""

from __future__ import annotations

import math
import secrets
import socket
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import cast

from cchp.robot.datagram import SIZE, BadDatagram, TwistDatagram, decode, encode

_Twist = tuple[float, float, float, float, float, float]

__all__ = ["GEN3_MAX_ANGULAR_RAD_S", "GEN3_MAX_LINEAR_M_S", "LimitsError", "LinkGate", "ReceiverLimits", "ReceiverStats",
           "TwistReceiver", "TwistSender", "parse_udp_url"]

ZERO = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
#: Kinova Gen3's own twist limits (equal to cchp.policy.safety's KINOVA_*; copied so that this file stands alone)
GEN3_MAX_LINEAR_M_S = 0.5
GEN3_MAX_ANGULAR_RAD_S = 1.74
#: within a live session a datagram may be at most this many ahead of the newest ...
SEQ_SLACK = 1000
#: ... plus this many per second since the newest arrived (no sender sends faster)
MAX_RATE_HZ = 1000
_ROUNDING = 1e-6  # float32 rounding of a twist at the sender's limit


def parse_udp_url(url: str) -> tuple[str, int]:
    """``udp://HOST:PORT`` -> (host, port); ValueError naming the expected form."""
    if not url.startswith("udp://") or ":" not in url[6:]:
        raise ValueError(f"a robot address is udp://HOST:PORT, got {url!r}")
    host, _, port = url[6:].rpartition(":")
    if not port.isdigit() or not 0 < int(port) < 65536 or not host:
        raise ValueError(f"a robot address is udp://HOST:PORT with a port 1..65535, got {url!r}")
    return host.strip("[]"), int(port)


class TwistSender:
    """Sends one datagram per call of :meth:`send`; :meth:`stop` sends zero twists flagged ``stop``.

    Each sender draws a random session id (``session``) unless one is given."""

    def __init__(self, host: str, port: int, max_age_s: float = 0.1, session: int | None = None) -> None:
        self.address = (host, int(port))
        self.max_age_s = float(max_age_s)
        self.session = session if session is not None else 1 + secrets.randbelow(2**32 - 1)
        self.seq = 0
        self._sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)

    def send(self, twist, capture_ns: int, flags: frozenset[str] | set[str] = frozenset()) -> TwistDatagram:
        """Send ``twist`` (6,) (m/s, rad/s, base frame) for the frame captured at ``capture_ns``."""
        d = TwistDatagram(self.seq, int(capture_ns), time.time_ns(), cast(_Twist, tuple(float(v) for v in twist)),
                          frozenset(flags), self.max_age_s, self.session)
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


class LimitsError(ValueError):
    """A receiver limit out of range; ``name`` is the field."""

    def __init__(self, name: str, what: str) -> None:
        super().__init__(f"{name} {what}")
        self.name, self.what = name, what


@dataclass(frozen=True)
class ReceiverLimits:
    """The receiver's own limits: |v| <= ``max_linear`` (m/s), |w| <= ``max_angular`` (rad/s), and the
    deadman ``deadman_s`` (s), the longest silence before zero twist whatever a datagram asks.
    Defaults: the Gen3's twist limits, and 0.2 s (the longest ``cchp live --stall-timeout``)."""

    max_linear: float = GEN3_MAX_LINEAR_M_S
    max_angular: float = GEN3_MAX_ANGULAR_RAD_S
    deadman_s: float = 0.2

    def __post_init__(self) -> None:
        for name, top in (("max_linear", 10.0), ("max_angular", 10.0), ("deadman_s", 1.0)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 < v <= top):
                raise LimitsError(name, f"must be in (0, {top}], got {v!r}")

    def within(self, twist) -> bool:
        """Whether ``twist`` (6,) is inside the limits (float32 rounding allowed)."""
        lin, ang = math.hypot(*twist[:3]), math.hypot(*twist[3:])
        return lin <= self.max_linear * (1 + _ROUNDING) and ang <= self.max_angular * (1 + _ROUNDING)


@dataclass
class ReceiverStats:
    """What the receiver saw. ``received``: accepted datagrams; ignored ones by kind: ``malformed`` (not well
    formed, ``bad_checksum`` among them), ``stale`` (seq), ``foreign`` (another or an ended session),
    ``over_limit`` (each stopped the arm); ``deadman_stops``; ``why``: the reason of the last command
    (twist, stop, deadman, over_limit, closing); ``events``: (kind, monotonic s) of stops."""

    received: int = 0
    malformed: int = 0
    bad_checksum: int = 0
    stale: int = 0
    foreign: int = 0
    over_limit: int = 0
    deadman_stops: int = 0
    last: TwistDatagram | None = None
    moving: bool = False
    why: str = ""
    events: list = field(default_factory=list)


class LinkGate:
    """The receiver's decisions, without sockets, threads or a clock of its own: :meth:`take` for each
    datagram's bytes and :meth:`tick` as often as possible, both with the monotonic time ``now`` (s).
    Each returns ``(twist, datagram | None)`` to command, or None for nothing to command."""

    def __init__(self, limits: ReceiverLimits | None = None) -> None:
        self.limits = limits or ReceiverLimits()
        self.stats = ReceiverStats()
        self._session: int | None = None
        self._newest = 0
        self._last_t = -math.inf
        self._deadman = self.limits.deadman_s
        self._released = True  # no session, or it sent stop: the link is free
        self._past: OrderedDict[int, tuple[int, float] | None] = OrderedDict()  # session -> (newest, t); None: ended

    def take(self, data: bytes, now: float) -> tuple[tuple, TwistDatagram | None] | None:
        """Decide on one datagram received at ``now``."""
        try:
            d = decode(data)
        except BadDatagram as e:
            self.stats.malformed += 1
            self.stats.bad_checksum += e.reason == "checksum"
            return None
        if not self._in_session(d, now):
            self.stats.foreign += 1
            return None
        if not self._fresh(d.seq, now):
            self.stats.stale += 1
            return None
        if not self.limits.within(d.twist):
            return self._over_limit(d, now)
        self.stats.received += 1
        self.stats.last, self._newest, self._last_t = d, d.seq, now
        self._deadman = min(self.limits.deadman_s, d.max_age_s)
        self._released = "stop" in d.flags
        self.stats.moving = not self._released and any(d.twist)
        if "stop" in d.flags:
            self.stats.events.append(("stop", now))
        return self._command(d.twist if self.stats.moving else ZERO, d, "stop" if "stop" in d.flags else "twist")

    def tick(self, now: float) -> tuple[tuple, TwistDatagram | None] | None:
        """The deadman: zero twist once the arm moved and nothing was accepted for the deadman."""
        if self.stats.moving and now - self._last_t > self._deadman:
            self.stats.moving = False
            self.stats.deadman_stops += 1
            self.stats.events.append(("deadman", now))
            return self._command(ZERO, None, "deadman")
        return None

    def _in_session(self, d: TwistDatagram, now: float) -> bool:
        """Whether ``d``'s session holds the link, taking the link for it when it is free. A session that
        lost the link by silence may take it back (its newest ``seq`` kept); one that stopped never."""
        if d.session == self._session:
            return True
        free = self._released or now - self._last_t > self._deadman
        if not free or self._past.get(d.session, ()) is None:
            return False
        if self._session is not None:
            self._remember(self._session, None if self._released else (self._newest, self._last_t))
        self._session = d.session
        self._newest, self._last_t = self._past.pop(d.session, None) or ((d.seq - 1) % 2**32, now)
        return True

    def _remember(self, session: int, state: tuple[int, float] | None) -> None:
        self._past[session] = state
        while len(self._past) > 64:
            self._past.popitem(last=False)

    def _fresh(self, seq: int, now: float) -> bool:
        """Whether ``seq`` is newer than the newest and not implausibly far ahead of it."""
        ahead = (seq - self._newest) % 2**32
        return 0 < ahead <= SEQ_SLACK + MAX_RATE_HZ * max(0.0, now - self._last_t)

    def _over_limit(self, d: TwistDatagram, now: float) -> tuple[tuple, TwistDatagram | None]:
        """A twist beyond the receiver's limits: stop the arm, end the session."""
        self.stats.over_limit += 1
        self.stats.events.append(("over_limit", now))
        self._remember(d.session, None)
        self._session, self._released, self.stats.moving = None, True, False
        return self._command(ZERO, None, "over_limit")

    def _command(self, twist: tuple, d: TwistDatagram | None, why: str) -> tuple[tuple, TwistDatagram | None]:
        self.stats.why = why
        return twist, d


class TwistReceiver:
    """Receives datagrams on ``host:port`` and calls ``command(twist (6,), datagram | None)`` for what the
    :class:`LinkGate` accepts, and ``command(ZERO, None)`` when it stops the arm by itself (the deadman, a
    twist over the limits, closing; ``stats.why`` says which). Use as a context manager.

    ``command`` is where a lab calls its arm (e.g. Kinova's twist command);
    it runs on the receiver's thread and must return quickly.
    """

    def __init__(self, command: Callable[[tuple, TwistDatagram | None], None], host: str = "127.0.0.1",
                 port: int = 0, poll_s: float = 0.01, limits: ReceiverLimits | None = None) -> None:
        self.command = command
        self.gate = LinkGate(limits)
        self._sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((host, port))
        self._sock.settimeout(poll_s)
        self.port = self._sock.getsockname()[1]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="twist-receiver", daemon=True)

    @property
    def stats(self) -> ReceiverStats:
        return self.gate.stats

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
        self.stats.why = "closing"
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
            for out in (self.gate.tick(time.monotonic()),  # the deadman first: a late datagram is no excuse
                        None if data is None else self.gate.take(data, time.monotonic())):
                if out is not None:
                    self.command(*out)
