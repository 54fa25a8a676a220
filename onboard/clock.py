"""Time: one clock abstraction for every budget, timeout and measured duration.

The daemon and the emulated world can run on simulated time faster than real time, and
a replay must see the times that were recorded; so nothing that plans, executes or
records reads the system clock itself. It is handed a :class:`Clock`:

* :class:`SystemClock` — the machine's monotonic clock (``time.monotonic_ns``), for
  wall-clock budgets on a real robot and in the offline commands;
* :class:`ManualClock` — moves only when told (:meth:`ManualClock.advance`); tests use
  it to make time-dependent behaviour exact;
* :class:`SimClock` — follows a simulation's time, set by whoever steps the world (the
  emulated hardware) or by the clock messages of the emulated world; it never goes
  backwards.

Times are integer nanoseconds (``now_ns``); ``now_s`` is the same reading in seconds
for arithmetic on budgets. A clock's origin is arbitrary: only differences of readings
of one clock mean anything. The planner takes a plain ``() -> float`` function of
seconds (``clock.now_s``), so that it imports nothing of the rest of onboard.
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable

__all__ = ["Clock", "ManualClock", "SimClock", "Stopwatch", "SystemClock", "ns_from_s"]

_NS_PER_S = 1_000_000_000


def ns_from_s(seconds: float) -> int:
    """Seconds as integer nanoseconds, rounded to the nearest."""
    return round(seconds * _NS_PER_S)


@runtime_checkable
class Clock(Protocol):
    """A monotonic source of time."""

    def now_ns(self) -> int:
        """The current time, integer nanoseconds since the clock's origin."""
        ...

    def now_s(self) -> float:
        """The current time in seconds (``now_ns() / 1e9``)."""
        ...


class SystemClock:
    """The machine's monotonic clock: real time, never set back by NTP."""

    def now_ns(self) -> int:
        return time.monotonic_ns()

    def now_s(self) -> float:
        return time.monotonic_ns() / _NS_PER_S

    def __repr__(self) -> str:
        return "SystemClock()"


class ManualClock:
    """A clock that moves only when :meth:`advance` or :meth:`set_ns` is called."""

    def __init__(self, start_ns: int = 0) -> None:
        self._ns = int(start_ns)

    def now_ns(self) -> int:
        return self._ns

    def now_s(self) -> float:
        return self._ns / _NS_PER_S

    def advance(self, seconds: float) -> int:
        """Move forward by ``seconds`` (≥ 0); returns the new time in ns."""
        if not seconds >= 0:  # also refuses NaN
            raise ValueError(f"a clock cannot go backwards: advance({seconds!r})")
        self._ns += ns_from_s(seconds)
        return self._ns

    def set_ns(self, t_ns: int) -> None:
        """Jump to ``t_ns``, which must not be before the current time."""
        if t_ns < self._ns:
            raise ValueError(f"a clock cannot go backwards: {t_ns} ns < {self._ns} ns")
        self._ns = int(t_ns)

    def __repr__(self) -> str:
        return f"ManualClock({self._ns})"


class SimClock(ManualClock):
    """Simulated time: advanced by the world's stepping (``advance``) or set from the
    emulated world's clock messages (``observe_ns``)."""

    def observe_ns(self, t_ns: int) -> bool:
        """Take a reported simulation time; stale or repeated reports (a message that
        arrives late) are ignored. True when the clock moved."""
        if t_ns <= self._ns:
            return False
        self._ns = int(t_ns)
        return True

    def __repr__(self) -> str:
        return f"SimClock({self._ns})"


class Stopwatch:
    """Elapsed time on a clock since construction (or :meth:`restart`)."""

    def __init__(self, clock: Clock) -> None:
        self.clock = clock
        self._t0_ns = clock.now_ns()

    def restart(self) -> None:
        self._t0_ns = self.clock.now_ns()

    @property
    def elapsed_ns(self) -> int:
        return self.clock.now_ns() - self._t0_ns

    @property
    def elapsed_s(self) -> float:
        return self.elapsed_ns / _NS_PER_S
