"""The push executor's world model made of an imagination's geometry.

:class:`~onboard.control.executor.PushExecutor` plans each approach from a
:class:`~onboard.control.executor.WorldModel`; control knows nothing of obstructions, so
the model that answers with the imagination's approach planner and widest-path utility
lives here, above both. It reads the state it is given when asked: the fused map and
the localised robot on a robot (:mod:`onboard.daemon.node`), the ground truth of the
emulated world in ``sim-hw execute``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from onboard.control import Approach
from onboard.obstruction.actions import PushAction
from onboard.obstruction.imagination import Imagination, ImaginedState

__all__ = ["ImaginedWorld"]


class ImaginedWorld:
    """A :class:`WorldModel` made of an imagination's geometry (never its physics): the
    approaches and utility of whatever state ``state()`` reads now — the ground truth of
    an emulated world, or the fused map of a robot."""

    def __init__(self, imagination: Imagination, state: Callable[[], ImaginedState]) -> None:
        self.imagination = imagination
        self.state = state

    def approach(self, push: PushAction) -> Approach:
        target, reach = self.imagination.approach(self.state(), push, with_path=True)
        path = None
        if reach.path is not None:
            path = tuple((float(x), float(y)) for x, y in np.asarray(reach.path, dtype=float))
        return Approach(target, bool(reach.reachable), path)

    def utility(self) -> float:
        return self.imagination.utility(self.state()).score
