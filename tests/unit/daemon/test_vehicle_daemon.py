"""The vehicle daemon with a fake bridge, session and clock: lifecycle, commands, following, holds, stop."""

import json

import pytest

from swarmpilot.comms.messages import Command, LeaderTrajectory, Obstacle
from swarmpilot.daemon.flightlog import FlightLog, read_flight_log
from swarmpilot.daemon.lifecycle import State
from swarmpilot.daemon.perception import UdpPerception
from swarmpilot.daemon.vehicle import VehicleDaemon, Worker, column_blocked
from swarmpilot.formation import LeaderSegment
from swarmpilot.formation import LeaderTrajectory as FTraj

from .fakes import SHAPE, T0, Clock, FakeBridge, FakeGate, FakeSession, mission_msg, vehicle_config


def make(tmp_path=None, **follower):
    clk = Clock()
    bridge, session, gate = FakeBridge(clk), FakeSession(), FakeGate()
    flog = FlightLog(tmp_path, "1", clk).open() if tmp_path is not None else None
    d = VehicleDaemon(vehicle_config(**follower), bridge=bridge, session=session, clock=clk,
                      worker=Worker(synchronous=True), flightlog=flog)
    d.start(gate=gate)
    return d, clk, bridge, session, gate


class HeldJob(Worker):
    """Runs every job at once except the named one, which the test runs when it says so."""

    def __init__(self, name: str):
        super().__init__(synchronous=True)
        self.name, self.held = name, []

    def submit(self, name, job):
        if name == self.name:
            self.held.append(job)
        else:
            super().submit(name, job)


def run(d, clk, seconds, dt=0.04):
    for _ in range(int(round(seconds / dt))):
        clk.t += dt
        d.tick()


def fly(d, clk, seconds, msg, every_s=0.32, dt=0.04):
    """Run while a planner republishes `msg` (the same plan, a newer seq) every `every_s`."""
    k = 0
    for i in range(int(round(seconds / dt))):
        if i % int(round(every_s / dt)) == 0:
            k += 1
            d._on_trajectory(msg.__class__(**{**{f: getattr(msg, f) for f in msg.__struct_fields__},
                                              "seq": msg.seq + k}))
        clk.t += dt
        d.tick()


def command(d, kind, n=[0]):  # noqa: B006 - a request counter
    n[0] += 1
    return d.session.cb["command"](Command(kind=kind, target="1", request_id=f"r{n[0]}", issuer="gcs",
                                           t_s=d.clock()))


def traj(segments, t0=T0, seq=0, epoch=1):
    ft = FTraj(t0, (2.0, 1.0, 1.2), 0.0, tuple(LeaderSegment(*s) for s in segments))
    return LeaderTrajectory.from_formation(ft, SHAPE, epoch=epoch, seq=seq, planner_id="p",
                                           planner_priority=1, dt_s=0.1)


def to_mission(d, clk):
    d.session.cb["mission"](mission_msg())
    run(d, clk, 0.1)
    assert command(d, "takeoff").accepted
    run(d, clk, 0.2)
    assert d.lifecycle.state is State.FORMATION
    assert command(d, "start").accepted
    run(d, clk, 0.1)


def test_link_and_preflight_lead_to_ready_and_takeoff_needs_a_mission():
    d, clk, bridge, session, _ = make()
    run(d, clk, 0.1)
    assert d.lifecycle.state is State.READY
    assert bridge.calls[:2] == ["connect", "preflight"]
    ack = command(d, "takeoff")
    assert ack.result == "rejected" and ack.reason == "no mission yet (the slot height comes from it)"
    ack = command(d, "start")
    assert ack.result == "rejected" and ack.reason == "start is not accepted in state ready"
    assert session.states[-1].lifecycle == "ready"


def test_takeoff_climbs_to_the_slot_height_then_holds_the_slot_until_start():
    d, clk, bridge, session, _ = make()
    d.session.cb["mission"](mission_msg())
    run(d, clk, 0.1)
    assert command(d, "takeoff").accepted
    run(d, clk, 0.2)
    assert "takeoff 1.20" in bridge.calls  # slot z = leader 1.2 + h 0.0, from the ground
    assert d.lifecycle.state is State.FORMATION
    assert bridge.setpoints[-1].pos_map_m == pytest.approx((1.5, 1.4, 1.2))
    assert bridge.setpoints[-1].vel_map_m_s == (0.0, 0.0, 0.0)
    assert session.states[-1].lifecycle == "formation" and session.states[-1].armed


def test_start_is_refused_in_formation_until_the_vehicle_is_at_its_slot():
    d, clk, bridge, session, _ = make()
    d.session.cb["mission"](mission_msg())
    run(d, clk, 0.1)
    assert command(d, "takeoff").accepted
    bridge.follow = False  # the vehicle does not get there: it hangs 0.6 m off its slot
    bridge.move_to_map((2.1, 1.4, 1.2))
    run(d, clk, 0.2)
    assert d.lifecycle.state is State.FORMATION
    ack = command(d, "start")
    assert ack.result == "rejected" and ack.reason.startswith("not at its slot yet (")
    assert 0.55 <= float(ack.reason.split("(")[1].split(" m away")[0]) <= 0.75
    bridge.move_to_map((1.55, 1.4, 1.2))  # now 0.05 m off
    run(d, clk, 0.1)
    assert command(d, "start").accepted


def test_a_takeoff_that_fails_on_the_ground_is_retried_once_then_it_lands():
    d, clk, bridge, _, _ = make()
    d.takeoff_retry_s = 0.0
    bridge.fail_once.add("takeoff 1.20")
    d.session.cb["mission"](mission_msg())
    run(d, clk, 0.1)
    assert d.in_critical_sequence()  # ready: on the ground, waiting for takeoff
    command(d, "takeoff")
    run(d, clk, 0.2)
    assert d.lifecycle.state is State.FORMATION and bridge.calls.count("takeoff 1.20") == 2
    assert not d.in_critical_sequence()
    d2, clk2, bridge2, _, _ = make()
    d2.takeoff_retry_s = 0.0
    bridge2.fail.add("takeoff 1.20")
    d2.session.cb["mission"](mission_msg())
    run(d2, clk2, 0.1)
    command(d2, "takeoff")
    run(d2, clk2, 0.2)
    assert bridge2.calls.count("takeoff 1.20") == 2 and d2.lifecycle.state is State.LANDED


def test_in_mission_it_follows_the_trajectory_at_the_loop_rate_with_feed_forward():
    d, clk, bridge, session, _ = make()
    to_mission(d, clk)
    assert d.lifecycle.state is State.HOLD  # started, nothing to follow yet
    n0 = len(bridge.setpoints)
    fly(d, clk, 2.0, traj([(30.0, 0.5, 0.0, 0.0)], t0=clk.t))
    assert d.lifecycle.state is State.MISSION
    assert len(bridge.setpoints) - n0 == 50  # every 40 ms tick hands one setpoint to the streamer
    sp = bridge.setpoints[-1]
    assert sp.vel_map_m_s == pytest.approx((0.5, 0.0, 0.0))
    assert sp.pos_map_m[0] == pytest.approx(1.5 + 0.5 * 2.0, abs=0.03)
    st = session.states[-1]
    assert st.lifecycle == "mission" and st.leader_epoch == 1 and st.formation_error_m < 0.05


def test_a_stale_trajectory_holds_and_a_fresh_one_resumes():
    d, clk, bridge, _, _ = make()
    to_mission(d, clk)
    d._on_trajectory(traj([(30.0, 0.5, 0.0, 0.0)], t0=clk.t))
    run(d, clk, 0.8)
    assert d.lifecycle.state is State.MISSION
    run(d, clk, 0.6)  # 1.4 s since the last update > stale_after_s = 1.0
    assert d.lifecycle.state is State.HOLD
    held = bridge.setpoints[-1]
    run(d, clk, 1.0)
    assert bridge.setpoints[-1].pos_map_m == held.pos_map_m and held.vel_map_m_s == (0.0, 0.0, 0.0)
    fresh = traj([(30.0, 0.5, 0.0, 0.0)], t0=clk.t, seq=1)
    d._on_trajectory(fresh)
    run(d, clk, 0.1)
    assert d.lifecycle.state is State.MISSION
    # the new plan starts the leader over at x = 2 (its slot 0.5 m behind the held point): the command
    # does not jump back, it blends (0.5 m/s slot speed - 0.5 m/s blend = standing for now)
    assert bridge.setpoints[-1].pos_map_m[0] == pytest.approx(held.pos_map_m[0], abs=1e-6)
    assert bridge.setpoints[-1].vel_map_m_s[0] == pytest.approx(0.0, abs=1e-6)
    fly(d, clk, 3.5, fresh)  # 0.5 m at 0.5 m/s, the last 0.25 m with the exponential tail
    assert bridge.setpoints[-1].vel_map_m_s[0] == pytest.approx(0.5)  # blended out: following again


def test_leader_loss_holds_and_a_commanded_hold_is_not_resumed_by_trajectories():
    d, clk, bridge, _, gate = make()
    to_mission(d, clk)
    d._on_trajectory(traj([(30.0, 0.5, 0.0, 0.0)], t0=clk.t))
    run(d, clk, 0.3)
    gate.leader_lost = True
    run(d, clk, 0.1)
    assert d.lifecycle.state is State.HOLD
    gate.leader_lost = False
    d._on_trajectory(traj([(30.0, 0.5, 0.0, 0.0)], t0=clk.t, seq=1, epoch=2))
    run(d, clk, 0.1)
    assert d.lifecycle.state is State.MISSION
    assert command(d, "hold").accepted
    run(d, clk, 0.1)
    held = bridge.setpoints[-1]
    d._on_trajectory(traj([(30.0, 0.5, 0.0, 0.0)], t0=clk.t, seq=2, epoch=2))
    run(d, clk, 0.5)
    assert d.lifecycle.state is State.HOLD and bridge.setpoints[-1].pos_map_m == held.pos_map_m
    assert command(d, "start").accepted
    run(d, clk, 0.1)
    assert d.lifecycle.state is State.MISSION


def test_at_the_target_it_settles_then_lands_and_the_flight_log_records_it(tmp_path):
    d, clk, bridge, _, _ = make(tmp_path)
    to_mission(d, clk)
    d.mission = mission_msg(target=(3.0, 1.0, 1.2))
    plan = traj([(2.0, 0.5, 0.0, 0.0)], t0=clk.t)  # ends at x = 3.0, in the target
    fly(d, clk, 2.5, plan)
    assert d.lifecycle.state is State.MISSION
    fly(d, clk, 1.2, plan)
    assert d.lifecycle.state is State.LANDED
    assert bridge.calls[-2:] == ["land", "wait_landed"]
    d.flightlog.close()
    recs = read_flight_log(tmp_path / "flight-1.jsonl")
    kinds = {r["type"] for r in recs}
    assert {"start", "transition", "command", "trajectory", "mission", "tick"} <= kinds
    trans = [(r["from"], r["to"]) for r in recs if r["type"] == "transition"]
    assert ("mission", "landing") in trans and trans[-1] == ("landing", "landed")
    tick = [r for r in recs if r["type"] == "tick" and r["lifecycle"] == "mission"][-1]
    assert set(tick) >= {"v", "t_s", "est", "desired", "cmd", "leader", "traj", "hold", "safety",
                         "formation_error_m"}
    assert all(r["v"] == 1 for r in recs)


def test_the_landing_spot_is_computed_off_the_loop_which_streams_on_and_lands_only_once_it_is_known():
    clk = Clock()
    bridge, session, gate = FakeBridge(clk), FakeSession(), FakeGate()
    d = VehicleDaemon(vehicle_config(), bridge=bridge, session=session, clock=clk,
                      worker=HeldJob("landing_spot"))
    d.start(gate=gate)
    to_mission(d, clk)
    d.mission = mission_msg(target=(3.0, 1.0, 1.2))
    plan = traj([(2.0, 0.5, 0.0, 0.0)], t0=clk.t)
    fly(d, clk, 5.0, plan)  # at the target and settled long ago, but the spot is not known yet
    assert len(d.worker.held) == 1 and d.lifecycle.state is State.MISSION
    n = len(bridge.setpoints)
    fly(d, clk, 0.4, plan)
    assert len(bridge.setpoints) > n  # the stream goes on meanwhile
    d.worker.held.pop()()
    fly(d, clk, 0.2, plan)
    assert d.lifecycle.state is State.LANDED


def test_a_vehicle_that_lags_its_final_slot_flies_there_before_landing_at_the_target():
    d, clk, bridge, _, _ = make(max_lead_m=0.3)
    bridge.follow = False  # the vehicle does not move by itself: we move it
    to_mission(d, clk)
    d.mission = mission_msg(target=(3.0, 1.0, 1.2))
    plan = traj([(2.0, 0.5, 0.0, 0.0)], t0=clk.t)
    fly(d, clk, 4.0, plan)  # settle time over, the vehicle still at its start slot, 1 m behind
    assert d.lifecycle.state is State.MISSION
    assert d.last_output.formation_error_m == pytest.approx(1.0, abs=0.05)
    bridge.move_to_map(d.last_output.desired.pos_map_m)
    fly(d, clk, 0.2, plan)
    assert d.lifecycle.state is State.LANDED


def test_a_planner_that_keeps_republishing_a_standing_leader_in_the_target_also_ends_the_mission():
    d, clk, bridge, _, _ = make()
    to_mission(d, clk)
    d.mission = mission_msg(target=(2.0, 1.0, 1.2))  # the leader's start is already in the target
    fly(d, clk, 0.8, traj([(500.0, 0.0, 0.0, 0.0)], t0=clk.t))  # stands, never ends
    assert d.lifecycle.state is State.MISSION
    fly(d, clk, 0.4, traj([(500.0, 0.0, 0.0, 0.0)], t0=clk.t))
    assert d.lifecycle.state is State.LANDED


def test_sigterm_in_the_air_lands_then_lets_the_process_exit():
    d, clk, bridge, _, _ = make()
    to_mission(d, clk)
    d.request_stop("sigterm")
    run(d, clk, 0.1)
    assert d.lifecycle.state is State.LANDED and d.done.is_set() and d.exit_code == 0
    assert "land" in bridge.calls


def test_sigterm_above_a_mapped_obstacle_holds_instead_of_landing():
    d, clk, bridge, _, _ = make()
    to_mission(d, clk)
    d.map.put(Obstacle(id="table", source="map", origin="gcs", t_s=T0, box_min_m=(1.0, 1.0, 0.0),
                       box_max_m=(2.0, 2.0, 0.8)))
    d.request_stop("sigterm")
    run(d, clk, 0.1)
    assert "land" not in bridge.calls and bridge.mode == "AUTO.LOITER" and d.done.is_set()


def test_sigterm_on_the_ground_exits_at_once_and_a_refused_landing_falls_back_to_hold():
    d, clk, _, _, _ = make()
    run(d, clk, 0.1)
    d.request_stop("sigterm")
    run(d, clk, 0.04)
    assert d.done.is_set() and d.lifecycle.state is State.READY
    d, clk, bridge, _, _ = make()
    to_mission(d, clk)
    bridge.fail.add("land")
    d.request_stop("sigterm")
    run(d, clk, 0.1)
    assert bridge.mode == "AUTO.LOITER" and d.done.is_set() and d.counters["land_failed"] == 1


def test_a_failed_link_or_preflight_exits_with_status_1_and_never_arms():
    for step in ("connect", "preflight"):
        clk = Clock()
        bridge = FakeBridge(clk)
        bridge.fail.add(step)
        d = VehicleDaemon(vehicle_config(), bridge=bridge, session=FakeSession(), clock=clk,
                          worker=Worker(synchronous=True))
        d.start(gate=FakeGate())
        run(d, clk, 0.1)
        assert d.done.is_set() and d.exit_code == 1 and not bridge.armed
        assert not any(c.startswith("takeoff") for c in bridge.calls)


def test_a_preflight_whose_parameter_reply_times_out_is_retried_and_a_refusal_is_not():
    for replies, ready in ((["timeout", "ok"], True), (["timeout", "timeout", "timeout"], False),
                           (["refused", "ok"], False)):
        clk = Clock()
        bridge = FakeBridge(clk)
        script = list(replies)

        def preflight(script=script):
            r = script.pop(0)
            if r == "timeout":
                raise RuntimeError("parameter COM_OBL_RC_ACT: no PARAM_VALUE within 3.0 s")
            if r == "refused":
                raise RuntimeError("parameter COM_OBL_RC_ACT: set 5, autopilot reports 0")
            return {"COM_OBL_RC_ACT": 5.0}

        bridge.preflight = preflight
        d = VehicleDaemon(vehicle_config(), bridge=bridge, session=FakeSession(), clock=clk,
                          worker=Worker(synchronous=True))
        d.start(gate=FakeGate())
        run(d, clk, 0.1)
        assert (d.lifecycle.state.value == "ready") is ready, (replies, d.lifecycle.state)
        assert d.done.is_set() is not ready


def test_an_exception_inside_a_tick_is_counted_and_the_loop_goes_on():
    d, clk, bridge, session, _ = make()
    to_mission(d, clk)
    d._on_trajectory(traj([(30.0, 0.5, 0.0, 0.0)], t0=clk.t))
    bridge.fail.add("set_setpoint")
    run(d, clk, 0.4)
    assert d.counters["tick_error"] == 10
    bridge.fail.clear()
    n = len(bridge.setpoints)
    run(d, clk, 0.2)
    assert len(bridge.setpoints) == n + 5


def test_bad_perception_datagrams_are_dropped_and_counted_good_ones_become_sensed_obstacles():
    got = []
    p = UdpPerception(17599, "1", got.append, lambda: T0)
    for bad in (b"\xff\x00", b"[1, 2]", json.dumps({"schema": 2, "type": "obstacle"}).encode(),
                json.dumps({"schema": 1, "type": "obstacle", "id": "x", "vertices_m": [[1, 2]]}).encode(),
                json.dumps({"schema": 1, "type": "obstacle", "id": "a/b",
                            "vertices_m": [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]}).encode()):
        assert p.handle(bad) is None
    ok = json.dumps({"schema": 1, "type": "obstacle", "instance": 0, "t_s": 3.0, "id": "late",
                     "vertices_m": [[8, 4, 0], [8.2, 4, 0], [8, 6, 0], [8, 4, 3], [8.2, 6, 3]]}).encode()
    ob = p.handle(ok)
    assert p.bad == 5 and p.received == 1 and got == [ob]
    assert ob.source == "sensed" and ob.origin == "1" and ob.id == "late" and len(ob.vertices_m) == 5


def test_the_landing_column_check_sees_obstacles_below_but_not_beside_or_above():
    table = Obstacle(id="table", source="map", origin="g", t_s=T0, box_min_m=(1.0, 1.0, 0.0),
                     box_max_m=(2.0, 2.0, 0.8))
    lamp = Obstacle(id="lamp", source="map", origin="g", t_s=T0, box_min_m=(5.0, 5.0, 2.0),
                    box_max_m=(6.0, 6.0, 3.0))
    assert column_blocked([table, lamp], (1.5, 1.5, 1.2), 0.15) == "table"
    assert column_blocked([table, lamp], (2.1, 1.5, 1.2), 0.15) == "table"  # within the radius
    assert column_blocked([table, lamp], (2.3, 1.5, 1.2), 0.15) is None
    assert column_blocked([table, lamp], (5.5, 5.5, 1.2), 0.15) is None  # the lamp is above


def test_after_a_watchdog_stall_hold_the_daemon_re_enters_offboard_once_setpoints_flow_again():
    d, clk, bridge, _, _ = make()
    d.session.cb["mission"](mission_msg())
    run(d, clk, 0.1)
    assert command(d, "takeoff").accepted
    run(d, clk, 0.2)
    assert d.lifecycle.state is State.FORMATION
    bridge.streamer.stalled = True  # the loop stalled: the bridge held and asked for AUTO.LOITER
    bridge.stall_events += ["stall: holding at NED (0, 0, -1.2)", "hold mode AUTO.LOITER"]
    bridge.mode = "AUTO.LOITER"
    run(d, clk, 0.2)
    assert "start_offboard" not in bridge.calls  # not while the stream is still stalled
    bridge.streamer.stalled = False
    run(d, clk, 0.2)
    assert bridge.calls.count("start_offboard") == 1 and bridge.mode == "OFFBOARD"
    assert d.counters["offboard_resumed"] == 1
    run(d, clk, 0.2)
    assert bridge.calls.count("start_offboard") == 1  # once per stall


class StoppableStreamer:
    stalled = False
    stopped = False

    def stop(self):
        self.stopped = True


def test_a_crash_reported_by_the_autopilot_faults_the_daemon_publishes_it_and_stops_commanding(tmp_path):
    from firmware_bridge.telemetry import ArmedMode, StatusText

    d, clk, bridge, session, _ = make(tmp_path)
    bridge.streamer = StoppableStreamer()
    # the bridge stamps telemetry with its own monotonic clock: the daemon must not compare it with its own
    bridge.telemetry.put(StatusText(7000.0, 0, "Crash detected: an old one, before takeoff"))
    to_mission(d, clk)
    fly(d, clk, 1.0, traj([(30.0, 0.5, 0.0, 0.0)], t0=clk.t))
    assert d.lifecycle.state is State.MISSION  # a crash text from before takeoff is not this flight's
    bridge.telemetry.put(StatusText(7010.0, 0, "Crash detected: vehicle 43"))
    bridge.telemetry.put(ArmedMode(7010.0, False, "OFFBOARD", 0, 0, 6, "HEARTBEAT"))
    run(d, clk, 0.1)
    assert d.lifecycle.state is State.FAILED and bridge.streamer.stopped
    assert "Crash detected: vehicle 43" in d.crash_reason and d.counters["crashes"] == 1
    n = len(bridge.setpoints)
    fly(d, clk, 1.0, traj([(30.0, 0.5, 0.0, 0.0)], t0=clk.t))
    assert len(bridge.setpoints) == n  # no more setpoints, trajectories or not
    st = session.states[-1]
    assert st.lifecycle == "fault" and "crashed" in st.health
    assert not d.done.is_set()  # keeps publishing the fault until it is stopped
    assert not command(d, "land").accepted
    d.request_stop()
    run(d, clk, 0.1)
    assert d.done.is_set()
    d.flightlog.close()
    recs = [json.loads(line) for line in open(next(tmp_path.glob("*.jsonl")))]
    assert any(r["type"] == "fault" for r in recs)
    assert any(r["type"] == "transition" and r["event"] == "crash" for r in recs)


def test_a_crash_while_landing_on_sigterm_ends_the_daemon_instead_of_waiting_for_a_landing():
    from firmware_bridge.telemetry import ArmedMode, StatusText

    d, clk, bridge, _, _ = make()
    bridge.streamer = StoppableStreamer()
    to_mission(d, clk)
    fly(d, clk, 1.0, traj([(30.0, 0.5, 0.0, 0.0)], t0=clk.t))
    bridge.land = lambda: bridge.calls.append("land")  # the descent is under way, not yet landed
    def not_yet(timeout_s=30.0):
        raise TimeoutError("still descending")

    bridge.wait_landed = not_yet
    d.request_stop()
    run(d, clk, 0.1)
    assert not d.done.is_set()  # landing: the daemon waits for the ground
    bridge.telemetry.put(StatusText(7010.0, 0, "Crash detected: vehicle 43"))  # onto a crashed neighbour
    bridge.telemetry.put(ArmedMode(7010.0, False, "AUTO.LAND", 0, 0, 6, "HEARTBEAT"))
    run(d, clk, 0.1)
    assert d.lifecycle.state is State.FAILED and d.done.is_set()  # /tmp/s10d: hung 30 s until SIGKILL


def test_an_emergency_heartbeat_alone_also_counts_as_a_crash_in_the_air_but_not_on_the_ground():
    from firmware_bridge.telemetry import ArmedMode

    d, clk, bridge, _, _ = make()
    bridge.telemetry.put(ArmedMode(clk(), False, "POSCTL", 0, 0, 6, "HEARTBEAT"))
    run(d, clk, 0.1)
    assert d.lifecycle.state is State.READY
    bridge.telemetry.put(ArmedMode(7001.0, False, "POSCTL", 0, 0, 3, "HEARTBEAT"))  # STANDBY again
    to_mission(d, clk)
    fly(d, clk, 0.5, traj([(30.0, 0.5, 0.0, 0.0)], t0=clk.t))
    assert d.lifecycle.state is State.MISSION
    bridge.telemetry.put(ArmedMode(7010.0, False, "OFFBOARD", 0, 0, 6, "HEARTBEAT"))
    run(d, clk, 0.08)
    assert d.lifecycle.state is State.FAILED and d.crash_reason == "autopilot state EMERGENCY"


def test_global_fix_datagrams_go_to_the_fix_callback_and_bad_ones_are_dropped_and_counted():
    from swarmpilot.daemon.perception import GlobalFixReading

    fixes, obstacles = [], []
    p = UdpPerception(17598, "1", obstacles.append, lambda: T0, on_fix=fixes.append)
    for bad in ({"schema": 1, "type": "global_fix", "pos_map_m": [1.0, 2.0], "sigma_m": 0.05},
                {"schema": 1, "type": "global_fix", "pos_map_m": [1.0, 2.0, "x"], "sigma_m": 0.05},
                {"schema": 1, "type": "global_fix", "pos_map_m": [1.0, 2.0, float("nan")], "sigma_m": 0.05},
                {"schema": 1, "type": "global_fix", "pos_map_m": [1.0, 2.0, 1.0], "sigma_m": 0.0},
                {"schema": 1, "type": "teleport", "pos_map_m": [1.0, 2.0, 1.0]}):
        assert p.handle(json.dumps(bad).encode()) is None
    ok = p.handle(json.dumps({"schema": 1, "type": "global_fix", "instance": 0, "t_s": 9.0,
                              "pos_map_m": [1.0, 2.0, 1.2], "sigma_m": 0.05}).encode())
    assert ok == GlobalFixReading((1.0, 2.0, 1.2), 0.05, T0) and fixes == [ok] and obstacles == []
    assert p.bad == 5 and p.fixes == 1 and p.received == 0
    # without a fix consumer fixes are counted as unused, never an error
    q = UdpPerception(17597, "1", obstacles.append, lambda: T0)
    q.handle(json.dumps({"schema": 1, "type": "global_fix", "pos_map_m": [1, 2, 1], "sigma_m": 0.1}).encode())
    assert q.fixes_unused == 1 and q.bad == 0


def test_landing_spots_closer_than_the_landing_spacing_are_moved_apart_by_half_the_deficit_each():
    from swarmpilot.daemon.vehicle import LAND_SPACING_M
    from swarmpilot.formation import FollowerSlot, FormationShape

    d, clk, bridge, _, _ = make()
    to_mission(d, clk)
    # vehicle 1's slot 0.3 m straight ahead of vehicle 2's, 0.35 m higher: apart in the air, too close
    # side by side on the floor
    stacked = FormationShape("stacked", 0.15,
                             (FollowerSlot(1, 0.5, 0.0, 0.35), FollowerSlot(2, 0.8, 0.0, 0.0)))
    ft = FTraj(clk.t, (2.0, 1.0, 1.2), 0.0, (LeaderSegment(1.0, 0.0, 0.0, 0.0),))
    d._on_trajectory(LeaderTrajectory.from_formation(ft, stacked, epoch=1, seq=50, planner_id="p",
                                                     planner_priority=1, dt_s=0.1))
    run(d, clk, 0.1)
    off = d.landing_offset()
    # vehicle 1 moves forward (away from 2, which is behind it) by (0.45 - 0.3) / 2
    assert off == pytest.approx((0.5 * (LAND_SPACING_M - 0.3), 0.0, 0.0), abs=1e-6)
    # well spaced slots (the fakes' shape: 0.8 m apart) are left where they are
    d2, clk2, _, _, _ = make()
    to_mission(d2, clk2)
    d2._on_trajectory(traj([(1.0, 0.0, 0.0, 0.0)], t0=clk2.t, seq=50))
    run(d2, clk2, 0.1)
    assert d2.landing_offset() == pytest.approx((0.0, 0.0, 0.0))


def test_a_px4s_velocity_d_gain_sets_the_acceleration_feed_forward_gain_unless_configured():
    from firmware_bridge.modes import Autopilot

    class PX4(FakeBridge):
        autopilot = Autopilot.PX4
        params = {"MPC_XY_VEL_D_ACC": 0.2}

        def get_param(self, name, timeout_s=2.0):
            if name not in self.params:
                raise TimeoutError(f"no PARAM_VALUE for {name}")
            return self.params[name]

    def daemon(bridge, **follower):
        clk = Clock()
        d = VehicleDaemon(vehicle_config(**follower), bridge=bridge, session=FakeSession(), clock=clk,
                          worker=Worker(synchronous=True))
        d.start(gate=FakeGate())
        return d

    assert daemon(PX4(Clock())).follower.acc_ff_gain == pytest.approx(1.2)
    assert daemon(PX4(Clock()), acc_ff_gain=1.0).follower.acc_ff_gain == 1.0  # configured wins
    silent = PX4(Clock())
    silent.params = {}
    d = daemon(silent)
    assert d.follower.acc_ff_gain == 1.0 and d.counters["acc_ff_gain_unread"] == 1
    assert d.lifecycle.state.name != "FAILED"  # an unread gain is no reason to stop
    assert daemon(FakeBridge(Clock())).follower.acc_ff_gain == 1.0  # not a PX4 (ArduPilot, fakes)


def test_in_formation_a_vehicle_waits_above_its_takeoff_point_while_a_neighbour_still_climbs():
    from swarmpilot.comms.messages import VehicleState

    def nb(lifecycle, t):
        return VehicleState(id=2, t_s=t, pos_map_m=(1.6, 1.0, 0.6), vel_map_m_s=(0.0, 0.0, 0.8), yaw_rad=0.0,
                            pos_cov_m2=((0.01, 0, 0), (0, 0.01, 0), (0, 0, 0.01)), lifecycle=lifecycle,
                            mode="OFFBOARD", armed=True)

    # it stood 0.6 m ahead of its slot (1.5, 1.4), which it shares in x, y with a stacked partner
    clk, spot = Clock(), (2.1, 1.4, 0.0)
    bridge = FakeBridge(clk, origin=spot)
    d = VehicleDaemon(vehicle_config(origin=spot), bridge=bridge, session=FakeSession(), clock=clk,
                      worker=Worker(synchronous=True))
    d.start(gate=FakeGate())
    d.session.cb["mission"](mission_msg())
    run(d, clk, 0.1)
    d._on_state(nb("takeoff", clk()))
    assert command(d, "takeoff").accepted
    run(d, clk, 0.2)
    assert d.lifecycle.state is State.FORMATION
    d._on_state(nb("takeoff", clk()))
    run(d, clk, 0.2)
    assert bridge.setpoints[-1].pos_map_m == pytest.approx((2.1, 1.4, 1.2))  # up, not across
    assert d.counters["formation_waits"] == 1
    d._on_state(nb("formation", clk()))
    run(d, clk, 0.2)
    # then to the slot, blended (no jump), and it stays the target
    assert d._formation_target(clk()).pos_map_m == pytest.approx((1.5, 1.4, 1.2))
    run(d, clk, 3.0)
    assert bridge.setpoints[-1].pos_map_m == pytest.approx((1.5, 1.4, 1.2), abs=1e-3)



def _offboard_daemon():
    clk = Clock()
    bridge, session, gate = FakeBridge(clk), FakeSession(), FakeGate()
    bridge.streamer.running = True  # the stream runs: the autopilot flies it in OFFBOARD
    d = VehicleDaemon(vehicle_config(), bridge=bridge, session=session, clock=clk, worker=HeldJob("land"))
    d.start(gate=gate)
    return d, clk, bridge


def test_landing_first_descends_in_offboard_to_the_handover_height_then_the_autopilot_lands():
    from swarmpilot.daemon.vehicle import LAND_DESCENT_M_S, LAND_HANDOVER_AGL_M

    d, clk, bridge = _offboard_daemon()
    to_mission(d, clk)
    d.mission = mission_msg(target=(3.0, 1.0, 1.2))
    plan = traj([(2.0, 0.5, 0.0, 0.0)], t0=clk.t)
    fly(d, clk, 4.0, plan)
    assert d.lifecycle.state is State.LANDING and len(d.worker.held) == 1
    n0 = len(bridge.setpoints)
    xy0 = bridge.setpoints[n0 - 1].pos_map_m[:2]
    run(d, clk, 3.5)  # 1.2 m at 0.4 m/s: 2.1 s, then it holds at the handover height
    zs = [sp.pos_map_m[2] for sp in bridge.setpoints[n0:]]
    assert "land" not in bridge.calls
    assert all(b <= a + 1e-9 for a, b in zip(zs, zs[1:], strict=False))  # only down
    assert max(a - b for a, b in zip(zs, zs[1:], strict=False)) <= LAND_DESCENT_M_S * 0.04 + 1e-6
    assert zs[-1] == pytest.approx(LAND_HANDOVER_AGL_M, abs=1e-6)
    assert all(sp.pos_map_m[:2] == pytest.approx(xy0, abs=1e-6) for sp in bridge.setpoints[n0:])
    d.worker.held.pop()()  # at the handover height: the job hands over to the autopilot at once
    assert bridge.calls[-2:] == ["land", "wait_landed"]


def test_a_vehicle_already_low_or_not_in_offboard_lands_without_the_offboard_descent():
    d, clk, bridge = _offboard_daemon()
    to_mission(d, clk)
    bridge.mode = "AUTO.LOITER"  # e.g. the autopilot holds after a stalled stream
    d.mission = mission_msg(target=(3.0, 1.0, 1.2))
    plan = traj([(2.0, 0.5, 0.0, 0.0)], t0=clk.t)
    fly(d, clk, 4.0, plan)
    assert d.lifecycle.state is State.LANDING and d._descent is None
    n0 = len(bridge.setpoints)
    run(d, clk, 0.5)
    assert len(bridge.setpoints) == n0  # nothing streamed for a descent
    d.worker.held.pop()()
    assert bridge.calls[-2:] == ["land", "wait_landed"]


def test_the_move_to_the_landing_spot_ramps_at_the_landing_speed_with_its_velocity_fed_forward():
    import numpy as np

    from swarmpilot.daemon.follower import Setpoint
    from swarmpilot.daemon.vehicle import LAND_MOVE_M_S

    d, clk, bridge = _offboard_daemon()
    to_mission(d, clk)
    d._land_offset = np.array([1.2, 0.0, 0.0])
    cmd = Setpoint((5.0, 1.0, 1.2), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    xs, vs = [], []
    for _ in range(200):
        clk.t += 0.04
        sp = d._toward_spot(cmd, clk.t, None)
        xs.append(sp.pos_map_m[0])
        vs.append(sp.vel_map_m_s[0])
    steps = np.diff(xs)
    assert steps.max() <= LAND_MOVE_M_S * 0.04 + 1e-9 and steps.min() >= -1e-12
    assert vs[0] == pytest.approx(LAND_MOVE_M_S) and vs[-1] == 0.0
    assert xs[-1] == pytest.approx(6.2, abs=1e-9)
    d._land_offset = None  # left the target: the command ramps back to the slot
    for _ in range(200):
        clk.t += 0.04
        sp = d._toward_spot(cmd, clk.t, None)
    assert sp.pos_map_m[0] == pytest.approx(5.0, abs=1e-9)


def test_a_vehicle_passing_through_its_landing_spot_does_not_land_until_it_has_stopped_there():
    d, clk, bridge, _, _ = make()
    bridge.follow = False  # the vehicle does not move by itself: we move it
    to_mission(d, clk)
    d.mission = mission_msg(target=(3.0, 1.0, 1.2))
    plan = traj([(2.0, 0.5, 0.0, 0.0)], t0=clk.t)
    fly(d, clk, 3.0, plan)
    slot = d.last_output.desired.pos_map_m
    bridge.move_to_map(slot, (0.3, 0.0, 0.0))  # at the spot, still moving at 0.3 m/s
    fly(d, clk, 1.5, plan)
    assert d.lifecycle.state is State.MISSION
    bridge.move_to_map(slot)
    fly(d, clk, 0.2, plan)
    assert d.lifecycle.state is State.LANDED
