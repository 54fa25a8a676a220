"""Rotating recordings for long-running processes (the daemon).

A :class:`RotatingRecorder` writes ``DIR/<stem>_0000.mcap``, then ``<stem>_0001.mcap``
and so on: before a message is written, the current file is finished and the next one
started when the current file holds at least one message and

* its size (:attr:`McapRecorder.size_bytes`: written bytes plus the open chunk,
  uncompressed) has reached ``max_bytes``, or
* the message's log time is ``max_duration_ns`` or more after the file's first message.

So a file ends at most one message (and its summary) past ``max_bytes``. Every file is
self-contained: it carries the schemas and channels of every topic registered so far
(also those registered in earlier files), so each one can be read alone. Sequence
numbers continue across files, so a reader of consecutive files can tell a loss from a
rotation. Rotation depends only on what was written, never on the wall clock: the same
calls give the same files. Files are never overwritten (``overwrite=True`` allows it).
"""

from __future__ import annotations

import threading
from pathlib import Path
from types import TracebackType
from typing import Any, Self

from onboard.errors import OutputError
from onboard.recording.errors import RecorderStateError, RecordingValueError
from onboard.recording.writer import DEFAULT_CHUNK_SIZE, ChannelSpec, McapRecorder, schema_bytes

__all__ = ["RotatingRecorder"]

_NEW, _STARTED, _FINISHED = "not started", "started", "finished"


class RotatingRecorder:
    """A :class:`~onboard.recording.writer.Recorder` over a numbered series of files."""

    def __init__(
        self,
        directory: str | Path,
        stem: str = "recording",
        *,
        max_bytes: int | None = None,
        max_duration_ns: int | None = None,
        profile: str = "onboard",
        library: str = "onboard",
        compression: str = "zstd",
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        chunked: bool = True,
        overwrite: bool = False,
    ) -> None:
        if max_bytes is not None and max_bytes < 1:
            raise RecordingValueError("max_bytes", max_bytes, "is not a positive size")
        if max_duration_ns is not None and max_duration_ns < 1:
            raise RecordingValueError("max_duration_ns", max_duration_ns, "is not positive")
        if not stem or "/" in stem:
            raise RecordingValueError("stem", stem, "is not a file name stem")
        self.directory = Path(directory)
        self.stem = stem
        self.max_bytes = max_bytes
        self.max_duration_ns = max_duration_ns
        # The same, as limits no file reaches when there is none (one comparison each).
        self._limit_bytes = max_bytes if max_bytes is not None else 2**64
        self._limit_ns = max_duration_ns if max_duration_ns is not None else 2**64
        self._options: dict[str, Any] = {
            "profile": profile,
            "library": library,
            "compression": compression,
            "chunk_size": chunk_size,
            "chunked": chunked,
            "overwrite": overwrite,
        }
        self._lock = threading.RLock()
        self._state = _NEW
        self._current: McapRecorder | None = None
        self._specs: dict[str, ChannelSpec] = {}
        self.paths: list[Path] = []

    @property
    def state(self) -> str:
        return self._state

    @property
    def current_path(self) -> Path | None:
        """The file being written (None before start and after finish)."""
        return self.paths[-1] if self._current is not None else None

    def path_of(self, index: int) -> Path:
        return self.directory / f"{self.stem}_{index:04d}.mcap"

    # -- lifecycle ---------------------------------------------------------------------
    def start(self) -> Self:
        """Create the directory if needed and start the first file."""
        with self._lock:
            if self._state == _STARTED:
                return self
            if self._state == _FINISHED:
                raise RecorderStateError("start", _FINISHED)
            try:
                self.directory.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise OutputError(
                    f"cannot create the recording folder ({exc.strerror or exc})",
                    subject=str(self.directory),
                ) from None
            self._open_next()
            self._state = _STARTED
            return self

    def _open_next(self, previous: McapRecorder | None = None) -> McapRecorder:
        """Start the next file, with every topic so far, numbered on from ``previous``."""
        path = self.path_of(len(self.paths))
        rec = McapRecorder(path, **self._options).start()
        self.paths.append(path)
        self._current = rec
        for topic, spec in self._specs.items():
            rec.register(spec, next_sequence=previous.next_sequence(topic) if previous else 0)
        return rec

    def rotate(self) -> None:
        """Finish the current file and start the next one now."""
        with self._lock:
            self._rotated()

    def _rotated(self) -> McapRecorder:
        current = self._require_started("rotate")
        current.finish()
        self._current = None
        return self._open_next(current)

    def finish(self) -> None:
        """Finish the current file. Idempotent."""
        with self._lock:
            if self._state == _FINISHED:
                return
            self._state = _FINISHED
            current, self._current = self._current, None
            if current is not None:
                current.finish()

    def flush(self, *, close_chunk: bool = False) -> None:
        with self._lock:
            if self._current is not None:
                self._current.flush(close_chunk=close_chunk)

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.finish()

    def _require_started(self, action: str) -> McapRecorder:
        if self._current is None:
            raise RecorderStateError(action, self._state)
        return self._current

    # -- channels and messages -----------------------------------------------------------
    def channel(
        self,
        topic: str,
        schema_name: str,
        schema: dict[str, Any] | bytes | None,
        *,
        encoding: str = "msgpack",
        metadata: dict[str, str] | None = None,
    ) -> None:
        """Register a topic in this file and every later one (see
        :meth:`McapRecorder.channel`)."""
        spec = ChannelSpec(
            topic=topic,
            schema_name=schema_name if schema is not None else "",
            schema_data=schema_bytes(schema),
            schema_encoding="jsonschema" if schema is not None else "",
            message_encoding=encoding,
            metadata=dict(metadata or {}),
        )
        with self._lock:
            self._require_started("register a channel").register(spec)
            self._specs.setdefault(topic, spec)

    def has_channel(self, topic: str) -> bool:
        with self._lock:
            return topic in self._specs

    def _before_message(self, log_time_ns: int) -> McapRecorder:
        """The file the next message goes to: the current one, or the next if the
        current one is full (see the module docstring)."""
        current = self._current
        if current is None:
            raise RecorderStateError("write", self._state)
        first = current.first_log_time_ns
        if first is not None and (  # the file holds a message
            current.size_bytes >= self._limit_bytes
            or (isinstance(log_time_ns, int) and log_time_ns - first >= self._limit_ns)
        ):
            return self._rotated()
        return current

    def write(
        self, topic: str, log_time_ns: int, payload: Any, *, publish_time_ns: int | None = None
    ) -> None:
        with self._lock:
            current = self._before_message(log_time_ns)
            current.write(topic, log_time_ns, payload, publish_time_ns=publish_time_ns)

    def write_raw(
        self, topic: str, log_time_ns: int, data: bytes, *, publish_time_ns: int | None = None
    ) -> None:
        lock = self._lock
        lock.acquire()  # not ``with``: twice the cost, on every message
        try:
            current = self._before_message(log_time_ns)
            current.write_raw(topic, log_time_ns, data, publish_time_ns=publish_time_ns)
        finally:
            lock.release()

    def __repr__(self) -> str:
        return f"RotatingRecorder({str(self.directory)!r}, {self.stem!r}, {len(self.paths)} files)"
