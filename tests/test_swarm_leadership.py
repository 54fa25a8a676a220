"""The leadership state machine (onboard.swarm.leadership), robot by robot: bids and
their order, terms, stale messages, leases and their expiry, CheckQuorum, PreVote, one
vote per term, restarts from the persisted state, closing, and the wire it speaks.

The robots here talk over a small exact network (:class:`Net`): one clock for all,
every message delivered after ``delay_s`` unless a link is cut, every robot ticked each
``tick_s``; no transport, so that each rule is seen on its own. The fault-injection
harness (tests/test_swarm_faults.py) runs the same machines over the in-memory
transport under seeded faults.
"""

from __future__ import annotations

import json
from collections import Counter
from typing import Any

import pytest

from onboard.clock import ns_from_s
from onboard.messages import keys
from onboard.messages.envelope import MAX_ENVELOPE_BYTES, Envelope, decode, encode
from onboard.messages.schemas import message_info
from onboard.messages.types import (
    MAX_MAP_OBJECTS,
    ROBOT_ID_PATTERN,
    MappedObject,
    SwarmAck,
    SwarmBid,
    SwarmCampaign,
    SwarmClosed,
    SwarmHeartbeat,
    SwarmReport,
    SwarmVote,
)
from onboard.swarm.leadership import (
    ForeignSenderError,
    Leadership,
    LeadershipConfig,
    LeadershipConfigError,
    NotAMemberError,
    Obstruction,
    Persisted,
    Role,
    SwarmStateError,
    better,
    scene_digest,
)

L_S = 1.0  # the lease
IDS = ("epuck-01", "epuck-02", "epuck-03")
OB = "obstruction-1"


class Outputs:
    """What one machine sends, decides, refuses and persists."""

    def __init__(self) -> None:
        self.sent: list[tuple[str, Any]] = []
        self.decisions: list[tuple[str, int, dict[str, Any]]] = []
        self.rejected: list[tuple[str, Exception]] = []
        self.persisted: Persisted | None = None

    def publish(self, key: str, body: Any) -> None:
        self.sent.append((key, body))

    def decide(self, kind: str, t_ns: int, doc: dict[str, Any]) -> None:
        json.dumps(doc)  # a decision is recordable as JSON
        self.decisions.append((kind, t_ns, doc))

    def reject(self, key: str, t_ns: int, error: Exception) -> None:
        self.rejected.append((key, error))

    def persist(self, state: Persisted) -> None:
        self.persisted = state

    def kinds(self, kind: str) -> list[dict[str, Any]]:
        return [d for k, _, d in self.decisions if k == kind]


class Net:
    """Robots on one exact network: ``run(seconds)`` moves time in ``tick_s`` steps,
    delivering each message ``delay_s`` after it was sent to every robot whose link to
    the sender is not cut, and ticking every robot that is up."""

    def __init__(
        self,
        bids: dict[str, float],
        *,
        ids: tuple[str, ...] = IDS,
        delay_s: float = 0.005,
        tick_s: float = 0.01,
        start_s: float = 10.0,
    ) -> None:
        self.ids = ids
        self.bids = bids
        self.now = ns_from_s(start_s)
        self.delay = ns_from_s(delay_s)
        self.tick = ns_from_s(tick_s)
        self.out: dict[str, Outputs] = {}
        self.robots: dict[str, Leadership] = {}
        self.cut: set[frozenset[str]] = set()
        self.down: set[str] = set()
        self.queue: list[tuple[int, int, str, str, Envelope]] = []
        self.published: dict[str, list[Any]] = {r: [] for r in ids}
        self.seq = Counter()
        self.n = 0
        for r in ids:
            self.start(r)

    def config(self, robot: str) -> LeadershipConfig:
        return LeadershipConfig.for_lease(robot, self.ids, L_S)

    def start(self, robot: str, restored: Persisted | None = None) -> Leadership:
        out = Outputs()
        self.out[robot] = out
        m = Leadership(
            self.config(robot),
            out,
            lambda ob, r=robot: self.bids.get(r, 0.0),
            now_ns=self.now,
            restored=restored,
        )
        self.robots[robot] = m
        self.down.discard(robot)
        self._collect(robot)
        return m

    def crash(self, robot: str) -> Persisted | None:
        self.down.add(robot)
        return self.out[robot].persisted

    def isolate(self, robot: str) -> None:
        for other in self.ids:
            if other != robot:
                self.cut.add(frozenset((robot, other)))

    def heal(self) -> None:
        self.cut.clear()

    def _collect(self, robot: str) -> None:
        out = self.out[robot]
        for key, body in out.sent:
            self.published[robot].append(body)
            env = Envelope(robot, self.seq[key], self.now, body)
            self.seq[key] += 1
            decode(encode(env))  # what goes out is what the wire accepts
            for other in self.ids:
                if other != robot:
                    self.n += 1
                    self.queue.append((self.now + self.delay, self.n, other, key, env))
        out.sent.clear()

    def deliver(self, robot: str, key: str, env: Envelope) -> None:
        self.robots[robot].on_message(key, env, self.now)
        self._collect(robot)

    def run(self, seconds: float) -> None:
        end = self.now + ns_from_s(seconds)
        while self.now < end:
            self.now += self.tick
            due = sorted(q for q in self.queue if q[0] <= self.now)
            self.queue = [q for q in self.queue if q[0] > self.now]
            for _, _, to, key, env in due:
                if to in self.down or frozenset((to, env.sender)) in self.cut:
                    continue
                self.deliver(to, key, env)
            for r in self.ids:
                if r not in self.down:
                    self.robots[r].on_tick(self.now)
                    self._collect(r)

    def leaders(self) -> dict[str, tuple[str, int]]:
        """robot -> (its known leader, its term), robots that are up."""
        out = {}
        for r in self.ids:
            if r not in self.down:
                v = self.robots[r].view(OB)
                out[r] = (v.leader, v.term) if v else (None, 0)
        return out

    def report(self, robot: str) -> None:
        self.robots[robot].report(OB, (), self.now)
        self._collect(robot)


def _elected(net: Net) -> list[dict[str, Any]]:
    return [d for r in net.ids for d in net.out[r].kinds("swarm_leader") if d["how"] == "elected"]


# -- bids and their order -------------------------------------------------------------------


def test_every_robot_that_hears_a_report_bids_and_the_highest_bid_leads():
    net = Net({"epuck-01": 0.2, "epuck-02": 0.9, "epuck-03": 0.5})
    net.run(1.1)  # the lease after start, in which a robot stands for nothing
    net.report("epuck-01")
    net.run(0.5)
    for r in IDS:
        own = [d for d in net.out[r].kinds("swarm_bid") if d["robot"] == r]
        assert len(own) == 1 and own[0]["bid"] == net.bids[r]
        heard = {d["robot"] for d in net.out[r].kinds("swarm_bid")}
        assert heard == set(IDS)
    assert net.leaders() == dict.fromkeys(IDS, ("epuck-02", 1))
    assert net.robots["epuck-02"].view(OB).role is Role.LEADER
    assert net.robots["epuck-02"].holds_lease(OB, net.now)
    assert [d["leader"] for d in _elected(net)] == ["epuck-02"]
    reports = net.out["epuck-03"].kinds("swarm_report")
    assert reports[0]["reporter"] == "epuck-01" and reports[0]["digest"] == scene_digest(())


def test_equal_bids_are_won_by_the_lower_robot_id():
    assert better((0.5, "epuck-01"), (0.5, "epuck-02"))
    assert not better((0.5, "epuck-02"), (0.5, "epuck-01"))
    assert better((0.6, "epuck-09"), (0.5, "epuck-01"))
    assert not better((0.5, "epuck-01"), (0.5, "epuck-01"))
    net = Net(dict.fromkeys(IDS, 0.7))
    net.run(1.1)
    net.report("epuck-03")
    net.run(0.5)
    assert net.leaders() == dict.fromkeys(IDS, ("epuck-01", 1))


def test_a_robot_with_a_higher_bid_refuses_its_vote_to_a_lower_one():
    net = Net({"epuck-01": 0.2, "epuck-02": 0.9, "epuck-03": 0.5})
    net.run(1.1)
    m = net.robots["epuck-02"]
    m.on_message(
        keys.swarm_key("epuck-01", SwarmCampaign),
        Envelope("epuck-01", 0, net.now, SwarmCampaign(OB, "", 1, True, 0.2)),
        net.now,
    )
    (vote,) = [b for _, b in net.out["epuck-02"].sent if isinstance(b, SwarmVote)]
    assert not vote.granted and vote.prevote
    assert net.out["epuck-02"].kinds("swarm_vote")[0]["why"] == "its own bid ranks higher"


def test_a_single_robot_leads_alone():
    net = Net({"solo": 0.3}, ids=("solo",))
    net.run(1.1)
    net.report("solo")
    net.run(0.3)
    assert net.leaders() == {"solo": ("solo", 1)}
    assert net.robots["solo"].holds_lease(OB, net.now)


# -- terms, leases, loss of the leader ------------------------------------------------------


def _settled(bids: dict[str, float] | None = None, tick_s: float = 0.01) -> Net:
    net = Net(bids or {"epuck-01": 0.2, "epuck-02": 0.9, "epuck-03": 0.5}, tick_s=tick_s)
    net.run(1.1)
    net.report("epuck-01")
    net.run(0.5)
    return net


def test_the_loss_of_the_leader_starts_a_new_term_led_by_the_next_best_bid():
    net = _settled()
    lost_at = net.now
    net.crash("epuck-02")
    t = 0.0
    while net.leaders()["epuck-01"] != ("epuck-03", 2):
        net.run(0.01)
        t += 0.01
        assert t < 2 * L_S, "no new leader within two leases"
    assert t > L_S * 0.9  # the followers waited out the lease they promised
    net.run(0.2)
    assert net.leaders() == {"epuck-01": ("epuck-03", 2), "epuck-03": ("epuck-03", 2)}
    lost = net.out["epuck-01"].kinds("swarm_leader_lost")
    assert lost[0]["leader"] == "epuck-02" and lost[0]["why"] == "no heartbeat for a lease"
    assert net.now - lost_at < ns_from_s(2 * L_S)


def test_a_follower_forgets_a_leader_silent_for_a_lease_and_bids_again():
    net = _settled()
    net.isolate("epuck-03")
    net.run(L_S - 0.25)  # the last heartbeat came at most a heartbeat period before
    assert net.robots["epuck-03"].view(OB).leader == "epuck-02"
    net.published["epuck-03"].clear()
    net.run(0.3)
    v = net.robots["epuck-03"].view(OB)
    assert v.leader is None and v.term == 1
    assert net.out["epuck-03"].kinds("swarm_leader_lost")
    # it bids again at once, and every heartbeat period while it knows no leader
    assert any(isinstance(b, SwarmBid) for b in net.published["epuck-03"])


def test_stale_messages_are_rejected_counted_and_recorded():
    net = _settled()
    net.crash("epuck-02")
    net.run(2 * L_S)
    assert net.leaders()["epuck-01"][1] == 2
    m = net.robots["epuck-01"]
    out = net.out["epuck-01"]
    out.sent.clear()
    old = SwarmHeartbeat(OB, "", 1, 99, 0.9)  # the old leader's, delivered late
    m.on_message(keys.swarm_key("epuck-02", old), Envelope("epuck-02", 7, 0, old), net.now)
    assert m.counts["stale"] == 1
    (stale,) = out.kinds("swarm_stale")
    assert stale == {
        "obstruction": OB,
        "key": "onboard/epuck-02/swarm/heartbeat",
        "sender": "epuck-02",
        "term": 1,
        "current_term": 2,
    }
    assert not out.sent  # not acknowledged
    assert m.view(OB).leader == "epuck-03"
    ack = SwarmAck(OB, 1, "epuck-02", 3, 0.5)
    m.on_message(keys.swarm_key("epuck-03", ack), Envelope("epuck-03", 8, 0, ack), net.now)
    assert m.counts["stale"] == 2


def test_a_leader_that_loses_its_majority_steps_down_within_a_lease():
    net = _settled()
    leader = net.robots["epuck-02"]
    net.isolate("epuck-02")
    cut_at = net.now
    while leader.view(OB).role is Role.LEADER:
        net.run(0.01)
        assert net.now - cut_at <= ns_from_s(L_S + 0.25), "CheckQuorum did not step it down"
    (down,) = net.out["epuck-02"].kinds("swarm_step_down")
    assert down["why"] == "no majority acknowledged its heartbeats within a lease"
    # it held its lease only until before the followers' promise ran out
    assert not leader.holds_lease(OB, net.now)


def test_a_leader_holds_its_lease_only_while_a_majority_acknowledges_it():
    net = _settled(tick_s=0.001)
    leader = net.robots["epuck-02"]
    assert leader.holds_lease(OB, net.now)
    net.isolate("epuck-02")
    while leader.holds_lease(OB, net.now):
        net.run(0.001)
    lease_end = net.now
    assert leader.view(OB).role is Role.LEADER
    while leader.view(OB).role is Role.LEADER:
        net.run(0.001)
    # the lease is (1 - ρ)/(1 + ρ) of the lease a leader steps down after
    rho = net.config("epuck-02").max_drift
    assert net.now - lease_end == pytest.approx(ns_from_s(L_S * 2 * rho / (1 + rho)), abs=2e6)


def test_prevote_keeps_a_cut_off_robot_from_disturbing_a_working_leader():
    net = _settled()
    net.isolate("epuck-01")
    net.run(5 * L_S)
    cut = net.robots["epuck-01"]
    assert cut.view(OB).term == 1  # no term raised without a majority of pre-votes
    assert net.out["epuck-01"].kinds("swarm_campaign")  # it did try
    assert net.robots["epuck-02"].view(OB).role is Role.LEADER
    # its pre-vote requests, should they reach robots that hear their leader, are refused
    (req,) = {b for b in net.published["epuck-01"] if isinstance(b, SwarmCampaign)}
    assert req.prevote and req.term == 2
    key = keys.swarm_key("epuck-01", req)
    for voter, why in (("epuck-03", "it hears leader epuck-02"), ("epuck-02", "it leads")):
        net.deliver(voter, key, Envelope("epuck-01", 0, net.now, req))
        assert net.out[voter].kinds("swarm_vote")[-1]["why"] == why
        assert net.robots[voter].view(OB).term == 1
    net.heal()
    net.run(0.5)
    assert net.leaders() == dict.fromkeys(IDS, ("epuck-02", 1))
    assert not any(d["role"] == "leader" for d in net.out["epuck-02"].kinds("swarm_step_down"))


def test_a_prevote_changes_no_one_s_term_or_vote():
    net = Net({"epuck-01": 0.9, "epuck-02": 0.2, "epuck-03": 0.5})
    net.run(1.1)
    m = net.robots["epuck-02"]
    req = SwarmCampaign(OB, "", 5, True, 0.9)
    m.on_message(keys.swarm_key("epuck-01", req), Envelope("epuck-01", 0, 0, req), net.now)
    (vote,) = [b for _, b in net.out["epuck-02"].sent if isinstance(b, SwarmVote)]
    assert vote.granted and vote.prevote and vote.voter_term == 0
    assert m.view(OB).term == 0
    assert m.persisted().elections[0].voted_for == ""


def test_a_robot_grants_one_vote_per_term():
    net = Net({"epuck-01": 0.9, "epuck-02": 0.1, "epuck-03": 0.8})
    net.run(1.1)
    m = net.robots["epuck-02"]
    out = net.out["epuck-02"]
    for sender, bid in (("epuck-03", 0.8), ("epuck-01", 0.9), ("epuck-03", 0.8)):
        req = SwarmCampaign(OB, "", 1, False, bid)
        m.on_message(keys.swarm_key(sender, req), Envelope(sender, 0, 0, req), net.now)
    votes = [(b.candidate, b.granted) for _, b in out.sent if isinstance(b, SwarmVote)]
    assert votes == [("epuck-03", True), ("epuck-01", False), ("epuck-03", True)]
    assert out.persisted is not None and out.persisted.elections[0].voted_for == "epuck-03"
    assert out.kinds("swarm_vote")[1]["why"] == "it voted for epuck-03 in this term"


def test_a_restarted_robot_keeps_its_term_and_vote_and_waits_a_lease_before_voting():
    net = _settled()
    state = net.crash("epuck-03")
    assert state is not None
    (record,) = state.elections
    assert (record.term, record.voted_for) == (1, "epuck-02")
    restored = Persisted.from_dict(json.loads(json.dumps(state.to_dict())))
    assert restored == state
    m = net.start("epuck-03", restored)
    net.run(0.02)
    assert m.view(OB).term == 1  # taken up again on the first tick, with its bid
    out = net.out["epuck-03"]
    out.sent.clear()
    # another candidate of term 1: it voted in term 1 already
    req = SwarmCampaign(OB, "", 1, False, 0.95)
    m.on_message(keys.swarm_key("epuck-01", req), Envelope("epuck-01", 0, 0, req), net.now)
    assert out.kinds("swarm_vote")[-1]["why"] == "it voted for epuck-02 in this term"
    # a pre-vote within its first lease: it may have promised a lease before it crashed
    req = SwarmCampaign(OB, "", 2, True, 0.95)
    m.on_message(keys.swarm_key("epuck-01", req), Envelope("epuck-01", 1, 0, req), net.now)
    assert out.kinds("swarm_vote")[-1]["why"] == "it promised a lease"
    assert m.quiet(net.now) and not m.quiet(net.now + ns_from_s(L_S))
    # and it follows the working leader again
    net.run(0.5)
    assert net.leaders() == dict.fromkeys(IDS, ("epuck-02", 1))


def test_a_restarted_swarm_takes_its_obstructions_up_again():
    net = _settled()
    states = {r: net.crash(r) for r in IDS}
    for r in IDS:
        net.start(r, states[r])
    net.run(3 * L_S)
    leaders = net.leaders()
    assert len(set(leaders.values())) == 1
    leader, term = leaders["epuck-01"]
    assert leader == "epuck-02" and term == 2  # a new election, by the best bid again


def test_liveliness_loss_of_the_leader_starts_the_bids_but_not_the_votes():
    net = _settled()
    m = net.robots["epuck-01"]
    m.on_liveliness("epuck-02", False, net.now)
    assert m.view(OB).leader is None
    assert net.out["epuck-01"].kinds("swarm_leader_lost")[-1]["why"] == (
        "its liveliness token went away"
    )
    req = SwarmCampaign(OB, "", 2, True, 0.95)
    m.on_message(keys.swarm_key("epuck-03", req), Envelope("epuck-03", 0, 0, req), net.now)
    assert net.out["epuck-01"].kinds("swarm_vote")[-1]["why"] == "it promised a lease"


# -- refusals, closing, state ---------------------------------------------------------------


def test_messages_on_another_robot_s_key_or_from_a_stranger_are_refused():
    net = Net({"epuck-01": 0.5})
    m = net.robots["epuck-01"]
    bid = SwarmBid(OB, "", 0, 0.5)
    m.on_message(keys.swarm_key("epuck-02", bid), Envelope("epuck-03", 0, 0, bid), net.now)
    m.on_message(keys.swarm_key("intruder", bid), Envelope("intruder", 0, 0, bid), net.now)
    m.on_message(keys.status("epuck-02"), Envelope("epuck-02", 0, 0, bid), net.now)
    errors = [type(e) for _, e in net.out["epuck-01"].rejected]
    assert errors[:2] == [ForeignSenderError, NotAMemberError] and len(errors) == 3
    assert m.view(OB) is None and m.counts["rejected"] == 3


def test_closing_an_obstruction_ends_its_election_everywhere():
    net = _settled()
    net.robots["epuck-02"].close(OB, net.now)
    net._collect("epuck-02")
    net.run(0.1)
    for r in IDS:
        assert net.robots[r].view(OB) is None and OB in net.robots[r].closed
        assert net.out[r].persisted.closed == (OB,)
    # a robot that missed it is told again when it talks of it (once a heartbeat period)
    net.run(0.2)
    m = net.robots["epuck-01"]
    late = SwarmBid(OB, "", 1, 0.5)
    m.on_message(keys.swarm_key("epuck-03", late), Envelope("epuck-03", 0, 0, late), net.now)
    assert any(isinstance(b, SwarmClosed) for _, b in net.out["epuck-01"].sent)
    with pytest.raises(SwarmStateError, match="closed"):
        m.report(OB, (), net.now)


def test_persisted_state_round_trips_and_a_bad_file_is_refused_naming_the_field():
    obj = MappedObject("box", "cube", (0.1, 0.2, 0.03), (0.0, 0.0, 0.0, 1.0), (0.0,) * 36)
    net = Net({"epuck-01": 0.5})
    m = net.robots["epuck-01"]
    m.report(OB, (obj,), net.now)
    state = m.persisted()
    doc = json.loads(json.dumps(state.to_dict()))
    assert Persisted.from_dict(doc) == state
    assert state.elections[0].obstruction.objects == (obj,)
    bad = json.loads(json.dumps(doc))
    bad["elections"][0]["term"] = -1
    with pytest.raises(SwarmStateError, match=r"elections\[0\]\.term"):
        Persisted.from_dict(bad)
    bad = json.loads(json.dumps(doc))
    bad["elections"][0]["objects"][0]["position_m"][0] = 1e9
    with pytest.raises(SwarmStateError, match=r"objects\[0\]\.position_m\[0\]"):
        Persisted.from_dict(bad)
    with pytest.raises(SwarmStateError, match="robot_id"):
        Persisted.from_dict({**doc, "robot_id": "Not An Id"})
    with pytest.raises(SwarmStateError, match="not epuck-02's"):
        Leadership(
            LeadershipConfig("epuck-02", ("epuck-01", "epuck-02")),
            Outputs(),
            lambda ob: 0.0,
            now_ns=0,
            restored=state,
        )


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"members": ()}, "members"),
        ({"members": ("epuck-01", "epuck-01")}, "members"),
        ({"members": ("Epuck",)}, "members"),
        ({"robot_id": "epuck-09"}, "robot_id"),
        ({"lease_s": 0.0}, "lease_s"),
        ({"heartbeat_s": 0.5}, "heartbeat_s"),
        ({"retry_s": 0.9}, "retry_s"),
        ({"max_drift": 0.5}, "max_drift"),
        ({"stagger_s": float("nan")}, "stagger_s"),
    ],
)
def test_an_invalid_configuration_is_refused_naming_the_field(kwargs, field):
    base = {"robot_id": "epuck-01", "members": ("epuck-01", "epuck-02")}
    with pytest.raises(LeadershipConfigError, match=f"swarm.{field}"):
        LeadershipConfig(**{**base, **kwargs})


def test_a_bid_outside_0_1_is_refused():
    m = Leadership(LeadershipConfig("a", ("a",)), Outputs(), lambda ob: 1.5, now_ns=0)
    with pytest.raises(SwarmStateError, match="not a recall quality"):
        m.report(OB, (), 0)


def test_bid_for_is_given_the_reported_obstruction():
    seen: list[Obstruction] = []
    obj = MappedObject("box", "cube", (0.1, 0.2, 0.03), (0.0, 0.0, 0.0, 1.0), (0.0,) * 36)
    net = Net({"epuck-01": 0.5})
    net.robots["epuck-02"]._bid_for = lambda ob: seen.append(ob) or 0.4
    net.robots["epuck-01"].report(OB, (obj,), net.now)
    net._collect("epuck-01")
    net.run(0.05)
    assert seen == [Obstruction(OB, scene_digest((obj,)), "epuck-01", (obj,))]


# -- the wire -------------------------------------------------------------------------------


SWARM_TYPES = (
    SwarmReport,
    SwarmBid,
    SwarmCampaign,
    SwarmVote,
    SwarmHeartbeat,
    SwarmAck,
    SwarmClosed,
)


def test_swarm_keys_are_per_robot_and_each_carries_its_one_message_type():
    for cls in SWARM_TYPES:
        key = keys.swarm_key("epuck-04", cls)
        parsed = keys.parse(key)
        assert parsed.robot_id == "epuck-04" and parsed.spec.message is cls
        assert keys.message_type_of(key) is cls
        assert keys.matches(keys.all_swarm(), key)
        assert parsed.spec.publisher == "the robot's daemon"
    assert keys.swarm_key("e1", SwarmHeartbeat) == "onboard/e1/swarm/heartbeat"
    assert not keys.matches(keys.all_swarm(), keys.status("e1"))
    assert {message_info(c).name for c in SWARM_TYPES} == {
        f"onboard.{c.__name__}" for c in SWARM_TYPES
    }


def test_robot_ids_in_message_bodies_follow_the_key_id_pattern():
    assert ROBOT_ID_PATTERN == keys.ID_PATTERN


def test_swarm_messages_refuse_out_of_range_fields():
    from onboard.messages.errors import ValidationError

    for bad in (
        SwarmBid(OB, "", 0, 1.5),
        SwarmBid(OB, "", -1, 0.5),
        SwarmBid(OB, "ABC", 0, 0.5),
        SwarmBid("bad id!", "", 0, 0.5),
        SwarmBid(OB, "", 0, float("nan")),
        SwarmVote(OB, 1, "Not An Id", True, True, 1, 0.5),
        SwarmAck(OB, 1, "", 1, 0.5),
    ):
        with pytest.raises(ValidationError):
            encode(Envelope("epuck-01", 0, 0, bad))


def test_the_largest_report_fits_one_envelope():
    obj = MappedObject(
        "o" * 64, "c" * 128, (-99.5, 99.5, 1.5), (0.5, -0.5, 0.5, -0.5), (-123456.789,) * 36
    )
    report = SwarmReport("x" * 64, "f" * 64, (obj,) * MAX_MAP_OBJECTS)
    data = encode(Envelope("s" * 32, 2**63 - 1, 2**63 - 1, report))
    assert len(data) < MAX_ENVELOPE_BYTES
    assert decode(data).body == report


def test_a_repeated_or_late_heartbeat_renews_nothing():
    net = _settled()
    m = net.robots["epuck-03"]
    e_round = m._elections[OB].heard_round
    out = net.out["epuck-03"]
    out.sent.clear()
    contact = m._elections[OB].leader_contact_ns
    late = SwarmHeartbeat(OB, "", 1, e_round, 0.9)  # the latest round again: a duplicate
    key = keys.swarm_key("epuck-02", late)
    m.on_message(key, Envelope("epuck-02", 0, 0, late), net.now + 1000)
    older = SwarmHeartbeat(OB, "", 1, e_round - 1, 0.9)  # held back on the way
    m.on_message(key, Envelope("epuck-02", 1, 0, older), net.now + 2000)
    assert out.sent == [] and m._elections[OB].leader_contact_ns == contact
    newer = SwarmHeartbeat(OB, "", 1, e_round + 1, 0.9)
    m.on_message(key, Envelope("epuck-02", 2, 0, newer), net.now + 3000)
    assert [type(b) for _, b in out.sent] == [SwarmAck]
    assert m._elections[OB].leader_contact_ns == net.now + 3000
