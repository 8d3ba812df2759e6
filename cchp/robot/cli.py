"""``cchp robot receive``: the reference receiver of the twist datagram, printing what it would command.

A lab copies :mod:`cchp.robot.udp`'s :class:`TwistReceiver` (with its :class:`LinkGate`) and replaces the
print with its arm's twist command; the limits, the session rule and the deadman are already there.
"""

from __future__ import annotations

import argparse
import time

from cchp.core.errors import UsageError
from cchp.robot.udp import GEN3_MAX_ANGULAR_RAD_S, GEN3_MAX_LINEAR_M_S, LimitsError, ReceiverLimits

_FLAG = {"max_linear": "--max-linear", "max_angular": "--max-angular", "deadman_s": "--deadman"}


def register(tree) -> None:
    p = tree.command("receive", _receive, group="robot",
                     help="reference receiver of cchp live's twist datagrams: prints the twists it would command, "
                          "holding its own limits and deadman",
                     example="cchp robot receive --port 9870\ncchp robot receive --host 0.0.0.0 --port 9870 --json")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1, local only)")
    p.add_argument("--port", type=int, default=9870, help="UDP port (default 9870)")
    p.add_argument("--seconds", type=float, default=None, help="stop after this long (default: until Ctrl-C)")
    p.add_argument("--max-linear", type=float, default=GEN3_MAX_LINEAR_M_S,
                   help=f"the receiver's limit on |v| (m/s); a datagram beyond it stops the arm "
                        f"(default {GEN3_MAX_LINEAR_M_S}, the Gen3's)")
    p.add_argument("--max-angular", type=float, default=GEN3_MAX_ANGULAR_RAD_S,
                   help=f"the receiver's limit on |w| (rad/s) (default {GEN3_MAX_ANGULAR_RAD_S}, the Gen3's)")
    p.add_argument("--deadman", type=float, default=ReceiverLimits.deadman_s,
                   help="the longest silence (s) before zero twist; a sender may ask for less, never more "
                        f"(default {ReceiverLimits.deadman_s})")


def _receive(args: argparse.Namespace) -> int:
    from cchp.core.console import log, to_json
    from cchp.robot.udp import TwistReceiver

    if not 0 < args.port < 65536:
        raise UsageError(f"--port must be 1..65535, got {args.port}")
    try:
        limits = ReceiverLimits(args.max_linear, args.max_angular, args.deadman)
    except LimitsError as e:
        raise UsageError(f"{_FLAG[e.name]} {e.what}") from e

    def command(twist, datagram) -> None:  # the one place a lab calls its arm
        why = rx.stats.why
        if args.json:
            print(to_json({"t_ns": time.time_ns(), "twist": list(twist), "why": why,
                           "seq": None if datagram is None else datagram.seq,
                           "flags": [] if datagram is None else sorted(datagram.flags)}, indent=None), flush=True)
        elif why == "deadman":
            print("deadman: no valid datagram within the deadman; commanding zero twist", flush=True)
        elif why == "over_limit":
            print(f"over limit: a twist beyond |v| {limits.max_linear} m/s or |w| {limits.max_angular} rad/s; "
                  "commanding zero twist until a new session", flush=True)
        elif why == "closing":
            print("closing: commanding zero twist", flush=True)
        else:
            print(f"seq {datagram.seq:>8}  v {twist[0]:+.3f} {twist[1]:+.3f} {twist[2]:+.3f} m/s  "
                  f"w {twist[3]:+.3f} {twist[4]:+.3f} {twist[5]:+.3f} rad/s  {' '.join(sorted(datagram.flags))}",
                  flush=True)

    try:
        rx = TwistReceiver(command, host=args.host, port=args.port, limits=limits)
    except OSError as e:
        raise UsageError(f"cannot listen on udp://{args.host}:{args.port}: {e.strerror}") from e
    log(f"listening on udp://{args.host}:{rx.port} (Ctrl-C to stop)")
    with rx:
        end = None if args.seconds is None else time.monotonic() + args.seconds
        while end is None or time.monotonic() < end:
            time.sleep(0.05)
    st = rx.stats
    log(f"received {st.received} datagrams; ignored {st.malformed} malformed ({st.bad_checksum} bad checksum), "
        f"{st.stale} stale, {st.foreign} of another session; {st.over_limit} over the limits; "
        f"{st.deadman_stops} deadman stops")
    return 0
