"""The daemon's configuration: one TOML file, every field documented, overridable.

``onboard run --config FILE`` reads a TOML file of the tables below (``systemd/
onboard.toml`` is the documented example); every field has a default, so an empty file
is a valid configuration for robot ``epuck-01`` on loopback. A key that is not one of
these is refused (a misspelt key would otherwise be a silently ignored setting), and so
is a value of the wrong type or out of range: :class:`DaemonConfigError` names the file
and the ``table.key``. Any field can be overridden from the command line with
``--set table.key=VALUE`` (VALUE in TOML syntax: ``--set planning.budget_s=1.5``,
``--set zenoh.connect=["tcp/127.0.0.1:7447"]``); the overrides are checked like the
file.

=====================  ======================================================================
table.key              meaning (default)
=====================  ======================================================================
robot.id               the robot's id, its keys' prefix (``epuck-01``)
robot.variant          the e-puck model: ``epuck1`` or ``epuck2`` (``epuck1``)
models.dir             PCA basis and object memory; "" = the shipped ``models/`` (``""``)
models.seed_experience experience memory to start from when the state directory has none;
                       "" = ``models.dir``/experience.json (``""``)
state.dir              where the daemon keeps its own experience memory and recordings;
                       "" = ``$ONBOARD_STATE_DIR`` or ``./state/<robot.id>`` (``""``)
world.scenario         scenario name or scene file: the arena (bounds, start and goal regions,
                       walls) and the object models the robot knows (``two-boxes``)
world.sensing_range_m  how far object-SLAM sees; documents the map, used in reports (0.6)
zenoh.mode             ``peer`` or ``client`` (``peer``)
zenoh.listen           endpoints to listen on (``[]``)
zenoh.connect          endpoints to connect to (``["tcp/127.0.0.1:7447"]``)
zenoh.tls.*            root_ca_certificate, listen_certificate, listen_private_key,
                       connect_certificate, connect_private_key (paths), enable_mtls
zenoh.user             user name for zenoh's user/password authentication (``""``)
zenoh.password_file    file holding the password (never the password itself) (``""``)
clock.source           ``sim``: follow the emulated world's ``sim/clock``; ``system``: the
                       machine's monotonic clock, ticking every control period (``sim``)
planning.algo          ``ebtts``, ``tts`` or ``uct`` (``ebtts``)
planning.budget_s      time budget of one search, wall-clock seconds (2.0)
planning.iterations    iteration budget of one search; 0 = none (0)
planning.seed          seed of the first search; the k-th search uses seed + k (0)
planning.budget_m      metres a plan may drive (3.0)
planning.min_recall_q  recall threshold q(s, m) for EBTTS (0.6)
planning.stop_on_goal  end a search at its first plan that opens the way (true); false
                       spends the whole budget looking for a cheaper plan
planning.remember      remember cleared scenes into the experience memory (true)
planning.max_memories  a memory holding this many takes no more from peers (1000)
execution.closed_loop  compare the map with the imagined state after every push and replan
                       when they diverge (true); false executes each plan to its end blindly
                       (the open-loop baseline of ``onboard bench daemon``)
execution.replan_distance_m  an object this far from where the plan imagined it after a
                       push makes the daemon replan from what it observes (0.03)
execution.replan_yaw_deg     likewise for its heading (20.0)
execution.max_replans  replans before the daemon gives up (FAILED) (6)
execution.settle_s     time after a push before the map is compared (0.6)
recording.enabled      record the run to MCAP (true)
recording.dir          "" = ``state.dir``/recordings (``""``)
recording.max_bytes    rotate the file at this size (67108864)
recording.max_duration_s   rotate the file after this much recorded time (3600)
recording.chunk_bytes  MCAP chunk size; with the one-second flush it bounds what a crash
                       loses (65536)
recording.rejections_per_key_s  refused messages recorded verbatim per key and second;
                       the rest are counted (``/rejections/suppressed``): a flood costs
                       the daemon little; 0 records every one (50)
wire.max_future_s      a message stamped this far ahead of the daemon's clock is refused (1.0)
wire.max_age_s         a message stamped this long ago is refused (5.0)
wire.max_rate_per_key_s  messages a key may bring per second of the daemon's clock (the
                       world sends 20); beyond, they are refused undecoded, so that a
                       flood costs a counter; 0 = no limit (100.0)
swarm.members          the robots that elect a leader for each obstruction, this one
                       included; fewer than two: no election, the robot leads itself (``[]``)
swarm.lease_s          the leader's lease, seconds of the daemon's clock; a new leader
                       follows a lost one within two leases (1.0)
swarm.heartbeat_s      the leader's heartbeat period, at most a third of the lease (0.2)
=====================  ======================================================================
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from onboard.errors import ConfigError
from onboard.messages.keys import ID_PATTERN

__all__ = [
    "ClockConfig",
    "DaemonConfig",
    "DaemonConfigError",
    "ExecutionConfig",
    "ModelsConfig",
    "PlanningConfig",
    "RecordingConfig",
    "RobotConfig",
    "StateConfig",
    "SwarmConfig",
    "WireConfig",
    "WorldConfig",
    "ZenohSettings",
    "config_from_dict",
    "load_config",
]


class DaemonConfigError(ConfigError):
    """A configuration file or override is invalid; the daemon exits 2 (no restart)."""


@dataclass(frozen=True)
class RobotConfig:
    id: str = "epuck-01"
    variant: str = "epuck1"


@dataclass(frozen=True)
class ModelsConfig:
    dir: str = ""
    seed_experience: str = ""


@dataclass(frozen=True)
class StateConfig:
    dir: str = ""


@dataclass(frozen=True)
class WorldConfig:
    scenario: str = "two-boxes"
    sensing_range_m: float = 0.6


@dataclass(frozen=True)
class TlsSettings:
    root_ca_certificate: str = ""
    listen_certificate: str = ""
    listen_private_key: str = ""
    connect_certificate: str = ""
    connect_private_key: str = ""
    enable_mtls: bool = False


@dataclass(frozen=True)
class ZenohSettings:
    mode: str = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    user: str = ""
    password_file: str = ""
    tls: TlsSettings = field(default_factory=TlsSettings)


@dataclass(frozen=True)
class ClockConfig:
    source: str = "sim"


@dataclass(frozen=True)
class PlanningConfig:
    algo: str = "ebtts"
    budget_s: float = 2.0
    iterations: int = 0
    seed: int = 0
    budget_m: float = 3.0
    min_recall_q: float = 0.6
    stop_on_goal: bool = True
    remember: bool = True
    max_memories: int = 1000


@dataclass(frozen=True)
class ExecutionConfig:
    closed_loop: bool = True
    replan_distance_m: float = 0.03
    replan_yaw_deg: float = 20.0
    max_replans: int = 6
    settle_s: float = 0.6


@dataclass(frozen=True)
class RecordingConfig:
    enabled: bool = True
    dir: str = ""
    max_bytes: int = 64 * 1024 * 1024
    max_duration_s: float = 3600.0
    chunk_bytes: int = 64 * 1024
    rejections_per_key_s: int = 50


@dataclass(frozen=True)
class WireConfig:
    max_future_s: float = 1.0
    max_age_s: float = 5.0
    max_rate_per_key_s: float = 100.0


@dataclass(frozen=True)
class SwarmConfig:
    members: tuple[str, ...] = ()
    lease_s: float = 1.0
    heartbeat_s: float = 0.2

    def peers_of(self, robot_id: str) -> tuple[str, ...]:
        """Every member, ``robot_id`` included, in id order; () when it leads alone."""
        members = tuple(sorted(set(self.members) | {robot_id}))
        return members if len(members) >= 2 else ()


@dataclass(frozen=True)
class DaemonConfig:
    """The whole configuration; :func:`load_config` makes one from a file and overrides."""

    robot: RobotConfig = field(default_factory=RobotConfig)
    models: ModelsConfig = field(default_factory=ModelsConfig)
    state: StateConfig = field(default_factory=StateConfig)
    world: WorldConfig = field(default_factory=WorldConfig)
    zenoh: ZenohSettings = field(default_factory=ZenohSettings)
    clock: ClockConfig = field(default_factory=ClockConfig)
    planning: PlanningConfig = field(default_factory=PlanningConfig)
    execution: ExecutionConfig = field(default_factory=ExecutionConfig)
    recording: RecordingConfig = field(default_factory=RecordingConfig)
    wire: WireConfig = field(default_factory=WireConfig)
    swarm: SwarmConfig = field(default_factory=SwarmConfig)

    def to_dict(self) -> dict[str, Any]:
        """The configuration as TOML tables (what a recording keeps of the run)."""

        def plain(v: Any) -> Any:
            if dataclasses.is_dataclass(v):
                return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
            if isinstance(v, tuple):
                return list(v)
            return v

        return plain(self)

    @property
    def members(self) -> tuple[str, ...]:
        """The swarm this robot elects leaders with, itself included; () alone."""
        return self.swarm.peers_of(self.robot.id)

    @property
    def models_dir(self) -> Path:
        """The recall model folder: ``models.dir``, else the default one."""
        from onboard.paths import models_dir

        return Path(self.models.dir) if self.models.dir else models_dir()

    @property
    def state_dir(self) -> Path:
        """Where the daemon keeps its state (experience memory, recordings)."""
        if self.state.dir:
            return Path(self.state.dir)
        env = os.environ.get("ONBOARD_STATE_DIR", "")
        return Path(env) if env else Path("state") / self.robot.id

    @property
    def recording_dir(self) -> Path:
        return Path(self.recording.dir) if self.recording.dir else self.state_dir / "recordings"

    @property
    def experience_path(self) -> Path:
        """The daemon's own experience memory (created from the seed on first start)."""
        return self.state_dir / "experience.json"


# -- checking -----------------------------------------------------------------------------

_ID = re.compile(ID_PATTERN)
_ALGOS = ("ebtts", "tts", "uct")


def _positive(v: float) -> bool:
    return math.isfinite(v) and v > 0


# Per field, beyond its type: a test of the value and what it must be.
_RULES: dict[str, tuple[Any, str]] = {
    "robot.id": (lambda v: _ID.fullmatch(v) is not None, f"an id matching {ID_PATTERN}"),
    "robot.variant": (lambda v: v in ("epuck1", "epuck2"), "epuck1 or epuck2"),
    "world.scenario": (lambda v: bool(v), "a scenario name or a scene file"),
    "world.sensing_range_m": (_positive, "a positive distance in metres"),
    "zenoh.mode": (lambda v: v in ("peer", "client"), "peer or client"),
    "clock.source": (lambda v: v in ("sim", "system"), "sim or system"),
    "planning.algo": (lambda v: v in _ALGOS, " or ".join(_ALGOS)),
    "planning.budget_s": (_positive, "a positive number of seconds"),
    "planning.iterations": (lambda v: 0 <= v <= 10_000_000, "a count from 0 (none)"),
    "planning.seed": (lambda v: 0 <= v < 2**32, "an integer in [0, 2**32)"),
    "planning.budget_m": (_positive, "a positive number of metres"),
    "planning.min_recall_q": (lambda v: 0.0 <= v <= 1.0, "a number in [0, 1]"),
    "planning.max_memories": (lambda v: 1 <= v <= 1_000_000, "a count from 1"),
    "execution.replan_distance_m": (_positive, "a positive distance in metres"),
    "execution.replan_yaw_deg": (_positive, "a positive angle in degrees"),
    "execution.max_replans": (lambda v: 0 <= v <= 100, "a count from 0 to 100"),
    "execution.settle_s": (lambda v: math.isfinite(v) and 0 <= v <= 10, "0 to 10 seconds"),
    "recording.max_bytes": (lambda v: v >= 1024 * 1024, "at least 1 MiB"),
    "recording.max_duration_s": (lambda v: math.isfinite(v) and v >= 1, "at least 1 second"),
    "recording.chunk_bytes": (lambda v: 1024 <= v <= 64 * 1024 * 1024, "1 KiB to 64 MiB"),
    "recording.rejections_per_key_s": (lambda v: 0 <= v <= 1_000_000, "a count from 0 (all)"),
    "wire.max_future_s": (_positive, "a positive number of seconds"),
    "wire.max_age_s": (_positive, "a positive number of seconds"),
    "wire.max_rate_per_key_s": (
        lambda v: math.isfinite(v) and v >= 0,
        "a rate in messages per second, 0 for no limit",
    ),
    "swarm.members": (
        lambda v: len(v) <= 32 and all(_ID.fullmatch(m) for m in v),
        f"at most 32 robot ids matching {ID_PATTERN}",
    ),
    "swarm.lease_s": (lambda v: math.isfinite(v) and 0.1 <= v <= 60, "0.1 to 60 seconds"),
    "swarm.heartbeat_s": (lambda v: math.isfinite(v) and 0.01 <= v <= 30, "0.01 to 30 seconds"),
}


def _type_name(t: Any) -> str:
    return {str: "a string", bool: "true or false", int: "an integer", float: "a number"}.get(
        t, "a list of strings"
    )


def _convert(value: Any, kind: Any, where: str, source: str) -> Any:
    def bad(what: str) -> DaemonConfigError:
        return DaemonConfigError(
            f"{where} = {_shown(value)}: {what}",
            subject=source,
            hint="systemd/onboard.toml documents every field",
        )

    if kind is bool or kind is str:
        if type(value) is not kind:
            raise bad(f"must be {_type_name(kind)}")
        out = value
    elif kind is int:
        if type(value) is not int:
            raise bad("must be an integer")
        out = value
    elif kind is float:
        if type(value) not in (int, float):
            raise bad("must be a number")
        out = float(value)
    else:  # tuple[str, ...]
        if not (isinstance(value, list) and all(type(v) is str for v in value)):
            raise bad("must be a list of strings")
        out = tuple(value)
    rule = _RULES.get(where)
    if rule is not None and not rule[0](out):
        raise bad(f"must be {rule[1]}")
    return out


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


_KINDS = {"str": str, "bool": bool, "int": int, "float": float}


def _build(cls: type, doc: Any, prefix: str, source: str) -> Any:
    if not isinstance(doc, dict):
        raise DaemonConfigError(
            f"{prefix or 'the file'} must be a table",
            subject=source,
            hint="see systemd/onboard.toml",
        )
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(doc) - set(fields))
    if unknown:
        where = ".".join(filter(None, (prefix, unknown[0])))
        known = ", ".join(sorted(fields))
        raise DaemonConfigError(
            f"unknown key {where}", subject=source, hint=f"{prefix or 'top-level'} keys: {known}"
        )
    values: dict[str, Any] = {}
    for name, value in doc.items():
        f = fields[name]
        where = ".".join(filter(None, (prefix, name)))
        kind = f.type if isinstance(f.type, str) else f.type.__name__
        nested = _NESTED.get(kind)
        if nested is not None:
            values[name] = _build(nested, value, where, source)
        else:
            values[name] = _convert(value, _KINDS.get(kind, tuple), where, source)
    return cls(**values)


_NESTED: dict[str, type] = {
    "RobotConfig": RobotConfig,
    "ModelsConfig": ModelsConfig,
    "StateConfig": StateConfig,
    "WorldConfig": WorldConfig,
    "ZenohSettings": ZenohSettings,
    "TlsSettings": TlsSettings,
    "ClockConfig": ClockConfig,
    "PlanningConfig": PlanningConfig,
    "ExecutionConfig": ExecutionConfig,
    "RecordingConfig": RecordingConfig,
    "WireConfig": WireConfig,
    "SwarmConfig": SwarmConfig,
}


def _apply_override(doc: dict[str, Any], text: str) -> None:
    where, sep, raw = text.partition("=")
    where = where.strip()
    if not sep or not where or any(not part for part in where.split(".")):
        raise DaemonConfigError(
            f"{text!r} is not TABLE.KEY=VALUE", subject="--set", hint="e.g. --set planning.seed=3"
        )
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()  # a bare word is a string: --set world.scenario=one-box
    *tables, key = where.split(".")
    node = doc
    for t in tables:
        node = node.setdefault(t, {})
        if not isinstance(node, dict):
            raise DaemonConfigError(f"{where}: {t} is not a table", subject="--set")
    node[key] = value


def load_config(
    path: str | Path | None, overrides: tuple[str, ...] | list[str] = ()
) -> DaemonConfig:
    """The configuration of the TOML file at ``path`` (None: the defaults) with the
    ``--set TABLE.KEY=VALUE`` overrides applied; :class:`DaemonConfigError` naming the
    file (or ``--set``) and the key for anything invalid."""
    doc: dict[str, Any] = {}
    source = "--set"
    if path is not None:
        p = Path(path)
        source = str(p)
        if not p.is_file():
            what = "is a folder" if p.is_dir() else "does not exist"
            raise DaemonConfigError(
                f"the configuration file {what}",
                subject=source,
                hint="systemd/onboard.toml is an example",
            )
        try:
            doc = tomllib.loads(p.read_bytes().decode("utf-8"))
        except UnicodeDecodeError:
            raise DaemonConfigError("the configuration is not UTF-8 text", subject=source) from None
        except tomllib.TOMLDecodeError as exc:
            raise DaemonConfigError(f"not valid TOML ({exc})", subject=source) from None
        except OSError as exc:
            raise DaemonConfigError(f"cannot be read ({exc.strerror})", subject=source) from None
    for text in overrides:
        _apply_override(doc, text)
    if path is not None and overrides:
        source = f"{source} with --set"
    return _checked(_build(DaemonConfig, doc, "", source), source)


def config_from_dict(doc: Any, *, source: str) -> DaemonConfig:
    """The configuration of tables already read (a recording's ``/daemon/config``),
    checked by the same rules as a file; errors name ``source``."""
    return _checked(_build(DaemonConfig, doc, "", source), source)


def _checked(config: DaemonConfig, source: str) -> DaemonConfig:
    """The rules that join two fields."""
    s = config.swarm
    if not s.heartbeat_s <= s.lease_s / 3:
        raise DaemonConfigError(
            f"swarm.heartbeat_s = {s.heartbeat_s:g}: must be at most a third of swarm.lease_s "
            f"({s.lease_s:g})",
            subject=source,
            hint="a follower must hear a few heartbeats within a lease",
        )
    return config
