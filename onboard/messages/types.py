"""Every message type of onboard, each defined once.

Wire messages travel between nodes inside an envelope (:mod:`onboard.messages.
envelope`) on the keys of :mod:`onboard.messages.keys`:

=====================  ====================================================
``WheelCommand``       wheel speeds for the two stepper motors, steps/s
``HardwareState``      step counters, the 8 raw proximity values, battery V
``PoseEstimate``       localisation: x, y, yaw and their 3×3 covariance
``ObjectMap``          object-SLAM: identified objects, pose and covariance
``SimClockTick``       simulated time of the emulated world, ns
``DaemonStatus``       the daemon's lifecycle state
``SwarmReport``        a robot found an obstruction: its id, digest and map
``SwarmBid``           a robot's recall quality q for an obstruction
``SwarmCampaign``      a request for a pre-vote or a vote in an election
``SwarmVote``          the answer to a campaign, granted or not
``SwarmHeartbeat``     the leader of an obstruction renewing its lease
``SwarmAck``           a follower acknowledging a heartbeat
``SwarmClosed``        an obstruction is cleared: its election is over
``ExperienceShare``    a memory a robot gained, for its peers
``TeamTask``           the leader's task for its team: one push, who, from where
``TeamReport``         a team member's pose and how far it got with the task
=====================  ====================================================

The ``Swarm*`` messages are the leadership protocol of :mod:`onboard.swarm.leadership`
(which says what each field means to it); every one names its obstruction, and every
message of an election carries its sender's bid, so that any of them tells who is alive
and what it would bring. ``TeamTask`` and ``TeamReport`` are how a leader and its
followers make the pushes of a plan together (:mod:`onboard.daemon.team`).

Recording messages are only ever written to MCAP files, bare (no envelope):
``BodyState``, ``Contact`` and ``ProtocolRun`` (the interaction dataset, see
:mod:`onboard.dataset`); ``MessageRejected`` and ``LivelinessChange`` (what a recorded
transport saw, see :mod:`onboard.transport.recorded`).

Frames and units: positions in metres in the arena frame (z up, origin at the arena
centre on the ground), angles in radians, quaternions ``(x, y, z, w)``, times in the
names' units. Covariances are row-major. Every bound below is part of the wire
contract: a value outside it is refused on sending and on receiving.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from onboard.messages.schemas import (
    Array,
    Bool,
    Choice,
    Float,
    Int,
    Str,
    Struct,
    message_type,
    spec,
    struct_type,
)

__all__ = [
    "COVARIANCE_LIMIT",
    "MAX_MAP_OBJECTS",
    "MAX_TERM",
    "MAX_WHEEL_STEPS_S",
    "N_PROXIMITY",
    "POSITION_LIMIT_M",
    "PROXIMITY_RAW_MAX",
    "ROBOT_ID_PATTERN",
    "BodyState",
    "Contact",
    "DaemonState",
    "DaemonStatus",
    "HardwareState",
    "LivelinessChange",
    "MappedObject",
    "MessageRejected",
    "ObjectMap",
    "PoseEstimate",
    "ProtocolRun",
    "ProtocolRunGeometry",
    "SimClockTick",
    "SlotPose",
    "SwarmAck",
    "SwarmBid",
    "SwarmCampaign",
    "SwarmClosed",
    "SwarmHeartbeat",
    "SwarmReport",
    "SwarmVote",
    "TaskPhase",
    "TeamPhase",
    "TeamReport",
    "TeamTask",
    "WheelCommand",
]

#: Wheel command limit: the fastest e-puck firmware (e-puck2: 1100 steps/s); the
#: hardware clamps further to its own variant's maximum.
MAX_WHEEL_STEPS_S = 1100
N_PROXIMITY = 8
PROXIMITY_RAW_MAX = 4095
#: Positions on the wire: any arena fits in ±100 m.
POSITION_LIMIT_M = 100.0
#: Each covariance entry, in the squared units of its variables.
COVARIANCE_LIMIT = 1e6
MAX_MAP_OBJECTS = 64
#: Quaternion components: unit quaternions plus rounding slack.
_QUAT_LIMIT = 1.0 + 1e-6
_INT32 = 2**31
_INT63 = 2**63 - 1

_OBJECT_ID = Str(64, 1, r"[A-Za-z0-9_.:-]+")
_POSITION = Float(-POSITION_LIMIT_M, POSITION_LIMIT_M)
_COVARIANCE = Float(-COVARIANCE_LIMIT, COVARIANCE_LIMIT)
_QUATERNION = Array.fixed(Float(-_QUAT_LIMIT, _QUAT_LIMIT), 4)

# Recorded (dataset) values come from simulation, not from the wire: generous bounds.
_DATASET_LIMIT = 1e6
_DATASET_FLOAT = Float(-_DATASET_LIMIT, _DATASET_LIMIT)
_DATASET_VEC3 = Array.fixed(_DATASET_FLOAT, 3)
_COUNT = Int(0, 1_000_000_000)

#: Robot ids in message bodies: the pattern of ``onboard.messages.keys.ID_PATTERN`` (which
#: this module cannot import; a test checks they are the same).
ROBOT_ID_PATTERN = r"[a-z0-9][a-z0-9_-]{0,31}"
#: Election terms and heartbeat rounds: non-negative int63, as sequence numbers are.
MAX_TERM = _INT63
_ROBOT_ID = Str(32, 1, ROBOT_ID_PATTERN)
_OBSTRUCTION_ID = Str(64, 1, r"[A-Za-z0-9_.:-]+")
_DIGEST = Str(64, 0, r"[0-9a-f]*")
_TERM = Int(0, MAX_TERM)
_BID = Float(0.0, 1.0)


# -- wire messages ---------------------------------------------------------------------


@message_type("onboard.WheelCommand", wire=True)
@dataclass(frozen=True)
class WheelCommand:
    """Wheel speeds for the two stepper motors, steps/s, positive forward."""

    left_steps_s: int = field(
        metadata=spec(Int(-MAX_WHEEL_STEPS_S, MAX_WHEEL_STEPS_S), "left wheel, steps/s")
    )
    right_steps_s: int = field(
        metadata=spec(Int(-MAX_WHEEL_STEPS_S, MAX_WHEEL_STEPS_S), "right wheel, steps/s")
    )


@message_type("onboard.HardwareState", wire=True)
@dataclass(frozen=True)
class HardwareState:
    """What the e-puck's sensors read: the two step counters (commanded steps, int32,
    wrapping), the eight raw IR proximity values ps0..ps7 and the battery voltage."""

    left_steps: int = field(metadata=spec(Int(-_INT32, _INT32 - 1), "left step counter"))
    right_steps: int = field(metadata=spec(Int(-_INT32, _INT32 - 1), "right step counter"))
    proximity_raw: tuple[int, ...] = field(
        metadata=spec(
            Array.fixed(Int(0, PROXIMITY_RAW_MAX), N_PROXIMITY),
            "raw IR proximity ps0..ps7, higher is closer",
        )
    )
    battery_v: float = field(metadata=spec(Float(0.0, 10.0), "battery voltage, V"))


@message_type("onboard.PoseEstimate", wire=True)
@dataclass(frozen=True)
class PoseEstimate:
    """The robot's pose from localisation, in the arena frame, with its covariance."""

    x_m: float = field(metadata=spec(_POSITION, "axle centre x, m"))
    y_m: float = field(metadata=spec(_POSITION, "axle centre y, m"))
    yaw_rad: float = field(
        metadata=spec(Float(-math.pi, math.pi), "heading, rad, counter-clockwise from +x")
    )
    covariance: tuple[float, ...] = field(
        metadata=spec(
            Array.fixed(_COVARIANCE, 9), "3×3 covariance of (x_m, y_m, yaw_rad), row-major"
        )
    )


@struct_type
@dataclass(frozen=True)
class MappedObject:
    """One object identified by object-SLAM."""

    object_id: str = field(metadata=spec(_OBJECT_ID, "the map's id of this object"))
    catalogue_id: str = field(
        metadata=spec(
            Str(128),
            "the object model it was identified as (an object id of the robot's object "
            "models); empty if not identified",
        )
    )
    position_m: tuple[float, float, float] = field(
        metadata=spec(Array.fixed(_POSITION, 3), "centre of mass (x, y, z), m")
    )
    orientation_xyzw: tuple[float, float, float, float] = field(
        metadata=spec(_QUATERNION, "orientation quaternion (x, y, z, w)")
    )
    covariance: tuple[float, ...] = field(
        metadata=spec(
            Array.fixed(_COVARIANCE, 36),
            "6×6 covariance of (x, y, z, roll, pitch, yaw), row-major, m and rad",
        )
    )


@message_type("onboard.ObjectMap", wire=True)
@dataclass(frozen=True)
class ObjectMap:
    """The objects object-SLAM has identified around the robot."""

    objects: tuple[MappedObject, ...] = field(
        metadata=spec(Array(Struct(MappedObject), 0, MAX_MAP_OBJECTS), "identified objects")
    )


@message_type("onboard.SimClockTick", wire=True)
@dataclass(frozen=True)
class SimClockTick:
    """The emulated world's simulated time (what a ``SimClock`` follows)."""

    sim_time_ns: int = field(metadata=spec(Int(0, _INT63), "simulated time, ns"))


class DaemonState(enum.Enum):
    """The daemon's lifecycle states (``onboard.daemon.lifecycle`` has the transitions)."""

    STARTING = "starting"  # loading the models, opening the wire, waiting for a map
    IDLE = "idle"  # the way to the goal is open (or nothing to do yet)
    BLOCKED = "blocked"  # the fused map shows no passage wide enough to the goal
    PLANNING = "planning"  # searching for pushes that clear the way (EBTTS)
    EXECUTING = "executing"  # driving and pushing, push by push
    CLEARED = "cleared"  # the way is open and the robot went on to its goal
    FAILED = "failed"  # no plan clears the way, or a fault it cannot recover from
    STOPPING = "stopping"  # shutting down: wheels stopped, recording being finished


@message_type("onboard.DaemonStatus", wire=True)
@dataclass(frozen=True)
class DaemonStatus:
    """The daemon's lifecycle state, with a short human-readable detail."""

    state: DaemonState = field(metadata=spec(Choice(DaemonState), "lifecycle state"))
    detail: str = field(metadata=spec(Str(256), "what it is doing or why it failed"))
    utility: float = field(
        default=0.0,
        metadata=spec(
            Float(0.0, 1000.0), "widest passage to the goal on the fused map ÷ robot width"
        ),
    )
    at_goal: bool = field(default=False, metadata=spec(Bool(), "the robot is in its goal region"))
    plans: int = field(default=0, metadata=spec(_COUNT, "searches run since the start"))
    pushes: int = field(default=0, metadata=spec(_COUNT, "pushes executed since the start"))
    replans: int = field(default=0, metadata=spec(_COUNT, "replans since the start"))


# -- wire messages: the swarm's leadership protocol --------------------------------------


@message_type("onboard.SwarmReport", wire=True)
@dataclass(frozen=True)
class SwarmReport:
    """A robot found its way blocked: the obstruction's id, the digest of the map it
    observed and that map, so that every robot can judge how well it remembers it."""

    obstruction_id: str = field(metadata=spec(_OBSTRUCTION_ID, "the obstruction's id"))
    digest: str = field(
        metadata=spec(_DIGEST, "hex digest of the observed map (onboard.swarm.scene_digest)")
    )
    objects: tuple[MappedObject, ...] = field(
        metadata=spec(Array(Struct(MappedObject), 0, MAX_MAP_OBJECTS), "the observed map")
    )


@message_type("onboard.SwarmBid", wire=True)
@dataclass(frozen=True)
class SwarmBid:
    """A robot's bid to lead the clearing of an obstruction: its recall quality q (its
    best memory's similarity to the scene), sent when it hears of the obstruction and
    again while it knows no leader of it."""

    obstruction_id: str = field(metadata=spec(_OBSTRUCTION_ID, "the obstruction's id"))
    digest: str = field(metadata=spec(_DIGEST, "hex digest of the reported map"))
    term: int = field(metadata=spec(_TERM, "the sender's current term of this obstruction"))
    bid: float = field(metadata=spec(_BID, "recall quality q of the sender, in [0, 1]"))


@message_type("onboard.SwarmCampaign", wire=True)
@dataclass(frozen=True)
class SwarmCampaign:
    """A candidate asks for votes: a pre-vote (would you vote for me in ``term``? it
    changes no one's state) or the vote of ``term`` itself."""

    obstruction_id: str = field(metadata=spec(_OBSTRUCTION_ID, "the obstruction's id"))
    digest: str = field(metadata=spec(_DIGEST, "hex digest of the reported map"))
    term: int = field(metadata=spec(_TERM, "the term the candidate stands in"))
    prevote: bool = field(metadata=spec(Bool(), "true: a pre-vote, false: the vote"))
    bid: float = field(metadata=spec(_BID, "recall quality q of the candidate"))


@message_type("onboard.SwarmVote", wire=True)
@dataclass(frozen=True)
class SwarmVote:
    """The answer to a campaign: granted or not, with the voter's own term (a candidate
    behind the times learns the term from it)."""

    obstruction_id: str = field(metadata=spec(_OBSTRUCTION_ID, "the obstruction's id"))
    term: int = field(metadata=spec(_TERM, "the term of the campaign answered"))
    candidate: str = field(metadata=spec(_ROBOT_ID, "the candidate answered"))
    prevote: bool = field(metadata=spec(Bool(), "true: a pre-vote, false: the vote"))
    granted: bool = field(metadata=spec(Bool(), "true: the vote is granted"))
    voter_term: int = field(metadata=spec(_TERM, "the voter's current term"))
    bid: float = field(metadata=spec(_BID, "recall quality q of the voter"))


@message_type("onboard.SwarmHeartbeat", wire=True)
@dataclass(frozen=True)
class SwarmHeartbeat:
    """The leader of an obstruction in ``term``: sent every heartbeat period; a majority
    acknowledging round ``round`` renews its lease."""

    obstruction_id: str = field(metadata=spec(_OBSTRUCTION_ID, "the obstruction's id"))
    digest: str = field(metadata=spec(_DIGEST, "hex digest of the reported map"))
    term: int = field(metadata=spec(_TERM, "the leader's term"))
    round: int = field(metadata=spec(_TERM, "the heartbeat's number in the term, from 1"))
    bid: float = field(metadata=spec(_BID, "recall quality q of the leader"))


@message_type("onboard.SwarmAck", wire=True)
@dataclass(frozen=True)
class SwarmAck:
    """A follower acknowledges heartbeat ``round`` of ``leader`` in ``term``."""

    obstruction_id: str = field(metadata=spec(_OBSTRUCTION_ID, "the obstruction's id"))
    term: int = field(metadata=spec(_TERM, "the term of the heartbeat acknowledged"))
    leader: str = field(metadata=spec(_ROBOT_ID, "the leader acknowledged"))
    round: int = field(metadata=spec(_TERM, "the heartbeat round acknowledged"))
    bid: float = field(metadata=spec(_BID, "recall quality q of the follower"))


@message_type("onboard.SwarmClosed", wire=True)
@dataclass(frozen=True)
class SwarmClosed:
    """The obstruction is cleared (or given up): its election is over for good."""

    obstruction_id: str = field(metadata=spec(_OBSTRUCTION_ID, "the obstruction's id"))
    digest: str = field(metadata=spec(_DIGEST, "hex digest of the reported map"))
    term: int = field(metadata=spec(_TERM, "the sender's term of this obstruction"))


#: RRV floats are bounded like the dataset's, action statistics by these.
_RRV_VALUE = Float(-_DATASET_LIMIT, _DATASET_LIMIT)
_MEMORY_ID = Str(128, 1, r"[A-Za-z0-9_.:#~+=-]+")
_ACTION_NAME = Str(64, 1, r"[A-Za-z0-9_.:+-]+")


@struct_type
@dataclass(frozen=True)
class SharedObject:
    """One object of a shared memory's scene: its id there, its RRV, its position."""

    object_id: str = field(metadata=spec(_OBJECT_ID, "the object's id in the memory"))
    rrv: tuple[float, ...] = field(
        metadata=spec(Array(_RRV_VALUE, 1, 64), "its relevant-representation vector")
    )
    xy_m: tuple[float, float] = field(
        metadata=spec(Array.fixed(_POSITION, 2), "its position (x, y), m")
    )


@struct_type
@dataclass(frozen=True)
class SharedAction:
    """A move's statistics in a shared memory: e(i, m) as visits and mean reward."""

    name: str = field(metadata=spec(_ACTION_NAME, "the push's name (actions.py)"))
    visits: int = field(metadata=spec(_COUNT, "times the move was tried"))
    mean_reward: float = field(metadata=spec(Float(-1e6, 1e6), "its mean reward"))


@message_type("onboard.ExperienceShare", wire=True)
@dataclass(frozen=True)
class ExperienceShare:
    """A memory a robot gained clearing an obstruction, for its peers: the solved
    scene (its objects' RRVs and positions) and its moves' statistics. Receivers check
    it further as the memory file's reader does (dimensions, the retention rule)."""

    obstruction_id: str = field(metadata=spec(_OBSTRUCTION_ID, "the obstruction cleared"))
    memory_id: str = field(metadata=spec(_MEMORY_ID, "the memory's id"))
    objects: tuple[SharedObject, ...] = field(
        metadata=spec(Array(Struct(SharedObject), 1, 32), "the scene's objects")
    )
    actions: tuple[SharedAction, ...] = field(
        metadata=spec(Array(Struct(SharedAction), 0, 256), "the moves' statistics")
    )


# -- wire messages: pushing together -------------------------------------------------

#: Robots named in one push: the widest row of e-pucks the scenes hold, and then some.
MAX_TEAM = 8


class TaskPhase(enum.Enum):
    """What the leader asks of the robots of one push (``TeamTask.phase``)."""

    APPROACH = "approach"  # drive to your slot, face the push, say when you are there
    PUSH = "push"  # push at full speed from ``start_ns`` for ``duration_s``, then stop
    HOLD = "hold"  # stop where you are and wait (the push is called off)


class TeamPhase(enum.Enum):
    """How far a member got with the leader's task (``TeamReport.phase``)."""

    WAITING = "waiting"  # following the obstruction, no part in the current push
    APPROACHING = "approaching"  # on the way to its slot
    READY = "ready"  # at its slot (or as near as it got), facing the push
    PUSHING = "pushing"  # pushing
    DONE = "done"  # pushed and stopped


@struct_type
@dataclass(frozen=True)
class SlotPose:
    """Where one robot of a push starts it: its slot, facing the push."""

    x_m: float = field(metadata=spec(_POSITION, "slot x, m"))
    y_m: float = field(metadata=spec(_POSITION, "slot y, m"))
    yaw_rad: float = field(metadata=spec(Float(-math.pi, math.pi), "heading of the push, rad"))


@message_type("onboard.TeamTask", wire=True)
@dataclass(frozen=True)
class TeamTask:
    """The leader of an obstruction (in ``term``) tells its team its part in push
    ``seq`` of the term: ``robots[j]`` starts it from ``slots[j]`` (from the push's
    right to its left). Sent when the phase changes and again every half second."""

    obstruction_id: str = field(metadata=spec(_OBSTRUCTION_ID, "the obstruction's id"))
    term: int = field(metadata=spec(_TERM, "the leader's term"))
    seq: int = field(metadata=spec(_TERM, "the push's number in the term, from 1"))
    phase: TaskPhase = field(metadata=spec(Choice(TaskPhase), "what the robots do now"))
    action: str = field(metadata=spec(_ACTION_NAME, "the push's name (actions.py)"))
    robots: tuple[str, ...] = field(
        metadata=spec(Array(_ROBOT_ID, 1, MAX_TEAM), "the robots that push, slot by slot")
    )
    slots: tuple[SlotPose, ...] = field(
        metadata=spec(Array(Struct(SlotPose), 1, MAX_TEAM), "each robot's slot")
    )
    duration_s: float = field(metadata=spec(Float(0.0, 60.0), "how long to push, s"))
    start_ns: int = field(
        default=0,
        metadata=spec(Int(0, _INT63), "PUSH: when every robot starts pushing, ns of the clock"),
    )


@message_type("onboard.TeamReport", wire=True)
@dataclass(frozen=True)
class TeamReport:
    """A member of an obstruction's team: where it is, and how far it got with push
    ``seq`` of ``term`` (0: none yet). Sent when its phase changes and every 0.25 s."""

    obstruction_id: str = field(metadata=spec(_OBSTRUCTION_ID, "the obstruction's id"))
    term: int = field(metadata=spec(_TERM, "the member's term of the obstruction"))
    seq: int = field(metadata=spec(_TERM, "the push it is taking part in, 0 for none"))
    phase: TeamPhase = field(metadata=spec(Choice(TeamPhase), "how far it got"))
    x_m: float = field(metadata=spec(_POSITION, "its pose: x, m"))
    y_m: float = field(metadata=spec(_POSITION, "its pose: y, m"))
    yaw_rad: float = field(metadata=spec(Float(-math.pi, math.pi), "its pose: heading, rad"))
    arrived: bool = field(
        default=False, metadata=spec(Bool(), "READY: it reached its slot (else as near as it got)")
    )


# -- recording messages: the interaction dataset ---------------------------------------


@message_type("onboard.BodyState", wire=False)
@dataclass(frozen=True)
class BodyState:
    """One body's state at one sample of a protocol run."""

    run: int = field(metadata=spec(_COUNT, "run index"))
    sample: int = field(metadata=spec(_COUNT, "sample index within the run"))
    t_s: float = field(metadata=spec(Float(0.0, 1e9), "time since the run's start, s"))
    position_m: tuple[float, float, float] = field(metadata=spec(_DATASET_VEC3, "position, m"))
    euler_xyz_rad: tuple[float, float, float] = field(
        metadata=spec(_DATASET_VEC3, "orientation as x-y-z Euler angles, rad")
    )
    quaternion_xyzw: tuple[float, float, float, float] = field(
        metadata=spec(Array.fixed(_DATASET_FLOAT, 4), "orientation quaternion (x, y, z, w)")
    )
    linear_velocity_m_s: tuple[float, float, float] = field(
        metadata=spec(_DATASET_VEC3, "linear velocity, m/s")
    )
    angular_velocity_rad_s: tuple[float, float, float] = field(
        metadata=spec(_DATASET_VEC3, "angular velocity, rad/s")
    )


@message_type("onboard.Contact", wire=False)
@dataclass(frozen=True)
class Contact:
    """The robot touches the object at this sample of a protocol run."""

    run: int = field(metadata=spec(_COUNT, "run index"))
    sample: int = field(metadata=spec(_COUNT, "sample index within the run"))
    t_s: float = field(metadata=spec(Float(0.0, 1e9), "time since the run's start, s"))


@struct_type
@dataclass(frozen=True)
class ProtocolRunGeometry:
    """Where one protocol run starts (the fields of ``onboard.protocol.RunGeometry``)."""

    run_index: int = field(metadata=spec(_COUNT, "run index"))
    down_face: int = field(metadata=spec(_COUNT, "face of the object on the ground"))
    out_face: int = field(metadata=spec(_COUNT, "face the robot pushes"))
    offset_index: int = field(metadata=spec(_COUNT, "index of the lateral offset"))
    object_orientation_xyzw: tuple[float, float, float, float] = field(
        metadata=spec(Array.fixed(_DATASET_FLOAT, 4), "object orientation (x, y, z, w)")
    )
    object_position_m: tuple[float, float, float] = field(
        metadata=spec(_DATASET_VEC3, "object position, m")
    )
    robot_xy_m: tuple[float, float] = field(
        metadata=spec(Array.fixed(_DATASET_FLOAT, 2), "robot position, m")
    )
    robot_yaw_rad: float = field(metadata=spec(_DATASET_FLOAT, "robot heading, rad"))
    face_normal_xy: tuple[float, float] = field(
        metadata=spec(Array.fixed(_DATASET_FLOAT, 2), "outward normal of the pushed face")
    )
    face_width_m: float = field(metadata=spec(_DATASET_FLOAT, "width of the pushed face, m"))
    offset_m: float = field(metadata=spec(_DATASET_FLOAT, "lateral offset of the robot, m"))


@message_type("onboard.ProtocolRun", wire=False)
@dataclass(frozen=True)
class ProtocolRun:
    """The start of one protocol run and its geometry."""

    run: int = field(metadata=spec(_COUNT, "run index"))
    geometry: ProtocolRunGeometry = field(
        metadata=spec(Struct(ProtocolRunGeometry), "start geometry")
    )


# -- recording messages: what a transport saw ------------------------------------------


@message_type("onboard.MessageRejected", wire=False)
@dataclass(frozen=True)
class MessageRejected:
    """A received message was refused; its bytes are recorded verbatim beside this."""

    key: str = field(metadata=spec(Str(256), "key the message arrived on"))
    error: str = field(
        metadata=spec(Str(64, 1, r"[A-Za-z_][A-Za-z0-9_]*"), "error class, e.g. ValidationError")
    )
    field_path: str = field(metadata=spec(Str(256), "offending field, empty if none"))
    reason: str = field(metadata=spec(Str(512), "the error's text"))
    size_bytes: int = field(metadata=spec(Int(0, _INT32 - 1), "size of the message, bytes"))


@message_type("onboard.LivelinessChange", wire=False)
@dataclass(frozen=True)
class LivelinessChange:
    """A liveliness token appeared (``alive``) or disappeared."""

    key: str = field(metadata=spec(Str(256), "key of the token"))
    alive: bool = field(metadata=spec(Bool(), "true when the token appeared"))
