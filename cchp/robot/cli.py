"""``cchp robot receive``: the reference receiver of the twist datagram, printing what it would command.

A lab copies :mod:`cchp.robot.udp`'s :class:`TwistReceiver` and replaces the
print with its arm's twist command; the deadman is already there.
"""

from __future__ import annotations

import argparse
import time

from cchp.core.errors import UsageError


def register(tree) -> None:
    p = tree.command("receive", _receive, group="robot",
                     help="reference receiver of cchp live's twist datagrams (prints the twists, stops on "
                          "silence after 0.1 s)",
                     example="cchp robot receive --port 9870\ncchp robot receive --host 0.0.0.0 --port 9870 --json")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1, local only)")
    p.add_argument("--port", type=int, default=9870, help="UDP port (default 9870)")
    p.add_argument("--seconds", type=float, default=None, help="stop after this long (default: until Ctrl-C)")


def _receive(args: argparse.Namespace) -> int:
    from cchp.core.console import log, to_json
    from cchp.robot.udp import TwistReceiver

    if not 0 < args.port < 65536:
        raise UsageError(f"--port must be 1..65535, got {args.port}")

    closing = [False]

    def command(twist, datagram) -> None:  # the one place a lab calls its arm
        why = "twist" if datagram is not None else ("closing" if closing[0] else "deadman")
        if args.json:
            print(to_json({"t_ns": time.time_ns(), "twist": list(twist), "why": why,
                           "seq": None if datagram is None else datagram.seq,
                           "flags": [] if datagram is None else sorted(datagram.flags)}, indent=None), flush=True)
        elif why == "deadman":
            print("deadman: no datagram for the sender's max age; commanding zero twist", flush=True)
        elif why == "closing":
            print("closing: commanding zero twist", flush=True)
        else:
            print(f"seq {datagram.seq:>8}  v {twist[0]:+.3f} {twist[1]:+.3f} {twist[2]:+.3f} m/s  "
                  f"w {twist[3]:+.3f} {twist[4]:+.3f} {twist[5]:+.3f} rad/s  {' '.join(sorted(datagram.flags))}",
                  flush=True)

    try:
        rx = TwistReceiver(command, host=args.host, port=args.port)
    except OSError as e:
        raise UsageError(f"cannot listen on udp://{args.host}:{args.port}: {e.strerror}") from e
    log(f"listening on udp://{args.host}:{rx.port} (Ctrl-C to stop)")
    with rx:
        end = None if args.seconds is None else time.monotonic() + args.seconds
        try:
            while end is None or time.monotonic() < end:
                time.sleep(0.05)
        finally:
            closing[0] = True
    log(f"received {rx.stats.received} datagrams ({rx.stats.malformed} malformed, {rx.stats.stale} stale ignored), "
        f"{rx.stats.deadman_stops} deadman stops")
    return 0
