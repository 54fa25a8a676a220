"""The push action: what the robot does to an obstruction, and its one text name.

Thesis §3.1 plans over pushes of identified objects. A push here is an object (its
index in the scene's object list), a direction in the arena frame (0 = towards +x,
across the corridor; 1 = +y; 2 = −x; 3 = −y), a lateral offset as a fraction of the
pushed face's width (positive to the push's left) and a duration in seconds.

Its name, ``o{i}:d{k}:x{offset:+.1f}:t{duration:g}``, is how plans, search trees,
experience memories and recordings refer to it; recall translates names between scenes
by object index (:mod:`onboard.obstruction.experience`). The offset is named to one
decimal, so actions whose offsets differ by less are the same action.

A **joint push** is the same push made by ``n_robots`` e-pucks side by side (2 to
:data:`MAX_JOINT_ROBOTS`; :mod:`onboard.obstruction.imagination` places them). Its name
is the single push's with the suffix ``:r{n_robots}``; a push by one robot has no
suffix, so every name written before joint pushes existed names the same push today.
Which of a scene's robots make a push is not part of the action: the imagination
assigns them from where they are (a plan document lists them per action).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "DIRECTION_NAMES",
    "DIRECTION_VECTORS",
    "MAX_JOINT_ROBOTS",
    "MAX_PUSH_DURATION_S",
    "N_DIRECTIONS",
    "PushAction",
    "action_name",
    "parse_action_name",
]

N_DIRECTIONS = 4
DIRECTION_NAMES = ("+x", "+y", "-x", "-y")  # direction k, arena frame
DIRECTION_VECTORS = ((1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0))  # unit, arena frame
MAX_PUSH_DURATION_S = 60.0  # a plan's push longer than this is not a push but a mistake
MAX_JOINT_ROBOTS = 16
"""Most e-pucks one joint push may name (16 × 75 mm side by side is a 1.2 m face: beyond
any object the interaction protocol fits)."""

_ACTION_RE = re.compile(r"^o(\d+):d([0-3]):x([+-]\d+\.\d):t([0-9.eE+-]+?)(?::r(\d+))?$")

ActionArgs = tuple[int, int, float, float] | tuple[int, int, float, float, int]


def action_name(i: int, k: int, offset: float, duration: float, n_robots: int = 1) -> str:
    """The push on object ``i`` in direction ``k`` at lateral ``offset`` for ``duration`` s,
    by ``n_robots`` e-pucks side by side (the suffix ``:r{n}`` only when more than one)."""
    if not (isinstance(i, int | np.integer) and i >= 0):
        raise ValueError(f"object index must be an int >= 0, got {i!r}")
    if not (isinstance(k, int | np.integer) and 0 <= k < N_DIRECTIONS):
        raise ValueError(f"push direction must be 0..3, got {k!r}")
    if not (math.isfinite(offset) and math.isfinite(duration) and duration > 0):
        raise ValueError(f"offset must be finite and duration > 0, got {offset!r}, {duration!r}")
    if not (
        isinstance(n_robots, int | np.integer)
        and not isinstance(n_robots, bool)
        and 1 <= n_robots <= MAX_JOINT_ROBOTS
    ):
        raise ValueError(f"a push is made by 1..{MAX_JOINT_ROBOTS} robots, got {n_robots!r}")
    off = f"{offset:+.1f}"
    if off == "-0.0":
        off = "+0.0"  # one name per action
    name = f"o{int(i)}:d{int(k)}:x{off}:t{duration:g}"
    return name if n_robots == 1 else f"{name}:r{int(n_robots)}"


def parse_action_name(name: str) -> ActionArgs:
    """The arguments of :func:`action_name` that give ``name``: (object index, direction,
    offset, duration) for a push by one robot, the same and ``n_robots`` for a joint
    push (``:r{n}``); ValueError if it is not a push-action name."""
    m = _ACTION_RE.match(name)
    if m is None:
        raise ValueError(
            f"not a push-action name: {name!r} (expected o{{i}}:d{{k}}:x{{offset:+.1f}}:t{{s}}, "
            "and :r{n} for a push by n robots)"
        )
    duration = float(m.group(4))
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"push-action name {name!r} has a non-positive duration")
    args = (int(m.group(1)), int(m.group(2)), float(m.group(3)), duration)
    if m.group(5) is None:
        return args
    n = int(m.group(5))
    if not 2 <= n <= MAX_JOINT_ROBOTS or m.group(5) != str(n):
        raise ValueError(
            f"push-action name {name!r} names {m.group(5)} robots: a joint push is made by "
            f"2..{MAX_JOINT_ROBOTS} (one robot's push has no :r suffix)"
        )
    return (*args, n)


@dataclass(frozen=True)
class PushAction:
    object_index: int
    direction: int  # 0 +x, 1 +y, 2 −x, 3 −y (arena frame)
    offset: float  # fraction of the face width, positive to the push's left
    duration_s: float
    n_robots: int = 1  # e-pucks pushing side by side (a joint push when more than one)

    @property
    def name(self) -> str:
        return action_name(
            self.object_index, self.direction, self.offset, self.duration_s, self.n_robots
        )

    @property
    def joint(self) -> bool:
        """Whether several robots make this push together."""
        return self.n_robots > 1

    @property
    def direction_name(self) -> str:
        return DIRECTION_NAMES[self.direction]

    @property
    def direction_vector(self) -> tuple[float, float]:
        return DIRECTION_VECTORS[self.direction]

    @classmethod
    def from_name(cls, name: str) -> PushAction:
        return cls(*parse_action_name(name))

    def to_dict(self) -> dict[str, Any]:
        """The action's fields as a plan document lists them (``n_robots`` only for a
        joint push, so a one-robot push is listed as it always was)."""
        doc: dict[str, Any] = {
            "name": self.name,
            "object_index": self.object_index,
            "direction": self.direction,
            "offset": self.offset,
            "duration_s": self.duration_s,
        }
        if self.n_robots != 1:
            doc["n_robots"] = self.n_robots
        return doc

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], *, n_objects: int) -> PushAction:
        """The action a plan document lists; ValueError naming the field that is wrong
        (missing, not a number, outside the scene of ``n_objects`` objects)."""
        try:
            i, k = d["object_index"], d["direction"]
            offset, duration = float(d["offset"]), float(d["duration_s"])
        except KeyError as exc:
            raise ValueError(f"has no {exc.args[0]!r}") from None
        except (TypeError, ValueError):
            raise ValueError("offset and duration_s must be numbers") from None
        if isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < n_objects:
            raise ValueError(
                f"object_index {i!r} does not fit the scene: it has {n_objects} objects "
                f"(0..{n_objects - 1})"
            )
        if isinstance(k, bool) or not isinstance(k, int) or k not in range(N_DIRECTIONS):
            raise ValueError(f"direction {k!r} does not fit: directions are 0..3 (+x, +y, -x, -y)")
        if not (math.isfinite(offset) and -1.0 <= offset <= 1.0):
            raise ValueError(f"offset {offset} is not a fraction of the face in [-1, 1]")
        if not (math.isfinite(duration) and 0.0 < duration <= MAX_PUSH_DURATION_S):
            raise ValueError(f"duration_s {duration} is not in (0, {MAX_PUSH_DURATION_S:g}] s")
        n = d.get("n_robots", 1)
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_JOINT_ROBOTS:
            raise ValueError(f"n_robots {n!r} is not a number of robots (1..{MAX_JOINT_ROBOTS})")
        return cls(i, k, offset, duration, n)
