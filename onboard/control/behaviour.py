"""Ticked behaviours: the status they report and the lifecycle every behaviour shares.

A behaviour is configured by its constructor and then *ticked*: ``tick(now_s)`` looks
at the world, issues at most a command, and returns at once with a :class:`Status`:

* ``RUNNING`` — not finished; tick again after the world has moved on;
* ``SUCCESS`` / ``FAILURE`` — finished; the next tick starts it afresh.

A tick never blocks: it neither waits nor loops until something happens, and it never
advances time. Whoever owns time (the real robot's control loop, or the emulation's
stepping) ticks at the control period and moves the world between ticks.

``stop()`` halts the behaviour: motion behaviours zero the wheels. It runs on every way
out that is not a finish of the behaviour's own: pre-emption by a parent, an exception
inside a tick (the tick stops the behaviour, then re-raises), and shutdown. It is
idempotent, and safe on a behaviour that never ran.

Subclasses implement :meth:`Behaviour.start` (once, on the first tick of a run),
:meth:`Behaviour.update` (every tick) and :meth:`Behaviour.halt` (what ``stop`` does).
"""

from __future__ import annotations

import abc
import enum
from collections.abc import Callable

__all__ = ["TIME_EPSILON_S", "Behaviour", "Call", "Status", "elapsed_reached"]

# Times are compared with a margin because ``now_s`` readings are floats: 14.35 - 12.35
# is not exactly 2.0, and a deadline must not slip by a whole control period for it.
TIME_EPSILON_S = 1e-6


def elapsed_reached(now_s: float, since_s: float, duration_s: float) -> bool:
    """Has ``duration_s`` passed between ``since_s`` and ``now_s``?"""
    return now_s - since_s >= duration_s - TIME_EPSILON_S


class Status(enum.Enum):
    """What a tick reports. ``INVALID``: not started, or stopped (never returned by a
    tick)."""

    INVALID = "invalid"
    RUNNING = "running"
    SUCCESS = "success"
    FAILURE = "failure"

    @property
    def finished(self) -> bool:
        return self in (Status.SUCCESS, Status.FAILURE)


class Behaviour(abc.ABC):
    """Base of every behaviour: the tick/stop lifecycle around ``start``/``update``."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.status = Status.INVALID

    def tick(self, now_s: float) -> Status:
        """Advance the behaviour by one control period's decision; never blocks."""
        try:
            if self.status is not Status.RUNNING:
                self.start(now_s)
            status = self.update(now_s)
        except BaseException:
            self.stop()
            raise
        self.status = status
        return status

    def stop(self) -> None:
        """Halt (motion behaviours zero the wheels); idempotent."""
        self.halt()
        self.status = Status.INVALID

    # -- for subclasses -------------------------------------------------------------
    def start(self, now_s: float) -> None:  # noqa: B027 - an optional hook
        """Begin a run (the first tick after construction, a finish or a stop)."""

    @abc.abstractmethod
    def update(self, now_s: float) -> Status:
        """One decision of a run: RUNNING, SUCCESS or FAILURE; never blocks."""

    def halt(self) -> None:  # noqa: B027 - an optional hook
        """What :meth:`stop` does; must be idempotent."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, {self.status.name})"


class Call(Behaviour):
    """A leaf that calls ``fn(now_s)`` once per run and succeeds: for recording what a
    tree has done at a point of its sequence (the robot's pose after a turn, say)."""

    def __init__(self, name: str, fn: Callable[[float], None]) -> None:
        super().__init__(name)
        self._fn = fn

    def update(self, now_s: float) -> Status:
        self._fn(now_s)
        return Status.SUCCESS
