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
        if isinstance(body, SwarmHeartbeat):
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


@pytest.mark.slow
def test_a_leader_killed_mid_push_is_replaced_within_two_leases_and_the_way_is_cleared(
    sim_hw_serve, tmp_path
):
    sim, _err, port = sim_hw_serve(
        [sys.executable, "-m", "sim_hw"],
        ["--scenario", "two-boxes", "--robots", "3", "--lockstep", "--lockstep-timeout-s", "10",
         "--wait-for-daemons", "3"],
    )  # fmt: skip
    monitor_port = free_loopback_port()
    peer_ports = [free_loopback_port() for _ in ROBOTS]
    watch = _Watch()
    monitor = ZenohTransport(
        ZenohConfig.loopback(monitor_port, (port,)), "monitor", clock=SystemClock()
    ).open()
    procs: dict[str, subprocess.Popen] = {}
    try:
        monitor.subscribe(keys.SIM_CLOCK, watch.on_clock)
        monitor.subscribe(keys.all_robots(keys.Topic.STATUS), watch.on_status)
        monitor.subscribe(keys.all_swarm(), watch.on_beat)
        for i, rid in enumerate(ROBOTS):
            cfg = _write_config(
                tmp_path, rid, "two-boxes", (port, monitor_port, *peer_ports[:i]), 2.0,
                listen=peer_ports[i], members=ROBOTS,
            )  # fmt: skip
            procs[rid] = subprocess.Popen(
                [sys.executable, "-m", "onboard", "run", "--config", str(cfg)],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )

        def pushing_leader():
            for rid, term, _ in reversed(watch.beats):
                st = watch.status.get(rid)
                if st is not None and st.state is DaemonState.EXECUTING:
                    return rid, term
            return None

        leader, term = watch.wait(pushing_leader, "a leader pushing")
        procs[leader].send_signal(signal.SIGKILL)
        procs[leader].wait(10)
        with watch.cond:
            killed_ns = watch.sim_ns

        def new_leader():
            return next(((r, t, at) for r, t, at in watch.beats if r != leader and t > term), None)

        successor, _new_term, at_ns = watch.wait(new_leader, "a new leader")
        assert (at_ns - killed_ns) / 1e9 <= 2 * LEASE_S
        survivors = [r for r in ROBOTS if r != leader]

        def arrived():
            sts = [watch.status.get(r) for r in survivors]
            return all(
                s is not None and s.at_goal and s.state in (DaemonState.CLEARED, DaemonState.IDLE)
                for s in sts
            )

        watch.wait(arrived, "the survivors at their goal")
        assert watch.status[successor].state is DaemonState.CLEARED
        assert all(procs[r].poll() is None for r in survivors)
    finally:
        monitor.close()
        for p in procs.values():
            if p.poll() is None:
                p.terminate()
        for p in procs.values():
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()
        sim.terminate()
        sim.wait(15)
