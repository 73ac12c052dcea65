"""MissionPlannerLoop with a scripted planner (a test double) and, once, with the real planner."""

import math

import numpy as np
import pytest

from swarmpilot.errors import InputError
from swarmpilot.formation import (
    FormationShape,
    LeaderSegment,
    LeaderTrajectory,
    follower_desired_states,
    straight_slots_map_m,
)
from swarmpilot.geometry import ConvexPolytope
from swarmpilot.planning import LoopStatus, MissionPlannerLoop, Plan, PlannerParams, PlanStatus

SHAPE = FormationShape.from_slots("two", 0.15, [(1, 0.5, 0.4, 0.0), (2, 0.5, -0.4, 0.0)])
START = np.array([1.0, 2.0, 1.0])
TARGET = np.array([6.0, 2.0, 1.0])
BMIN, BMAX = (0.0, 0.0, 0.0), (10.0, 8.0, 3.0)


def _tail(traj, now, pos, heading):
    """traj from now on, re-based at (pos, heading): the 'shifted previous solution'."""
    kt = traj.knot_times_s
    segs = []
    for j, sg in enumerate(traj.segments):
        if kt[j + 1] <= now + 1e-12:
            continue
        dur = float(kt[j + 1] - max(kt[j], now))
        alpha = sg.alpha_rad if kt[j] >= now - 1e-12 else 0.0
        segs.append(LeaderSegment(dur, sg.v_h_m_s, sg.v_v_m_s, sg.omega_rad_s, alpha))
    return LeaderTrajectory(now, tuple(pos), heading, tuple(segs), migration_radius_m=traj.migration_radius_m)


def _plan(now, traj, **kw):
    turns = sum(1 for s in traj.segments if s.alpha_rad != 0.0)
    first = traj.segments[0].alpha_rad if traj.segments else 0.0
    return Plan(status=PlanStatus.OK, t0_s=now, solve_time_s=0.001, trajectory=traj, n_maneuvers=turns,
                turn_now_rad=first, cost=1.0, t_end_s=traj.end_time_s, **kw)


class ScriptedPlanner:
    """First call: `first(now, leader)` -> segments; later calls: the warm plan's tail (or `script`)."""

    def __init__(self, first, script=None):
        self.first = first
        self.script = script or {}
        self.calls = []

    def replan(self, now_s, leader, obstacles, target_pos_m, target_radius_m, *, warm=None, shape=None,
               follower_pos_map_m=None, cold=None):
        self.calls.append({"t": now_s, "leader": leader, "warm": warm, "obstacles": list(obstacles),
                           "shape": shape})
        k = len(self.calls) - 1
        if k in self.script:
            out = self.script[k](now_s, leader)
            if isinstance(out, Exception):
                raise out
            if isinstance(out, Plan):
                return out
            return _plan(now_s, LeaderTrajectory(now_s, tuple(leader.pos_map_m), leader.heading_rad,
                                                 tuple(out)))
        if warm is None:
            segs = self.first(now_s, leader)
            if isinstance(segs, Plan):
                return segs
            return _plan(now_s, LeaderTrajectory(now_s, tuple(leader.pos_map_m), leader.heading_rad,
                                                 tuple(segs)))
        return _plan(now_s, _tail(warm.trajectory, now_s, leader.pos_map_m, leader.heading_rad),
                     lambda_lateral=warm.lambda_lateral)


def _straight(v=0.5, t_accel=1.0, t_cruise=8.0, t_brake=1.0):
    def segs(now, leader):
        return [LeaderSegment(t_accel, 0.5 * v, 0.0, 0.0), LeaderSegment(t_cruise, v, 0.0, 0.0),
                LeaderSegment(t_brake, 0.5 * v, 0.0, 0.0)]
    return segs


def _loop(planner, obstacles=None, target=TARGET, **kw):
    prm = PlannerParams(replan_period_s=0.5)
    return MissionPlannerLoop(prm, SHAPE, BMIN, BMAX, obstacles or {}, target, 0.4, START, 0.0,
                              planner=planner, **kw)


def _fly(loop, t_end, dt=0.05, t0=0.0, ideal=True, pos=None, record=None):
    """Step the loop with ideal followers (at their slots, at the slot velocity)."""
    from swarmpilot.formation import LeaderPath

    steps = []
    path = None
    pos = pos if pos is not None else straight_slots_map_m(SHAPE, START, 0.0)
    vel = np.zeros_like(pos)
    t = t0
    while t <= t_end + 1e-9:
        s = loop.step(t, pos, vel)
        steps.append((t, s))
        if record is not None:
            record.append(pos.copy())
        if path is None or s.migration is not None:
            path = LeaderPath(t, s.leader.pos_map_m, s.leader.heading_rad)
        else:
            path.append(t, s.leader.pos_map_m, s.leader.heading_rad)
        if ideal:
            des = follower_desired_states(s.shape, path, s.leader.v_h_m_s)
            pos, vel = des.pos_map_m, des.vel_map_m_s
        t = round(t + dt, 9)
    return steps


def test_the_leader_is_replaced_on_the_envelope_sphere_and_the_followers_do_not_move():
    loop = _loop(ScriptedPlanner(_straight()))
    s = loop.step(0.0, straight_slots_map_m(SHAPE, START, 0.0), np.zeros((2, 3)))
    # both followers 0.5 m behind at +-0.4: centre 0.5 m behind the start, R_f = 0.4, eps = 0.15
    np.testing.assert_allclose(s.leader.pos_map_m, START + [0.05, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(s.shape.p_m, [0.55, 0.55], atol=1e-9)
    np.testing.assert_allclose(s.shape.q_m, [0.4, -0.4], atol=1e-9)


def test_narrowing_keeps_a_separation_margin_over_the_collision_distance():
    planner = ScriptedPlanner(_straight())
    planner.params = PlannerParams(replan_period_s=0.5)
    loop = _loop(planner)
    loop.step(0.0, straight_slots_map_m(SHAPE, START, 0.0), np.zeros((2, 3)))
    # two radii (0.3 m) is where the evaluation calls it a collision; the 0.8 m wide pair keeps
    # 0.3 + 0.1 m at a scale of 0.5 (= the default lambda_min: nothing to raise)
    assert planner.params.lambda_min == pytest.approx(0.5, abs=1e-4)
    assert planner.calls[0]["shape"].min_separation_m == pytest.approx(0.3)  # R_min is derived from it
    planner = ScriptedPlanner(_straight())
    planner.params = PlannerParams(replan_period_s=0.5)
    loop = _loop(planner, separation_margin_m=0.3)
    loop.step(0.0, straight_slots_map_m(SHAPE, START, 0.0), np.zeros((2, 3)))
    assert planner.params.lambda_min == pytest.approx(0.75, abs=1e-4)  # 0.8 * 0.75 = 0.6 m


def test_it_replans_every_period_warm_started_from_the_previous_plan():
    planner = ScriptedPlanner(_straight())
    steps = _fly(_loop(planner), 3.0)
    times = [c["t"] for c in planner.calls]
    assert times == pytest.approx([0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0])
    assert planner.calls[0]["warm"] is None
    assert all(c["warm"] is not None for c in planner.calls[1:])
    # each warm start is the plan made at the previous replan
    plans = [s.plan for _, s in steps if s.plan is not None]
    for p_prev, c in zip(plans, planner.calls[1:], strict=False):
        assert c["warm"] is p_prev
    # the leader follows the plan: 0.25 m/s for 1 s, then 0.5 m/s
    by_t = dict(steps)
    assert by_t[1.0].leader.pos_map_m[0] == pytest.approx(1.05 + 0.25, abs=1e-9)
    assert by_t[3.0].leader.pos_map_m[0] == pytest.approx(1.05 + 0.25 + 1.0, abs=1e-9)
    assert by_t[3.0].leader.v_h_m_s == pytest.approx(0.5)
    assert all(s.status is LoopStatus.FLYING for _, s in steps)


def test_the_executed_trajectory_is_continuous_across_replans():
    planner = ScriptedPlanner(_straight())
    loop = _loop(planner)
    steps = _fly(loop, 4.0)
    traj = steps[-1][1].trajectory
    for t, s in steps:
        np.testing.assert_allclose(traj.state_at(t).pos_map_m, s.leader.pos_map_m, atol=1e-9)


def _corner_plan(now, leader):
    # 1 m at 0.5 m/s (after 1 s at 0.25), a stop, a +90 deg turn, then 2 m north
    return [LeaderSegment(1.0, 0.25, 0.0, 0.0), LeaderSegment(1.5, 0.5, 0.0, 0.0),
            LeaderSegment(0.5, 0.0, 0.0, 0.0, math.pi / 2), LeaderSegment(4.0, 0.5, 0.0, 0.0)]


def test_a_turn_waits_for_stopped_followers_then_migrates_from_their_real_positions():
    planner = ScriptedPlanner(_corner_plan)
    loop = _loop(planner, target=np.array([2.5, 5.0, 1.0]))
    # ideal followers until the turn point (t = 2.5 s)
    steps = _fly(loop, 2.45)
    assert all(s.migration is None for _, s in steps)
    # at the turn point, followers still moving: the loop waits
    s = loop.step(2.5, steps[-1][1].shape and straight_slots_map_m(SHAPE, START, 0.0), np.full((2, 3), 0.2))
    assert s.status is LoopStatus.WAITING_TO_TURN and s.migration is None and s.leader.v_h_m_s == 0.0
    stopped_at = s.leader.pos_map_m.copy()
    np.testing.assert_allclose(stopped_at, START + [0.05 + 0.25 + 0.75, 0.0, 0.0], atol=1e-9)
    slots = straight_slots_map_m(s.shape, stopped_at, 0.0)
    n_calls = len(planner.calls)
    s = loop.step(2.55, slots + [0.3, 0.0, 0.0], np.zeros((2, 3)))  # stopped but 0.3 m off the slot
    assert s.status is LoopStatus.WAITING_TO_TURN and s.migration is None
    assert len(planner.calls) == n_calls  # no replans while waiting at a turn
    real = slots + np.array([[0.05, 0.02, 0.0], [-0.03, 0.0, 0.01]])
    s = loop.step(2.6, real, np.zeros((2, 3)))
    m = s.migration
    assert m is not None and m.alpha_rad == pytest.approx(math.pi / 2)
    np.testing.assert_allclose(m.pos_before_map_m, stopped_at, atol=1e-9)
    # the leader sits at C + (R_f + eps) dir(90 deg), C and R_f from the followers' real positions
    c_xy = 0.5 * (real[0, :2] + real[1, :2])
    r_f = 0.5 * np.linalg.norm(real[0] - real[1])
    np.testing.assert_allclose(s.leader.pos_map_m[:2], c_xy + [0.0, r_f + 0.15], atol=1e-6)
    assert s.leader.heading_rad == pytest.approx(math.pi / 2)
    # no follower moves: the new slots (straight behind the turned leader) are where they are
    slots_after = straight_slots_map_m(s.shape, s.leader.pos_map_m, math.pi / 2)
    np.testing.assert_allclose(slots_after, real, atol=1e-9)
    # an immediate replan with the turned shape, warm-started from the rest of the plan after the turn
    assert s.plan is not None and len(planner.calls) == n_calls + 1
    call = planner.calls[-1]
    assert call["shape"] is loop.nominal_shape
    w = call["warm"].trajectory
    assert w.t0_s == pytest.approx(2.6) and all(sg.alpha_rad == 0.0 for sg in w.segments)
    assert w.start_heading_rad == pytest.approx(math.pi / 2)
    # then it flies north
    later = _fly(loop, 5.0, t0=2.65, ideal=True, pos=real)
    assert later[-1][1].leader.pos_map_m[1] > s.leader.pos_map_m[1] + 0.8
    assert all(x.migration is None for _, x in later)
    # the residual of the real positions decays: the nominal shape comes back
    np.testing.assert_allclose(later[-1][1].shape.p_m, loop.nominal_shape.p_m, atol=1e-9)


def test_a_migration_while_narrowed_keeps_every_pair_of_slots_apart():
    from dataclasses import replace

    shape4 = FormationShape.from_slots("four", 0.15, [(1, 0.5, 0.4, 0.0), (2, 0.5, -0.4, 0.0),
                                                      (3, 0.9, 0.4, 0.2), (4, 0.9, -0.4, 0.2)])

    class NarrowCorner(ScriptedPlanner):
        def replan(self, now_s, leader, *a, **kw):
            return replace(super().replan(now_s, leader, *a, **kw), lambda_lateral=0.5)

    prm = PlannerParams(replan_period_s=0.5)
    loop = MissionPlannerLoop(prm, shape4, BMIN, BMAX, {}, np.array([2.5, 5.0, 1.0]), 0.4, START, 0.0,
                              planner=NarrowCorner(_corner_plan), turn_wait_timeout_s=0.5)
    pos = straight_slots_map_m(shape4, START, 0.0)
    migs = []
    for k in range(80):  # followers parked (the timeout executes the turn): only the shape matters
        s = loop.step(0.05 * k, pos, np.zeros((4, 3)))
        if s.migration is not None:
            migs.append(s.migration)
        slots = s.shape.slots_leader_frame_m()
        d = np.linalg.norm(slots[:, None] - slots[None], axis=-1)[np.triu_indices(4, 1)]
        assert d.min() >= shape4.min_separation_m - 1e-9
    assert len(migs) == 1


def test_a_turn_is_executed_after_the_wait_timeout_even_if_followers_never_settle():
    loop = _loop(ScriptedPlanner(_corner_plan), turn_wait_timeout_s=1.0)
    _fly(loop, 2.45)
    slots = straight_slots_map_m(loop.shape_now(), loop.step(2.5, np.zeros((2, 3)) + START,
                                                              np.zeros((2, 3))).leader.pos_map_m, 0.0)
    vel = np.full((2, 3), 0.3)
    migs = [loop.step(2.5 + 0.1 * k, slots, vel).migration for k in range(1, 12)]
    assert [k for k, m in enumerate(migs) if m is not None] == [9]  # at t = 3.5 s, 1 s after arriving


def test_a_late_obstacle_triggers_an_immediate_replan_that_sees_it():
    planner = ScriptedPlanner(_straight())
    loop = _loop(planner)
    _fly(loop, 1.1)
    n = len(planner.calls)
    box = ConvexPolytope.from_box((4.0, 1.0, 0.0), (4.2, 3.0, 3.0))
    loop.add_obstacle("late", box)
    pos = straight_slots_map_m(SHAPE, START, 0.0)
    s = loop.step(1.15, pos, np.zeros((2, 3)))
    assert s.plan is not None and len(planner.calls) == n + 1
    assert any(o is box for o in planner.calls[-1]["obstacles"])
    assert "late" in loop.obstacles


def test_a_late_obstacle_across_the_next_seconds_of_the_path_brakes_first_and_replans_on_the_next_step():
    planner = ScriptedPlanner(_straight())
    loop = _loop(planner)
    steps = _fly(loop, 2.0)
    v0 = steps[-1][1].leader.v_h_m_s
    assert v0 == pytest.approx(0.5)
    n = len(planner.calls)
    lead_x = steps[-1][1].leader.pos_map_m[0]
    # 1.2 m ahead of the leader: its slots reach it within block_check_s (3 s at 0.5 m/s)
    box = ConvexPolytope.from_box((lead_x + 1.2, 1.0, 0.0), (lead_x + 1.4, 3.0, 3.0))
    loop.add_obstacle("late", box)
    pos = straight_slots_map_m(SHAPE, START, 0.0)
    s = loop.step(2.05, pos, np.zeros((2, 3)))
    assert s.plan is None and len(planner.calls) == n  # no solve in the step that brakes
    assert s.status is LoopStatus.HOLDING and "new obstacle" in s.message
    assert loop.blocked_brakes == 1
    # the published trajectory brakes at 2 * a_max = 1 m/s^2 from 0.5 m/s: stopped 0.5 s later
    assert s.trajectory.state_at(2.05).v_h_m_s < v0
    assert s.trajectory.state_at(2.56).v_h_m_s == 0.0
    s = loop.step(2.1, pos, np.zeros((2, 3)))
    assert s.plan is not None and len(planner.calls) == n + 1
    assert any(o is box for o in planner.calls[-1]["obstacles"])
    assert planner.calls[-1]["warm"] is None  # cold: the old solution runs through the obstacle


def test_a_late_obstacle_off_the_path_is_replanned_around_without_braking():
    planner = ScriptedPlanner(_straight())
    loop = _loop(planner)
    _fly(loop, 2.0)
    loop.add_obstacle("aside", ConvexPolytope.from_box((2.0, 5.0, 0.0), (3.0, 6.0, 3.0)))
    s = loop.step(2.05, straight_slots_map_m(SHAPE, START, 0.0), np.zeros((2, 3)))
    assert s.plan is not None and s.status is LoopStatus.FLYING and loop.blocked_brakes == 0


def test_door_narrowing_scales_the_lateral_offsets_gradually_and_restores_them():
    lam = {"v": 0.6}

    class Narrow(ScriptedPlanner):
        def replan(self, now_s, leader, *a, **kw):
            p = super().replan(now_s, leader, *a, **kw)
            from dataclasses import replace
            return replace(p, lambda_lateral=lam["v"])

    loop = _loop(Narrow(_straight()), lateral_rate_m_s=0.2)
    steps = _fly(loop, 3.0)
    q = np.array([s.shape.q_m[0] for _, s in steps])
    assert q[0] == pytest.approx(0.4)
    assert np.all(np.abs(np.diff(q)) <= 0.2 * 0.05 + 1e-12)   # lateral rate bound
    assert q[-1] == pytest.approx(0.24)                       # 0.6 * 0.4, reached after 0.8 s
    lam["v"] = 1.0
    steps = _fly(loop, 5.0, t0=3.05, pos=None)
    assert steps[-1][1].shape.q_m[0] == pytest.approx(0.4)


def test_a_warm_start_that_keeps_postponing_motion_is_restarted_cold():
    class Procrastinator(ScriptedPlanner):
        """Warm replans keep the leader standing (a local optimum); a cold one moves it."""

        def replan(self, now_s, leader, obstacles, target_pos_m, target_radius_m, *, warm=None, cold=None,
                   **kw):
            self.calls.append({"t": now_s, "warm": warm, "cold": cold})
            if cold:
                self.unstuck = True
            if getattr(self, "unstuck", False) and not cold:  # from then on: the shifted previous plan
                return _plan(now_s, _tail(warm.trajectory, now_s, leader.pos_map_m, leader.heading_rad))
            segs = (_straight()(now_s, leader) if cold
                    else [LeaderSegment(3.0, 0.0, 0.0, 0.0), LeaderSegment(20.0, 0.2, 0.0, 0.0)])
            return _plan(now_s, LeaderTrajectory(now_s, tuple(leader.pos_map_m), leader.heading_rad,
                                                 tuple(segs)))

    planner = Procrastinator(None)
    loop = _loop(planner, stall_s=3.0)
    steps = _fly(loop, 5.0)
    cold = [c["t"] for c in planner.calls if c["cold"]]
    assert cold == pytest.approx([3.0]) and loop.stall_restarts == 1
    assert all(c["warm"] is not None for c in planner.calls[1:] if not c["cold"])
    assert dict(steps)[5.0].leader.pos_map_m[0] > 1.3  # moving since the cold replan


def test_a_solver_failure_holds_by_braking_along_the_path_and_retries_with_backoff():
    def fail(now, leader):
        return Plan(status=PlanStatus.SOLVER_FAILED, t0_s=now, solve_time_s=0.01, message="no pattern")

    script = {k: fail for k in range(4, 40)}
    planner = ScriptedPlanner(_straight(), script)
    loop = _loop(planner)
    steps = _fly(loop, 6.0)
    by_t = dict(steps)
    assert by_t[1.95].status is LoopStatus.FLYING
    s = by_t[2.0]
    assert s.status is LoopStatus.HOLDING and "no pattern" in s.message
    assert s.plan.status is PlanStatus.SOLVER_FAILED
    v = [x.leader.v_h_m_s for t, x in steps if t >= 2.0]
    assert v[0] <= 0.5 and v[-1] == 0.0 and all(b <= a + 1e-12 for a, b in zip(v, v[1:], strict=False))
    # braking at 2 * a_max = 1 m/s^2 from 0.5 m/s: stops within 0.5 s, 0.125 m further
    assert by_t[2.6].leader.v_h_m_s == 0.0
    x = [xx.leader.pos_map_m[0] for t, xx in steps if t >= 2.0]
    assert x[-1] - x[0] == pytest.approx(0.125, abs=0.01)
    retries = [c["t"] for c in planner.calls if c["t"] > 2.0]
    assert retries == pytest.approx([3.0, 5.0])  # 1 s, then 2 s later (backoff)
    assert all(xx.status is LoopStatus.HOLDING for t, xx in steps if t >= 2.0)


@pytest.mark.parametrize("status, expected", [
    (PlanStatus.INFEASIBLE_START, LoopStatus.INFEASIBLE_START),
    (PlanStatus.UNREACHABLE_TARGET, LoopStatus.UNREACHABLE_TARGET),
])
def test_infeasible_start_and_unreachable_target_are_named_holds(status, expected):
    def bad(now, leader):
        return Plan(status=status, t0_s=now, solve_time_s=0.0, message="why")

    loop = _loop(ScriptedPlanner(bad))
    s = loop.step(0.0, straight_slots_map_m(SHAPE, START, 0.0), np.zeros((2, 3)))
    assert s.status is expected and s.message.endswith("why")
    assert s.leader.v_h_m_s == 0.0 and s.trajectory.state_at(5.0).v_h_m_s == 0.0


def test_a_planner_exception_becomes_a_hold_not_a_crash():
    planner = ScriptedPlanner(_straight(), {2: lambda now, leader: RuntimeError("boom")})
    steps = _fly(_loop(planner), 1.2)
    s = dict(steps)[1.0]
    assert s.status is LoopStatus.HOLDING and "boom" in s.message


def test_reaching_the_target_stops_replanning():
    planner = ScriptedPlanner(_straight(v=0.5, t_cruise=9.0))
    loop = _loop(planner, target=np.array([3.0, 2.0, 1.0]))
    steps = _fly(loop, 8.0)
    reached = [t for t, s in steps if s.status is LoopStatus.REACHED_TARGET]
    # from x = 1.05: 0.25 m in the first second, then 0.5 m/s; inside the 0.4 m sphere at x >= 2.6
    assert reached[0] == pytest.approx(3.7, abs=0.051)
    assert max(c["t"] for c in planner.calls) < reached[0]
    assert all(s.status is LoopStatus.REACHED_TARGET for t, s in steps if t >= reached[0])


def test_bad_input_is_a_one_line_input_error():
    loop = _loop(ScriptedPlanner(_straight()))
    with pytest.raises(InputError):
        loop.step(0.0, np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(InputError):
        loop.step(0.0, np.full((2, 3), np.nan), np.zeros((2, 3)))
    loop.step(1.0, straight_slots_map_m(SHAPE, START, 0.0), np.zeros((2, 3)))
    with pytest.raises(InputError):
        loop.step(0.5, straight_slots_map_m(SHAPE, START, 0.0), np.zeros((2, 3)))
    with pytest.raises(InputError):
        _loop(ScriptedPlanner(_straight()), target=np.array([np.inf, 0.0, 0.0]))


@pytest.mark.slow  # cold CasADi build and solve: tens of seconds on a shared machine
def test_with_the_real_planner_a_small_world_is_flown_into_the_target_around_a_pillar():
    from swarmpilot.geometry import batch_point_distances

    pillar = ConvexPolytope.from_box((3.2, 1.6, 0.0), (3.6, 2.4, 3.0))
    prm = PlannerParams(replan_period_s=0.5)
    loop = MissionPlannerLoop(prm, SHAPE, BMIN, (7.0, 4.0, 3.0), {"pillar": pillar}, (5.5, 2.0, 1.0), 0.4,
                              START, 0.0)
    fol = []
    steps = _fly(loop, 20.0, dt=0.1, record=fol)
    reached = [t for t, s in steps if s.status is LoopStatus.REACHED_TARGET]
    assert reached, [s.message for _, s in steps if s.message][:3]
    assert reached[0] < 15.0
    plans = [s.plan for t, s in steps if s.plan is not None]
    assert len(plans) >= 5 and all(p.ok for p in plans)
    assert all(p.min_clearance_m >= prm.r_a_m - prm.check_tol_m for p in plans)
    # every replan after the first is warm: the previous plan's re-checked rest kept without a solve
    # (0 candidates) or one warm solve (1 candidate), never the cold enumeration, unless that failed
    warm = [(p.candidates == 0 and bool(p.diagnostics.get("reused"))) or p.candidates == 1 for p in plans[1:]]
    assert sum(warm) >= len(plans[1:]) // 2
    # the (ideal) followers keep r_a from the pillar and stay in the world
    d = batch_point_distances(np.concatenate(fol), [pillar])
    assert float(d.min()) >= prm.r_a_m - prm.check_tol_m
