"""The planner service with a scripted mission loop and a fake election node."""

from types import SimpleNamespace

import msgspec
import numpy as np
import pytest

from swarmpilot.comms.election import Candidate, ElectionView
from swarmpilot.comms.messages import LeaderTrajectory, Obstacle, VehicleState
from swarmpilot.daemon.planner_service import (
    PUBLISH_MARGIN_S,
    PlannerService,
    planner_params_from_msg,
    resume_pose,
)
from swarmpilot.formation import LeaderPath, LeaderSegment, advance_path, follower_desired_states
from swarmpilot.formation import LeaderTrajectory as FTraj

from .fakes import SHAPE, T0, Clock, FakeSession, mission_msg

ME = Candidate(5, "gcs")


class FakeNode:
    def __init__(self) -> None:
        self.is_leader = True
        self.view = ElectionView(ME, 3, True)
        self.last_trajectory = None
        self.seq = 0
        self.published: list[LeaderTrajectory] = []

    def publish(self, msg):
        if not self.is_leader:
            return None
        out = msgspec.structs.replace(msg, epoch=self.view.epoch, seq=self.seq, planner_id=ME.id,
                                      planner_priority=ME.priority)
        self.seq += 1
        self.published.append(out)
        return out


class ScriptedLoop:
    """Moves the leader straight ahead at 0.5 m/s from where it was built; replans every step."""

    built: list = []

    def __init__(self, mission, shape, obstacles, pos, heading) -> None:
        self.shape, self.obstacles = shape, dict(obstacles)
        self.pos, self.heading = np.asarray(pos, float), float(heading)
        self.t0 = None
        self.added: list[str] = []
        self.times: list[float] = []
        ScriptedLoop.built.append(self)

    def add_obstacle(self, oid, poly) -> None:
        self.added.append(oid)

    def step(self, now, pos, vel):
        self.times.append(now)
        if self.t0 is None:
            self.t0 = now
        traj = FTraj(self.t0, tuple(self.pos), self.heading, (LeaderSegment(20.0, 0.5, 0.0, 0.0),))
        st = traj.state_at(now)
        return SimpleNamespace(status="flying", leader=st, trajectory=traj, shape=self.shape,
                               plan=SimpleNamespace(solve_time_s=0.004), migration=None, message="")


def service(clk):
    ScriptedLoop.built = []
    node = FakeNode()
    svc = PlannerService(FakeSession(), ME, clock=clk, loop_factory=ScriptedLoop, node=node)
    svc.mission = mission_msg(t_s=T0 - 10.0)
    return svc, node


def flying(svc, lifecycle="mission", ids=(1, 2)):
    for i in ids:
        svc._on_state(VehicleState(id=i, t_s=T0, pos_map_m=(1.5, 1.0 + 0.4 * (1 if i == 1 else -1), 1.2),
                                   vel_map_m_s=(0.0, 0.0, 0.0), yaw_rad=0.0,
                                   pos_cov_m2=((0.01, 0, 0), (0, 0.01, 0), (0, 0, 0.01)), lifecycle=lifecycle,
                                   mode="OFFBOARD", armed=True))


def test_the_leader_waits_until_every_follower_was_started_then_publishes_from_the_mission_start():
    clk = Clock()
    svc, node = service(clk)
    assert svc.step_once(clk()) is None  # no follower state yet
    flying(svc, "formation")
    assert svc.step_once(clk()) is None and not ScriptedLoop.built
    flying(svc, "mission", ids=(1,))
    flying(svc, "hold", ids=(2,))
    out = svc.step_once(clk())
    stand, plan = node.published
    # first, at once, the new term's "stand where you are"; then the loop's plan
    assert stand.seq == 0 and stand.epoch == 3 and stand.planner_id == "gcs"
    assert [sg.v_h_m_s for sg in stand.segments] == [0.0] and stand.start_pos_map_m == (2.0, 1.0, 1.2)
    assert out is plan and plan.seq == 1 and plan.segments[0].v_h_m_s == 0.5
    loop = ScriptedLoop.built[0]
    assert tuple(loop.pos) == (2.0, 1.0, 1.2) and loop.heading == 0.0 and loop.shape.ids == (1, 2)
    clk.t += 0.1
    assert svc.step_once(clk()).seq == 2
    assert len(ScriptedLoop.built) == 1  # the same loop keeps running


def test_the_loop_plans_for_when_its_plan_will_be_out_and_never_steps_back_in_time():
    clk = Clock()
    svc, node = service(clk)
    flying(svc)
    svc.step_once(clk())
    loop = ScriptedLoop.built[0]
    assert loop.times == [pytest.approx(T0 + 3.0)]  # no solve measured yet: the most conservative
    # the scripted solves are instant: the look-ahead shrinks to its floor, but loop time stays monotonic
    for _ in range(3):
        clk.t += 0.1
        svc.step_once(clk())
    assert all(b >= a for a, b in zip(loop.times, loop.times[1:], strict=False))
    assert svc._lookahead_s == pytest.approx(0.05)
    clk.t += 5.0
    svc.step_once(clk())
    assert loop.times[-1] == pytest.approx(clk.t + 0.05)
    # the published plan starts moving the leader only at the planned time: the followers are not left behind
    stand_until = node.published[-1].to_formation().state_at(T0 + 2.9)
    assert stand_until.v_h_m_s == 0.0


def test_a_follower_candidate_publishes_nothing_and_losing_the_lead_drops_the_loop():
    clk = Clock()
    svc, node = service(clk)
    flying(svc)
    node.is_leader = False
    assert svc.step_once(clk()) is None and not node.published
    node.is_leader = True
    svc.step_once(clk())
    node.is_leader = False
    svc._on_change(ElectionView(Candidate(1, "2"), 4, False))
    assert svc.step_once(clk()) is None and svc._loop is None


def test_a_slow_replan_does_not_starve_the_followers_the_last_plan_is_republished():
    clk = Clock()
    svc, node = service(clk)
    flying(svc)
    first = svc.step_once(clk())
    clk.t += 0.1
    assert svc.republish_if_quiet(clk()) is None  # published 0.1 s ago: nothing to do
    clk.t += 0.3  # the loop is busy solving: 0.4 s without a publication
    again = svc.republish_if_quiet(clk())
    assert again is not None and again.seq == first.seq + 1 and again.segments == first.segments
    node.is_leader = False
    clk.t += 1.0
    assert svc.republish_if_quiet(clk()) is None  # only the leader speaks


def test_obstacles_arriving_on_the_map_are_handed_to_the_loop_once():
    clk = Clock()
    svc, _ = service(clk)
    flying(svc)
    svc.step_once(clk())
    ob = Obstacle(id="late", source="sensed", origin="2", t_s=T0,
                  vertices_m=((8, 4, 0), (8.2, 4, 0), (8, 6, 0), (8, 4, 3), (8.2, 6, 3)))
    svc.map.put(ob)
    for _ in range(3):
        clk.t += 0.1
        svc.step_once(clk())
    assert ScriptedLoop.built[0].added == ["late"]


def test_a_new_leader_resumes_where_the_lost_one_left_the_leader_and_the_followers():
    clk = Clock()
    svc, node = service(clk)
    flying(svc)
    segs = (LeaderSegment(3.0, 0.5, 0.0, 0.4), LeaderSegment(20.0, 0.5, 0.0, 0.0))
    ft = FTraj(T0, (2.0, 1.0, 1.2), 0.0, segs)
    old = LeaderTrajectory.from_formation(ft, SHAPE, epoch=2, seq=7, planner_id="1", planner_priority=1,
                                          dt_s=0.1)
    node.last_trajectory = old
    svc._lost_at["1"] = T0 + 4.0  # the old leader's token vanished then; we take over later
    clk.t = T0 + 4.6
    svc.step_once(clk())
    loop = ScriptedLoop.built[0]
    st = ft.state_at(T0 + 4.0)
    assert loop.pos == pytest.approx(st.pos_map_m) and loop.heading == pytest.approx(st.heading_rad)
    # where the followers were told to be at T0 + 4 is exactly where the new shape puts them
    path = LeaderPath()
    shape, _ = advance_path(SHAPE, path, ft, T0 + 4.0)
    held = follower_desired_states(shape, path).pos_map_m
    straight = LeaderPath(T0 + 4.0, st.pos_map_m, st.heading_rad)
    again = follower_desired_states(loop.shape, straight).pos_map_m
    assert again == pytest.approx(held, abs=1e-9)


def test_resume_pose_keeps_every_follower_in_place_on_a_curve():
    ft = FTraj(T0, (0.0, 0.0, 1.0), 0.0, (LeaderSegment(6.0, 0.5, 0.0, 0.3),))
    msg = LeaderTrajectory.from_formation(ft, SHAPE, epoch=1, seq=0, planner_id="p", planner_priority=0,
                                          dt_s=0.1)
    pos, heading, shape = resume_pose(msg, T0 + 5.0)
    path = LeaderPath()
    s2, _ = advance_path(SHAPE, path, ft, T0 + 5.0)
    before = follower_desired_states(s2, path).pos_map_m
    after = follower_desired_states(shape, LeaderPath(T0 + 5.0, pos, heading)).pos_map_m
    assert after == pytest.approx(before, abs=1e-9)


def test_planner_overrides_from_the_mission_message_keep_integers_integers():
    m = msgspec.structs.replace(mission_msg(), planner={"n_steps": 12.0, "c1": 30.0})
    p = planner_params_from_msg(m)
    assert p.n_steps == 12 and isinstance(p.n_steps, int) and p.c1 == 30.0
    bad = msgspec.structs.replace(mission_msg(), planner={"n_steps": 0.0})
    with pytest.raises(ValueError, match="mission m: planner: "):
        planner_params_from_msg(bad)


def test_a_first_plan_that_arrives_after_its_start_delays_the_loop_clock_so_the_leader_starts_from_rest():
    clk = Clock()

    class SlowFirstSolve(ScriptedLoop):
        def step(self, now, pos, vel):
            if not self.times:
                clk.t += 4.0  # the first solve outlasts the 3 s look-ahead by 1 s
            return super().step(now, pos, vel)

    svc, node = service(clk)
    svc.loop_factory = SlowFirstSolve
    flying(svc)
    first = svc.step_once(clk())
    # the plan is published with its start after its publication: nobody sees a leader already under way
    assert first.t0_s >= clk() and first.to_formation().state_at(clk()).v_h_m_s == 0.0
    assert svc.counters["late_start_ms"] == pytest.approx(1000 + 1000 * PUBLISH_MARGIN_S, abs=5)
    # later plans keep the same time line: the loop's clock runs behind the wall clock by the lateness
    clk.t += 0.1
    second = svc.step_once(clk())
    assert second.t0_s == pytest.approx(first.t0_s)
    assert ScriptedLoop.built[0].times[-1] == pytest.approx(clk() - svc._t_shift + svc._lookahead_s)
