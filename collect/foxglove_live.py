"""Live view in Foxglove: serve what a live command records over Foxglove's WebSocket protocol.

A lab watches the session in the Foxglove app (Open connection > Foxglove
WebSocket > ``ws://127.0.0.1:8765``) while it is recorded: every message the
:class:`collect.recording.RecordingWriter` writes is published on a channel of
the same topic, with the same JSON bytes, the same schema (name and JSON
Schema, :mod:`collect.schemas`) and its publish time (the capture time) as the
message time. The server is Foxglove's own, from the ``foxglove-sdk`` package
(subprotocol ``foxglove.sdk.v1``, the wire format of ``foxglove.websocket.v1``).

Wiring it into a live command takes two lines::

    add_foxglove_options(p)                     # --foxglove, --foxglove-host, --foxglove-port
    ...
    with foxglove_from_args(args) as tap:       # None without --foxglove
        summary = record(..., tap=tap)          # or RecordingWriter(..., tap=tap)

Publishing never slows or stops the recording: a message is handed to the
SDK's per-client queue (about a microsecond; a slow client loses its oldest
messages) and a failure is counted (:attr:`FoxgloveTap.failed`), logged once
and otherwise ignored. The camera topics the writer writes once at the start
(``/{cam}/calibration`` and the world -> camera ``/tf``) are sent again to a
client that subscribes later, so a viewer that connects mid-session still
sees the cameras.
"""

from __future__ import annotations

import argparse
import contextlib
import threading
from collections.abc import Iterator
from typing import Any

from cchp.core.errors import DataError

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
#: the schemas of the camera topics written once at the start of a recording (sent again to late subscribers)
_STATIC_SCHEMAS = ("foxglove.CameraCalibration", "foxglove.FrameTransform")


class FoxgloveTap:
    """A ``tap`` for :class:`collect.recording.RecordingWriter` / :func:`collect.recorder.record`.

    Called ``(topic, schema_name, data, publish_time_ns)`` for every message written (``data``: the
    message's JSON bytes as stored; ``publish_time_ns``: int ns, the capture time); makes one channel per
    topic on first use and logs the bytes with the publish time. ``context``: the ``foxglove.Context``
    the server serves (:func:`foxglove_server` makes both).
    """

    def __init__(self, context) -> None:
        self._context = context
        self._channels: dict[str, Any] = {}  # topic -> foxglove.Channel (None: could not be made)
        self._static: dict[str, list[tuple[bytes, int]]] = {}
        self._leading = True  # still in the camera topics the writer writes before the first message
        self._lock = threading.Lock()
        self.url = ""  # where clients connect (set by foxglove_server)
        self.published = 0
        self.failed = 0

    def __call__(self, topic: str, schema_name: str, data: bytes, publish_time_ns: int) -> None:
        try:
            channel = self._channels.get(topic) if topic in self._channels else self._open(topic, schema_name)
            if self._leading:
                self._keep_static(topic, schema_name, data, publish_time_ns)
            if channel is None:
                raise DataError(f"no Foxglove channel for {topic}")
            channel.log(data, log_time=int(publish_time_ns))
            self.published += 1
        except Exception as e:  # a live view must never stop the recording
            self.failed += 1
            if self.failed == 1:
                from cchp.core.console import log

                log(f"foxglove: publishing {topic} failed ({e}); the recording goes on, the live view may lack "
                    "messages")

    def _open(self, topic: str, schema_name: str):
        """The channel of ``topic`` with the JSON Schema of ``schema_name`` (remembered as None if it fails)."""
        import foxglove

        from collect import schemas

        self._channels[topic] = None
        schema = foxglove.Schema(name=schema_name, encoding=schemas.SCHEMA_ENCODING,
                                 data=schemas.schema_bytes(schema_name))
        channel = foxglove.Channel(topic, schema=schema, message_encoding=schemas.MESSAGE_ENCODING,
                                   context=self._context)
        self._channels[topic] = channel
        return channel

    def _keep_static(self, topic: str, schema_name: str, data: bytes, publish_time_ns: int) -> None:
        if schema_name not in _STATIC_SCHEMAS:
            self._leading = False
            return
        with self._lock:
            self._static.setdefault(topic, []).append((data, int(publish_time_ns)))

    def resend_static(self, topic: str) -> None:
        """Log the start-of-recording camera messages of ``topic`` again (for a client that just subscribed)."""
        with self._lock:
            kept = list(self._static.get(topic, ()))
        channel = self._channels.get(topic)
        if channel is not None:
            for data, t_ns in kept:
                channel.log(data, log_time=t_ns)

    def watched(self, topic: str) -> bool:
        """Whether a client is subscribed to ``topic`` now."""
        channel = self._channels.get(topic)
        return channel is not None and channel.has_sinks()

    def close(self) -> None:
        """Close every channel (clients see them unadvertised)."""
        for channel in self._channels.values():
            if channel is not None:
                channel.close()


def _listener(tap: FoxgloveTap):
    """A server listener that sends a new subscriber the camera topics written at the start."""
    from foxglove.websocket import ServerListener

    class _Resend(ServerListener):
        def on_subscribe(self, client, channel) -> None:
            try:
                tap.resend_static(channel.topic)
            except Exception:  # a re-send is a courtesy: the live stream goes on without it
                pass

    return _Resend()


@contextlib.contextmanager
def foxglove_server(host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, name: str = "cobot-handling"
                    ) -> Iterator[FoxgloveTap]:
    """Run Foxglove's WebSocket server on ``host:port`` (0: any free port) and yield its tap.

    A port outside 0..65535, one in use (or another start failure) raises :class:`DataError` with one line,
    before anything is recorded. The server stops, and its channels close, when the block ends. ``tap.url``
    is the address to open in the Foxglove app.
    """
    import foxglove

    if not 0 <= int(port) < 65536:
        raise DataError(f"a Foxglove server port is 0..65535, got {port}")
    context = foxglove.Context()
    tap = FoxgloveTap(context)
    try:
        server = foxglove.start_server(name=name, host=host, port=int(port), context=context,
                                       server_listener=_listener(tap))
    except RuntimeError as e:
        why = "the port is in use; choose another with --foxglove-port" if "in use" in str(e) else str(e)
        raise DataError(f"cannot start the Foxglove server on {host}:{port}: {why}") from e
    tap.url = f"ws://{host}:{server.port}"
    try:
        yield tap
    finally:
        tap.close()
        server.stop()


def add_foxglove_options(p: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """--foxglove, --foxglove-host, --foxglove-port (every live command)."""
    p.add_argument("--foxglove", action="store_true",
                   help=f"serve the recorded topics live to the Foxglove app (ws://{DEFAULT_HOST}:{DEFAULT_PORT})")
    p.add_argument("--foxglove-host", default=DEFAULT_HOST,
                   help=f"Foxglove server address (default {DEFAULT_HOST}; 0.0.0.0 for other machines)")
    p.add_argument("--foxglove-port", type=_port, default=DEFAULT_PORT,
                   help=f"Foxglove server port (default {DEFAULT_PORT}; 0: any free port)")


def _port(text: str) -> int:
    """``--foxglove-port``: a TCP port, 0..65535 (argparse names the option when it is not)."""
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"takes a port number, got {text!r}") from None
    if not 0 <= port < 65536:
        raise argparse.ArgumentTypeError(f"must be 0..65535, got {port}")
    return port


@contextlib.contextmanager
def foxglove_from_args(args: argparse.Namespace) -> Iterator[FoxgloveTap | None]:
    """The tap of the server the options ask for (logging where to connect), or None without --foxglove."""
    if not getattr(args, "foxglove", False):
        yield None
        return
    import logging

    from cchp.core.console import log

    if not getattr(args, "debug", False):  # the SDK's own info lines (server started, shutting down) repeat ours
        logging.getLogger("foxglove").setLevel(logging.WARNING)
    with foxglove_server(args.foxglove_host, args.foxglove_port) as tap:
        log(f"foxglove: watch live at {tap.url} (Foxglove app: Open connection > Foxglove WebSocket)")
        yield tap
