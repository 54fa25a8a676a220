"""The swarm as a user runs it: ``sim-hw serve`` and three ``onboard run`` processes on
loopback zenoh, watched by a monitor peer; a leader killed with SIGKILL mid-push.

Every wait is on a condition (a status, a heartbeat), bounded by a deadline; times of
the protocol are read on the world's sim clock, as the daemons keep them."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time

import pytest

from onboard.clock import SystemClock
from onboard.daemon.demo import _write_config
from onboard.messages import keys
from onboard.messages.types import DaemonState, SimClockTick, SwarmHeartbeat
from onboard.transport.zenoh import ZenohConfig, ZenohTransport, free_loopback_port

LEASE_S = 1.0  # the daemons' default swarm.lease_s
ROBOTS = ("epuck-01", "epuck-02", "epuck-03")
TIMEOUT_S = 150.0


class _Watch:
    """What the monitor heard: statuses, heartbeats (leader, term, sim time), sim time."""

    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.status: dict[str, object] = {}
        self.beats: list[tuple[str, int, int]] = []
        self.sim_ns = 0

    def on_status(self, msg) -> None:
        with self.cond:
            self.status[keys.parse(msg.key).robot_id] = msg.body
            self.cond.notify_all()

    def on_beat(self, msg) -> None:
        body = msg.body
        robot = keys.parse(msg.key).robot_id
        if isinstance(body, SwarmHeartbeat) and msg.envelope.sender == robot:
            with self.cond:
                self.beats.append((keys.parse(msg.key).robot_id, body.term, self.sim_ns))
                self.cond.notify_all()

    def on_clock(self, msg) -> None:
        if isinstance(msg.body, SimClockTick):
            with self.cond:
                self.sim_ns = msg.body.sim_time_ns

    def wait(self, test, what: str):
        deadline = time.monotonic() + TIMEOUT_S
        with self.cond:
            while (found := test()) is None or found is False:
                left = deadline - time.monotonic()
                assert left > 0, f"timed out waiting for {what}: {self.status}"
                self.cond.wait(min(left, 0.5))
            return found


class _Swarm:
    """``sim-hw serve`` (lockstep, waiting for ``wait_for`` daemons) and a monitor peer
    that watches statuses, heartbeats and the sim clock; :meth:`start` starts member i's
    ``onboard run``, connected to the world, the monitor and the running members. Ends
    every process on exit."""

    def __init__(self, sim_hw_serve, tmp_path, wait_for: int) -> None:
        self.sim, _err, self.port = sim_hw_serve(
            [sys.executable, "-m", "sim_hw"],
            ["--scenario", "two-boxes", "--robots", "3", "--lockstep", "--lockstep-timeout-s",
             "10", "--wait-for-daemons", str(wait_for)],
        )  # fmt: skip
        self.tmp_path = tmp_path
        self.monitor_port = free_loopback_port()
        self.peer_ports = [free_loopback_port() for _ in ROBOTS]
        self.watch = _Watch()
        self.monitor = ZenohTransport(
            ZenohConfig.loopback(self.monitor_port, (self.port,)), "monitor", clock=SystemClock()
        ).open()
        self.procs: dict[str, subprocess.Popen] = {}
        w = self.watch
        self.monitor.subscribe(keys.SIM_CLOCK, w.on_clock)
        self.monitor.subscribe(keys.all_robots(keys.Topic.STATUS), w.on_status)
        self.monitor.subscribe(keys.all_swarm(), w.on_beat)

    def start(self, i: int) -> None:
        rid = ROBOTS[i]
        others = [p for j, p in enumerate(self.peer_ports) if ROBOTS[j] in self.procs]
        cfg = _write_config(
            self.tmp_path, rid, "two-boxes", (self.port, self.monitor_port, *others), 2.0,
            listen=self.peer_ports[i], members=ROBOTS,
        )  # fmt: skip
        self.procs[rid] = subprocess.Popen(
            [sys.executable, "-m", "onboard", "run", "--config", str(cfg)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )

    def arrived(self, robots) -> bool:
        """Whether every robot of ``robots`` is at its goal with the way open."""
        return all(
            (s := self.watch.status.get(r)) is not None
            and s.at_goal
            and s.state in (DaemonState.CLEARED, DaemonState.IDLE)
            for r in robots
        )

    def __enter__(self) -> _Swarm:
        return self

    def __exit__(self, *exc: object) -> None:
        self.monitor.close()
        for p in self.procs.values():
            if p.poll() is None:
                p.terminate()
        for p in self.procs.values():
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()
        self.sim.terminate()
        self.sim.wait(15)


@pytest.mark.slow
def test_a_leader_killed_mid_push_is_replaced_within_two_leases_and_the_way_is_cleared(
    sim_hw_serve, tmp_path
):
    with _Swarm(sim_hw_serve, tmp_path, wait_for=3) as swarm:
        watch = swarm.watch
        for i in range(len(ROBOTS)):
            swarm.start(i)

        def pushing_leader():
            for rid, term, _ in reversed(watch.beats):
                st = watch.status.get(rid)
                if st is not None and st.state is DaemonState.EXECUTING:
                    return rid, term
            return None

        leader, term = watch.wait(pushing_leader, "a leader pushing")
        swarm.procs[leader].send_signal(signal.SIGKILL)
        swarm.procs[leader].wait(10)
        with watch.cond:
            killed_ns = watch.sim_ns

        def new_leader():
            return next(((r, t, at) for r, t, at in watch.beats if r != leader and t > term), None)

        successor, _new_term, at_ns = watch.wait(new_leader, "a new leader")
        assert (at_ns - killed_ns) / 1e9 <= 2 * LEASE_S
        survivors = [r for r in ROBOTS if r != leader]
        watch.wait(lambda: swarm.arrived(survivors), "the survivors at their goal")
        assert watch.status[successor].state is DaemonState.CLEARED
        assert all(swarm.procs[r].poll() is None for r in survivors)


class _Flood(threading.Thread):
    """Publishes, until stopped, leadership messages under another robot's key (a valid
    heartbeat of a later term claiming to be epuck-03, on epuck-02's key) and garbage on
    the swarm keys, through ``transport``, about ``rate`` a second."""

    def __init__(self, transport, rate: float, now_ns) -> None:
        super().__init__(daemon=True)
        self.transport, self.period_s, self.now_ns = transport, 1.0 / rate, now_ns
        self.stop = threading.Event()
        self.sent = 0

    def run(self) -> None:
        from onboard.messages.envelope import Envelope, encode

        spoofed_key = keys.swarm_key("epuck-02", SwarmHeartbeat)
        seq = 0
        while not self.stop.wait(self.period_s):
            seq += 1
            beat = SwarmHeartbeat("obs-spoofed", "", 7, seq, 1.0)
            stamp = self.now_ns()  # the world's time: not refused as stale
            self.transport.publish(spoofed_key, encode(Envelope("epuck-03", seq, stamp, beat)))
            self.transport.publish(keys.swarm_key("epuck-01", SwarmHeartbeat), b"\x93garbage")
            self.sent += 2


@pytest.mark.slow
def test_a_robot_joining_late_follows_the_working_leader_while_spoofed_messages_are_refused(
    sim_hw_serve, tmp_path
):
    """Two of three members start; they elect a leader. The third starts while that
    leader works: it disturbs nobody (the leader keeps term 1), follows, and all three
    reach the goal. Meanwhile a peer floods heartbeats sent under another robot's key
    and garbage: every daemon refuses them, and the swarm clears its way regardless."""
    from onboard.daemon.replay import replay
    from onboard.recording.reader import read_messages

    with _Swarm(sim_hw_serve, tmp_path, wait_for=2) as swarm:
        watch = swarm.watch
        flood = _Flood(swarm.monitor, rate=200.0, now_ns=lambda: watch.sim_ns)
        try:
            swarm.start(0)
            swarm.start(1)
            flood.start()
            first = watch.wait(lambda: watch.beats[0] if watch.beats else None, "a leader")
            leader, term = first[0], first[1]
            assert leader in ROBOTS[:2] and term == 1
            swarm.start(2)  # the late one: connects to both running daemons
            watch.wait(lambda: swarm.arrived(ROBOTS), "all three at their goal")
            with watch.cond:
                beats = list(watch.beats)
            assert {(r, t) for r, t, _ in beats} == {(leader, 1)}  # one leader, one term
            assert watch.status[ROBOTS[2]].pushes == 0
        finally:
            flood.stop.set()
            flood.join(5)
    assert flood.sent > 100
    for rid in ROBOTS:
        files = sorted((tmp_path / "state" / rid / "recordings").glob("*.mcap"))
        refused = [m.payload["error"] for m in read_messages(files[0], ["/rejections"])]
        assert "ForeignSenderError" in refused and "DecodeError" in refused, (rid, set(refused))
        report = replay(files)
        assert report.identical, (rid, report.first_difference)
