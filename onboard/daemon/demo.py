"""``onboard demo``: the product on one machine — the emulated world and the robots'
daemons as separate processes on loopback zenoh, until the way is clear.

1. ``sim-hw serve --lockstep`` starts on a free loopback port with the scenario and
   N e-pucks (the world waits for every live daemon's command each 50 ms, so the run
   does not depend on how fast this machine is);
2. one ``onboard run`` per robot, each configured by a TOML file written into the
   output folder (its state — experience memory, recordings — under ``OUT/state/<id>``;
   the memory persists between demos unless ``--fresh``, so a second demo recalls the
   first one's scenes); with several robots, each listens on its own port and connects
   to the world's, the demo's and the earlier daemons', and the next starts once the
   previous one's liveliness token is up (so its links do not wait for zenoh's retry);
3. the demo listens to the daemons' status on zenoh and prints their progress (state
   changes, recall, plans, each push, replans), until every robot is cleared and at its
   goal, one fails, or the time is up; then it stops the daemons and the world with
   SIGTERM;
4. it writes a before/after picture of each robot's run from its recording (the scene
   as first planned, the objects where they were observed at the end), and with
   ``--json`` a summary: cleared or not, times, pushes planned and executed, replans,
   and the files written.

Exit status 0 when every robot cleared its way, 1 when not, 2 for bad options. Only
loopback is used.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from onboard.clock import SystemClock
from onboard.errors import ConfigError, OnboardError, OutputError
from onboard.messages import keys
from onboard.messages.types import DaemonState, DaemonStatus

if TYPE_CHECKING:
    from onboard.transport.base import LivelinessEvent, Received

__all__ = [
    "DEMO_ROBOTS",
    "DEMO_SCENARIO",
    "DEMO_TEAM_SCENARIO",
    "DemoResult",
    "default_scenario",
    "run_demo",
]

#: The main job: three e-pucks on a box that only the three of them, side by side, move.
DEMO_ROBOTS = 3
DEMO_TEAM_SCENARIO = "cooperative-box"
#: With one or two robots (which cannot move that box): two boxes one robot clears.
DEMO_SCENARIO = "two-boxes"


def default_scenario(robots: int) -> str:
    """The demo's scenario for ``robots`` when none is named."""
    return DEMO_TEAM_SCENARIO if robots >= 3 else DEMO_SCENARIO


_STOP_TIMEOUT_S = 20.0
_START_TIMEOUT_S = 60.0


@dataclass
class DemoResult:
    scenario: str
    robots: list[str]
    cleared: bool = False
    failed: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    sim_s: float = 0.0
    per_robot: dict[str, dict[str, Any]] = field(default_factory=dict)
    files: dict[str, list[str]] = field(default_factory=dict)
    timeline: str | None = None  # several robots: every daemon's decisions, merged

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _robot_ids(n: int) -> list[str]:
    return [f"epuck-{i:02d}" for i in range(1, n + 1)]


def _toml_str(text: str) -> str:
    return json.dumps(text)  # a JSON string is a TOML basic string


def _write_config(
    out: Path,
    rid: str,
    scenario: str,
    ports: tuple[int, ...],
    budget_s: float,
    *,
    listen: int | None = None,
    members: tuple[str, ...] = (),
    seed_experience: str = "",
    seed: int = 0,
) -> Path:
    """One daemon's configuration. Peers with scouting off route nothing for each other:
    in a swarm every daemon listens on its own port and connects to those before it."""
    state = out / "state" / rid
    path = out / f"{rid}.toml"
    zenoh = f"connect = {json.dumps([f'tcp/127.0.0.1:{p}' for p in ports])}\n"
    if listen is not None:
        zenoh += f"listen = {json.dumps([f'tcp/127.0.0.1:{listen}'])}\n"
    swarm = f"\n[swarm]\nmembers = {json.dumps(list(members))}\n" if members else ""
    path.write_text(
        "# written by onboard demo\n"
        f"[robot]\nid = {_toml_str(rid)}\n\n"
        f"[models]\nseed_experience = {_toml_str(seed_experience)}\n\n"
        f"[state]\ndir = {_toml_str(str(state))}\n\n"
        f"[world]\nscenario = {_toml_str(scenario)}\n\n"
        f"[zenoh]\n{zenoh}\n"
        f"[planning]\nbudget_s = {budget_s!r}\nseed = {int(seed)}\n"
        f"{swarm}"
    )
    return path


class _Pipe(threading.Thread):
    """Forward a child's stderr lines to ours (the daemons' progress)."""

    def __init__(self, stream: Any, prefix: str, show: bool) -> None:
        super().__init__(daemon=True)
        self.stream = stream
        self.prefix = prefix
        self.show = show
        self.lines: list[str] = []

    def run(self) -> None:
        for raw in iter(self.stream.readline, b""):
            line = raw.decode("utf-8", "replace").rstrip()
            if not line or line.startswith("pybullet build time"):
                continue
            self.lines.append(line)
            if self.show:
                print(f"{self.prefix}{line}", file=sys.stderr, flush=True)


def run_demo(
    *,
    scenario: str | None = None,
    robots: int = DEMO_ROBOTS,
    out: str | Path = "out/demo",
    speed: float = 0.0,
    budget_s: float = 2.0,
    timeout_s: float = 300.0,
    fresh: bool = False,
    picture: bool = True,
    quiet: bool = False,
    seed_experience: str = "",
    seed: int = 0,
) -> DemoResult:
    """Run the demo (module docstring); the result."""
    if robots < 1:
        raise ConfigError(f"{robots} is not 1 or more", subject="--robots")
    if not (timeout_s > 0 and budget_s > 0 and speed >= 0):
        raise ConfigError("times must be positive (and --speed 0 or more)", subject="--timeout-s")
    from onboard.obstruction.plan import load_scene

    # The wire is loaded when a demo runs, not when the command line is read.
    from onboard.transport.zenoh import ZenohConfig, ZenohTransport, free_loopback_port

    scenario = scenario or default_scenario(robots)
    scene = load_scene(scenario)  # a bad scenario is refused before anything starts
    if len(scene.robots) < robots:
        raise ConfigError(
            f"the scenario has start poses for {len(scene.robots)} robots, not {robots}",
            subject="--robots",
        )
    out_dir = Path(out)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        if fresh and (out_dir / "state").exists():
            shutil.rmtree(out_dir / "state")
    except OSError as exc:
        raise OutputError(
            f"cannot create the output folder ({exc.strerror})", subject=str(out_dir)
        ) from None
    ids = _robot_ids(robots)
    port = free_loopback_port()
    # zenoh peers with scouting off talk only to the peers they are connected to: each
    # daemon connects to the world and to the demo's monitor, which listens.
    monitor_port = free_loopback_port()
    result = DemoResult(scenario, ids)
    say = (lambda text: None) if quiet else (lambda text: print(text, file=sys.stderr, flush=True))
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("NOTIFY_SOCKET", None)
    sim_argv = [
        sys.executable, "-m", "sim_hw", "serve", "--scenario", scenario, "--robots", str(robots),
        "--listen", f"tcp/127.0.0.1:{port}", "--lockstep", "--speed", repr(speed),
        "--lockstep-timeout-s", repr(max(10.0, 5 * budget_s)), "--json",
        "--wait-for-daemons", str(robots),
    ]  # fmt: skip
    existing = {rid: _recordings(out_dir, rid) for rid in ids}
    t0 = time.monotonic()
    children: list[tuple[str, subprocess.Popen[bytes], _Pipe]] = []

    monitor = ZenohTransport(
        ZenohConfig.loopback(monitor_port, (port,)), "demo", clock=SystemClock()
    )
    statuses: dict[str, DaemonStatus] = {}
    changed = threading.Condition()
    sim_alive = threading.Event()

    def on_status(msg: Received) -> None:
        rid = keys.parse(msg.key).robot_id
        with changed:
            statuses[str(rid)] = msg.body
            changed.notify_all()

    daemons_up: set[str] = set()

    def on_alive(event: LivelinessEvent) -> None:
        if event.key == keys.SIM_ALIVE and event.alive:
            sim_alive.set()
        elif event.alive:
            with changed:
                daemons_up.add(str(keys.parse(event.key).robot_id))
                changed.notify_all()

    try:
        say(f"demo: {scenario} with {robots} robot(s); world on tcp/127.0.0.1:{port}")
        sim = subprocess.Popen(sim_argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
        sim_pipe = _Pipe(sim.stderr, "sim-hw: ", show=not quiet)
        sim_pipe.start()
        children.append(("sim-hw", sim, sim_pipe))
        for _ in range(100):  # the world's port may not be listening yet: retry the connect
            try:
                monitor.open()
                break
            except OnboardError:
                if sim.poll() is not None:
                    break
                time.sleep(0.1)
        if not monitor.is_open:
            raise OnboardError(
                "the emulated world did not start", subject="sim-hw serve",
                hint="; ".join(sim_pipe.lines[-3:]) or "run sim-hw serve by hand to see why",
            )  # fmt: skip
        monitor.subscribe_liveliness(keys.SIM_ALIVE, on_alive)
        monitor.subscribe_liveliness(keys.all_robots(keys.Topic.ALIVE), on_alive)
        monitor.subscribe(keys.all_robots(keys.Topic.STATUS), on_status)
        if not sim_alive.wait(_START_TIMEOUT_S):
            raise OnboardError("the emulated world did not come up", subject="sim-hw serve")
        swarm = len(ids) > 1
        peer_ports = [free_loopback_port() for _ in ids] if swarm else []
        for i, rid in enumerate(ids):
            cfg = _write_config(
                out_dir, rid, scenario, (port, monitor_port, *peer_ports[:i]), budget_s,
                listen=peer_ports[i] if swarm else None, members=tuple(ids) if swarm else (),
                seed_experience=seed_experience, seed=seed,
            )  # fmt: skip
            argv = [sys.executable, "-m", "onboard", "run", "--config", str(cfg)]
            proc = subprocess.Popen(
                argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env
            )
            pipe = _Pipe(proc.stderr, "", show=not quiet)
            pipe.start()
            children.append((rid, proc, pipe))
            if swarm:
                # The next daemons connect to this one's port: start them once it listens
                # (its liveliness token is up), or their links wait for zenoh's retry.
                up_by = time.monotonic() + _START_TIMEOUT_S
                with changed:
                    while rid not in daemons_up and proc.poll() is None:
                        if not changed.wait(timeout=max(0.0, up_by - time.monotonic())):
                            break
        deadline = time.monotonic() + timeout_s
        with changed:
            while time.monotonic() < deadline:
                done = [r for r in ids if _finished(statuses.get(r))]
                dead = [name for name, p, _ in children if p.poll() is not None]
                if len(done) == len(ids) or dead:
                    break
                changed.wait(timeout=0.5)
        result.wall_s = round(time.monotonic() - t0, 2)
        for rid in ids:
            st = statuses.get(rid)
            ok = st is not None and _arrived(st)
            result.per_robot[rid] = {
                "state": st.state.value if st else None,
                "detail": st.detail if st else "no status heard",
                "at_goal": bool(st and st.at_goal),
                "plans": st.plans if st else 0,
                "pushes": st.pushes if st else 0,
                "replans": st.replans if st else 0,
                "cleared": ok,
            }
            if not ok:
                result.failed.append(rid)
        result.cleared = not result.failed
    finally:
        monitor.close()
        summary = _stop(children)
    del summary  # the world ran on after the daemons stopped: its time is not the run's
    merged: list[tuple[int, str, str, dict[str, Any]]] = []
    for rid in ids:
        run_files = _last_run(sorted(_recordings(out_dir, rid) - existing[rid]))
        result.files[rid] = [str(f) for f in run_files]
        log = _read_run(run_files)
        if picture and run_files:
            png = _picture(log, run_files[0], out_dir / f"{rid}.png", rid)
            if png is not None:
                result.files[rid].append(str(png))
        ends = [t for t, kind, _ in log.decisions if kind in ("cleared", "arrived", "state")]
        if ends and log.first_tick_ns is not None:
            # From the first clock tick the daemon heard to its last decision.
            result.per_robot[rid]["sim_s"] = round((max(ends) - log.first_tick_ns) / 1e9, 2)
            result.sim_s = max(result.sim_s, result.per_robot[rid]["sim_s"])
        planned = sum(len(d["actions"]) for d in log.of("plan"))
        result.per_robot[rid]["pushes_planned"] = planned
        merged.extend((t, rid, kind, doc) for t, kind, doc in log.decisions)
    if len(ids) > 1 and merged:
        result.timeline = str(_write_timeline(out_dir / "timeline.txt", merged))
    return result


def _write_timeline(path: Path, merged: list[tuple[int, str, str, dict[str, Any]]]) -> Path:
    """Every daemon's decisions in one file, in sim-time order (ties: robot, then each
    daemon's own order), one line each as the daemons print them."""
    from onboard.daemon.run import _describe

    rows = sorted(merged, key=lambda e: (e[0], e[1]))  # stable: each daemon's own order
    t0 = rows[0][0]
    lines = [
        f"{(t - t0) / 1e9:9.2f} s  {rid}  {_describe(kind, doc)}" for t, rid, kind, doc in rows
    ]
    path.write_text(
        "# sim time since the first decision, robot, decision\n" + "\n".join(lines) + "\n"
    )
    return path


def _arrived(st: DaemonStatus) -> bool:
    """At the goal with the way open: after clearing it, or (a follower in a swarm, or a
    world with nothing in the way) without having had to."""
    return st.at_goal and st.state in (DaemonState.CLEARED, DaemonState.IDLE)


def _finished(st: DaemonStatus | None) -> bool:
    if st is None:
        return False
    return st.state is DaemonState.FAILED or _arrived(st)


def _stop(children: list[tuple[str, subprocess.Popen[bytes], _Pipe]]) -> dict[str, Any] | None:
    """SIGTERM the daemons first (they stop their wheels), then the world; the world's
    JSON summary."""
    summary = None
    for name, proc, _ in reversed(children):
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        try:
            out, _err = proc.communicate(timeout=_STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _err = proc.communicate()
        if name == "sim-hw" and out:
            with contextlib.suppress(ValueError):
                summary = json.loads(out.decode("utf-8", "replace"))
    return summary


def _recordings(out: Path, rid: str) -> set[Path]:
    return set((out / "state" / rid / "recordings").glob("*.mcap"))


def _last_run(files: list[Path]) -> list[Path]:
    """The files of the newest run (a run's files share their stem before ``_NNNN``)."""
    if not files:
        return []
    stem = files[-1].name.rsplit("_", 1)[0]
    return sorted(f for f in files if f.name.rsplit("_", 1)[0] == stem)


@dataclass
class _RunLog:
    """What the demo reads of a robot's recording, in one pass: when the daemon heard
    its first clock tick, and its decisions (log time, kind, document) in order."""

    first_tick_ns: int | None = None
    decisions: list[tuple[int, str, dict[str, Any]]] = field(default_factory=list)

    def of(self, kind: str) -> list[dict[str, Any]]:
        return [doc for _, k, doc in self.decisions if k == kind]


def _read_run(files: list[Path]) -> _RunLog:
    from onboard.recording.reader import read_messages

    log = _RunLog()
    for f in files:
        try:
            for m in read_messages(f, log_time_order=False, allow_truncated=True, decode=False):
                if m.topic == "/in/sim/clock" and log.first_tick_ns is None:
                    log.first_tick_ns = m.log_time_ns
                elif m.topic.startswith("/decisions/"):
                    doc = json.loads(m.data)
                    log.decisions.append((m.log_time_ns, m.topic.rsplit("/", 1)[1], doc))
        except OnboardError:
            continue  # a damaged file: what it held before the damage is kept
    return log


def _scene_of(plan: dict[str, Any], source: Path) -> Any:
    """The scene a plan decision was made for, as the robot saw it. Its parts are read
    by the scene readers (objects, arena); its layout is what the map showed — a pushed
    object may touch a wall — so it is not held to a scene file's layout rules."""
    from onboard.geometry import Pose2D
    from onboard.obstruction.world import ObstructionScene, PlacedObject

    doc = plan["scene"]
    where = f"{source} /decisions/plan"
    objects = tuple(PlacedObject.from_dict(o, source=where) for o in doc["objects"])
    arena_doc = {**doc, "objects": [], "robots": [_start_centre(doc)]}
    arena = ObstructionScene.from_dict(arena_doc, source=where).arena
    robots = tuple(Pose2D(*r) for r in doc["robots"])
    return ObstructionScene(doc["name"], arena, objects, robots, doc.get("description", ""))


def _start_centre(doc: dict[str, Any]) -> list[float]:
    x0, x1, y0, y1 = doc["arena"]["start"]
    return [(x0 + x1) / 2, (y0 + y1) / 2, 0.0]


def _picture(log: _RunLog, source: Path, path: Path, rid: str) -> Path | None:
    """The scene of the last plan that pushed (later plans hold the objects seen on the
    way) before, and every object where the map had it after its last push; None
    without a plan or without matplotlib."""
    plans, pushes = log.of("plan"), log.of("push")
    if not plans:
        return None
    try:
        import matplotlib  # noqa: F401 - the picture needs it; the daemon does not
    except ImportError:
        return None
    from onboard.geometry import Pose2D
    from onboard.obstruction.drawing import draw_plan
    from onboard.obstruction.imagination import Imagination, ImaginedState

    index = max((p["plan"] for p in pushes), default=0)
    plan = next(p for p in plans if p["index"] == index)
    scene = _scene_of(plan, source)
    # Geometry only (no world opened); a team's plan shows every robot of the team.
    before = after = Imagination(scene, robots=len(scene.robots)).initial_state()
    last = next((p for p in reversed(pushes) if p["plan"] == index), None)
    if last is not None:
        obs = last["observed"]
        robots = [Pose2D(*r) for r in obs.get("robots", [obs["robot"]])]
        after = ImaginedState(
            tuple(tuple(p) for p in obs["positions_m"]),
            tuple(tuple(q) for q in obs["orientations_xyzw"]),
            robots[0],
            tuple(robots[1:]),
        )  # type: ignore[arg-type]
    return draw_plan(
        scene, before, after, path, title=f"{rid}: {scene.name}", actions=plan["actions"]
    )
