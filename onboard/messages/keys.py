"""Key expressions: the one place that names what travels where.

Per-robot keys live under ``onboard/<robot_id>/`` (``<id>`` below); the emulated
world's clock is global.

============================  =================  ====================  ===========================
key                           message            publisher             subscribers
============================  =================  ====================  ===========================
onboard/<id>/hw/cmd           WheelCommand       the robot's daemon    the robot's hardware
onboard/<id>/hw/state         HardwareState      the robot's hardware  its daemon and localisation
onboard/<id>/pose             PoseEstimate       localisation          every daemon
onboard/<id>/map              ObjectMap          object-SLAM           the robot's daemon
onboard/<id>/status           DaemonStatus       the robot's daemon    other daemons, monitors
onboard/<id>/alive            liveliness token   the robot's daemon    other daemons, monitors
onboard/<id>/swarm/report     SwarmReport        the robot's daemon    every daemon
onboard/<id>/swarm/bid        SwarmBid           the robot's daemon    every daemon
onboard/<id>/swarm/campaign   SwarmCampaign      the robot's daemon    every daemon
onboard/<id>/swarm/vote       SwarmVote          the robot's daemon    every daemon
onboard/<id>/swarm/heartbeat  SwarmHeartbeat     the robot's daemon    every daemon
onboard/<id>/swarm/ack        SwarmAck           the robot's daemon    every daemon
onboard/<id>/swarm/closed     SwarmClosed        the robot's daemon    every daemon
onboard/<id>/experience       ExperienceShare    the robot's daemon    every daemon
onboard/<id>/observed         ObjectMap          the robot's daemon    every daemon
onboard/<id>/team/task        TeamTask           the robot's daemon    every daemon
onboard/<id>/team/report      TeamReport         the robot's daemon    every daemon
sim/clock                     SimClockTick       the emulated world    every node on sim time
sim/alive                     liveliness token   the emulated world    daemons, onboard demo
============================  =================  ====================  ===========================

In the emulation, sim_hw plays the hardware, the localisation and object-SLAM (it
serves ground truth) and the world's clock. ``alive`` is a liveliness token, not a
message: it exists while the daemon's session does, so peers notice a daemon that dies;
``sim/alive`` is the emulated world's.

The ``swarm/`` keys carry the leadership protocol among the robots
(:mod:`onboard.swarm.leadership`): each robot publishes only on its own keys, so a
receiver checks that the envelope's sender is the robot the key names;
:func:`all_swarm` is the key expression of every robot's swarm messages.

Build keys with the functions here (:func:`hw_cmd`, ... or :func:`robot_key`), never
by formatting strings elsewhere; :func:`parse` takes a key apart and
:func:`message_type_of` says which message a key carries. :func:`all_robots` gives
the wildcard over every robot (``onboard/*/pose``).

Syntax (a subset of zenoh's): chunks separated by ``/``; a chunk is a literal
(letters, digits, ``_ . : @ + = -``), ``*`` (exactly one chunk) or ``**`` (any number
of chunks, also none). Robot and node ids are 1..32 characters of lower-case letters,
digits, ``_`` and ``-``, starting with a letter or digit.
"""

from __future__ import annotations

import enum
import functools
import re
from dataclasses import dataclass

from onboard.messages.errors import KeyExprError
from onboard.messages.types import (
    DaemonStatus,
    ExperienceShare,
    HardwareState,
    ObjectMap,
    PoseEstimate,
    SimClockTick,
    SwarmAck,
    SwarmBid,
    SwarmCampaign,
    SwarmClosed,
    SwarmHeartbeat,
    SwarmReport,
    SwarmVote,
    TeamReport,
    TeamTask,
    WheelCommand,
)

__all__ = [
    "ID_PATTERN",
    "KEYS",
    "MAX_KEY_LENGTH",
    "ROOT",
    "SIM_ALIVE",
    "SIM_CLOCK",
    "SWARM_TOPICS",
    "KeySpec",
    "ParsedKey",
    "Topic",
    "alive",
    "all_robots",
    "all_swarm",
    "all_team",
    "check_id",
    "check_key",
    "check_key_expr",
    "hw_cmd",
    "hw_state",
    "matches",
    "message_type_of",
    "object_map",
    "parse",
    "pose",
    "robot_key",
    "status",
    "swarm_key",
]

ROOT = "onboard"
SIM_CLOCK = "sim/clock"
SIM_ALIVE = "sim/alive"
MAX_KEY_LENGTH = 256
#: Robot ids and node (sender) ids.
ID_PATTERN = r"[a-z0-9][a-z0-9_-]{0,31}"

_ID = re.compile(ID_PATTERN)
_LITERAL = re.compile(r"[A-Za-z0-9_.:@+=-]+")


class Topic(enum.Enum):
    """What a per-robot key carries: the part after ``onboard/<robot_id>/``."""

    HW_CMD = "hw/cmd"
    HW_STATE = "hw/state"
    POSE = "pose"
    MAP = "map"
    STATUS = "status"
    ALIVE = "alive"
    SWARM_REPORT = "swarm/report"
    SWARM_BID = "swarm/bid"
    SWARM_CAMPAIGN = "swarm/campaign"
    SWARM_VOTE = "swarm/vote"
    SWARM_HEARTBEAT = "swarm/heartbeat"
    SWARM_ACK = "swarm/ack"
    SWARM_CLOSED = "swarm/closed"
    EXPERIENCE = "experience"
    OBSERVED = "observed"
    TEAM_TASK = "team/task"
    TEAM_REPORT = "team/report"


@dataclass(frozen=True)
class KeySpec:
    """One row of the key table."""

    template: str  # with "<robot_id>" where the robot's id goes
    message: type | None  # None: a liveliness token
    publisher: str
    subscribers: str
    topic: Topic | None = None  # None: a global key


KEYS: tuple[KeySpec, ...] = (
    KeySpec(
        "onboard/<robot_id>/hw/cmd",
        WheelCommand,
        "the robot's daemon",
        "the robot's hardware",
        Topic.HW_CMD,
    ),
    KeySpec(
        "onboard/<robot_id>/hw/state",
        HardwareState,
        "the robot's hardware",
        "its daemon and localisation",
        Topic.HW_STATE,
    ),
    KeySpec("onboard/<robot_id>/pose", PoseEstimate, "localisation", "every daemon", Topic.POSE),
    KeySpec("onboard/<robot_id>/map", ObjectMap, "object-SLAM", "the robot's daemon", Topic.MAP),
    KeySpec(
        "onboard/<robot_id>/status",
        DaemonStatus,
        "the robot's daemon",
        "other daemons, monitors",
        Topic.STATUS,
    ),
    KeySpec(
        "onboard/<robot_id>/alive",
        None,
        "the robot's daemon",
        "other daemons, monitors",
        Topic.ALIVE,
    ),
    *(
        KeySpec(
            f"onboard/<robot_id>/{topic.value}",
            message,
            "the robot's daemon",
            "every daemon",
            topic,
        )
        for topic, message in (
            (Topic.SWARM_REPORT, SwarmReport),
            (Topic.SWARM_BID, SwarmBid),
            (Topic.SWARM_CAMPAIGN, SwarmCampaign),
            (Topic.SWARM_VOTE, SwarmVote),
            (Topic.SWARM_HEARTBEAT, SwarmHeartbeat),
            (Topic.SWARM_ACK, SwarmAck),
            (Topic.SWARM_CLOSED, SwarmClosed),
        )
    ),
    KeySpec(
        "onboard/<robot_id>/experience",
        ExperienceShare,
        "the robot's daemon",
        "every daemon",
        Topic.EXPERIENCE,
    ),
    KeySpec(
        "onboard/<robot_id>/observed",
        ObjectMap,
        "the robot's daemon",
        "every daemon",
        Topic.OBSERVED,
    ),
    KeySpec(
        "onboard/<robot_id>/team/task",
        TeamTask,
        "the robot's daemon",
        "every daemon",
        Topic.TEAM_TASK,
    ),
    KeySpec(
        "onboard/<robot_id>/team/report",
        TeamReport,
        "the robot's daemon",
        "every daemon",
        Topic.TEAM_REPORT,
    ),
    KeySpec(SIM_CLOCK, SimClockTick, "the emulated world", "every node on sim time"),
    KeySpec(SIM_ALIVE, None, "the emulated world", "daemons, onboard demo"),
)

_BY_TOPIC = {k.topic: k for k in KEYS if k.topic is not None}
#: The swarm message type of each swarm topic.
SWARM_TOPICS: dict[type, Topic] = {
    k.message: k.topic
    for k in KEYS
    if k.topic is not None and k.topic.value.startswith("swarm/") and k.message is not None
}
_GLOBAL = {k.template: k for k in KEYS if k.topic is None}


@dataclass(frozen=True)
class ParsedKey:
    """A key of the table taken apart: ``robot_id`` is None for a global key."""

    spec: KeySpec
    robot_id: str | None

    @property
    def topic(self) -> Topic | None:
        return self.spec.topic


def check_id(robot_id: str) -> str:
    """``robot_id`` if it is a valid robot or node id, else :class:`KeyExprError`."""
    if not isinstance(robot_id, str) or _ID.fullmatch(robot_id) is None:
        raise KeyExprError(str(robot_id), f"is not an id matching {ID_PATTERN}")
    return robot_id


def robot_key(robot_id: str, topic: Topic) -> str:
    """The key of ``topic`` for robot ``robot_id``."""
    return f"{ROOT}/{check_id(robot_id)}/{topic.value}"


def hw_cmd(robot_id: str) -> str:
    return robot_key(robot_id, Topic.HW_CMD)


def hw_state(robot_id: str) -> str:
    return robot_key(robot_id, Topic.HW_STATE)


def pose(robot_id: str) -> str:
    return robot_key(robot_id, Topic.POSE)


def object_map(robot_id: str) -> str:
    return robot_key(robot_id, Topic.MAP)


def status(robot_id: str) -> str:
    return robot_key(robot_id, Topic.STATUS)


def alive(robot_id: str) -> str:
    """The key of the robot daemon's liveliness token."""
    return robot_key(robot_id, Topic.ALIVE)


def swarm_key(robot_id: str, message: object) -> str:
    """The key robot ``robot_id`` publishes swarm ``message`` (a ``Swarm*`` body or type) on."""
    cls = message if isinstance(message, type) else type(message)
    try:
        topic = SWARM_TOPICS[cls]
    except KeyError:
        raise KeyExprError(cls.__name__, "is not a swarm message type") from None
    return robot_key(robot_id, topic)


def all_robots(topic: Topic) -> str:
    """The key expression matching ``topic`` of every robot."""
    return f"{ROOT}/*/{topic.value}"


def all_swarm() -> str:
    """The key expression matching every robot's swarm messages."""
    return f"{ROOT}/*/swarm/*"


def all_team() -> str:
    """The key expression matching every robot's team messages (pushing together)."""
    return f"{ROOT}/*/team/*"


def _chunks(text: str, *, wildcards: bool) -> list[str]:
    if not isinstance(text, str) or not 0 < len(text) <= MAX_KEY_LENGTH:
        raise KeyExprError(str(text), f"is not a string of 1..{MAX_KEY_LENGTH} characters")
    chunks = text.split("/")
    for i, c in enumerate(chunks):
        if wildcards and c in ("*", "**"):
            if c == "**" and i + 1 < len(chunks) and chunks[i + 1] in ("*", "**"):
                raise KeyExprError(text, "is not canonical: write */** for **/* and ** for **/**")
            continue
        if _LITERAL.fullmatch(c) is None:
            what = "literal or wildcard chunk" if wildcards else "literal chunk"
            raise KeyExprError(text, f"has {c!r}, which is not a {what}")
    return chunks


def check_key(key: str) -> str:
    """``key`` if it is a concrete key (no wildcards), else :class:`KeyExprError`."""
    _chunks(key, wildcards=False)
    return key


def check_key_expr(key_expr: str) -> str:
    """``key_expr`` if it is a valid key expression, else :class:`KeyExprError`."""
    _chunks(key_expr, wildcards=True)
    return key_expr


@functools.lru_cache(maxsize=16384)
def matches(key_expr: str, key: str) -> bool:
    """Whether the concrete ``key`` is in the set ``key_expr`` denotes. Cached: an
    in-memory bus asks it for every subscription of every message."""
    pattern = _chunks(key_expr, wildcards=True)
    chunks = _chunks(key, wildcards=False)
    # reach[j]: the pattern so far can match the first j chunks of the key.
    reach = [True] + [False] * len(chunks)
    for p in pattern:
        if p == "**":
            for j in range(1, len(reach)):
                reach[j] = reach[j] or reach[j - 1]
        else:
            nxt = [False] * len(reach)
            for j in range(1, len(reach)):
                nxt[j] = reach[j - 1] and (p == "*" or p == chunks[j - 1])
            reach = nxt
    return reach[-1]


def parse(key: str) -> ParsedKey:
    """Take a key of the table apart; :class:`KeyExprError` if it is not one."""
    chunks = _chunks(key, wildcards=False)
    if key in _GLOBAL:
        return ParsedKey(_GLOBAL[key], None)
    if len(chunks) >= 3 and chunks[0] == ROOT:
        try:
            topic = Topic("/".join(chunks[2:]))
        except ValueError:
            pass
        else:
            return ParsedKey(_BY_TOPIC[topic], check_id(chunks[1]))
    raise KeyExprError(key, "is not a key of the onboard key table")


@functools.lru_cache(maxsize=4096)
def message_type_of(key: str) -> type | None:
    """The message type the table puts on ``key``; None for a liveliness key and for a
    key outside the table (which may then carry any wire message). Cached: receivers
    ask it for every message."""
    try:
        return parse(key).spec.message
    except KeyExprError:
        return None
