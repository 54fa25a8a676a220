"""``python -m sim_hw.closed_loop``: one onboard daemon against the emulated world, in
one process, timed; the case ``onboard bench daemon`` runs for each (scenario, seed,
mode).

The world (:class:`~sim_hw.serve.Server`) and one daemon (:class:`~onboard.daemon.run.
Daemon`, robot ``epuck-01``) share one :class:`~onboard.transport.memory.MemoryBus`,
each in its own thread: the same nodes as ``sim-hw serve`` and ``onboard run`` over
zenoh, without the network. The server runs in lockstep with the daemon and as fast as
it steps (no pacing), so sim time runs at whatever speed the two keep up together; its
lockstep wait is long (``lockstep_timeout_s``), so the world waits while the daemon
plans, as it does in ``sim-hw serve --lockstep`` with a daemon that is thinking.

The daemon is the real one with its own configuration (``onboard.daemon.config``
defaults), overridden only where the case says: the scenario, the planning budget and
seed, ``execution.closed_loop`` (false: the open-loop baseline, each plan executed to
its end without comparing the map with the imagination), recording on or off, and a
fresh state directory (the shipped seed experience memory copied into it, as on a
robot's first start). Object-SLAM's sensing range is the case's (default 5 m: the first
map holds every object, so closed and open loop plan from the same first map).

The case ends when the daemon has cleared the way and reached its goal (``cleared``),
when it gave up (``failed``: FAILED), when the sim time limit is reached
(``sim_limit``), or after ``timeout_s`` of wall time (``timeout``). What is measured
besides the daemon's own counters, by a daemon subclass that only watches:

* wall time from the arrival of the map that showed the blockage (the last map before
  the first ``blockage`` decision) to the first ``plan`` decision — the daemon judges
  the way on sim time, so the recording's log times cannot give this;
* the daemon thread's CPU time in its main loop, split into the messages whose handling
  ran a search (planning) and the rest (the per-tick work: recording, checking,
  fusing, control), per second of sim time.

``--json`` prints the case as one JSON document; ``--list`` the scenario names.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from onboard.console import emit_json, native_stdout_captured, run_command
from onboard.errors import ConfigError

__all__ = ["CaseConfig", "main", "run_case"]

ROBOT_ID = "epuck-01"
DEFAULT_SENSING_RANGE_M = 5.0
DEFAULT_SIM_LIMIT_S = 600.0
DEFAULT_TIMEOUT_S = 120.0
_LOCKSTEP_TIMEOUT_S = 10.0
_POLL_S = 0.05


@dataclass(frozen=True)
class CaseConfig:
    """One case; every value is checked here and an error names its flag."""

    scenario: str
    seed: int = 0
    closed_loop: bool = True
    budget_s: float = 2.0
    recording: bool = True
    timeout_s: float = DEFAULT_TIMEOUT_S
    sim_limit_s: float = DEFAULT_SIM_LIMIT_S
    sensing_range_m: float = DEFAULT_SENSING_RANGE_M
    overrides: tuple[str, ...] = ()  # further --set TABLE.KEY=VALUE of the daemon

    def __post_init__(self) -> None:
        import math

        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"must be an integer >= 0, got {self.seed!r}", subject="--seed")
        for flag, value in (
            ("--budget-s", self.budget_s),
            ("--timeout-s", self.timeout_s),
            ("--sim-limit-s", self.sim_limit_s),
            ("--sensing-range-m", self.sensing_range_m),
        ):
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ConfigError(f"must be a positive finite number, got {value!r}", subject=flag)


class _Watch:
    """What the watching daemon saw, in wall time (``time.monotonic``)."""

    def __init__(self) -> None:
        self.started = threading.Event()
        self.done = threading.Event()
        self.last_map_wall: float | None = None
        self.blockage_map_wall: float | None = None
        self.blockage_wall: float | None = None
        self.first_plan_wall: float | None = None
        self.first_plan: dict[str, Any] | None = None
        self.first_search: dict[str, Any] | None = None
        self.first_session: dict[str, Any] | None = None
        self.decisions: dict[str, int] = {}
        self.plan_cpu_s = 0.0
        self.loop_cpu_start_s: float | None = None
        self.loop_cpu_end_s: float | None = None
        self.error: str | None = None


class _WatchedOutputs:
    """The daemon's outputs as they were, with the wall time of the decisions timed."""

    def __init__(self, inner: Any, watch: _Watch) -> None:
        self.inner = inner
        self.watch = watch

    def publish(self, key: str, body: Any) -> None:
        self.inner.publish(key, body)

    def decide(self, kind: str, t_ns: int, doc: dict[str, Any]) -> None:
        w = self.watch
        now = time.monotonic()
        w.decisions[kind] = w.decisions.get(kind, 0) + 1
        if kind == "blockage" and w.blockage_wall is None:
            w.blockage_wall = now
            w.blockage_map_wall = w.last_map_wall
        elif kind == "plan" and w.first_plan_wall is None:
            w.first_plan_wall = now
            w.first_plan = {
                "reaches_goal": bool(doc["reaches_goal"]),
                "pushes": len(doc["actions"]),
                "iterations": doc["iterations"],
                "imagined_pushes": doc["imagined_pushes"],
                "initial_utility": doc["initial_utility"],
                "predicted_utility": doc["predicted_utility"],
                "stopped_by": doc["stopped_by"],
            }
        elif kind == "search" and w.first_search is None:
            w.first_search = {"wall_s": doc.get("wall_s"), "iterations": doc.get("iterations")}
        self.inner.decide(kind, t_ns, doc)
        if kind in ("state", "arrived"):
            w.done.set()  # wakes the watcher: it judges whether the case is over

    def reject(self, key: str, t_ns: int, error: Any) -> None:
        self.inner.reject(key, t_ns, error)


class _TimedSession:
    """The daemon's planning session as it was, with its first plan call timed: how
    long the whole call took and how much of it probed the objects (outside the
    search's budget)."""

    def __init__(self, inner: Any, watch: _Watch) -> None:
        self._inner = inner
        self._watch = watch

    def plan(self, request: Any) -> Any:
        t0 = time.monotonic()
        result = self._inner.plan(request)
        if self._watch.first_session is None:
            self._watch.first_session = {
                "call_s": round(time.monotonic() - t0, 4),
                "probe_s": round(result.probe_s, 4),
                "search_s": round(result.wall_s, 4),
            }
        return result

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)


def _watching_daemon_class() -> type:
    from onboard.daemon.run import Daemon
    from onboard.messages.types import ObjectMap

    class WatchingDaemon(Daemon):
        """The daemon, unchanged, with what :class:`_Watch` records noted on the way."""

        watch: _Watch

        def start(self) -> None:
            super().start()
            assert self.logic is not None
            self.logic.out = _WatchedOutputs(self.logic.out, self.watch)
            self.logic.session = _TimedSession(self.logic.session, self.watch)
            self.watch.loop_cpu_start_s = time.thread_time()
            self.watch.started.set()

        def _enqueue(self, msg: Any) -> None:
            if isinstance(msg.envelope.body, ObjectMap):
                self.watch.last_map_wall = time.monotonic()
            super()._enqueue(msg)

        def _process(self, msg: Any) -> None:
            logic = self.logic
            assert logic is not None
            plans = logic.plans
            t0 = time.thread_time()
            super()._process(msg)
            if logic.plans != plans:
                self.watch.plan_cpu_s += time.thread_time() - t0

        def shutdown(self) -> None:
            if self.watch.loop_cpu_start_s is not None and self.watch.loop_cpu_end_s is None:
                self.watch.loop_cpu_end_s = time.thread_time()
            super().shutdown()

    return WatchingDaemon


def _scene(name: str) -> Any:
    from onboard.obstruction.plan import load_scene
    from sim_hw.scenarios import scenario, scenario_names

    return scenario(name) if name in scenario_names() else load_scene(name)


def _toml_string(text: str) -> str:
    import json

    return json.dumps(text)  # a JSON string is a TOML basic string


def run_case(case: CaseConfig, *, state_dir: str | Path | None = None) -> dict[str, Any]:
    """Run ``case`` (see the module docstring) and return what it measured. The daemon's
    state (experience memory, recordings) goes to ``state_dir``, a temporary folder
    removed afterwards when None."""
    from onboard.clock import SimClock
    from onboard.daemon.config import load_config
    from onboard.daemon.systemd import Notifier
    from onboard.transport.memory import MemoryBus, MemoryTransport
    from sim_hw.serve import ServeConfig, Server

    scene = _scene(case.scenario)
    tmp = None
    if state_dir is None:
        tmp = tempfile.mkdtemp(prefix="onboard-closed-loop-")
        state_dir = tmp
    state = Path(state_dir)
    overrides = [
        f"robot.id={_toml_string(ROBOT_ID)}",
        f"world.scenario={_toml_string(case.scenario)}",
        f"world.sensing_range_m={case.sensing_range_m!r}",
        f"state.dir={_toml_string(str(state))}",
        f"recording.dir={_toml_string(str(state / 'recordings'))}",
        f"recording.enabled={'true' if case.recording else 'false'}",
        f"planning.budget_s={case.budget_s!r}",
        f"planning.seed={case.seed}",
        f"execution.closed_loop={'true' if case.closed_loop else 'false'}",
        *case.overrides,
    ]
    config = load_config(None, overrides)
    bus = MemoryBus()
    server_transport = MemoryTransport(bus, "sim-hw", clock=SimClock()).open()
    serve_config = ServeConfig(
        seed=case.seed,
        sensing_range_m=case.sensing_range_m,
        lockstep=True,
        lockstep_timeout_s=_LOCKSTEP_TIMEOUT_S,
        speed=None,
        duration_s=case.sim_limit_s,
    )
    server = Server(server_transport, scene, serve_config)
    watch = _Watch()
    daemon = _watching_daemon_class()(
        config,
        transport=MemoryTransport(bus, ROBOT_ID, clock=SimClock()),
        notifier=Notifier(None),
        verbose=False,
    )
    daemon.watch = watch

    def run_daemon() -> None:
        try:
            daemon.run()
        except BaseException:  # reported in the result, never lost in a thread
            watch.error = traceback.format_exc(limit=8)
        finally:
            watch.started.set()
            watch.done.set()

    summary: list[Any] = []

    def run_server() -> None:
        try:
            summary.append(server.run())
        except BaseException:
            watch.error = watch.error or traceback.format_exc(limit=8)
        finally:
            watch.done.set()

    daemon_thread = threading.Thread(target=run_daemon, name="daemon", daemon=True)
    server_thread = threading.Thread(target=run_server, name="sim-hw", daemon=True)
    outcome = "timeout"
    t0 = time.monotonic()
    try:
        daemon_thread.start()
        watch.started.wait(case.timeout_s)
        t_started = time.monotonic()
        server_thread.start()
        deadline = t0 + case.timeout_s
        from onboard.messages.types import DaemonState

        while True:
            logic = daemon.logic
            if watch.error is not None:
                outcome = "error"
                break
            if logic is not None:
                if logic.state is DaemonState.FAILED:
                    outcome = "failed"
                    break
                if logic.state is DaemonState.CLEARED and logic.at_goal():
                    outcome = "cleared"
                    break
            if not server_thread.is_alive():
                outcome = "sim_limit"
                break
            if not daemon_thread.is_alive():
                outcome = "error"
                break
            left = deadline - time.monotonic()
            if left <= 0:
                outcome = "timeout"
                break
            watch.done.wait(min(_POLL_S, left))
            watch.done.clear()
        wall_s = time.monotonic() - t_started
        logic = daemon.logic
        sim_s = server.clock.now_s()
        truth = server.world.robots[0].ground_truth_pose()
        x0, x1, y0, y1 = scene.arena.goal
        result: dict[str, Any] = {
            "scenario": case.scenario,
            "seed": case.seed,
            "mode": "closed" if case.closed_loop else "open",
            "recording": case.recording,
            "budget_s": case.budget_s,
            "sensing_range_m": case.sensing_range_m,
            "outcome": outcome,
            "cleared": outcome == "cleared",
            "state": None if logic is None else logic.state.value,
            "detail": None if logic is None else logic.detail,
            "at_goal": None if logic is None else bool(logic.at_goal()),
            "in_goal_region": bool(x0 <= truth.x_m <= x1 and y0 <= truth.y_m <= y1),
            "plans": None if logic is None else logic.plans,
            "pushes": None if logic is None else logic.pushes,
            "replans": None if logic is None else logic.replans,
            "refused": daemon.refused,
            "dropped": daemon.dropped,
            "decisions": dict(sorted(watch.decisions.items())),
            "sim_s": round(sim_s, 3),
            "wall_s": round(wall_s, 3),
            "wall_per_sim_s": round(wall_s / sim_s, 4) if sim_s > 0 else None,
            "ready_s": None if daemon.ready_s is None else round(daemon.ready_s, 4),
            "first_plan": watch.first_plan,
            "first_search": watch.first_search,
            "first_session_plan": watch.first_session,
            "map_to_plan_s": _between(watch.blockage_map_wall, watch.first_plan_wall),
            "blockage_to_plan_s": _between(watch.blockage_wall, watch.first_plan_wall),
            "lockstep_timeouts": server.lockstep_timeouts,
            "error": watch.error,
        }
    finally:
        server.request_stop()
        daemon.request_stop()
        for thread in (server_thread, daemon_thread):
            if thread.ident is not None:  # started
                thread.join(30.0)
        if not server_thread.is_alive():
            server.close()
        server_transport.close()
    loop_cpu_s = None
    if watch.loop_cpu_start_s is not None and watch.loop_cpu_end_s is not None:
        loop_cpu_s = watch.loop_cpu_end_s - watch.loop_cpu_start_s
    work_cpu_s = None if loop_cpu_s is None else max(0.0, loop_cpu_s - watch.plan_cpu_s)
    result["daemon_cpu_s"] = None if loop_cpu_s is None else round(loop_cpu_s, 4)
    result["planning_cpu_s"] = round(watch.plan_cpu_s, 4)
    result["work_cpu_ms_per_sim_s"] = (
        round(1000.0 * work_cpu_s / sim_s, 3) if work_cpu_s is not None and sim_s > 0 else None
    )
    paths = daemon.recording_paths
    result["recording_bytes"] = sum(p.stat().st_size for p in paths if p.exists())
    if tmp is not None:
        shutil.rmtree(tmp, ignore_errors=True)
    return result


def _between(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else round(b - a, 4)


def _cmd(args: argparse.Namespace) -> int:
    if args.list:
        from sim_hw.scenarios import scenario_names

        emit_json(scenario_names()) if args.json else print("\n".join(scenario_names()))
        return 0
    if args.scenario is None:
        raise ConfigError("no scenario given", subject="--scenario", hint="see --list")
    case = CaseConfig(
        scenario=args.scenario,
        seed=args.seed,
        closed_loop=not args.open_loop,
        budget_s=args.budget_s,
        recording=args.recording,
        timeout_s=args.timeout_s,
        sim_limit_s=args.sim_limit_s,
        sensing_range_m=args.sensing_range_m,
        overrides=tuple(args.set),
    )
    with native_stdout_captured() as native:
        result = run_case(case, state_dir=args.state_dir)
    for line in native:
        print(line, file=sys.stderr)
    if args.json:
        emit_json(result)
    else:
        fields = ("outcome", "plans", "pushes", "replans", "sim_s", "wall_s", "map_to_plan_s")
        print(f"{case.scenario} seed {case.seed} {result['mode']} loop: ", end="")
        print(", ".join(f"{k} {result[k]}" for k in fields))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m sim_hw.closed_loop",
        description=(__doc__ or "").split("\n\n", 1)[0].replace("``", ""),
    )
    p.add_argument("--scenario", default=None, help="scenario name or scene JSON file")
    p.add_argument("--seed", type=int, default=0, help="sim noise and planning seed (default 0)")
    p.add_argument(
        "--open-loop", action="store_true", help="execution.closed_loop=false (the baseline)"
    )
    p.add_argument(
        "--budget-s", type=float, default=2.0, help="planning budget, wall s (default 2.0)"
    )
    p.add_argument(
        "--no-recording", dest="recording", action="store_false", help="recording.enabled=false"
    )
    p.add_argument(
        "--timeout-s",
        type=float,
        default=DEFAULT_TIMEOUT_S,
        help=f"wall seconds before the case is given up (default {DEFAULT_TIMEOUT_S:g})",
    )
    p.add_argument(
        "--sim-limit-s",
        type=float,
        default=DEFAULT_SIM_LIMIT_S,
        help=f"sim seconds before the case is given up (default {DEFAULT_SIM_LIMIT_S:g})",
    )
    p.add_argument(
        "--sensing-range-m",
        type=float,
        default=DEFAULT_SENSING_RANGE_M,
        help=f"object-SLAM's range (default {DEFAULT_SENSING_RANGE_M:g})",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="TABLE.KEY=VALUE",
        help="a further daemon configuration override (repeatable)",
    )
    p.add_argument("--state-dir", default=None, help="keep the daemon's state and recordings here")
    p.add_argument("--list", action="store_true", help="print the scenario names")
    p.add_argument("--json", action="store_true", help="one JSON document on stdout")
    p.set_defaults(func=_cmd)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    return run_command(build_parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
