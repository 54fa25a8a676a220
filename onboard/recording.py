"""MCAP recording: one writer and one reader for every recording the product makes.

Conventions (DESIGN.md, "Wire and recording conventions"): payloads are msgpack
(message encoding ``msgpack``) described by a JSON Schema (schema encoding
``jsonschema``); visual channels for Foxglove use JSON with the ``foxglove.*`` schemas.
Times are integer nanoseconds.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import msgpack

__all__ = ["McapRecorder", "RecordedMessage", "read_messages"]


@dataclass(frozen=True)
class RecordedMessage:
    topic: str
    schema_name: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    payload: Any


class McapRecorder:
    """Writes msgpack (or JSON) messages to an MCAP file.

    ``start()`` opens the file; ``channel()`` registers a topic once; ``write()`` adds a
    message; ``finish()`` is idempotent and ``__exit__`` calls it.
    """

    def __init__(self, path: str | Path, *, profile: str = "onboard") -> None:
        self.path = Path(path)
        self.profile = profile
        self._file = None
        self._writer = None
        self._channels: dict[str, int] = {}
        self._encodings: dict[str, str] = {}
        self._sequence: dict[str, int] = {}

    def start(self) -> McapRecorder:
        from mcap.writer import Writer

        if self._writer is None:
            self._file = open(self.path, "wb")  # noqa: SIM115 - closed in finish()
            self._writer = Writer(self._file)
            self._writer.start(profile=self.profile, library="onboard")
        return self

    def channel(
        self,
        topic: str,
        schema_name: str,
        schema: dict[str, Any],
        *,
        encoding: str = "msgpack",
        metadata: dict[str, str] | None = None,
    ) -> None:
        """Register ``topic`` with a JSON Schema; ``encoding`` is msgpack or json."""
        assert self._writer is not None, "start() first"
        if topic in self._channels:
            return
        sid = self._writer.register_schema(
            name=schema_name, encoding="jsonschema", data=json.dumps(schema).encode()
        )
        self._channels[topic] = self._writer.register_channel(
            topic=topic, message_encoding=encoding, schema_id=sid, metadata=metadata or {}
        )
        self._encodings[topic] = encoding
        self._sequence[topic] = 0

    def write(
        self, topic: str, log_time_ns: int, payload: Any, *, publish_time_ns: int | None = None
    ) -> None:
        assert self._writer is not None, "start() first"
        if self._encodings[topic] == "json":
            data = json.dumps(payload, separators=(",", ":")).encode()
        else:
            data = msgpack.packb(payload, use_bin_type=True)
        self.write_raw(topic, log_time_ns, data, publish_time_ns=publish_time_ns)

    def write_raw(
        self, topic: str, log_time_ns: int, data: bytes, *, publish_time_ns: int | None = None
    ) -> None:
        """Add an already-encoded message (the bytes are recorded verbatim)."""
        assert self._writer is not None, "start() first"
        seq = self._sequence[topic]
        self._sequence[topic] = seq + 1
        self._writer.add_message(
            channel_id=self._channels[topic],
            log_time=int(log_time_ns),
            data=data,
            publish_time=int(log_time_ns if publish_time_ns is None else publish_time_ns),
            sequence=seq,
        )

    def finish(self) -> None:
        if self._writer is not None:
            self._writer.finish()
            self._writer = None
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> McapRecorder:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.finish()


def read_messages(path: str | Path, topics: list[str] | None = None) -> Iterator[RecordedMessage]:
    """Decode every message of an MCAP file written by :class:`McapRecorder`, in log order."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(topics=topics, log_time_order=True):
            if channel.message_encoding == "json":
                payload = json.loads(message.data)
            else:
                payload = msgpack.unpackb(message.data, raw=False)
            yield RecordedMessage(
                topic=channel.topic,
                schema_name=schema.name if schema else "",
                log_time_ns=message.log_time,
                publish_time_ns=message.publish_time,
                sequence=message.sequence,
                payload=payload,
            )
