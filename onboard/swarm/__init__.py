"""The swarm: robots that clear obstructions together, led by whichever knows the
situation best.

* :mod:`~onboard.swarm.leadership` — experience-based leadership: per obstruction, an
  election in which each robot bids its recall quality q, kept safe by terms, majority
  votes, leases, PreVote and CheckQuorum; a deterministic state machine;
* :mod:`~onboard.swarm.node` — that machine bound to a transport;
* :mod:`~onboard.swarm.faults` — the deterministic fault-injection harness that checks
  the protocol's guarantees over thousands of seeded schedules (crashes, restarts,
  partitions, loss, delay, duplication, reordering, clock skew).
"""

from onboard.swarm.leadership import (
    Leadership,
    LeadershipConfig,
    LeaderView,
    Obstruction,
    Persisted,
    Role,
    better,
    scene_digest,
)
from onboard.swarm.node import Decision, SwarmNode

__all__ = [
    "Decision",
    "LeaderView",
    "Leadership",
    "LeadershipConfig",
    "Obstruction",
    "Persisted",
    "Role",
    "SwarmNode",
    "better",
    "scene_digest",
]
