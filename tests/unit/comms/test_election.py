"""Election logic and the followers' trajectory gate, with a fake clock (no Zenoh)."""

from __future__ import annotations

import pytest

from swarmpilot.comms.election import (
    NOT_LEADER,
    OLD_SEQ,
    STALE_EPOCH,
    Candidate,
    Election,
    ElectionParams,
    TrajectoryGate,
)
from swarmpilot.errors import InputError


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> None:
        self.t += dt


P = ElectionParams(settle_s=0.5, reassert_interval_s=1.0)
GCS, V1, V2 = Candidate(0, "gcs"), Candidate(1, "1"), Candidate(1, "2")


def node(me, clock, *others):
    e = Election(me, P, clock)
    for c in others:
        e.candidate_up(c)
    return e


def test_a_lone_candidate_waits_the_settle_time_then_leads_with_epoch_1():
    clock = Clock()
    e = node(V1, clock)
    assert e.update().leader is None
    clock.advance(0.49)
    assert not e.update().is_self
    clock.advance(0.02)
    view = e.update()
    assert view.is_self and view.leader == V1 and view.epoch == 1


def test_best_priority_leads_and_equal_priorities_are_broken_by_id():
    clock = Clock()
    nodes = [node(GCS, clock, V1, V2), node(V1, clock, GCS, V2), node(V2, clock, GCS, V1)]
    clock.advance(0.6)
    views = [n.update() for n in nodes]
    assert [v.leader for v in views] == [GCS, GCS, GCS]
    assert [v.is_self for v in views] == [True, False, False]
    # Without the ground station, "1" < "2" at equal priority.
    for n in nodes[1:]:
        n.candidate_down("gcs")
    assert [n.update().leader for n in nodes[1:]] == [V1, V1]
    assert nodes[1].is_leader and not nodes[2].is_leader


def test_losing_the_leader_hands_over_at_once_with_a_higher_epoch():
    clock = Clock()
    e = node(V1, clock, GCS)
    clock.advance(1.0)
    assert e.update().leader == GCS
    e.observe_claim(5, "gcs", 0)  # the ground station leads term 5
    assert e.update().epoch == 5
    e.candidate_down("gcs")
    view = e.update()  # no settle wait: this node has been alive long
    assert view.is_self and view.epoch == 6


def test_a_late_candidate_learns_the_epoch_from_vehicle_states_before_it_may_lead():
    clock = Clock()
    e = node(GCS, clock)
    e.observe_epoch(41)  # a vehicle reports following epoch 41
    clock.advance(0.6)
    view = e.update()
    assert view.is_self and view.epoch == 42


def test_a_leader_that_claimed_too_low_reasserts_above_what_vehicles_report():
    clock = Clock()
    e = node(GCS, clock)
    clock.advance(0.6)
    assert e.update().epoch == 1
    e.observe_epoch(9)
    clock.advance(1.1)
    assert e.update().epoch == 10


def test_a_flapping_better_candidate_does_not_take_over_until_it_stays_up():
    clock = Clock()
    e = node(V1, clock)
    clock.advance(1.0)
    assert e.update().is_self
    epoch = e.epoch
    for _ in range(5):  # up 0.3 s, down 0.1 s: never settles
        e.candidate_up(GCS)
        clock.advance(0.3)
        assert e.update().is_self
        e.candidate_down("gcs")
        clock.advance(0.1)
        assert e.update().is_self
    assert e.epoch == epoch and e.terms_started == 1
    e.candidate_up(GCS)
    clock.advance(0.6)
    view = e.update()
    assert view.leader == GCS and not view.is_self


def test_a_claim_from_a_better_candidate_makes_it_leader_without_waiting():
    clock = Clock()
    e = node(V1, clock)
    clock.advance(1.0)
    assert e.update().is_self
    e.candidate_up(GCS)
    e.observe_claim(e.epoch + 1, "gcs", 0)  # it already leads in its own view
    view = e.update()
    assert view.leader == GCS and view.epoch == 2 and not view.is_self


def test_a_worse_claimer_with_a_higher_epoch_makes_the_leader_reassert_but_rate_limited():
    clock = Clock()
    e = node(GCS, clock)
    clock.advance(0.6)
    assert e.update().epoch == 1
    e.observe_claim(3, "1", 1)  # "1" did not see us and started term 3
    assert e.update().epoch == 4 and e.is_leader
    e.observe_claim(5, "1", 1)  # and again, too soon: no epoch race
    assert e.update().epoch == 4
    clock.advance(1.1)
    assert e.update().epoch == 6


def test_a_new_leader_starts_its_term_above_the_epochs_other_nodes_report():
    clock = Clock()
    e = node(V1, clock, GCS)
    clock.advance(1.0)
    e.candidate_down("gcs")
    assert e.update().epoch == 1  # it had seen no epoch yet
    assert e.start_term_above(7)  # a follower reports following epoch 7
    assert e.epoch == 8
    assert not e.start_term_above(3)  # lower reports change nothing
    assert not e.start_term_above(8, new_term=False)  # others following my own term
    assert e.epoch == 8
    assert e.start_term_above(9, new_term=False) and e.epoch == 10
    observer = node(None, clock)
    assert not observer.start_term_above(9) and observer.epoch == 0


def test_a_stale_claim_from_a_resumed_old_leader_does_not_make_it_leader_at_once():
    clock = Clock()
    e = node(V1, clock)
    clock.advance(1.0)
    e.observe_epoch(4)
    assert e.update().is_self and e.epoch == 5
    e.candidate_up(GCS)  # the old leader resumes, still publishing its old term 3
    e.observe_claim(3, "gcs", 0)
    assert e.update().is_self  # keeps leading while the returning candidate settles
    e.observe_claim(6, "gcs", 0)  # once it starts a current term, it leads
    assert e.update().leader == GCS


def test_nodes_with_the_same_events_agree_on_leader_and_epoch():
    clock = Clock()
    cands = [GCS, V1, V2]
    nodes = [node(c, clock, *[o for o in cands if o != c]) for c in cands]
    observer = node(None, clock, *cands)
    clock.advance(0.6)
    for n in nodes + [observer]:
        n.update()
    leader = next(n for n in nodes if n.is_leader)
    for n in nodes + [observer]:
        if n is not leader:
            n.observe_claim(leader.epoch, leader.me.id, leader.me.priority)
    assert {(n.update().leader, n.epoch) for n in nodes + [observer]} == {(GCS, 1)}
    # The leader dies: the survivors agree on the next one and the next epoch.
    survivors = [n for n in nodes if n is not leader] + [observer]
    for n in survivors:
        n.candidate_down("gcs")
    views = [n.update() for n in survivors]
    assert {v.leader for v in views} == {V1}
    new = next(n for n in survivors if n.is_leader)
    for n in survivors:
        n.observe_claim(new.epoch, "1", 1)
    assert {n.update().epoch for n in survivors} == {2}


def test_an_observer_never_leads():
    clock = Clock()
    e = node(None, clock)
    clock.advance(10)
    assert e.update().leader is None and not e.is_leader


def test_candidate_and_params_are_validated():
    with pytest.raises(InputError):
        Candidate(-1, "x")
    with pytest.raises(InputError):
        Candidate(0, "a/b")
    with pytest.raises(InputError):
        ElectionParams(settle_s=-1.0)


# --------------------------------------------------------------------------------------------------
def test_gate_accepts_newer_epochs_and_rejects_older_ones():
    g = TrajectoryGate(Clock())
    assert g.offer(3, 0, "gcs", 0).accepted
    assert g.offer(3, 1, "gcs", 0).accepted
    v = g.offer(2, 99, "1", 1)
    assert not v.accepted and v.reason == STALE_EPOCH
    assert g.offer(4, 0, "1", 1).accepted  # a new term, whoever leads it
    assert (g.epoch, g.leader.id) == (4, "1")
    assert not g.offer(3, 5, "gcs", 0).accepted  # the old leader's late messages
    assert g.rejected == {STALE_EPOCH: 2}


def test_gate_rejects_repeated_or_reordered_sequence_numbers():
    g = TrajectoryGate(Clock())
    assert g.offer(1, 5, "gcs", 0).accepted
    assert g.offer(1, 5, "gcs", 0).reason == OLD_SEQ
    assert g.offer(1, 4, "gcs", 0).reason == OLD_SEQ


def test_gate_resolves_a_same_epoch_tie_by_priority_then_id():
    g = TrajectoryGate(Clock())
    assert g.offer(2, 0, "2", 1).accepted
    assert g.offer(2, 0, "1", 1).accepted  # same epoch, better id
    assert g.offer(2, 9, "2", 1).reason == NOT_LEADER
    assert g.offer(2, 1, "gcs", 0).accepted  # better priority
    assert g.leader == GCS


def test_gate_reports_leader_loss_until_a_new_trajectory_is_accepted():
    g = TrajectoryGate(Clock())
    g.offer(1, 0, "gcs", 0)
    g.planner_lost("1")  # not the leader: no effect
    assert not g.leader_lost
    g.planner_lost("gcs")
    assert g.leader_lost
    assert not g.offer(1, 0, "gcs", 0).accepted and g.leader_lost
    assert g.offer(2, 0, "1", 1).accepted and not g.leader_lost
