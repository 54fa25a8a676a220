"""``sim-hw serve``: the emulated world on the wire.

The core (:class:`sim_hw.serve.Server`) runs over a :class:`MemoryTransport`: what one
period publishes and in which order, the map's range and rate, the seeded noise, wheel
commands, lockstep and pacing. Then the command line: bad input is one line and exit
status 2, and one real ``sim-hw serve`` process is driven over zenoh on a free loopback
port until SIGTERM. Every wait is on a condition with a deadline (TIMEOUT_S).
"""

from __future__ import annotations

import dataclasses
import json
import math
import signal
import socket
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from onboard.clock import ManualClock, SimClock, SystemClock
from onboard.errors import ConfigError
from onboard.messages import keys
from onboard.messages.types import (
    HardwareState,
    ObjectMap,
    PoseEstimate,
    SimClockTick,
    WheelCommand,
)
from onboard.transport.base import Received
from onboard.transport.memory import MemoryBus, MemoryTransport
from onboard.transport.zenoh import ZenohConfig, ZenohTransport
from sim_hw.scenarios import scenario
from sim_hw.serve import (
    MAP_SIGMA_M,
    MAP_SIGMA_YAW_RAD,
    POSE_SIGMA_M,
    POSE_SIGMA_YAW_RAD,
    EmulatedWorld,
    ServeConfig,
    Server,
    distance_to_polygon_m,
)

TIMEOUT_S = 10.0
PERIOD_NS = 50_000_000
E1, E2 = "epuck-01", "epuck-02"


class Probe:
    """A node on the bus that records every message, in arrival order."""

    def __init__(self, bus: MemoryBus, node_id: str = "probe") -> None:
        self.transport = MemoryTransport(bus, node_id, clock=ManualClock()).open()
        self.got: list[Received] = []
        self.transport.subscribe("**", self.got.append)

    def bodies(self, key: str) -> list[Any]:
        return [m.body for m in self.got if m.key == key]

    def periods(self) -> list[list[Received]]:
        """The messages grouped by period: each group ends with its sim/clock tick."""
        out, group = [], []
        for m in self.got:
            if m.key.startswith("onboard/") and m.key.endswith("/hw/cmd"):
                continue  # what the test itself sent
            group.append(m)
            if m.key == keys.SIM_CLOCK:
                out.append(group)
                group = []
        assert not group, "messages after the last tick"
        return out


@pytest.fixture
def make_server() -> Iterator:
    """``make_server(scene="one-box", **config)``: (server, bus), the server started on a
    fresh bus; everything is closed after the test."""
    made: list[tuple[Server, MemoryTransport]] = []

    def make(scene: str = "one-box", **config: Any) -> tuple[Server, MemoryBus]:
        bus = MemoryBus()
        transport = MemoryTransport(bus, "sim-hw", clock=SimClock()).open()
        config.setdefault("speed", None)
        server = Server(transport, scenario(scene), ServeConfig(**config))
        made.append((server, transport))
        return server, bus

    yield make
    for server, transport in made:
        server.close()
        transport.close()


# -- one period ---------------------------------------------------------------------------


def test_each_period_publishes_state_and_pose_per_robot_map_at_5_hz_and_the_clock_last(
    make_server,
):
    server, bus = make_server(robots=3)
    probe = Probe(bus)
    server.start()
    for _ in range(9):
        server.step()
    periods = probe.periods()
    assert len(periods) == 9
    ids = ("epuck-01", "epuck-02", "epuck-03")
    for k, group in enumerate(periods):
        tick = group[-1]
        assert isinstance(tick.body, SimClockTick)
        assert tick.body.sim_time_ns == (k + 1) * PERIOD_NS
        expected = []
        for rid in ids:
            expected += [keys.hw_state(rid), keys.pose(rid)]
            if k % 4 == 0:
                expected.append(keys.object_map(rid))
        assert [m.key for m in group[:-1]] == expected, k
        for m in group:  # stamped with the sim time of the period, by sim-hw
            assert m.envelope.stamp_ns == tick.body.sim_time_ns
            assert m.envelope.sender == "sim-hw"
    state = probe.bodies(keys.hw_state(E1))[-1]
    assert isinstance(state, HardwareState)
    assert len(state.proximity_raw) == 8 and 3.4 < state.battery_v <= 4.2
    assert server.summary().published == 9 * 7 + 3 * 3


def test_sim_alive_is_declared_while_serving(make_server):
    server, bus = make_server()
    watcher = MemoryTransport(bus, "watcher", clock=ManualClock()).open()
    assert watcher.alive(keys.SIM_ALIVE) == []
    server.start()
    assert watcher.alive(keys.SIM_ALIVE) == [keys.SIM_ALIVE]
    server.close()
    assert watcher.alive(keys.SIM_ALIVE) == []


def test_the_map_holds_exactly_the_objects_within_the_sensing_range(make_server):
    for range_m in (0.35, 0.6):
        server, bus = make_server("rubble", robots=1, sensing_range_m=range_m)
        probe = Probe(bus)
        server.start()
        server.step()
        truth = server.world.robots[0].ground_truth_pose()
        near = {
            o.spec.object_id
            for o in server.world.objects()
            if distance_to_polygon_m((truth.x_m, truth.y_m), o.footprint()) <= range_m
        }
        assert 0 < len(near) < len(server.world.scene.objects), range_m  # a real cut
        (mapped,) = probe.bodies(keys.object_map(E1))
        assert isinstance(mapped, ObjectMap)
        assert {m.object_id for m in mapped.objects} == near
        for m in mapped.objects:
            assert m.catalogue_id == m.object_id


def test_map_poses_are_the_true_body_poses_with_their_noise_and_covariance(make_server):
    server, bus = make_server("rubble", robots=1)
    probe = Probe(bus)
    server.start()
    errors_m, errors_yaw = [], []
    for k in range(40):
        server.step()
        if k % 4:
            continue
        truth = {o.spec.object_id: o for o in server.world.objects()}
        for m in probe.bodies(keys.object_map(E1))[-1].objects:
            t = truth[m.object_id]
            errors_m += list(np.subtract(m.position_m, t.position_m))
            # The noise turns the true orientation about world z: q = q_z(dyaw) * q_true.
            w = np.dot(m.orientation_xyzw, t.orientation_xyzw)  # cos(dyaw / 2)
            errors_yaw.append(2.0 * math.acos(min(1.0, abs(w))))
            cov = np.asarray(m.covariance).reshape(6, 6)
            diag = [MAP_SIGMA_M**2] * 3 + [0.0, 0.0, MAP_SIGMA_YAW_RAD**2]
            assert np.allclose(cov, np.diag(diag))
    assert len(errors_yaw) == 40  # 4 objects in range, 10 maps
    assert 0.7 * MAP_SIGMA_M < np.std(errors_m) < 1.3 * MAP_SIGMA_M
    assert (
        0.6 * MAP_SIGMA_YAW_RAD
        < np.sqrt(np.mean(np.square(errors_yaw)))
        < 1.4 * (MAP_SIGMA_YAW_RAD)
    )


def test_pose_is_the_ground_truth_with_seeded_gaussian_noise(make_server):
    def run(seed: int) -> tuple[list[PoseEstimate], list[tuple[float, float, float]]]:
        server, bus = make_server(robots=3, seed=seed)
        probe = Probe(bus)
        server.start()
        truth = []
        for _ in range(30):
            server.step()
            truth += [
                (p.x_m, p.y_m, p.yaw_rad)
                for p in (b.ground_truth_pose() for b in server.world.robots)
            ]
        poses = [m.body for m in probe.got if m.key.endswith("/pose")]
        return poses, truth

    poses, truth = run(seed=7)
    again, _ = run(seed=7)
    other, _ = run(seed=8)
    assert poses == again  # the same seed, the same noise
    assert [p.x_m for p in other] != [p.x_m for p in poses]
    err = np.array([(p.x_m, p.y_m, p.yaw_rad) for p in poses]) - np.array(truth)
    assert 0.7 * POSE_SIGMA_M < err[:, :2].std() < 1.3 * POSE_SIGMA_M
    assert 0.7 * POSE_SIGMA_YAW_RAD < err[:, 2].std() < 1.3 * POSE_SIGMA_YAW_RAD
    v_m, v_yaw = POSE_SIGMA_M**2, POSE_SIGMA_YAW_RAD**2
    assert poses[0].covariance == pytest.approx((v_m, 0, 0, 0, v_m, 0, 0, 0, v_yaw))


def test_a_wheel_command_moves_its_robot_and_counts_its_steps(make_server):
    server, bus = make_server(robots=2)
    probe = Probe(bus)
    daemon = MemoryTransport(bus, E1, clock=ManualClock()).open()
    server.start()
    server.step()
    start = [b.ground_truth_pose() for b in server.world.robots]
    daemon.publish(keys.hw_cmd(E1), WheelCommand(600, 600))
    for _ in range(20):  # 1 s
        server.step()
    end = [b.ground_truth_pose() for b in server.world.robots]
    assert end[0].x_m - start[0].x_m > 0.05  # 600 steps/s is about 7.7 cm/s
    assert abs(end[1].x_m - start[1].x_m) < 1e-3
    state = probe.bodies(keys.hw_state(E1))[-1]
    assert state.left_steps == state.right_steps == 600
    assert probe.bodies(keys.hw_state(E2))[-1].left_steps == 0
    assert probe.bodies(keys.pose(E1))[-1].x_m > start[0].x_m + 0.05


def test_a_malformed_command_is_counted_as_rejected_and_moves_nothing(make_server):
    server, bus = make_server()
    daemon = MemoryTransport(bus, E1, clock=ManualClock()).open()
    server.start()
    daemon.publish(keys.hw_cmd(E1), b"\x93not an envelope")
    daemon.publish(keys.hw_cmd(E1), PoseEstimate(0.0, 0.0, 0.0, (0.0,) * 9))  # wrong type
    server.step()
    s = server.summary()
    assert (s.received, s.rejected) == (0, 2)
    assert server.world.robots[0].step_counters() == (0, 0)


# -- lockstep and pacing ------------------------------------------------------------------


class Daemon:
    """A daemon's liveliness token, and what it heard of the clock."""

    def __init__(self, bus: MemoryBus, robot_id: str = E1, *, reply_ns_offset: int | None = None):
        self.transport = MemoryTransport(bus, robot_id, clock=ManualClock()).open()
        self.robot_id = robot_id
        self.ticks: list[int] = []
        self.reply_ns_offset = reply_ns_offset
        self.transport.subscribe(keys.SIM_CLOCK, self._on_tick)
        self.token = self.transport.declare_token(keys.alive(robot_id))

    def _on_tick(self, m: Received) -> None:
        self.ticks.append(m.body.sim_time_ns)
        if self.reply_ns_offset is not None:  # answer at once, stamped tick + offset
            self.command(m.body.sim_time_ns + self.reply_ns_offset)

    def command(self, stamp_ns: int) -> None:
        self.transport.clock.set_ns(max(stamp_ns, self.transport.clock.now_ns()))
        self.transport.publish(keys.hw_cmd(self.robot_id), WheelCommand(0, 0))


def _run_in_thread(server: Server) -> tuple[threading.Thread, list]:
    result: list = []
    thread = threading.Thread(target=lambda: result.append(server.run()), daemon=True)
    thread.start()
    return thread, result


def test_lockstep_waits_for_the_alive_daemons_command_on_the_last_tick(make_server):
    server, bus = make_server(lockstep=True, lockstep_timeout_s=60.0, duration_s=0.15)
    daemon = Daemon(bus)
    thread, result = _run_in_thread(server)
    assert server.lockstep_waiting.wait(TIMEOUT_S), "the server never waited"
    assert daemon.ticks == [PERIOD_NS]  # it did not go on without the daemon
    daemon.command(PERIOD_NS)  # the acknowledgement of tick 1
    daemon.reply_ns_offset = 0  # and of every later tick, at once
    thread.join(TIMEOUT_S)
    assert not thread.is_alive()
    assert daemon.ticks == [PERIOD_NS, 2 * PERIOD_NS, 3 * PERIOD_NS]
    assert result[0].lockstep_timeouts == 0


def test_lockstep_does_not_take_a_command_stamped_before_the_tick(make_server):
    server, bus = make_server(lockstep=True, lockstep_timeout_s=0.05, duration_s=0.15)
    Daemon(bus, reply_ns_offset=-1)
    assert server.run().lockstep_timeouts == 2  # before periods 2 and 3


def test_lockstep_times_out_on_a_silent_daemon_and_ignores_robots_without_one(make_server):
    server, bus = make_server(lockstep=True, lockstep_timeout_s=0.2, duration_s=0.15)
    daemon = Daemon(bus)
    t0 = time.monotonic()
    summary = server.run()
    assert summary.lockstep_timeouts == 2
    assert time.monotonic() - t0 >= 0.4
    assert summary.periods == 3 and daemon.ticks[-1] == 3 * PERIOD_NS

    alone, _ = make_server(lockstep=True, lockstep_timeout_s=60.0, duration_s=0.5)
    assert alone.run().lockstep_timeouts == 0  # no daemon alive: nothing to wait for


def test_lockstep_stops_waiting_for_a_daemon_that_goes_away(make_server):
    server, bus = make_server(lockstep=True, lockstep_timeout_s=60.0, duration_s=0.5)
    daemon = Daemon(bus)
    thread, result = _run_in_thread(server)
    assert server.lockstep_waiting.wait(TIMEOUT_S)
    daemon.token.close()
    thread.join(TIMEOUT_S)
    assert not thread.is_alive()
    assert result[0].periods == 10 and result[0].lockstep_timeouts == 0


def test_pacing_is_never_faster_than_speed_times_real_time(make_server):
    server, _ = make_server(speed=2.0, duration_s=0.5)
    t0 = time.monotonic()
    summary = server.run()
    assert summary.periods == 10
    # The first tick goes out at once, each later one 25 ms after the one before.
    assert time.monotonic() - t0 >= 9 * 0.025


def test_request_stop_ends_a_paced_run_promptly(make_server):
    server, bus = make_server(speed=1.0)
    ticked = threading.Event()
    listener = MemoryTransport(bus, "listener", clock=ManualClock()).open()
    listener.subscribe(keys.SIM_CLOCK, lambda m: ticked.set())
    thread, result = _run_in_thread(server)
    assert ticked.wait(TIMEOUT_S)
    server.request_stop()  # what SIGTERM and SIGINT do
    thread.join(TIMEOUT_S)
    assert not thread.is_alive()
    assert result[0].periods >= 1


def test_config_values_are_refused_naming_their_flag():
    for kwargs, flag in [
        ({"robots": 0}, "--robots"),
        ({"speed": -1.0}, "--speed"),
        ({"speed": math.nan}, "--speed"),
        ({"lockstep_timeout_s": 0.0}, "--lockstep-timeout-s"),
        ({"sensing_range_m": math.inf}, "--sensing-range-m"),
        ({"duration_s": -2.0}, "--duration-s"),
        ({"seed": -1}, "--seed"),
    ]:
        with pytest.raises(ConfigError) as info:
            ServeConfig(**kwargs)
        assert info.value.subject == flag


def test_a_scene_whose_object_ids_cannot_go_on_the_wire_is_refused():
    scene = scenario("one-box")
    o = scene.objects[0]
    bad = scene.with_objects(
        [dataclasses.replace(o, spec=dataclasses.replace(o.spec, object_id="a box"))]
    )
    with pytest.raises(ConfigError, match="'a box'"):
        EmulatedWorld(bad, 1)


def test_distance_to_polygon_is_zero_inside_and_euclidean_outside():
    square = np.array([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0)])
    assert distance_to_polygon_m((0.5, 0.5), square) == 0.0
    assert distance_to_polygon_m((2.0, 0.5), square) == pytest.approx(1.0)
    assert distance_to_polygon_m((2.0, 2.0), square) == pytest.approx(math.sqrt(2.0))


# -- the command line ---------------------------------------------------------------------


def _one_line_error(r, *needles: str) -> None:
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if "error:" in ln]
    assert len(lines) == 1, r.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])


def test_bad_input_is_one_line_and_exit_status_2(cli):
    serve = ("sim-hw", "serve", "--duration-s", "0.05")
    _one_line_error(cli(*serve, "--scenario", "no-such", "--robots", "1"), "no-such")
    _one_line_error(cli(*serve, "--scenario", "one-box", "--robots", "4"), "--robots", "1 to 3")
    _one_line_error(
        cli(*serve, "--scenario", "one-box", "--robots", "1", "--listen", "nowhere"), "--listen"
    )
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        r = cli(
            *serve, "--scenario", "one-box", "--robots", "1", "--listen", f"tcp/127.0.0.1:{port}"
        )
        _one_line_error(r, str(port), "in use")


def test_serve_process_speaks_zenoh_and_stops_on_sigterm(console_script, sim_hw_serve):
    proc, err, port = sim_hw_serve(
        [console_script("sim-hw")],
        ["--scenario", "one-box", "--robots", "2", "--speed", "4", "--json"],
    )
    node = None
    try:
        assert "epuck-01, epuck-02" in "".join(err.lines)
        node = ZenohTransport(
            ZenohConfig.loopback(None, connect_ports=(port,)), "probe", clock=SystemClock()
        ).open()
        events = {name: threading.Event() for name in ("alive", "tick", "pose", "map")}
        poses: list[PoseEstimate] = []

        def on_pose(m: Received) -> None:
            poses.append(m.body)
            events["pose"].set()

        node.subscribe_liveliness(
            keys.SIM_ALIVE, lambda e: e.alive and events["alive"].set(), history=True
        )
        node.subscribe(keys.SIM_CLOCK, lambda m: events["tick"].set())
        node.subscribe(keys.pose(E1), on_pose)
        node.subscribe(keys.object_map(E1), lambda m: m.body.objects and events["map"].set())
        for name, event in events.items():
            assert event.wait(TIMEOUT_S), f"no {name} from sim-hw serve"
        x0 = poses[-1].x_m
        deadline = time.monotonic() + TIMEOUT_S
        while poses[-1].x_m < x0 + 0.01:  # publish until it drives (subscriptions settle)
            assert time.monotonic() < deadline, "the robot did not move"
            node.publish(keys.hw_cmd(E1), WheelCommand(800, 800))
            events["pose"].clear()
            events["pose"].wait(1.0)
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=TIMEOUT_S)
        err.join(TIMEOUT_S)
        assert proc.returncode == 0, err.lines
        summary = json.loads(out)
        assert summary["received"] >= 1 and summary["periods"] >= 1
        robots = {r["robot_id"]: r for r in summary["robots"]}
        assert robots[E1]["x_m"] > x0 + 0.005
        assert robots[E2]["x_m"] == pytest.approx(-0.5, abs=1e-3)
    finally:
        if node is not None:
            node.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
