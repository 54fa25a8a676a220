"""Behaviours made of behaviours: a :class:`Sequence` of children, and
:class:`BestEffort`, which lets a sequence go on past a child that failed.

A composite ticks its children within its own tick, so a child that finishes hands
over to the next in the same control period: no period is lost between the end of one
motion and the start of the next. Whatever a composite stops, it stops through the
child's ``stop()``, so the wheels are zeroed however the composite is left.
"""

from __future__ import annotations

from collections.abc import Sequence as SequenceOf

from onboard.control.behaviour import Behaviour, Status

__all__ = ["BestEffort", "Sequence"]


class Sequence(Behaviour):
    """Run the children in order: RUNNING while one runs, FAILURE as soon as one fails
    (that child is stopped and the rest are not run), SUCCESS when all succeeded.

    A sequence remembers where it is between ticks: a RUNNING child is ticked again,
    the ones before it are not re-run. Pre-empting the sequence (``stop()``) stops the
    running child.
    """

    def __init__(self, name: str, children: SequenceOf[Behaviour]) -> None:
        super().__init__(name)
        self.children = tuple(children)
        self._index = 0

    @property
    def current(self) -> Behaviour | None:
        """The child that runs, or runs next; None once all have run."""
        return self.children[self._index] if self._index < len(self.children) else None

    def start(self, now_s: float) -> None:
        self._index = 0

    def update(self, now_s: float) -> Status:
        while (child := self.current) is not None:
            status = child.tick(now_s)
            if status is Status.RUNNING:
                return Status.RUNNING
            if status is Status.FAILURE:
                child.stop()  # whatever it left behind is halted before anything else
                return Status.FAILURE
            self._index += 1
        return Status.SUCCESS

    def halt(self) -> None:
        child = self.current
        if child is not None and child.status is Status.RUNNING:
            child.stop()


class BestEffort(Behaviour):
    """Run ``child`` and succeed when it finishes, whether it succeeded or failed;
    :attr:`outcome` keeps how it finished (INVALID while it has not)."""

    def __init__(self, child: Behaviour, name: str | None = None) -> None:
        super().__init__(name or f"best effort: {child.name}")
        self.child = child
        self.outcome = Status.INVALID

    def start(self, now_s: float) -> None:
        self.outcome = Status.INVALID

    def update(self, now_s: float) -> Status:
        status = self.child.tick(now_s)
        if status is Status.RUNNING:
            return Status.RUNNING
        self.outcome = status
        return Status.SUCCESS

    def halt(self) -> None:
        if self.child.status is Status.RUNNING:
            self.child.stop()
