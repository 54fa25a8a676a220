"""Experience-based leadership: which robot leads the clearing of an obstruction.

The thesis motivates the swarm by one observation — "the most suitable leader … will
likely change based on who has the most relevant knowledge for the current situation" —
and gives no mechanism. This module is ours: an election per obstruction in which each
robot bids its recall quality q (its best memory's similarity to the scene, §3.1's
q(s, m)), made safe against crashes, lost, late, repeated and reordered messages and
partitions with the machinery of Raft (terms, majority votes, leases, PreVote,
CheckQuorum). It is a deterministic state machine: no thread, socket, file or clock of
its own. It is driven by :meth:`Leadership.on_message`, :meth:`Leadership.on_tick` and
:meth:`Leadership.on_liveliness`, each given the node's clock (sim time in the daemon),
and answers through an :class:`Outputs` (publish, decide, reject, persist), as
:class:`onboard.daemon.node.DaemonLogic` does; :attr:`Leadership.wakeup_ns` says when
its next timer falls due.

The protocol, per obstruction
-----------------------------
* **Report and bids.** A robot that finds its way blocked reports the obstruction
  (``SwarmReport``: an id, the digest of its observed map, the map). Every robot that
  hears of it — from the report or from any other message naming it — asks
  ``bid_for(obstruction)`` once for its q and broadcasts it (``SwarmBid``), and again
  every heartbeat period while it knows no leader of the obstruction. Every message of
  an election carries its sender's bid, so each robot keeps a table of bids and of when
  it last heard each peer.
* **Order of robots.** A robot is better than another when its bid is higher; equal
  bids are broken by robot id, the **lower id (in string order) winning**.
* **Standing.** A robot without a leader waits ``bid_window_s`` after it noticed (so
  the bids arrive; no longer once it holds every member's bid), plus ``stagger_s`` for
  each live robot that bids better than it (live: heard from within a lease and its
  liveliness token not gone), and defers while
  a better robot campaigns (and gives up its own pre-vote campaign when a better robot
  stands for the same term). Then it asks for **pre-votes** for the next term
  (``SwarmCampaign`` with ``prevote``): a pre-vote changes nobody's state. A robot
  grants one when the term is ahead of its own, it hears no leader (no heartbeat within
  a lease), it has promised no lease (below), and the candidate is not worse than
  itself. With a majority of pre-votes the candidate increments its term, votes for
  itself, persists both and asks for **votes**; a robot grants at most one vote per
  term (persisted before the answer is sent), under the same conditions. A majority of
  votes makes it the **leader** of that term. Campaign messages are repeated every
  ``retry_s``; a campaign that has not won within ``campaign_timeout_s`` is given up
  and retried later (after ``retry_s`` plus its stagger).
* **Terms.** Every message names its sender's term of the obstruction. A message of a
  later term makes the receiver adopt it (forgetting its vote and any leadership); a
  message of an earlier term is **stale**: counted and recorded (a ``swarm_stale``
  decision), and nothing of it is used but the sender's bid and that it is alive.
  Exception (Raft's rule against disruptive servers): a vote request of a later term
  that reaches a robot still within a leader's lease is refused without adopting it.
* **Lease.** The leader sends a heartbeat every ``heartbeat_s`` (round 1, 2, …); each
  follower answers with an acknowledgement (``SwarmAck``) and promises, for one lease
  ``lease_s`` on its own clock from receiving it, to grant no pre-vote and no vote. A
  round acknowledged by a majority (the leader included) gives the leader a lease of
  ``lease_s · (1 − ρ) / (1 + ρ)`` from when it sent the round, ρ = ``max_drift`` the
  bound on clock rates: so the leader's lease ends, in real time, before any promise
  that granted it, and two leases of one obstruction never overlap while clocks keep
  within ρ of real time (:meth:`Leadership.holds_lease`: act only while it holds).
* **CheckQuorum.** A leader steps down when no round sent within the last lease was
  acknowledged by a majority (e.g. it is cut off in a minority, or the followers
  crashed), and when it hears of a later term.
* **Loss of the leader.** A follower that has not heard a heartbeat for a lease (or
  sees the leader's liveliness token go) forgets the leader and bids again; once its
  promise has run out it may stand. The new term is the old one plus one.
* **Restart.** A robot persists, per obstruction, the obstruction (id, digest, map), its
  term and its vote, and the obstructions closed, through :meth:`Outputs.persist`
  (before the vote it protects is sent). Restarted from them it takes its obstructions
  up again on its first tick (asking ``bid_for`` again), and, when it restored an open
  election, grants no vote and does not stand for one lease (it may have promised a
  lease before it crashed; opening an election persists it before any acknowledgement,
  so a robot that restores none has promised nothing and takes part at once). Without
  the persisted vote a restarted robot could vote twice in a term.
* **Closing.** :meth:`Leadership.close` (the obstruction is cleared) ends its election
  for good: ``SwarmClosed`` is sent, and answered again to anyone still talking of it.

Membership is fixed by configuration (``members``, this robot included): a majority is
more than half of that set, whoever is up.

Guarantees (the fault-injection harness :mod:`onboard.swarm.faults` checks them)
--------------------------------------------------------------------------------
* Safety, always (any crash, loss, delay, duplication, reordering, partition, clock):
  at most one leader per obstruction per term — two leaders of a term would need two
  majorities of votes, which intersect in a robot that votes once per term (persisted).
* Leases: while every clock runs within ρ of real time, no two robots hold a lease of
  one obstruction at the same time.
* Liveness: when the leader is lost and a majority of robots is up (for at least a
  lease since its last start) and connected, a new leader within two lease periods,
  under the loss, delay and duplication rates the harness applies (messages late by a
  small part of a lease; a link late by a large part of it slows every step of an
  election as much). PreVote and the lease keep a robot that cannot reach a majority
  from disturbing a working leader.
* Agreement: after the network heals, every robot knows the same leader and term.
* Not guaranteed: that the leader is the best bidder of all robots — it is the best
  bidder among those that stood, and a working leader is not replaced by a better one
  that turns up later; progress while no majority is connected; leases when clocks
  drift beyond ρ (the terms still keep one leader per term); that a new leader is never
  deposed at once — a candidate that won its pre-votes just before another won the
  vote moves to a later term, and its next message makes that leader step down (safe,
  and followed by another election).
"""

from __future__ import annotations

import enum
import functools
import hashlib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple, Protocol

import msgpack

from onboard.clock import ns_from_s
from onboard.errors import ConfigError, OnboardError
from onboard.messages import keys
from onboard.messages.envelope import Envelope
from onboard.messages.errors import KeyExprError, RefusedError, ValidationError, short_repr
from onboard.messages.schemas import from_payload, to_payload
from onboard.messages.types import (
    MAX_MAP_OBJECTS,
    MAX_TERM,
    MappedObject,
    ObjectMap,
    SwarmAck,
    SwarmBid,
    SwarmCampaign,
    SwarmClosed,
    SwarmHeartbeat,
    SwarmReport,
    SwarmVote,
)

__all__ = [
    "MAX_CLOSED",
    "MAX_OPEN",
    "ForeignSenderError",
    "LeaderView",
    "Leadership",
    "LeadershipConfig",
    "LeadershipConfigError",
    "Leading",
    "NotAMemberError",
    "Obstruction",
    "Outputs",
    "Persisted",
    "PersistedElection",
    "Role",
    "SwarmStateError",
    "TooManyObstructionsError",
    "better",
    "scene_digest",
]

_parse = functools.lru_cache(maxsize=1024)(keys.parse)  # a robot hears few keys, often

#: Open obstructions a robot follows at once; a new one beyond is refused.
MAX_OPEN = 64
#: Closed obstructions remembered (the oldest forgotten first).
MAX_CLOSED = 256


# -- errors ---------------------------------------------------------------------------------


class LeadershipConfigError(ConfigError):
    """A leadership configuration value is invalid."""

    def __init__(self, field: str, value: object, rule: str) -> None:
        self.field = field
        self.value = value
        self.rule = rule
        super().__init__(f"{value!r} {rule}", subject=f"swarm.{field}")


class SwarmStateError(OnboardError):
    """The state machine was asked something its state does not allow, or restored from
    a state that is not its own."""


class ForeignSenderError(RefusedError):
    """A swarm message whose envelope's sender is not the robot its key names."""


class NotAMemberError(RefusedError):
    """A swarm message from a robot that is not a configured member of the swarm."""


class TooManyObstructionsError(RefusedError):
    """A message naming a new obstruction while :data:`MAX_OPEN` are open."""


# -- configuration and values ---------------------------------------------------------------


@dataclass(frozen=True)
class LeadershipConfig:
    """The protocol's parameters; every duration on the robot's own clock.

    ``members`` is every robot of the swarm, this one (``robot_id``) included; the
    majority is of that set. ``max_drift`` bounds how far any robot's clock rate may be
    from real time (0.01: 1 %); leases are shortened by it. :meth:`for_lease` derives the
    other durations from the lease."""

    robot_id: str
    members: tuple[str, ...]
    lease_s: float = 1.0
    heartbeat_s: float = 0.2
    retry_s: float = 0.1
    bid_window_s: float = 0.15
    stagger_s: float = 0.1
    campaign_timeout_s: float = 0.5
    max_drift: float = 0.01

    @classmethod
    def for_lease(
        cls, robot_id: str, members: Iterable[str], lease_s: float, **overrides: Any
    ) -> LeadershipConfig:
        """The default proportions for a lease of ``lease_s``: heartbeats at a fifth of
        it, retries and the stagger at a tenth, the bid window at 0.15, campaigns given
        up after half a lease."""
        base = {
            "heartbeat_s": lease_s / 5,
            "retry_s": lease_s / 10,
            "bid_window_s": lease_s * 0.15,
            "stagger_s": lease_s / 10,
            "campaign_timeout_s": lease_s / 2,
        }
        return cls(robot_id, tuple(members), lease_s, **{**base, **overrides})

    def __post_init__(self) -> None:
        members = self.members
        if not isinstance(members, tuple) or not members:
            raise LeadershipConfigError("members", members, "is not a non-empty tuple of ids")
        for m in members:
            try:
                keys.check_id(m)
            except KeyExprError:
                raise LeadershipConfigError(
                    "members", m, f"is not a robot id matching {keys.ID_PATTERN}"
                ) from None
        if len(set(members)) != len(members):
            raise LeadershipConfigError("members", members, "names a robot twice")
        if self.robot_id not in members:
            raise LeadershipConfigError("robot_id", self.robot_id, "is not one of the members")
        for name in ("lease_s", "heartbeat_s", "retry_s", "campaign_timeout_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v < 3600:
                raise LeadershipConfigError(name, v, "is not a duration in (0, 3600) s")
        for name in ("bid_window_s", "stagger_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v < 3600:
                raise LeadershipConfigError(name, v, "is not a duration in [0, 3600) s")
        if not self.heartbeat_s <= self.lease_s / 3:
            raise LeadershipConfigError(
                "heartbeat_s", self.heartbeat_s, "must be at most a third of lease_s"
            )
        if not self.retry_s <= self.campaign_timeout_s:
            raise LeadershipConfigError(
                "retry_s", self.retry_s, "must be at most campaign_timeout_s"
            )
        d = self.max_drift
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not 0 <= d <= 0.1:
            raise LeadershipConfigError("max_drift", d, "is not a clock-rate bound in [0, 0.1]")

    @property
    def majority(self) -> int:
        return len(self.members) // 2 + 1


@dataclass(frozen=True)
class Obstruction:
    """What a robot knows of an obstruction: its id, the digest of the reported map,
    who reported it ("" when it was learnt from another message) and the reported map
    (empty when only its id and digest are known)."""

    obstruction_id: str
    digest: str
    reporter: str = ""
    objects: tuple[MappedObject, ...] = ()


def scene_digest(objects: Iterable[MappedObject]) -> str:
    """The hex SHA-256 of an observed map (its objects' wire form, in the order given)."""
    payload = to_payload(ObjectMap(tuple(objects)))
    return hashlib.sha256(msgpack.packb(payload, use_bin_type=True)).hexdigest()


class Role(enum.Enum):
    """A robot's role in one obstruction's election."""

    FOLLOWER = "follower"
    PRECANDIDATE = "precandidate"  # asking for pre-votes
    CANDIDATE = "candidate"  # asking for votes, in a term it has moved to
    LEADER = "leader"


def better(a: tuple[float, str], b: tuple[float, str]) -> bool:
    """Whether robot ``a = (bid, id)`` ranks before ``b``: the higher bid, and of equal
    bids the lower id."""
    return a[0] > b[0] or (a[0] == b[0] and a[1] < b[1])


class Leading(NamedTuple):
    """An obstruction a robot leads: its term, whether the robot holds its lease now,
    and when the heartbeat round that a majority last acknowledged was sent (None:
    none yet), on the robot's clock."""

    obstruction_id: str
    term: int
    holds_lease: bool
    lease_from_ns: int | None


@dataclass(frozen=True)
class LeaderView:
    """One robot's view of one obstruction's election."""

    obstruction_id: str
    term: int
    role: Role
    leader: str | None
    holds_lease: bool
    bid: float


@dataclass(frozen=True)
class PersistedElection:
    """One obstruction as a robot keeps it across a restart: the obstruction, its term
    and this robot's vote in it ("" for none)."""

    obstruction: Obstruction
    term: int
    voted_for: str = ""

    @property
    def obstruction_id(self) -> str:
        return self.obstruction.obstruction_id


_ELECTION_FIELDS = {"obstruction_id", "digest", "reporter", "objects", "term", "voted_for"}


@dataclass(frozen=True)
class Persisted:
    """What a robot must keep across a restart: every open obstruction with its term and
    this robot's vote, and the obstructions closed (the latest :data:`MAX_CLOSED`).
    :meth:`to_dict` and :meth:`from_dict` are its file form (JSON-ready)."""

    robot_id: str
    elections: tuple[PersistedElection, ...] = ()
    closed: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {
            "robot_id": self.robot_id,
            "elections": [
                {
                    "obstruction_id": e.obstruction.obstruction_id,
                    "digest": e.obstruction.digest,
                    "reporter": e.obstruction.reporter,
                    "objects": to_payload(ObjectMap(e.obstruction.objects))["objects"],
                    "term": e.term,
                    "voted_for": e.voted_for,
                }
                for e in self.elections
            ],
            "closed": list(self.closed),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Persisted:
        """The state in ``d``; :class:`SwarmStateError` naming the field if it is not one."""

        def bad(where: str, value: object, rule: str) -> SwarmStateError:
            return SwarmStateError(
                f"{short_repr(value)} {rule}",
                subject=f"persisted swarm state: {where}",
                hint="delete the swarm state file to start from term 0 (a restarted robot "
                "then waits a lease before it votes)",
            )

        if not isinstance(d, Mapping) or set(d) != {"robot_id", "elections", "closed"}:
            raise bad("the document", d, "is not a map of robot_id, elections, closed")
        rid = d["robot_id"]
        if not _is_id(rid):
            raise bad("robot_id", rid, "is not a robot id")
        elections = []
        if not isinstance(d["elections"], list) or len(d["elections"]) > MAX_OPEN:
            raise bad("elections", d["elections"], f"is not a list of at most {MAX_OPEN}")
        for i, e in enumerate(d["elections"]):
            where = f"elections[{i}]"
            if not isinstance(e, Mapping) or set(e) != _ELECTION_FIELDS:
                raise bad(where, e, f"is not a map of {', '.join(sorted(_ELECTION_FIELDS))}")
            try:
                report = from_payload(
                    SwarmReport,
                    {
                        "obstruction_id": e["obstruction_id"],
                        "digest": e["digest"],
                        "objects": e["objects"],
                    },
                )
            except ValidationError as exc:
                raise bad(f"{where}.{exc.field}", exc.value, exc.rule) from None
            term, voted, reporter = e["term"], e["voted_for"], e["reporter"]
            if type(term) is not int or not 0 <= term <= MAX_TERM:
                raise bad(f"{where}.term", term, "is not a term (an integer ≥ 0)")
            if not isinstance(voted, str) or (voted and not _is_id(voted)):
                raise bad(f"{where}.voted_for", voted, "is not a robot id or empty")
            if not isinstance(reporter, str) or (reporter and not _is_id(reporter)):
                raise bad(f"{where}.reporter", reporter, "is not a robot id or empty")
            ob = Obstruction(report.obstruction_id, report.digest, reporter, report.objects)
            elections.append(PersistedElection(ob, term, voted))
        closed = d["closed"]
        if (
            not isinstance(closed, list)
            or len(closed) > MAX_CLOSED
            or not all(isinstance(c, str) and 0 < len(c) <= 64 for c in closed)
        ):
            raise bad("closed", closed, f"is not a list of at most {MAX_CLOSED} obstruction ids")
        return cls(rid, tuple(elections), tuple(closed))


def _is_id(robot_id: object) -> bool:
    try:
        keys.check_id(robot_id)  # type: ignore[arg-type]
    except KeyExprError:
        return False
    return True


class Outputs(Protocol):
    """Where the state machine's effects go: the wire, the recording, the state file."""

    def publish(self, key: str, body: Any) -> None: ...

    def decide(self, kind: str, t_ns: int, doc: dict[str, Any]) -> None: ...

    def reject(self, key: str, t_ns: int, error: RefusedError) -> None: ...

    def persist(self, state: Persisted) -> None:
        """Keep ``state`` durably before returning: it is called before the message it
        protects (a vote) is published."""
        ...


# -- the state machine ----------------------------------------------------------------------


@dataclass
class _Round:
    sent_ns: int
    acks: set[str] = field(default_factory=set)


@dataclass
class _Election:
    obstruction: Obstruction
    bid: float
    term: int = 0
    voted_for: str | None = None
    role: Role = Role.FOLLOWER
    leader: str | None = None
    leader_contact_ns: int = 0
    promise_until_ns: int = 0  # no pre-vote, no vote before (a lease promised to a leader)
    leaderless_since_ns: int | None = None
    bids_complete_ns: int | None = None  # when it first held every member's bid
    defer_until_ns: int = 0
    next_stand_ns: int = 0
    next_bid_ns: int = 0
    bids: dict[str, float] = field(default_factory=dict)
    # campaign
    campaign_term: int = 0
    campaign_started_ns: int = 0
    campaign_sent_ns: int = 0
    grants: set[str] = field(default_factory=set)
    denials: set[str] = field(default_factory=set)
    # leadership
    round: int = 0
    rounds: dict[int, _Round] = field(default_factory=dict)
    quorum_round: int = 0
    quorum_deadline_ns: int = 0
    lease_until_ns: int | None = None
    next_heartbeat_ns: int = 0
    heard_round: int = 0  # the latest heartbeat round heard from the leader of this term
    # decisions already recorded (a retried campaign is answered again, recorded once)
    answered: set[tuple[str, int, bool, bool]] = field(default_factory=set)


class Leadership:
    """One robot's side of the leadership protocol (see the module docstring).

    ``bid_for(obstruction)`` gives this robot's q in [0, 1], asked once per obstruction
    when the robot first hears of it. ``restored`` is the state persisted before a
    restart; ``now_ns`` the robot's clock at start."""

    def __init__(
        self,
        config: LeadershipConfig,
        outputs: Outputs,
        bid_for: Callable[[Obstruction], float],
        *,
        now_ns: int,
        restored: Persisted | None = None,
    ) -> None:
        self.config = config
        self.robot_id = config.robot_id
        self.members = config.members
        self.majority = config.majority
        self.out = outputs
        self._bid_for = bid_for
        self.lease_ns = ns_from_s(config.lease_s)
        self.heartbeat_ns = ns_from_s(config.heartbeat_s)
        self.retry_ns = ns_from_s(config.retry_s)
        self.bid_window_ns = ns_from_s(config.bid_window_s)
        self.stagger_ns = ns_from_s(config.stagger_s)
        self.campaign_timeout_ns = ns_from_s(config.campaign_timeout_s)
        rho = config.max_drift
        self.lease_hold_ns = int(self.lease_ns * (1 - rho) / (1 + rho))
        self.now_ns = int(now_ns)
        # A robot may have promised a lease only in an election it persisted (opening one
        # persists it, before any acknowledgement): one that restores none has promised
        # nothing, and may vote and stand at once.
        promised = restored is not None and bool(restored.elections)
        self._quiet_until_ns = self.now_ns + (self.lease_ns if promised else 0)
        self._elections: dict[str, _Election] = {}
        self._closed: dict[str, int] = {}  # obstruction id -> when last told, ns
        self._stored: dict[str, PersistedElection] = {}  # restored, not yet reopened
        self._heard: dict[str, int] = {}
        self._lost: set[str] = set()
        self.counts: dict[str, int] = {
            "stale": 0,
            "rejected": 0,
            "elected": 0,
            "step_downs": 0,
            "votes_granted": 0,
        }
        if restored is not None:
            if restored.robot_id != self.robot_id:
                raise SwarmStateError(
                    f"is {restored.robot_id}'s, not {self.robot_id}'s",
                    subject="persisted swarm state",
                    hint="each robot restores its own state file",
                )
            for c in restored.closed[-MAX_CLOSED:]:
                self._closed[c] = -(2**62)
            for r in restored.elections[:MAX_OPEN]:
                if r.obstruction_id not in self._closed:
                    self._stored[r.obstruction_id] = r
        self.out.decide(
            "swarm_start",
            self.now_ns,
            {
                "robot": self.robot_id,
                "members": list(self.members),
                "restored": [
                    {"obstruction": o, "term": r.term, "voted_for": r.voted_for}
                    for o, r in self._stored.items()
                ],
                "quiet_until_ns": self._quiet_until_ns,
            },
        )

    # -- what the robot asks ----------------------------------------------------------------
    def report(
        self, obstruction_id: str, objects: Iterable[MappedObject], now_ns: int
    ) -> Obstruction:
        """This robot found obstruction ``obstruction_id`` with the observed map
        ``objects``: tell the swarm and bid. Reporting a known obstruction again sends
        the report again (its bid stays)."""
        self._advance(now_ns)
        objs = tuple(objects)[:MAX_MAP_OBJECTS]
        if obstruction_id in self._closed:
            raise SwarmStateError(
                "is closed",
                subject=f"obstruction {obstruction_id}",
                hint="report a new obstruction under a new id",
            )
        e = self._elections.get(obstruction_id)
        if e is None and len(self._elections) >= MAX_OPEN:
            raise SwarmStateError(
                f"cannot be followed: {MAX_OPEN} obstructions are open",
                subject=f"obstruction {obstruction_id}",
                hint="close cleared obstructions (Leadership.close)",
            )
        ob = Obstruction(obstruction_id, scene_digest(objs), self.robot_id, objs)
        self._send(SwarmReport(ob.obstruction_id, ob.digest, objs))
        self.out.decide(
            "swarm_report",
            self.now_ns,
            {
                "obstruction": obstruction_id,
                "reporter": self.robot_id,
                "digest": ob.digest,
                "objects": len(objs),
            },
        )
        if e is None:
            e = self._open(ob)
            assert e is not None
        elif not e.obstruction.objects:
            e.obstruction = ob
        return e.obstruction

    def close(self, obstruction_id: str, now_ns: int) -> None:
        """The obstruction is cleared: end its election here and tell the swarm."""
        self._advance(now_ns)
        e = self._elections.get(obstruction_id)
        digest = e.obstruction.digest if e else ""
        stored = self._stored.get(obstruction_id)
        term = e.term if e else (stored.term if stored else 0)
        self._close(obstruction_id, self.robot_id)
        self._send(SwarmClosed(obstruction_id, digest, term))

    # -- what the robot reads ---------------------------------------------------------------
    def obstruction(self, obstruction_id: str) -> Obstruction | None:
        """What this robot knows of an obstruction it follows (its reported map, when a
        report reached it), None when it follows no such obstruction."""
        e = self._elections.get(obstruction_id)
        return None if e is None else e.obstruction

    def view(self, obstruction_id: str) -> LeaderView | None:
        """This robot's view of the obstruction's election (None: not followed)."""
        e = self._elections.get(obstruction_id)
        if e is None:
            return None
        return LeaderView(
            obstruction_id,
            e.term,
            e.role,
            e.leader,
            self._holds(e, self.now_ns),
            e.bid,
        )

    def views(self) -> dict[str, LeaderView]:
        return {o: v for o in self._elections if (v := self.view(o)) is not None}

    def leading(self, now_ns: int) -> list[Leading]:
        """The obstructions this robot leads, and how."""
        return [
            Leading(
                oid,
                e.term,
                self._holds(e, now_ns),
                None if e.lease_until_ns is None else e.lease_until_ns - self.lease_hold_ns,
            )
            for oid, e in self._elections.items()
            if e.role is Role.LEADER
        ]

    def quiet(self, now_ns: int) -> bool:
        """Within the lease after its start, when it neither votes nor stands."""
        return now_ns < self._quiet_until_ns

    def holds_lease(self, obstruction_id: str, now_ns: int) -> bool:
        """Whether this robot leads the obstruction with a valid lease at ``now_ns``:
        what it must check before acting as its leader."""
        e = self._elections.get(obstruction_id)
        return e is not None and self._holds(e, now_ns)

    @property
    def closed(self) -> tuple[str, ...]:
        return tuple(self._closed)

    def persisted(self) -> Persisted:
        """The state :meth:`Outputs.persist` was last given (computed afresh)."""
        records = dict(self._stored)
        for oid, e in self._elections.items():
            records[oid] = PersistedElection(e.obstruction, e.term, e.voted_for or "")
        return Persisted(self.robot_id, tuple(records.values()), tuple(self._closed))

    @property
    def wakeup_ns(self) -> int | None:
        """When the next timer falls due (None: none is set): call :meth:`on_tick` then."""
        wake: int | None = self.now_ns if self._stored else None
        for e in self._elections.values():
            t = self._next_timer(e)
            if t is not None and (wake is None or t < wake):
                wake = t
        return wake

    # -- inputs -----------------------------------------------------------------------------
    def on_message(self, key: str, envelope: Envelope, now_ns: int) -> None:
        """Handle one accepted swarm message (the transport validated its form)."""
        self._advance(now_ns)
        now = self.now_ns
        body = envelope.body
        sender = envelope.sender
        topic = keys.SWARM_TOPICS.get(type(body))
        try:
            parsed = _parse(key)
        except KeyExprError:
            parsed = None
        if topic is None or parsed is None or parsed.topic is not topic:
            self._reject(key, RefusedError(key, "is not a swarm key carrying this message"))
            return
        if parsed.robot_id != sender:
            why = f"sent by {sender} on {parsed.robot_id}'s key"
            self._reject(key, ForeignSenderError(key, why))
            return
        if sender not in self.members:
            self._reject(key, NotAMemberError(key, f"{sender} is not a member of the swarm"))
            return
        if sender == self.robot_id:
            return  # its own message, heard back
        self._heard[sender] = now
        self._lost.discard(sender)
        oid = body.obstruction_id
        if oid in self._closed:
            if not isinstance(body, SwarmClosed):
                self._tell_closed(oid)
            return
        if isinstance(body, SwarmClosed):
            self._close(oid, sender)
            return
        e = self._elections.get(oid)
        if e is None:
            if isinstance(body, (SwarmVote, SwarmAck)):
                return  # an answer about an obstruction it does not follow
            if len(self._elections) >= MAX_OPEN:
                self._reject(key, TooManyObstructionsError(key, f"{MAX_OPEN} are open"))
                return
            if isinstance(body, SwarmReport):
                self._decide_report(body, sender)
                ob = Obstruction(oid, body.digest, sender, body.objects)
            else:
                ob = Obstruction(oid, body.digest)
            e = self._open(ob)
            if e is None:
                return
        elif isinstance(body, SwarmReport):
            self._decide_report(body, sender)
            if not e.obstruction.objects and body.objects:
                e.obstruction = replace(
                    e.obstruction, reporter=sender, objects=body.objects, digest=body.digest
                )
            return
        if isinstance(body, SwarmReport):
            return
        self._learn_bid(e, sender, body.bid)
        if isinstance(body, SwarmHeartbeat):
            self._on_heartbeat(e, key, sender, body)
        elif isinstance(body, SwarmAck):
            self._on_ack(e, key, sender, body)
        elif isinstance(body, SwarmCampaign):
            self._on_campaign(e, key, sender, body)
        elif isinstance(body, SwarmVote):
            self._on_vote(e, key, sender, body)
        elif isinstance(body, SwarmBid):
            self._on_bid(e, key, sender, body)

    def on_liveliness(self, robot_id: str, alive: bool, now_ns: int) -> None:
        """A member's liveliness token appeared or went away. A robot whose token went
        does not count as live when ranking bids, and a follower stops waiting for a
        leader whose token went (the lease it promised still holds)."""
        self._advance(now_ns)
        if robot_id not in self.members or robot_id == self.robot_id:
            return
        if alive:
            self._lost.discard(robot_id)
            return
        self._lost.add(robot_id)
        for e in self._elections.values():
            if e.role is Role.FOLLOWER and e.leader == robot_id:
                self._leader_lost(e, "its liveliness token went away")

    def on_tick(self, now_ns: int) -> None:
        """Run the timers due at ``now_ns`` (the robot's clock). The first tick after a
        restart takes up again every obstruction the robot persisted (asking its bid)."""
        self._advance(now_ns)
        self._resume()
        for e in list(self._elections.values()):
            self._timers(e)

    # -- message handlers -------------------------------------------------------------------
    def _on_bid(self, e: _Election, key: str, sender: str, m: SwarmBid) -> None:
        if m.term < e.term:
            self._stale(e, key, sender, m.term)
        elif m.term > e.term:
            self._adopt(e, m.term, f"a bid of {sender}")

    def _on_heartbeat(self, e: _Election, key: str, sender: str, m: SwarmHeartbeat) -> None:
        now = self.now_ns
        if m.term < e.term:
            self._stale(e, key, sender, m.term)
            return
        if m.term > e.term:
            self._adopt(e, m.term, f"a heartbeat of {sender}")
        if e.role is Role.LEADER:
            # Two leaders of one term: impossible unless the protocol is broken.
            self.out.decide(
                "swarm_conflict",
                now,
                {"obstruction": e.obstruction.obstruction_id, "term": e.term, "other": sender},
            )
            return
        if e.role is not Role.FOLLOWER:
            self._step_down(e, f"{sender} leads term {m.term}")
        if m.round <= e.heard_round:
            return  # a repeated or late heartbeat of this term: it renews nothing
        e.heard_round = m.round
        if e.leader != sender:
            e.leader = sender
            e.leaderless_since_ns = None
            self.out.decide(
                "swarm_leader",
                now,
                {
                    "obstruction": e.obstruction.obstruction_id,
                    "term": e.term,
                    "leader": sender,
                    "bid": m.bid,
                    "how": "heartbeat",
                },
            )
        e.leader_contact_ns = now
        e.promise_until_ns = max(e.promise_until_ns, now + self.lease_ns)
        self._send(SwarmAck(e.obstruction.obstruction_id, e.term, sender, m.round, e.bid))

    def _on_ack(self, e: _Election, key: str, sender: str, m: SwarmAck) -> None:
        if m.term < e.term:
            self._stale(e, key, sender, m.term)
            return
        if m.term > e.term:
            self._adopt(e, m.term, f"an acknowledgement of {sender}")
            return
        if e.role is Role.LEADER and m.leader == self.robot_id:
            r = e.rounds.get(m.round)
            if r is not None:
                r.acks.add(sender)
                self._check_quorum_round(e, m.round)

    def _on_campaign(self, e: _Election, key: str, sender: str, m: SwarmCampaign) -> None:
        now = self.now_ns
        oid = e.obstruction.obstruction_id
        mine = (e.bid, self.robot_id)
        theirs = (m.bid, sender)
        if better(theirs, mine):
            if e.role is Role.PRECANDIDATE and m.term >= e.campaign_term:
                # a better robot stands for the same term: make way for it
                self.out.decide(
                    "swarm_campaign_failed",
                    now,
                    {
                        "obstruction": oid,
                        "term": e.campaign_term,
                        "prevote": True,
                        "grants": sorted(e.grants),
                        "denials": sorted(e.denials),
                        "why": f"{sender} ranks higher and stands",
                    },
                )
                e.role = Role.FOLLOWER
            if e.role is Role.FOLLOWER:
                e.defer_until_ns = max(e.defer_until_ns, now + 2 * self.retry_ns)
        if m.prevote:
            granted, why = self._prevote_answer(e, m.term, theirs)
        else:
            if m.term < e.term:
                self._stale(e, key, sender, m.term)
                return
            if self._sticky(e):
                granted, why = False, f"it is within the lease of {e.leader}"
            else:
                if m.term > e.term:
                    self._adopt(e, m.term, f"a vote request of {sender}")
                granted, why = self._vote_answer(e, theirs)
                if granted:
                    e.voted_for = sender
                    self._persist()
                    self.counts["votes_granted"] += 1
        answer = (sender, m.term, m.prevote, granted)
        if answer not in e.answered:
            e.answered.add(answer)
            self.out.decide(
                "swarm_vote",
                now,
                {
                    "obstruction": oid,
                    "candidate": sender,
                    "term": m.term,
                    "prevote": m.prevote,
                    "granted": granted,
                    "why": why,
                    "candidate_bid": m.bid,
                    "own_bid": e.bid,
                },
            )
        self._send(SwarmVote(oid, m.term, sender, m.prevote, granted, e.term, e.bid))

    def _prevote_answer(
        self, e: _Election, term: int, theirs: tuple[float, str]
    ) -> tuple[bool, str]:
        now = self.now_ns
        if e.role is Role.LEADER:
            return False, "it leads"
        if term <= e.term:
            return False, f"term {term} is not ahead of its term {e.term}"
        if e.leader is not None and now < e.leader_contact_ns + self.lease_ns:
            return False, f"it hears leader {e.leader}"
        if now < self._promise(e):
            return False, "it promised a lease"
        if better((e.bid, self.robot_id), theirs):
            return False, "its own bid ranks higher"
        return True, "no leader, and the candidate ranks at least as high"

    def _vote_answer(self, e: _Election, theirs: tuple[float, str]) -> tuple[bool, str]:
        now = self.now_ns
        if e.role is Role.LEADER:
            return False, "it leads this term"
        if e.voted_for is not None and e.voted_for != theirs[1]:
            return False, f"it voted for {e.voted_for} in this term"
        if now < self._promise(e):
            return False, "it promised a lease"
        if better((e.bid, self.robot_id), theirs):
            return False, "its own bid ranks higher"
        return True, "its vote of this term, to a candidate ranking at least as high"

    def _on_vote(self, e: _Election, key: str, sender: str, m: SwarmVote) -> None:
        if m.candidate != self.robot_id:
            return
        if m.voter_term > e.term:
            self._adopt(e, m.voter_term, f"the vote of {sender}")
            return
        if m.prevote:
            if e.role is Role.PRECANDIDATE and m.term == e.campaign_term:
                (e.grants if m.granted else e.denials).add(sender)
                self._count(e)
            return
        if m.term < e.term:
            self._stale(e, key, sender, m.term)
            return
        if e.role is Role.CANDIDATE and m.term == e.term:
            (e.grants if m.granted else e.denials).add(sender)
            self._count(e)

    # -- transitions ------------------------------------------------------------------------
    def _open(self, ob: Obstruction) -> _Election | None:
        """Start following an obstruction: ask for this robot's bid and send it."""
        if len(self._elections) >= MAX_OPEN:
            return None
        oid = ob.obstruction_id
        q = self._bid_for(ob)
        if isinstance(q, bool) or not isinstance(q, (int, float)) or not 0.0 <= q <= 1.0:
            raise SwarmStateError(
                f"bid_for gave {q!r}, not a recall quality in [0, 1]",
                subject=f"obstruction {oid}",
            )
        stored = self._stored.pop(oid, None)
        term, voted = (stored.term, stored.voted_for or None) if stored else (0, None)
        if stored is not None and not ob.objects:
            ob = stored.obstruction
        now = self.now_ns
        e = _Election(ob, float(q), term=term, voted_for=voted)
        e.leaderless_since_ns = now
        e.bids[self.robot_id] = e.bid
        self._elections[oid] = e
        self.out.decide(
            "swarm_bid",
            now,
            {"obstruction": oid, "robot": self.robot_id, "bid": e.bid, "term": term},
        )
        self._persist()
        self._send_bid(e)
        return e

    def _send_bid(self, e: _Election) -> None:
        ob = e.obstruction
        self._send(SwarmBid(ob.obstruction_id, ob.digest, e.term, e.bid))
        e.next_bid_ns = self.now_ns + self.heartbeat_ns

    def _adopt(self, e: _Election, term: int, why: str) -> None:
        """A later term: follow it, with no vote and no leader yet."""
        if e.role is not Role.FOLLOWER:
            self._step_down(e, f"term {term} from {why}")
        e.term = term
        e.voted_for = None
        e.heard_round = 0
        if e.leader is not None:
            e.leader = None
            e.leaderless_since_ns = self.now_ns
        elif e.leaderless_since_ns is None:
            e.leaderless_since_ns = self.now_ns
        e.answered.clear()
        self._persist()

    def _step_down(self, e: _Election, why: str) -> None:
        self.counts["step_downs"] += 1
        self.out.decide(
            "swarm_step_down",
            self.now_ns,
            {
                "obstruction": e.obstruction.obstruction_id,
                "term": e.term,
                "role": e.role.value,
                "held_lease": self._holds(e, self.now_ns),
                "why": why,
            },
        )
        if e.leader == self.robot_id:
            e.leader = None
        e.role = Role.FOLLOWER
        e.rounds.clear()
        e.lease_until_ns = None
        e.leaderless_since_ns = self.now_ns if e.leader is None else e.leaderless_since_ns
        e.next_stand_ns = self.now_ns + self.retry_ns + self._rank(e) * self.stagger_ns
        e.next_bid_ns = self.now_ns

    def _leader_lost(self, e: _Election, why: str) -> None:
        self.out.decide(
            "swarm_leader_lost",
            self.now_ns,
            {
                "obstruction": e.obstruction.obstruction_id,
                "term": e.term,
                "leader": e.leader,
                "why": why,
            },
        )
        e.leader = None
        e.leaderless_since_ns = self.now_ns
        e.next_bid_ns = self.now_ns

    def _stand(self, e: _Election) -> None:
        """Ask for pre-votes for the next term."""
        e.role = Role.PRECANDIDATE
        e.campaign_term = e.term + 1
        self._campaign(e, prevote=True)

    def _campaign(self, e: _Election, *, prevote: bool) -> None:
        now = self.now_ns
        e.grants = {self.robot_id}
        e.denials = set()
        e.campaign_started_ns = now
        self.out.decide(
            "swarm_campaign",
            now,
            {
                "obstruction": e.obstruction.obstruction_id,
                "term": e.campaign_term,
                "prevote": prevote,
                "bid": e.bid,
                "rank": self._rank(e),
            },
        )
        self._send_campaign(e)
        self._count(e)

    def _send_campaign(self, e: _Election) -> None:
        ob = e.obstruction
        prevote = e.role is Role.PRECANDIDATE
        self._send(SwarmCampaign(ob.obstruction_id, ob.digest, e.campaign_term, prevote, e.bid))
        e.campaign_sent_ns = self.now_ns

    def _count(self, e: _Election) -> None:
        if len(e.grants) < self.majority:
            return
        if e.role is Role.PRECANDIDATE:
            e.term = e.campaign_term
            e.voted_for = self.robot_id
            e.heard_round = 0
            e.leader = None
            e.answered.clear()
            self._persist()
            e.role = Role.CANDIDATE
            self._campaign(e, prevote=False)
        elif e.role is Role.CANDIDATE:
            self._lead(e)

    def _lead(self, e: _Election) -> None:
        now = self.now_ns
        e.role = Role.LEADER
        e.leader = self.robot_id
        e.leaderless_since_ns = None
        e.round = 0
        e.rounds.clear()
        e.quorum_round = 0
        e.quorum_deadline_ns = now + self.lease_ns
        e.lease_until_ns = None
        self.counts["elected"] += 1
        self.out.decide(
            "swarm_leader",
            now,
            {
                "obstruction": e.obstruction.obstruction_id,
                "term": e.term,
                "leader": self.robot_id,
                "bid": e.bid,
                "how": "elected",
                "votes": sorted(e.grants),
            },
        )
        self._heartbeat(e)

    def _heartbeat(self, e: _Election) -> None:
        now = self.now_ns
        e.round += 1
        e.rounds[e.round] = _Round(now, {self.robot_id})
        for r in [r for r, v in e.rounds.items() if v.sent_ns + self.lease_ns <= now]:
            del e.rounds[r]
        e.next_heartbeat_ns = now + self.heartbeat_ns
        ob = e.obstruction
        self._send(SwarmHeartbeat(ob.obstruction_id, ob.digest, e.term, e.round, e.bid))
        self._check_quorum_round(e, e.round)

    def _check_quorum_round(self, e: _Election, round_: int) -> None:
        r = e.rounds.get(round_)
        if r is None or len(r.acks) < self.majority or round_ <= e.quorum_round:
            return
        e.quorum_round = round_
        e.quorum_deadline_ns = r.sent_ns + self.lease_ns
        e.lease_until_ns = r.sent_ns + self.lease_hold_ns
        for old in [k for k in e.rounds if k < round_]:
            del e.rounds[old]

    def _close(self, oid: str, by: str) -> None:
        e = self._elections.pop(oid, None)
        self._stored.pop(oid, None)
        self._closed[oid] = self.now_ns
        while len(self._closed) > MAX_CLOSED:
            del self._closed[next(iter(self._closed))]
        self._persist()
        self.out.decide(
            "swarm_closed",
            self.now_ns,
            {"obstruction": oid, "by": by, "term": e.term if e else None},
        )

    def _tell_closed(self, oid: str) -> None:
        """Answer a robot still talking of a closed obstruction, once per heartbeat."""
        if self.now_ns - self._closed[oid] >= self.heartbeat_ns:
            self._closed[oid] = self.now_ns
            self._send(SwarmClosed(oid, "", 0))

    # -- timers -----------------------------------------------------------------------------
    def _timers(self, e: _Election) -> None:
        now = self.now_ns
        if e.role is Role.LEADER:
            if now >= e.quorum_deadline_ns:
                self._step_down(e, "no majority acknowledged its heartbeats within a lease")
            elif now >= e.next_heartbeat_ns:
                self._heartbeat(e)
            return
        if e.role in (Role.PRECANDIDATE, Role.CANDIDATE):
            if now >= e.campaign_started_ns + self.campaign_timeout_ns:
                self.out.decide(
                    "swarm_campaign_failed",
                    now,
                    {
                        "obstruction": e.obstruction.obstruction_id,
                        "term": e.campaign_term,
                        "prevote": e.role is Role.PRECANDIDATE,
                        "grants": sorted(e.grants),
                        "denials": sorted(e.denials),
                        "why": "no majority within the campaign timeout",
                    },
                )
                e.role = Role.FOLLOWER
                e.next_stand_ns = now + self.retry_ns + self._rank(e) * self.stagger_ns
                self._send_bid(e)
            elif now >= e.campaign_sent_ns + self.retry_ns:
                self._send_campaign(e)
            return
        if e.leader is not None and now >= e.leader_contact_ns + self.lease_ns:
            self._leader_lost(e, "no heartbeat for a lease")
        if e.leader is None:
            if now >= e.next_bid_ns:
                self._send_bid(e)
            if self._may_stand(e):
                self._stand(e)

    def _stand_at(self, e: _Election) -> int | None:
        """When a leaderless follower may stand, as things are now (None: not leaderless)."""
        if e.role is not Role.FOLLOWER or e.leader is not None or e.leaderless_since_ns is None:
            return None
        # The window is for the bids to arrive: it ends once every member's bid is in, and
        # the stagger by rank then counts from when they were (so robots that noticed the
        # obstruction at different times still stand one after the other, best first).
        if e.bids_complete_ns is None and all(m in e.bids for m in self.members):
            e.bids_complete_ns = self.now_ns
        if e.bids_complete_ns is not None:
            since = max(e.bids_complete_ns, e.leaderless_since_ns)
        else:
            since = e.leaderless_since_ns + self.bid_window_ns
        return max(
            self._promise(e),
            since + self._rank(e) * self.stagger_ns,
            e.defer_until_ns,
            e.next_stand_ns,
        )

    def _may_stand(self, e: _Election) -> bool:
        at = self._stand_at(e)
        return at is not None and self.now_ns >= at

    def _next_timer(self, e: _Election) -> int | None:
        if e.role is Role.LEADER:
            return min(e.next_heartbeat_ns, e.quorum_deadline_ns)
        if e.role in (Role.PRECANDIDATE, Role.CANDIDATE):
            return min(
                e.campaign_sent_ns + self.retry_ns, e.campaign_started_ns + self.campaign_timeout_ns
            )
        if e.leader is not None:
            return e.leader_contact_ns + self.lease_ns
        times = [e.next_bid_ns]
        stand = self._stand_at(e)
        if stand is not None:
            times.append(stand)
            # a better robot that falls silent lowers this robot's rank
            mine = (e.bid, self.robot_id)
            for m, q in e.bids.items():
                if m != self.robot_id and self._live(m) and better((q, m), mine):
                    times.append(self._heard[m] + self.lease_ns)
        return min(times)

    # -- helpers ----------------------------------------------------------------------------
    def _resume(self) -> None:
        while self._stored and len(self._elections) < MAX_OPEN:
            oid = next(iter(self._stored))
            self._open(self._stored[oid].obstruction)
        self._stored.clear()

    def _advance(self, now_ns: int) -> None:
        if now_ns > self.now_ns:
            self.now_ns = int(now_ns)

    def _promise(self, e: _Election) -> int:
        return max(e.promise_until_ns, self._quiet_until_ns)

    def _sticky(self, e: _Election) -> bool:
        """Within a known leader's lease (its own, or the one it promised)."""
        if e.role is Role.LEADER:
            return self._holds(e, self.now_ns)
        return e.leader is not None and self.now_ns < e.promise_until_ns

    def _holds(self, e: _Election, now_ns: int) -> bool:
        return e.role is Role.LEADER and e.lease_until_ns is not None and now_ns < e.lease_until_ns

    def _live(self, robot: str) -> bool:
        if robot == self.robot_id:
            return True
        t = self._heard.get(robot)
        return t is not None and robot not in self._lost and self.now_ns - t < self.lease_ns

    def _rank(self, e: _Election) -> int:
        """How many live robots bid better than this one."""
        mine = (e.bid, self.robot_id)
        return sum(
            1
            for m, q in e.bids.items()
            if m != self.robot_id and self._live(m) and better((q, m), mine)
        )

    def _learn_bid(self, e: _Election, robot: str, q: float) -> None:
        if robot not in e.bids:
            self.out.decide(
                "swarm_bid",
                self.now_ns,
                {"obstruction": e.obstruction.obstruction_id, "robot": robot, "bid": q},
            )
        e.bids[robot] = q

    def _decide_report(self, m: SwarmReport, sender: str) -> None:
        self.out.decide(
            "swarm_report",
            self.now_ns,
            {
                "obstruction": m.obstruction_id,
                "reporter": sender,
                "digest": m.digest,
                "objects": len(m.objects),
            },
        )

    def _stale(self, e: _Election, key: str, sender: str, term: int) -> None:
        self.counts["stale"] += 1
        self.out.decide(
            "swarm_stale",
            self.now_ns,
            {
                "obstruction": e.obstruction.obstruction_id,
                "key": key,
                "sender": sender,
                "term": term,
                "current_term": e.term,
            },
        )

    def _reject(self, key: str, error: RefusedError) -> None:
        self.counts["rejected"] += 1
        self.out.reject(key, self.now_ns, error)

    def _persist(self) -> None:
        self.out.persist(self.persisted())

    def _send(self, body: Any) -> None:
        self.out.publish(keys.swarm_key(self.robot_id, body), body)
