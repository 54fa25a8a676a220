"""The experience the planner can be biased with: EBUCT's q(s, m) and e(i, m) (thesis §3.1).

EBUCT adds R · q(s, m) · e(i, m) to UCT(i): q is the similarity in [0, 1] of the most
appropriate memory m to the current scene s, and e(i, m) the score of move i stored in m.
The planner asks an :class:`ExperienceProvider` once per search node (when the node is
first expanded) and caches the answer on the node, so recall cost is paid per node, not
per selection.

The thesis recalls one memory per *scene*; we recall per search state, so that deeper
nodes (whose scene has changed) can match other memories. A provider that only knows
the root scene can return the same :class:`Recall` for every state.
"""

from __future__ import annotations

import math
from collections.abc import Hashable, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

__all__ = ["ExperienceProvider", "Recall"]


@dataclass(frozen=True, slots=True)
class Recall:
    """The best memory for a state: its similarity q and its per-move scores e."""

    quality: float  # q(s, m) in [0, 1]; 1 means the memory is this very state
    scores: Mapping[str, float] = field(default_factory=dict)  # e(i, m) by action name, [0, 1]
    memory_id: str = ""  # which memory was recalled (for records and debugging)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.quality) and 0.0 <= self.quality <= 1.0):
            raise ValueError(f"recall quality must be in [0, 1], got {self.quality!r}")
        for name, score in self.scores.items():
            if not (math.isfinite(score) and 0.0 <= score <= 1.0):
                raise ValueError(f"recalled score of {name!r} must be in [0, 1], got {score!r}")

    @property
    def value(self) -> float:
        """The best remembered move's score, max e(i, m) (0 without scores): what the
        memory says a state like this one is worth."""
        return max(self.scores.values(), default=0.0)

    def bias(self, action_name: str) -> float:
        """q(s, m) · e(i, m) for the move named ``action_name`` (0 if m has no score)."""
        return self.quality * self.scores.get(action_name, 0.0)


class ExperienceProvider(Protocol):
    """Recalls the most appropriate memory for a search state, or None without one."""

    def recall(self, state: Any, key: Hashable) -> Recall | None:
        """Best memory for ``state`` (whose transposition key is ``key``)."""
        ...
