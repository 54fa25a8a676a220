"""Telling systemd how the daemon is doing: the sd_notify protocol, without libsystemd.

Under ``Type=notify`` (``systemd/onboard@.service``) systemd waits for ``READY=1`` before
it counts the daemon as started, and with ``WatchdogSec=`` it restarts a daemon that has
not sent ``WATCHDOG=1`` for that long. The protocol is small enough to speak directly:
newline-separated ``KEY=value`` lines in one datagram to the unix socket named by
``$NOTIFY_SOCKET`` (a path, or an abstract socket written with a leading ``@``), and the
watchdog period in ``$WATCHDOG_USEC``, meant for the process ``$WATCHDOG_PID`` when set.

:class:`Notifier` owns that conversation. Outside systemd (no ``$NOTIFY_SOCKET``) every
call is a no-op, so the daemon calls it unconditionally. Telling systemd is a courtesy,
never a reason to stop: a send that fails (systemd restarted, socket gone, queue full) is
logged once per outage and dropped; nothing here raises, and nothing blocks the main
loop (the socket is non-blocking).

The notifier reads no clock: the main loop passes its reading to :meth:`Notifier.due`
and :meth:`Notifier.watchdog`, so that keep-alives follow the daemon's clock and tests
are exact. systemd counts the watchdog in real time, so that reading must advance at
least as fast as real time (a monotonic wall clock; a simulation clock only when it
runs at or above real speed). Keep-alives go out every half period, as systemd advises.
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Mapping
from types import TracebackType
from typing import Self

__all__ = ["Notifier"]

_log = logging.getLogger(__name__)

_US_PER_S = 1_000_000


def _socket_address(value: str) -> str | bytes | None:
    """The ``sendto`` address of a ``$NOTIFY_SOCKET`` value; None when it is not one."""
    if value.startswith("/"):
        return value
    if value.startswith("@") and len(value) > 1:
        return b"\0" + value[1:].encode()
    return None


def _watchdog_usec(environ: Mapping[str, str], pid: int) -> int | None:
    """The watchdog period meant for process ``pid``, microseconds; None when it has none."""
    raw_usec = environ.get("WATCHDOG_USEC")
    if raw_usec is None:
        return None
    raw_pid = environ.get("WATCHDOG_PID")
    if raw_pid is not None:
        try:
            if int(raw_pid) != pid:
                return None  # the watchdog is meant for another process (a parent)
        except ValueError:
            _log.warning("WATCHDOG_PID=%r is not a process id; watchdog off", raw_pid)
            return None
    try:
        usec = int(raw_usec)
    except ValueError:
        usec = 0
    if usec <= 0:
        _log.warning("WATCHDOG_USEC=%r is not a positive integer; watchdog off", raw_usec)
        return None
    return usec


def _one_line(text: str) -> str:
    """``text`` fit for one ``KEY=value`` line of the protocol."""
    return " ".join(text.splitlines())


class Notifier:
    """The daemon's side of the sd_notify protocol; a no-op without a notify socket.

    ``address`` is a ``$NOTIFY_SOCKET`` value (``/run/…`` or ``@name``), None outside
    systemd; ``watchdog_usec`` the watchdog period meant for this process, None when it
    has none. Usually built by :meth:`from_environment`. The main loop::

        notifier.ready(status="idle")
        while running:
            ...
            now_s = clock.now_s()
            if notifier.due(now_s):
                notifier.watchdog(now_s)
        notifier.stopping()
    """

    def __init__(self, address: str | None, *, watchdog_usec: int | None = None) -> None:
        self._address: str | bytes | None = None
        if address:
            self._address = _socket_address(address)
            if self._address is None:
                _log.warning(
                    "NOTIFY_SOCKET=%r is neither a path nor an @abstract name; "
                    "not notifying systemd",
                    address,
                )
        self._name = address or ""
        self._watchdog_usec = watchdog_usec if self._address is not None else None
        self._socket: socket.socket | None = None
        self._failing = False
        self._last_keep_alive_s: float | None = None

    @classmethod
    def from_environment(
        cls, environ: Mapping[str, str] | None = None, *, pid: int | None = None
    ) -> Notifier:
        """The notifier systemd set this process up for: ``$NOTIFY_SOCKET``,
        ``$WATCHDOG_USEC`` and ``$WATCHDOG_PID`` of ``environ`` (default ``os.environ``);
        the watchdog is on only when ``$WATCHDOG_PID`` is unset or is ``pid`` (default
        this process)."""
        env = os.environ if environ is None else environ
        this_pid = os.getpid() if pid is None else pid
        return cls(env.get("NOTIFY_SOCKET"), watchdog_usec=_watchdog_usec(env, this_pid))

    @property
    def enabled(self) -> bool:
        """Whether messages go anywhere (a usable notify socket was given)."""
        return self._address is not None

    @property
    def watchdog_interval_s(self) -> float | None:
        """Seconds between keep-alives (half the watchdog period); None when no
        watchdog is asked for."""
        if self._watchdog_usec is None:
            return None
        return self._watchdog_usec / _US_PER_S / 2

    def due(self, now_s: float) -> bool:
        """Whether a keep-alive is due at ``now_s`` (the main loop's clock reading):
        none was sent yet, or the last was sent at least :attr:`watchdog_interval_s`
        before. Always False without a watchdog. A reading earlier than the last one
        (another clock) counts as due: a keep-alive too many does no harm."""
        interval_s = self.watchdog_interval_s
        if interval_s is None:
            return False
        last_s = self._last_keep_alive_s
        return last_s is None or now_s < last_s or now_s - last_s >= interval_s

    def ready(self, status: str | None = None) -> None:
        """Start-up is complete (``READY=1``), with a status line when given."""
        fields = ["READY=1"]
        if status is not None:
            fields.append(f"STATUS={_one_line(status)}")
        self._send(fields)

    def status(self, text: str) -> None:
        """A one-line status for ``systemctl status`` (``STATUS=…``)."""
        self._send([f"STATUS={_one_line(text)}"])

    def watchdog(self, now_s: float | None = None) -> None:
        """A keep-alive (``WATCHDOG=1``); ``now_s``, the main loop's clock reading, is
        remembered for :meth:`due`."""
        if now_s is not None:
            self._last_keep_alive_s = now_s
        self._send(["WATCHDOG=1"])

    def stopping(self) -> None:
        """Shutdown has begun (``STOPPING=1``)."""
        self._send(["STOPPING=1"])

    def close(self) -> None:
        """Close the socket; later messages open it again."""
        if self._socket is not None:
            self._socket.close()
            self._socket = None

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def _send(self, fields: list[str]) -> None:
        if self._address is None:
            return
        datagram = "\n".join(fields).encode()
        try:
            if self._socket is None:
                self._socket = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
                self._socket.setblocking(False)
            self._socket.sendto(datagram, self._address)
        except OSError as exc:
            if not self._failing:
                _log.warning(
                    "cannot notify systemd at %s (%s); carrying on without it", self._name, exc
                )
            self._failing = True
            return
        if self._failing:
            _log.info("notifying systemd at %s again", self._name)
        self._failing = False

    def __repr__(self) -> str:
        return f"Notifier({self._name!r}, watchdog_usec={self._watchdog_usec!r})"
