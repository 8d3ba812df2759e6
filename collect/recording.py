"""Recording files: the writer of the toolkit.

Layout (see ``docs/recording-format.md``): JSON messages with ``jsonschema``
schemas (:mod:`collect.schemas`), zstd chunks closed at about
``chunk_size`` bytes or ``chunk_seconds`` of log time, whichever comes
first, CRCs on chunks, attachments, summary and the whole data section;
session facts as metadata records; the calibration and protocol as JSON
attachments. Times are int nanoseconds: ``publish_time`` = capture time,
``log_time`` = when the recorder received the message (defaults to the
publish time). A NaN in a message is written as ``null``.

A finished chunk is handed to the operating system at once, so a recorder
killed at any moment loses at most the chunk it was filling; the summary is
written by :meth:`RecordingWriter.close` (also on exceptions and Ctrl-C).
A file without summary is repaired by ``cchp collect recover``.

This module holds :class:`RecordingWriter` (when chunks close, what a
recording contains); it writes messages built elsewhere (:mod:`collect.messages`,
:mod:`collect.foxglove_messages`, a frame pair's by :mod:`collect.frame_messages`).
The records are written by :mod:`collect.mcap_writer`, parsed by
:mod:`collect.mcap_parse` and read back by :mod:`collect.mcap_reader`; other
stages import the public names from ``collect``.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cchp.core.errors import DataError
from cchp.core.public import software_version
from collect import schemas as _schemas
from collect.geometry import Calibration
from collect.mcap_parse import RecordingError
from collect.mcap_writer import MSG_OVERHEAD, McapStream, encode_message
from collect.protocol import Protocol

__all__ = ["RecordingWriter", "WriterConfig"]


@dataclass(frozen=True)
class WriterConfig:
    """Chunking of a :class:`RecordingWriter`: close a chunk at ``chunk_size`` bytes (uncompressed)
    or ``chunk_seconds`` of log time, whichever comes first."""

    chunk_size: int = 1 << 20
    chunk_seconds: float = 1.0

    def __post_init__(self) -> None:
        if not 1024 <= self.chunk_size <= (1 << 30):
            raise DataError(f"chunk_size must be between 1 KiB and 1 GiB, got {self.chunk_size}")
        if not 0 < self.chunk_seconds <= 3600:
            raise DataError(f"chunk_seconds must be in (0, 3600], got {self.chunk_seconds}")


class RecordingWriter:
    """Write one recording (context manager; the file is finished on exceptions and Ctrl-C).

    ``metadata``: named metadata records of string values (``{"session": {...}}``).
    ``calibration`` / ``protocol``: stored as attachments ``calibration.json``
    / ``protocol.json``; with a calibration, the first message also brings the
    camera topics (``/{cam}/calibration`` and world->camera ``/tf``) that
    viewers need. Refuses to overwrite an existing file (raw recordings are
    never rewritten) unless ``overwrite`` is set. ``clock_ns`` (default: the
    system clock) gives the attachment times and the ``end`` record's time, so
    that a generator can write byte-identical files. ``tap``, if given, is called
    with ``(topic, schema_name, data, publish_time_ns)`` for every message
    written (``data``: the JSON bytes as stored), after it is in the file: a
    live view (Foxglove, a web page) sees exactly what is recorded. An
    exception from the tap propagates (the file is still finished cleanly).
    """

    def __init__(self, path: str | os.PathLike, *, metadata: Mapping[str, Mapping[str, str]] | None = None,
                 calibration: Calibration | None = None, protocol: Protocol | None = None,
                 chunk_size: int = 1 << 20, chunk_seconds: float = 1.0, overwrite: bool = False,
                 clock_ns: Callable[[], int] | None = None,
                 tap: Callable[[str, str, bytes, int], None] | None = None) -> None:
        self.config = WriterConfig(chunk_size, chunk_seconds)
        self._tap = tap
        self._clock_ns = clock_ns
        self.path = Path(path)
        self.calibration = calibration
        try:
            self._file = open(self.path, "wb" if overwrite else "xb")
        except FileExistsError as e:
            raise RecordingError(f"{self.path} exists; recordings are never overwritten, choose another "
                                 "name") from e
        except OSError as e:
            raise RecordingError(f"cannot create recording {self.path}: {e.strerror}") from e
        self._mcap = McapStream(self._file, library=f"cobot-handling/{software_version()}")
        self._schema_ids: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str]] = {}
        self._sequence: dict[int, int] = {}
        self._chunk_bytes = 0
        self._chunk_t0: int | None = None  # log-time span of the open chunk
        self._chunk_t1 = 0
        self._chunk_ns = int(self.config.chunk_seconds * 1e9)
        self._closed = False
        self._camera_topics_done = calibration is None
        self.message_count = 0
        for name, values in (metadata or {}).items():
            self.add_metadata(name, values)
        if calibration is not None:
            self.add_attachment("calibration.json", calibration.to_json().encode(), "application/json")
        if protocol is not None:
            self.add_attachment("protocol.json", json.dumps(protocol.to_dict(), indent=2).encode(),
                                "application/json")
        self._file.flush()  # header, metadata and attachments reach the OS before any message

    # -- context manager -------------------------------------------------------------
    def __enter__(self) -> "RecordingWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            status = "interrupted" if issubclass(exc_type, KeyboardInterrupt) else "error"
            self.close(status=status, detail=f"{exc_type.__name__}: {exc}"[:500])

    # -- writing ---------------------------------------------------------------------
    def _channel(self, topic: str, schema_name: str) -> int:
        known = self._channels.get(topic)
        if known is not None:
            if known[1] != schema_name:
                raise RecordingError(f"topic {topic} already carries {known[1]}, cannot write {schema_name} on it")
            return known[0]
        if not topic.startswith("/"):
            raise RecordingError(f"topic names start with '/', got {topic!r}")
        sid = self._schema_ids.get(schema_name)
        if sid is None:
            data = _schemas.schema_bytes(schema_name)
            sid = self._mcap.register_schema(schema_name, _schemas.SCHEMA_ENCODING, data)
            self._schema_ids[schema_name] = sid
            self._chunk_bytes += len(data) + 64
        cid = self._mcap.register_channel(topic, _schemas.MESSAGE_ENCODING, sid)
        self._chunk_bytes += len(topic) + 64
        self._channels[topic] = (cid, schema_name)
        self._sequence[cid] = 0
        return cid

    def write(self, topic: str, schema_name: str, message: Mapping[str, Any], publish_time_ns: int,
              log_time_ns: int | None = None) -> None:
        """Write one message on ``topic`` (channel made on first use) with schema ``schema_name``.

        ``publish_time_ns``: capture time; ``log_time_ns``: receive time
        (None: the publish time), both int nanoseconds >= 0.
        """
        pub, log = self._times(publish_time_ns, log_time_ns)
        self._add(topic, schema_name, encode_message(message), pub, log)

    def write_encoded(self, topic: str, schema_name: str, data: bytes, publish_time_ns: int,
                      log_time_ns: int | None = None) -> None:
        """:meth:`write` of a message already encoded (``data``: the bytes :func:`encode_message` gives for
        it, or a fast path's same bytes), for writers that encode many messages at once."""
        pub, log = self._times(publish_time_ns, log_time_ns)
        self._add(topic, schema_name, data, pub, log)

    def _times(self, publish_time_ns: int, log_time_ns: int | None) -> tuple[int, int]:
        """Checked (publish, log) times; also brings the camera topics before the first message."""
        if self._closed:
            raise RecordingError(f"{self.path} is closed; open a new RecordingWriter")
        pub = int(publish_time_ns)
        log = pub if log_time_ns is None else int(log_time_ns)
        if pub < 0 or log < 0:
            raise RecordingError(f"message times are nanoseconds >= 0, got publish={pub} log={log}")
        if not self._camera_topics_done:
            self._camera_topics_done = True
            self._write_camera_topics(pub)
        return pub, log

    def _add(self, topic: str, schema_name: str, data: bytes, pub: int, log: int) -> None:
        # the per-message path (a recording has millions of messages): no calls it can do without
        known = self._channels.get(topic)
        cid = known[0] if known is not None and known[1] == schema_name else self._channel(topic, schema_name)
        t0 = self._chunk_t0
        if t0 is None:
            self._chunk_t0 = self._chunk_t1 = log
        else:
            t1 = self._chunk_t1
            lo, hi = (log if log < t0 else t0), (log if log > t1 else t1)
            if hi - lo >= self._chunk_ns:
                self._close_chunk()
                self._chunk_t0 = self._chunk_t1 = log
            else:
                self._chunk_t0, self._chunk_t1 = lo, hi
        seq = self._sequence[cid]
        self._sequence[cid] = (seq + 1) & 0xFFFFFFFF
        self._mcap.add_message(cid, log, data, pub, seq)
        self.message_count += 1
        self._chunk_bytes += len(data) + MSG_OVERHEAD
        if self._chunk_bytes >= self.config.chunk_size:
            self._close_chunk()
        if self._tap is not None:
            self._tap(topic, schema_name, data, pub)

    def write_all(self, items: Iterable[tuple[str, str, bytes]], publish_time_ns: int,
                  log_time_ns: int | None = None) -> None:
        """:meth:`write_encoded` of each ``(topic, schema_name, data)`` at the same times: the messages of one
        frame pair (:mod:`collect.frame_messages`)."""
        pub, log = self._times(publish_time_ns, log_time_ns)
        for topic, schema_name, data in items:
            self._add(topic, schema_name, data, pub, log)

    def _close_chunk(self) -> None:
        """Finish the open chunk and hand it to the operating system (survives a SIGKILL)."""
        self._mcap.flush()
        self._chunk_bytes = 0
        self._chunk_t0 = None

    def _write_camera_topics(self, t_ns: int) -> None:
        from collect import foxglove_messages as viz

        assert self.calibration is not None
        for topic, schema_name, msg in viz.camera_messages(t_ns, self.calibration):
            self.write(topic, schema_name, msg, t_ns)

    def add_metadata(self, name: str, values: Mapping[str, str]) -> None:
        """Add a metadata record ``name`` with string keys and values."""
        if not all(isinstance(k, str) and isinstance(v, str) for k, v in values.items()):
            raise RecordingError(f"metadata {name!r}: keys and values must be strings (JSON-encode structures)")
        self._mcap.add_metadata(name, dict(values))
        self._file.flush()

    def add_attachment(self, name: str, data: bytes, media_type: str) -> None:
        """Attach a file (``data`` bytes) under ``name`` with its media type."""
        now = _now_ns() if self._clock_ns is None else int(self._clock_ns())
        self._mcap.add_attachment(create_time=now, log_time=now, name=name, media_type=media_type,
                                  data=bytes(data))
        self._file.flush()

    def close(self, status: str = "ok", detail: str = "") -> None:
        """Finish the file: last chunk, an ``end`` metadata record, indexes, summary, footer. Idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            ended = _utc_now() if self._clock_ns is None else _utc_from_ns(int(self._clock_ns()))
            self._mcap.add_metadata("end", {"status": status, "detail": detail, "ended_utc": ended,
                                            "messages": str(self.message_count)})
            self._mcap.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        finally:
            self._file.close()


def _now_ns() -> int:
    import time

    return time.time_ns()


def _utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _utc_from_ns(t_ns: int) -> str:
    return _dt.datetime.fromtimestamp(t_ns / 1e9, tz=_dt.timezone.utc).isoformat(timespec="seconds")
