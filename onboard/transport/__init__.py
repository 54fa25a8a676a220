"""How onboard's nodes talk: one :class:`Transport` seam, three implementations.

* :mod:`~onboard.transport.base` — the protocol and what it delivers;
* :mod:`~onboard.transport.memory` — in-process, deterministic (:class:`MemoryBus`,
  :class:`MemoryTransport`);
* :mod:`~onboard.transport.zenoh` — the network (:class:`ZenohTransport`,
  :class:`ZenohConfig`); imported on first use, so the rest works without loading
  zenoh;
* :mod:`~onboard.transport.recorded` — any transport, with everything in and out
  recorded to MCAP (:class:`RecordedTransport`).
"""

from typing import Any

from onboard.transport.base import (
    Handle,
    LivelinessEvent,
    Received,
    Rejected,
    Transport,
    TransportStats,
)
from onboard.transport.errors import (
    TransportConfigError,
    TransportError,
    TransportOpenError,
    TransportStateError,
)
from onboard.transport.memory import MemoryBus, MemoryTransport
from onboard.transport.recorded import RecordedTransport

__all__ = [
    "Handle",
    "LivelinessEvent",
    "MemoryBus",
    "MemoryTransport",
    "Received",
    "RecordedTransport",
    "Rejected",
    "TlsConfig",
    "Transport",
    "TransportConfigError",
    "TransportError",
    "TransportOpenError",
    "TransportStateError",
    "TransportStats",
    "ZenohConfig",
    "ZenohTransport",
]

_ZENOH_NAMES = ("TlsConfig", "ZenohConfig", "ZenohTransport")


def __getattr__(name: str) -> Any:
    if name in _ZENOH_NAMES:
        from onboard.transport import zenoh as _zenoh

        return getattr(_zenoh, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
