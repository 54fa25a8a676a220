"""The fault-injection harness (onboard.swarm.faults) and what it shows of the
leadership protocol: 200 seeded schedules keep every guarantee, a schedule replays
identically from its seed (in another process too), and deliberately broken protocols
are caught — so the harness can fail.

The full 1000 schedules run through the command (``python -m onboard.swarm.faults``,
about a minute on two cores); README has its figures.
"""

from __future__ import annotations

import json
import os
from dataclasses import replace

import pytest

from onboard.clock import ManualClock
from onboard.messages import keys
from onboard.messages.types import SwarmBid
from onboard.swarm.faults import FaultBounds, main, run_schedule, run_schedules
from onboard.swarm.leadership import Leadership
from onboard.transport.memory import MemoryBus, MemoryTransport

# -- the protocol keeps its guarantees -------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("first", [0, 50, 100, 150])
def test_seeded_schedules_keep_safety_liveness_and_agreement(first):
    report = run_schedules(50, first)
    assert report.failing == ()
    assert (report.violations, report.liveness_misses, report.agreement_failures) == (0, 0, 0)
    # the schedules did what they are for: leaders were lost and found again
    assert report.liveness_windows >= 100
    assert report.recovery_leases_max is not None and report.recovery_leases_max <= 2.0
    assert report.first_leader_leases_max is not None and report.first_leader_leases_max <= 2.0
    assert set(report.faults) == {"crash", "heal", "partition", "restart", "slow"}
    m = report.messages
    assert min(m["lost"], m["duplicated"], m["partitioned"]) > 0
    assert report.stale_rejections > 0 and report.deposed_in_lease == 0
    assert set(report.robots) == {3, 4, 5}


def test_a_schedule_replays_identically_from_its_seed():
    a = run_schedule(7)
    b = run_schedule(7)
    assert a == b and not a.failed
    assert a.elections > 0 and sum(a.faults.values()) > 0
    assert run_schedule(8).digest != a.digest


def test_a_schedule_replays_identically_in_another_process(run_process, python_argv):
    """Nothing depends on the order of a set of strings (hash seeds differ per process)."""
    digests = []
    for hash_seed in ("1", "2"):
        env = {**os.environ, "PYTHONHASHSEED": hash_seed}
        r = run_process(
            [*python_argv, "-m", "onboard.swarm.faults", "--replay", "11", "--json"],
            env=env,
            timeout_s=60,
        )
        assert r.returncode == 0, r.stderr
        digests.append(json.loads(r.stdout)["digest"])
    assert digests[0] == digests[1] == run_schedule(11).digest


# -- the harness can fail --------------------------------------------------------------------


class WithoutMajority(Leadership):
    """Broken on purpose: one vote (its own) is a majority."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.majority = 1


class VotesTwice(Leadership):
    """Broken on purpose: forgets its vote of the term before each answer."""

    def _vote_answer(self, e, theirs):
        e.voted_for = None
        return super()._vote_answer(e, theirs)


class LeaseOutlivesPromise(Leadership):
    """Broken on purpose: keeps its lease half a lease longer than its followers
    promised, and steps down only then."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.lease_hold_ns = self.lease_ns * 3 // 2

    def _check_quorum_round(self, e, round_):
        super()._check_quorum_round(e, round_)
        if e.lease_until_ns is not None:
            e.quorum_deadline_ns = e.lease_until_ns


def test_the_harness_catches_a_protocol_without_majorities():
    report = run_schedules(10, 0, machine_factory=WithoutMajority)
    assert report.violations > 0 and not report.ok
    seed, problem = report.failing[0]
    assert "two leaders of" in problem
    again = run_schedule(seed, machine_factory=WithoutMajority)
    assert again.failed and again.problems()[0] == problem
    replay = f"(replay: onboard bench faults --replay {seed})"
    assert f"FAILED seed {seed}: {problem} {replay}" in report.text()


def test_the_harness_catches_a_robot_that_votes_twice_in_a_term():
    report = run_schedules(20, 23, robots=3, machine_factory=VotesTwice)
    assert any("two leaders of" in p for _, p in report.failing)
    assert run_schedules(20, 23, robots=3).ok  # the same schedules, the protocol as it is


def test_the_harness_catches_leases_that_outlive_the_followers_promise():
    report = run_schedules(12, 0, machine_factory=LeaseOutlivesPromise)
    assert any("hold leases of" in p for _, p in report.failing)


def test_bounds_out_of_range_are_refused():
    from onboard.errors import ConfigError

    for bad in ({"max_loss": 1.5}, {"robots": ()}, {"max_drift": 0.2}, {"min_delay_s": 0.0}):
        with pytest.raises(ConfigError):
            replace(FaultBounds(), **bad)


# -- the command -----------------------------------------------------------------------------


def test_the_command_prints_the_figures(capsys):
    assert main(["--schedules", "3", "--seed", "20"]) == 0
    out = capsys.readouterr().out
    for label in (
        "schedules",
        "violations",
        "liveness",
        "new leader",
        "agreement failures",
        "messages",
    ):
        assert any(line.startswith(label) for line in out.splitlines()), label
    assert "violations          0" in out
    assert main(["--schedules", "2", "--seed", "20", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["schedules"] == 2 and doc["violations"] == 0 and doc["failing"] == []
    assert set(doc["liveness"]) >= {"windows", "misses", "recovery_leases"}


def test_the_command_replays_one_seed_with_its_trace(capsys):
    assert main(["--replay", "20"]) == 0
    out = capsys.readouterr().out
    assert "reports obstruction-1" in out and "swarm_leader" in out and "FAULT" in out
    assert json.loads(out[out.index("\n{") :])["digest"] == run_schedule(20).digest


def test_the_command_refuses_a_bad_count(capsys):
    assert main(["--schedules", "0"]) == 2
    assert "--schedules" in capsys.readouterr().err


# -- the memory bus's carrier ----------------------------------------------------------------


class Holding:
    """A carrier that holds every delivery until told."""

    def __init__(self):
        self.held = []

    def carry(self, sender, receiver, key, deliver):
        self.held.append((sender, receiver, key, deliver))


def test_a_carrier_takes_over_the_memory_bus_deliveries():
    carrier = Holding()
    bus = MemoryBus(carrier=carrier)
    a = MemoryTransport(bus, "epuck-01", clock=ManualClock()).open()
    b = MemoryTransport(bus, "epuck-02", clock=ManualClock()).open()
    got, changes = [], []
    sub = b.subscribe(keys.all_swarm(), got.append)
    b.subscribe_liveliness(keys.all_robots(keys.Topic.ALIVE), changes.append)
    a.publish(keys.swarm_key("epuck-01", SwarmBid), SwarmBid("o", "", 0, 0.5))
    token = a.declare_token(keys.alive("epuck-01"))
    assert got == [] and changes == []  # nothing arrives but what the carrier runs
    (msg, alive) = carrier.held
    assert msg[:3] == ("epuck-01", "epuck-02", "onboard/epuck-01/swarm/bid")
    assert alive[:3] == ("epuck-01", "epuck-02", "onboard/epuck-01/alive")
    msg[3]()
    msg[3]()  # a duplicate
    alive[3]()
    assert [m.body.bid for m in got] == [0.5, 0.5]
    assert [c.alive for c in changes] == [True]
    token.close()
    assert carrier.held[-1][:3] == ("epuck-01", "epuck-02", "onboard/epuck-01/alive")
    sub.close()
    msg[3]()  # a delivery to a closed subscription does nothing
    assert len(got) == 2
