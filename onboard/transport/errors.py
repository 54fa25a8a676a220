"""Errors of the transports, rooted at :class:`onboard.errors.OnboardError`.

A bad *message* is not a transport error: it is a
:class:`~onboard.messages.errors.MessageError`, counted and handed to the
subscription's ``on_reject``, never raised into the transport's caller.
"""

from __future__ import annotations

from onboard.errors import ConfigError, OnboardError

__all__ = ["TransportConfigError", "TransportError", "TransportOpenError", "TransportStateError"]


class TransportError(OnboardError):
    """A transport cannot do what was asked."""


class TransportStateError(TransportError):
    """An operation the transport's lifecycle state does not allow (e.g. publish before
    ``open()`` or after ``close()``)."""

    def __init__(self, action: str, state: str) -> None:
        self.action = action
        self.state = state
        super().__init__(
            f"cannot {action}: the transport is {state}",
            subject="transport",
            hint="open() it first; a closed transport cannot be reopened",
        )


class TransportOpenError(TransportError):
    """The session could not be opened (e.g. a listen port is in use)."""

    def __init__(self, endpoints: tuple[str, ...], reason: str) -> None:
        self.endpoints = endpoints
        self.reason = reason
        super().__init__(
            reason,
            subject=", ".join(endpoints) or "zenoh session",
            hint="check the endpoints (is the port free? is the peer reachable?)",
        )


class TransportConfigError(ConfigError):
    """A transport configuration value is invalid."""

    def __init__(self, field: str, value: object, rule: str) -> None:
        self.field = field
        self.value = value
        self.rule = rule
        super().__init__(f"{value!r} {rule}", subject=field)
