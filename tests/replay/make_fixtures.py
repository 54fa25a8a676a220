"""Make the daemon recordings committed in ``tests/replay/`` (and run the closed loop
the daemon tests use).

:func:`run_closed_loop` is the whole system in one process: ``sim-hw serve``'s
:class:`~sim_hw.serve.Server` and one :class:`~onboard.daemon.run.Daemon` on one
:class:`~onboard.transport.memory.MemoryBus`, in lockstep, unpaced, each on its own
thread, until the daemon has failed or is cleared and at its goal (or a deadline of
wall time passes). The daemon records the run to MCAP like ``onboard run`` does.

Run as a script, it records each scenario of :data:`FIXTURES` and copies the recording
to ``tests/replay/<scenario>.mcap``::

    .venv/bin/python tests/replay/make_fixtures.py            # writes tests/replay/*.mcap
    .venv/bin/python tests/replay/make_fixtures.py --out DIR  # elsewhere

Regenerate them whenever the daemon's decisions change on purpose (its logic, the
recording's format, the recall model in ``models/``): ``tests/test_replay.py`` replays
them and expects every decision to come out identical.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from onboard.clock import ManualClock, SimClock
from onboard.daemon.config import load_config
from onboard.daemon.run import Daemon
from onboard.daemon.systemd import Notifier
from onboard.messages import keys
from onboard.messages.types import DaemonState, DaemonStatus
from onboard.obstruction.plan import load_scene
from onboard.transport.base import Received
from onboard.transport.memory import MemoryBus, MemoryTransport
from sim_hw.serve import ServeConfig, Server, ServeSummary

__all__ = ["FIXTURES", "LoopRun", "run_closed_loop"]

HERE = Path(__file__).resolve().parent
ROBOT = "epuck-01"

#: The committed recordings: scenario -> ``--set`` overrides of the daemon.
FIXTURES: dict[str, tuple[str, ...]] = {
    "one-box": (),
    "two-boxes": ("planning.seed=5",),
}


class _ReadyNotifier(Notifier):
    """A notifier that tells no systemd but lets a thread wait for READY=1."""

    def __init__(self) -> None:
        super().__init__(None)
        self.is_ready = threading.Event()

    def ready(self, status: str | None = None) -> None:
        self.is_ready.set()


@dataclass
class LoopRun:
    """What :func:`run_closed_loop` saw: every status the daemon published, in order,
    with its stamp; whether the run ended (failed, or cleared at the goal) before its
    deadline; the daemon (stopped: its logic and recording paths stay readable) and
    what sim-hw says it served."""

    daemon: Daemon
    statuses: list[tuple[int, DaemonStatus]] = field(default_factory=list)
    finished: bool = False
    wall_s: float = 0.0
    served: ServeSummary | None = None

    @property
    def recording(self) -> Path:
        paths = self.daemon.recording_paths
        assert len(paths) == 1, paths
        return paths[0]

    @property
    def outcome(self) -> DaemonStatus:
        """The status that ended the run (failed, or cleared at the goal)."""
        ended = [s for _, s in self.statuses if _done(s)]
        assert ended, f"the run did not end: {self.statuses[-1:]}"
        return ended[0]


def _done(status: DaemonStatus) -> bool:
    return status.state is DaemonState.FAILED or (
        status.state is DaemonState.CLEARED and status.at_goal
    )


def run_closed_loop(
    scenario: str,
    workdir: Path,
    overrides: Sequence[str] = (),
    *,
    timeout_s: float = 60.0,
    after_done_s: float = 0.0,
    on_tick: Callable[[MemoryTransport, int], None] | None = None,
) -> LoopRun:
    """Serve ``scenario`` to one daemon (``--set`` ``overrides`` on top of its state and
    recording folders under ``workdir``) until it is done (and then ``after_done_s``
    more of sim time, to the next status at least that much later) or ``timeout_s`` of
    wall time has passed; stop both. ``on_tick(probe, sim_time_ns)`` is called on every
    ``sim/clock`` tick, after the daemon got it, with a node of the bus it may publish
    on (what it publishes reaches the daemon after that tick)."""
    config = load_config(
        None,
        [
            f'world.scenario="{scenario}"',
            f'state.dir="{workdir / "state"}"',
            f'recording.dir="{workdir / "recordings"}"',
            *overrides,
        ],
    )
    bus = MemoryBus()
    notifier = _ReadyNotifier()
    daemon = Daemon(
        config,
        transport=MemoryTransport(bus, ROBOT, clock=SimClock()),
        notifier=notifier,
        verbose=False,
    )
    run = LoopRun(daemon)
    done = threading.Event()
    failures: list[BaseException] = []

    def guarded(fn: Callable[[], object]) -> Callable[[], None]:
        def body() -> None:
            try:
                fn()
            except BaseException as exc:  # re-raised on the caller's thread
                failures.append(exc)
                notifier.is_ready.set()  # nothing more to wait for
                done.set()

        return body

    daemon_thread = threading.Thread(target=guarded(daemon.run), name="daemon", daemon=True)
    daemon_thread.start()
    sim_transport = MemoryTransport(bus, "sim-hw", clock=SimClock()).open()
    server = Server(
        sim_transport,
        load_scene(scenario),
        ServeConfig(lockstep=True, lockstep_timeout_s=30.0, speed=None, duration_s=600.0),
    )
    probe = MemoryTransport(bus, "probe", clock=ManualClock()).open()

    done_at_ns: list[int] = []

    def on_status(msg: Received) -> None:
        stamp = msg.envelope.stamp_ns
        run.statuses.append((stamp, msg.body))
        if not done_at_ns and _done(msg.body):
            done_at_ns.append(stamp)
        if done_at_ns and stamp - done_at_ns[0] >= after_done_s * 1e9:
            done.set()

    probe.subscribe(keys.status(ROBOT), on_status)
    if on_tick is not None:

        def tick(msg: Received) -> None:
            if msg.envelope.sender == "sim-hw":  # not what on_tick itself publishes
                on_tick(probe, msg.body.sim_time_ns)

        probe.subscribe(keys.SIM_CLOCK, tick)
    server_thread = threading.Thread(target=guarded(server.run), name="sim-hw", daemon=True)
    t0 = time.monotonic()
    try:
        if not notifier.is_ready.wait(timeout_s):
            raise AssertionError(f"the daemon was not ready within {timeout_s} s")
        if not failures:
            server_thread.start()
            run.finished = done.wait(timeout_s) and not failures
    finally:
        run.wall_s = time.monotonic() - t0
        daemon.request_stop()
        daemon_thread.join(timeout_s)
        server.request_stop()
        if server_thread.ident is not None:  # started
            server_thread.join(timeout_s)
        run.served = server.summary()
        server.close()
        probe.close()
        sim_transport.close()
    if failures:
        raise failures[0]
    assert not daemon_thread.is_alive(), "the daemon did not stop"
    assert not server_thread.is_alive(), "sim-hw did not stop"
    return run


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=HERE, help="folder (default tests/replay)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for scenario, overrides in FIXTURES.items():
        with tempfile.TemporaryDirectory() as tmp:
            run = run_closed_loop(scenario, Path(tmp), overrides)
            if not run.finished:
                print(f"{scenario}: the run did not end: {run.statuses[-1:]}", file=sys.stderr)
                return 1
            target = args.out / f"{scenario}.mcap"
            shutil.copyfile(run.recording, target)
            s = run.outcome
            print(
                f"{target}: {target.stat().st_size} bytes, {s.state.value}, at goal "
                f"{s.at_goal}, {s.plans} plans, {s.pushes} pushes, {s.replans} replans, "
                f"{run.wall_s:.1f} s"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
