"""A transport that records everything it sends and receives to MCAP.

:class:`RecordedTransport` wraps any :class:`~onboard.transport.base.Transport` and a
:class:`~onboard.recording.writer.Recorder`. Every message goes to the recording
verbatim, as the bytes that crossed the wire, on a topic that says its direction and
its outcome:

=========================  ===================================================  ==========
topic                      what                                                 encoding
=========================  ===================================================  ==========
``/out/<key>``             every message this node published on ``<key>``       msgpack
``/in/<key>``              every message received on ``<key>`` and accepted     msgpack
``/rejected/<key>``        every message received on ``<key>`` and refused      raw bytes
``/rejections``            why each refused message was refused                 msgpack
``/rejections/suppressed`` with a limit: refusals counted, not recorded verbatim    json
``/liveliness``            liveliness tokens seen appearing and going           msgpack
=========================  ===================================================  ==========

``/out`` and ``/in`` channels register the envelope schema of the message type the key
table puts on the key (``onboard.Envelope`` for keys outside the table); a refused
message is by definition not one, so ``/rejected`` channels have no schema and message
encoding ``application/octet-stream``. ``/rejections`` carries
:class:`~onboard.messages.types.MessageRejected` and ``/liveliness``
:class:`~onboard.messages.types.LivelinessChange`, bare. Channel metadata repeat the
key, the direction (``in``/``out``) and the outcome (``sent``, ``accepted`` or
``rejected``). Bytes published verbatim are recorded as they are, like any others.

Times: a sent message is logged at the transport clock's time of sending (its publish
time too, unless an :class:`~onboard.messages.envelope.Envelope` was given: then its
stamp); a received one at its reception time (``Received.received_ns``), with the
sender's stamp as publish time when it was accepted. A message received by several
matching subscriptions is recorded once per subscription. A key's channel is
registered by its first message; the others only look its topic up, the recording of
every accepted message being on the daemon's hot path. The recorder's lifecycle
belongs to the caller: this wrapper neither starts nor finishes it; it is thread-safe,
and a failure to record is logged and counted (:attr:`RecordedTransport.
recording_errors`) but never stops a message.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from types import TracebackType
from typing import Any, Self

from onboard.clock import Clock
from onboard.messages import keys
from onboard.messages.envelope import ENVELOPE_SCHEMA_NAME, Envelope, encode, envelope_schema
from onboard.messages.errors import ValidationError
from onboard.messages.schemas import json_schema, message_info, to_payload
from onboard.messages.types import LivelinessChange, MessageRejected
from onboard.recording.writer import Recorder
from onboard.transport.base import (
    Handle,
    LivelinessCallback,
    LivelinessEvent,
    MessageCallback,
    Received,
    RejectCallback,
    Rejected,
    Transport,
    TransportStats,
)
from onboard.transport.errors import TransportStateError

__all__ = [
    "LIVELINESS_TOPIC",
    "RAW_ENCODING",
    "REJECTIONS_TOPIC",
    "SUPPRESSED_TOPIC",
    "RecordedTransport",
    "in_topic",
    "out_topic",
    "rejected_topic",
]

REJECTIONS_TOPIC = "/rejections"
SUPPRESSED_TOPIC = "/rejections/suppressed"
_SUPPRESSED = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "onboard.RejectionsSuppressed",
    "description": "refusals on one key in one second counted but not recorded verbatim",
    "type": "object",
    "properties": {
        "key": {"type": "string"},
        "second": {"type": "integer", "description": "the receiver's clock, whole seconds"},
        "suppressed": {"type": "integer", "minimum": 1},
        "recorded": {"type": "integer", "minimum": 0},
    },
    "required": ["key", "second", "suppressed", "recorded"],
}
LIVELINESS_TOPIC = "/liveliness"
#: Message encoding of the channels of refused bytes.
RAW_ENCODING = "application/octet-stream"


_log = logging.getLogger(__name__)


def out_topic(key: str) -> str:
    return f"/out/{key}"


def in_topic(key: str) -> str:
    return f"/in/{key}"


def rejected_topic(key: str) -> str:
    return f"/rejected/{key}"


# The topic of each outcome, and the direction it records.
_TOPIC_OF = {"sent": out_topic, "accepted": in_topic, "rejected": rejected_topic}
_DIRECTION_OF = {"sent": "out", "accepted": "in", "rejected": "in"}


def _clean(text: str, limit: int) -> str:
    text = "".join(c if c.isprintable() else " " for c in text)
    return text if len(text) <= limit else text[: limit - 3] + "..."


class RecordedTransport:
    """``inner`` with everything it sends and receives recorded to ``recorder``."""

    def __init__(
        self, inner: Transport, recorder: Recorder, *, rejections_per_key_s: int | None = None
    ) -> None:
        self.inner = inner
        self.recorder = recorder
        self._lock = threading.RLock()
        self._recording_errors = 0
        # A flood of refused messages must not cost the node what recording each one
        # would: with a limit, the first ``rejections_per_key_s`` refusals per key and
        # second (of the receiver's clock) are recorded verbatim; the others are counted,
        # and each second's count is recorded on SUPPRESSED_TOPIC.
        self.rejections_per_key_s = rejections_per_key_s
        self._window: dict[str, tuple[int, int, int]] = {}  # key: (second, recorded, dropped)
        self.rejections_suppressed = 0
        # Per outcome, key -> topic of the keys whose channel is registered: the path of
        # every message then costs a dict look-up, not a topic to build and a registration
        # to check (a recorder never forgets a channel; a rotating one carries it on).
        self._topics: dict[str, dict[str, str]] = {outcome: {} for outcome in _TOPIC_OF}
        self._sent_topics = self._topics["sent"]
        self._accepted_topics = self._topics["accepted"]

    @property
    def recording_errors(self) -> int:
        """Messages that could not be recorded (e.g. the recorder was finished first);
        each is logged, and the message is still sent or delivered."""
        return self._recording_errors

    # -- the Transport protocol, delegated ---------------------------------------------
    @property
    def node_id(self) -> str:
        return self.inner.node_id

    @property
    def clock(self) -> Clock:
        return self.inner.clock

    @property
    def is_open(self) -> bool:
        return self.inner.is_open

    def open(self) -> Self:
        self.inner.open()
        return self

    def close(self) -> None:
        self.inner.close()
        with self._lock:  # the last second's suppressed refusals, counted, not lost
            pending, self._window = self._window, {}
            for key, (second, recorded, dropped) in pending.items():
                if dropped:
                    self._guarded(self._write_suppressed, key, second, recorded, dropped)

    def _write_suppressed(self, key: str, second: int, recorded: int, dropped: int) -> None:
        self._ensure_json(SUPPRESSED_TOPIC, "onboard.RejectionsSuppressed", _SUPPRESSED)
        self.recorder.write(
            SUPPRESSED_TOPIC,
            max(self.clock.now_ns(), (second + 1) * 1_000_000_000 - 1),
            {"key": key, "second": second, "suppressed": dropped, "recorded": recorded},
        )

    def __enter__(self) -> Self:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def stats(self) -> TransportStats:
        return self.inner.stats()

    def seal(self, key: str, body: Any) -> bytes:
        return self.inner.seal(key, body)

    def publish(self, key: str, message: Any) -> bytes:
        """Seal (or encode) ``message``, record it on ``/out/<key>``, then send it (so the
        recording has it before any delivery it causes)."""
        if not self.inner.is_open:
            raise TransportStateError("publish", "not open")
        keys.check_key(key)
        if isinstance(message, (bytes, bytearray, memoryview)):
            data, stamp = bytes(message), None
        elif isinstance(message, Envelope):
            data, stamp = encode(message), message.stamp_ns
        else:
            data, stamp = self.inner.seal(key, message), None
        now = self.clock.now_ns()
        pub_t = now if stamp is None else stamp
        try:
            topic = self._sent_topics.get(key) or self._registered(key, "sent")
            self.recorder.write_raw(topic, now, data, publish_time_ns=pub_t)
        except Exception:  # recording must never stop the traffic it records
            self._failed()
        return self.inner.publish(key, data)

    def subscribe(
        self,
        key_expr: str,
        callback: MessageCallback,
        *,
        on_reject: RejectCallback | None = None,
        record_accepted: bool = True,
        max_rate_per_s: float | None = None,
    ) -> Handle:
        """As :meth:`Transport.subscribe`, recording what arrives. With
        ``record_accepted=False`` accepted messages are left for the caller to record
        with :meth:`record_accepted` — when it processes them, so that the recording
        holds them in the order they were acted on (a daemon that queues its input)."""

        record = self.record_accepted

        def accepted(msg: Received) -> None:
            record(msg)
            callback(msg)

        def rejected(msg: Rejected) -> None:
            self._guarded(self._record_rejection, msg)
            if on_reject is not None:
                on_reject(msg)

        return self.inner.subscribe(
            key_expr,
            accepted if record_accepted else callback,
            on_reject=rejected,
            max_rate_per_s=max_rate_per_s,
        )

    def record_accepted(self, msg: Received) -> None:
        """Record an accepted message on ``/in/<key>`` (see :meth:`subscribe`)."""
        try:
            topic = self._accepted_topics.get(msg.key) or self._registered(msg.key, "accepted")
            self.recorder.write_raw(
                topic, msg.received_ns, msg.data, publish_time_ns=msg.envelope.stamp_ns
            )
        except Exception:  # recording must never stop the traffic it records
            self._failed()

    def record_rejection(self, msg: Rejected) -> None:
        """Record a message refused after the transport accepted it (by the receiver's
        own checks): its bytes on ``/rejected/<key>``, why on ``/rejections``."""
        self._guarded(self._record_rejection, msg)

    def declare_token(self, key: str) -> Handle:
        return self.inner.declare_token(key)

    def alive(self, key_expr: str, *, timeout_s: float = 1.0) -> list[str]:
        return self.inner.alive(key_expr, timeout_s=timeout_s)

    def subscribe_liveliness(
        self, key_expr: str, callback: LivelinessCallback, *, history: bool = True
    ) -> Handle:
        def seen(event: LivelinessEvent) -> None:
            self._guarded(self._record_liveliness, event)
            callback(event)

        return self.inner.subscribe_liveliness(key_expr, seen, history=history)

    # -- recording -------------------------------------------------------------------------
    def _guarded(self, record: Callable[..., None], *args: Any) -> None:
        try:
            record(*args)
        except Exception:  # recording must never stop the traffic it records
            self._failed()

    def _failed(self) -> None:
        """Count and log the exception being handled: a message that was not recorded."""
        with self._lock:
            self._recording_errors += 1
        _log.exception("recording failed on %s", self.node_id)

    def _record_liveliness(self, event: LivelinessEvent) -> None:
        change = LivelinessChange(key=_clean(event.key, 256), alive=event.alive)
        with self._lock:
            self._ensure(LIVELINESS_TOPIC, LivelinessChange)
            self.recorder.write(LIVELINESS_TOPIC, event.received_ns, to_payload(change))

    def _ensure(self, topic: str, message_type: type) -> None:
        if not self.recorder.has_channel(topic):
            self.recorder.channel(topic, message_info(message_type).name, json_schema(message_type))

    def _registered(self, key: str, outcome: str) -> str:
        """Register the channel of ``key``'s messages with ``outcome`` (``sent``,
        ``accepted``, ``rejected``) unless the recorder has it; returns its topic."""
        topic = _TOPIC_OF[outcome](key)
        with self._lock:
            if not self.recorder.has_channel(topic):
                metadata = {"key": key, "direction": _DIRECTION_OF[outcome], "outcome": outcome}
                if outcome == "rejected":
                    self.recorder.channel(topic, "", None, encoding=RAW_ENCODING, metadata=metadata)
                else:
                    body_type = keys.message_type_of(key)
                    name = ENVELOPE_SCHEMA_NAME
                    if body_type is not None:
                        name = message_info(body_type).name
                    schema = envelope_schema(body_type)
                    self.recorder.channel(topic, name, schema, metadata=metadata)
            self._topics[outcome][key] = topic
        return topic

    def _admit_rejection(self, key: str, t_ns: int) -> bool:
        """Whether this refusal is recorded verbatim (see ``rejections_per_key_s``)."""
        limit = self.rejections_per_key_s
        if limit is None:
            return True
        second = t_ns // 1_000_000_000
        window, recorded, dropped = self._window.get(key, (second, 0, 0))
        if second != window:
            if dropped:
                self._write_suppressed(key, window, recorded, dropped)
            window, recorded, dropped = second, 0, 0
        admit = recorded < limit
        self._window[key] = (window, recorded + admit, dropped + (not admit))
        if not admit:
            self.rejections_suppressed += 1
        return admit

    def _ensure_json(self, topic: str, name: str, schema: dict[str, Any]) -> None:
        if not self.recorder.has_channel(topic):
            self.recorder.channel(topic, name, schema, encoding="json")

    def _record_rejection(self, msg: Rejected) -> None:
        with self._lock:
            if not self._admit_rejection(msg.key, msg.received_ns):
                return
        err = msg.error
        field_path = err.field if isinstance(err, ValidationError) else ""
        record = MessageRejected(
            key=_clean(msg.key, 256),
            error=type(err).__name__,
            field_path=_clean(field_path, 256),
            reason=_clean(str(err), 512),
            size_bytes=min(len(msg.data), 2**31 - 1),
        )
        t = msg.received_ns
        with self._lock:
            topic = self._topics["rejected"].get(msg.key) or self._registered(msg.key, "rejected")
            self.recorder.write_raw(topic, t, msg.data, publish_time_ns=t)
            self._ensure(REJECTIONS_TOPIC, MessageRejected)
            self.recorder.write(REJECTIONS_TOPIC, t, to_payload(record))
