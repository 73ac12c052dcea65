"""Real Zenoh sessions in separate processes on 127.0.0.1 (multicast off, fixed endpoints)."""

from __future__ import annotations

import signal
import threading
import time

from swarmpilot.comms import codec
from swarmpilot.comms.election_node import TrajectoryFollower
from swarmpilot.comms.session import Membership


def wait_until(pred, timeout: float = 10.0, period: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(period)
    return pred()


def test_vehicle_states_from_another_process_arrive_decoded(swarm):
    hub, sw = swarm
    s = hub()
    got = []
    s.subscribe_states(got.append)
    sw.start("vehicle", "3")
    assert wait_until(lambda: len(got) >= 5)
    assert {m.id for m in got} == {3}
    assert got[-1].pos_map_m == (3.0, 2.0, 1.5) and got[-1].lifecycle == "ready"
    assert s.counters.total_dropped == 0
    assert s.counters.accepted()["vs"] >= 5


def test_bad_samples_over_zenoh_are_dropped_and_counted_per_reason(swarm):
    hub, sw = swarm
    s = hub(roster={"1", "2", "gcs"})
    got = []
    s.subscribe_states(got.append)
    junk = sw.start("junk", "gcs")
    assert junk.wait_for("ready")["sent"] == 7
    assert wait_until(lambda: len(got) == 1 and s.counters.total_dropped == 6)
    assert got[0].id == 1
    assert s.counters.by_reason() == {codec.MALFORMED: 1, codec.VERSION: 1, codec.KEY_MISMATCH: 1,
                                      codec.UNKNOWN_SENDER: 1, codec.OVERSIZED: 1, codec.INVALID: 1}


def test_a_late_joiner_gets_the_whole_map_from_a_snapshot(swarm):
    hub, sw = swarm
    s = hub()
    live = s.join_map(serve=False)  # subscribed before: sees puts and the delete
    mapper = sw.start("mapper", "2", count=3)
    assert mapper.wait_for("ready")["obstacles"] == ["ob1", "ob2"]
    late = sw.start("late_joiner", "4")  # started after every put and delete
    assert late.wait_for("ready")["obstacles"] == ["ob1", "ob2"]
    assert wait_until(lambda: [o.id for o in live.obstacles()] == ["ob1", "ob2"])
    snap = s.fetch_map()
    assert [o.id for o in snap.obstacles()] == ["ob1", "ob2"]
    assert [r.id for r in snap.snapshot()[1]] == ["ob0"]  # the removal travels as a tombstone


def test_commands_are_acknowledged_by_each_targeted_vehicle(swarm):
    hub, sw = swarm
    s = hub()
    v1, v2 = sw.start("vehicle", "1"), sw.start("vehicle", "2")
    acks = s.send_command("hold", "all", timeout_s=2.0)
    assert [(a.vehicle_id, a.result) for a in acks] == [(1, "accepted"), (2, "accepted")]
    acks = s.send_command("land", 2, timeout_s=2.0)
    assert [(a.vehicle_id, a.result) for a in acks] == [(2, "accepted")]
    acks = s.send_command("start", 1, timeout_s=2.0)
    assert [(a.vehicle_id, a.result, a.reason) for a in acks] == [(1, "rejected", "no mission")]
    # A retry with the same request id is answered with the first ack, not executed twice.
    first = s.send_command("abort", 1, timeout_s=2.0, request_id="retry1")
    again = s.send_command("abort", 1, timeout_s=2.0, request_id="retry1")
    assert first == again and len(first) == 1
    assert len([e for e in v1.events if e["ev"] == "command" and e["request_id"] == "retry1"]) == 1
    assert len([e for e in v2.events if e["ev"] == "command"]) == 2  # hold (all) and land


def test_membership_follows_liveliness_tokens_of_processes(swarm):
    hub, sw = swarm
    s = hub()
    members = Membership().attach(s)
    v1, v2 = sw.start("vehicle", "1"), sw.start("vehicle", "2")
    assert wait_until(lambda: members.vehicles() == [1, 2])
    v2.kill(signal.SIGKILL)
    assert wait_until(lambda: members.vehicles() == [1], timeout=5.0)
    v1.stop()  # a clean close undeclares the token too
    assert wait_until(lambda: members.vehicles() == [], timeout=5.0)


def _follow(s):
    received = []
    lock = threading.Lock()

    def on_traj(tr):
        with lock:
            received.append((time.time(), tr.epoch, tr.planner_id))

    follower = TrajectoryFollower(s, on_traj).start()
    return follower, received


def test_sigkill_of_the_leader_hands_over_to_the_next_candidate_with_a_higher_epoch(swarm, record_property):
    hub, sw = swarm
    s = hub("obs")
    follower, received = _follow(s)
    gcs = sw.start("candidate", "gcs", priority=0)
    sw.start("candidate", "1", priority=1)
    sw.start("candidate", "2", priority=2)
    assert wait_until(lambda: follower.leader_id == "gcs" and len(received) >= 5, timeout=10.0)
    old_epoch = follower.epoch
    t_kill = gcs.kill(signal.SIGKILL)
    assert wait_until(lambda: follower.leader_id == "1", timeout=10.0)
    t_new, epoch, planner = next(r for r in received if r[2] == "1")
    failover_s = t_new - t_kill
    record_property("failover_sigkill_s", failover_s)
    print(f"failover after SIGKILL of the leader: {failover_s * 1000:.0f} ms (epoch {old_epoch} -> {epoch})")
    assert epoch > old_epoch
    assert failover_s < 5.0  # functional bound; the figure itself is reported by bench/comms_latency.py
    assert not follower.leader_lost
    assert all(r[2] != "gcs" for r in received if r[0] > t_new)


def test_a_hung_leader_is_replaced_after_the_lease_and_retakes_with_a_newer_epoch(swarm, record_property):
    hub, sw = swarm
    s = hub("obs")
    follower, received = _follow(s)
    gcs = sw.start("candidate", "gcs", priority=0)
    c1 = sw.start("candidate", "1", priority=1)
    assert wait_until(lambda: follower.leader_id == "gcs" and len(received) >= 3, timeout=10.0)
    first_epoch = follower.epoch
    t_stop = gcs.kill(signal.SIGSTOP)  # hung: its TCP links stay open, only the lease notices
    assert wait_until(lambda: follower.leader_id == "1", timeout=10.0), (c1.events, follower.gate.rejected,
                                                                        received[-3:], t_stop)
    t_new, second_epoch, _ = next(r for r in received if r[2] == "1")
    record_property("failover_hung_s", t_new - t_stop)
    print(f"failover after SIGSTOP of the leader (lease 1 s): {(t_new - t_stop) * 1000:.0f} ms")
    assert second_epoch > first_epoch
    gcs.popen.send_signal(signal.SIGCONT)  # it comes back, ranks better, and must start a newer term
    assert wait_until(lambda: follower.leader_id == "gcs" and follower.epoch > second_epoch, timeout=10.0)
    # Whatever the old leader had queued for its first term was refused, never followed again.
    late_old = [r for r in received if r[2] == "gcs" and r[1] == first_epoch and r[0] > t_new]
    assert late_old == []
