"""Follower control law: curvilinear slots with feed-forward, hold rules and the separation filter."""

import math

import numpy as np
import pytest

from swarmpilot.comms.messages import LeaderTrajectory, VehicleState
from swarmpilot.daemon.follower import (
    ACC_WINDOW_S,
    BLEND_TAU_S,
    WALL_CLEARANCE_M,
    Estimate,
    FollowerCore,
    SafetyFilter,
    Setpoint,
)
from swarmpilot.formation import FollowerSlot, FormationShape, LeaderSegment
from swarmpilot.formation import LeaderTrajectory as FTraj

T0 = 1.8e9  # wall-clock seconds, like the daemons' time base
SHAPE = FormationShape("t", 0.15, (FollowerSlot(1, 0.5, 0.4, 0.0), FollowerSlot(2, 0.5, -0.4, 0.2)))


class Clock:
    def __init__(self, t: float = T0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def traj_msg(segments, *, t0=T0, start=(2.0, 1.0, 1.2), heading=0.0, seq=0, shape=SHAPE, radius=0.0):
    ft = FTraj(t0, start, heading, tuple(LeaderSegment(*s) for s in segments), radius)
    return LeaderTrajectory.from_formation(ft, shape, epoch=1, seq=seq, planner_id="p", planner_priority=1,
                                           dt_s=0.1)


def state(vid, pos, t=T0, health=(), sigma2=0.01):
    cov = ((sigma2, 0.0, 0.0), (0.0, sigma2, 0.0), (0.0, 0.0, sigma2))
    return VehicleState(id=vid, t_s=t, pos_map_m=tuple(pos), vel_map_m_s=(0.0, 0.0, 0.0), yaw_rad=0.0,
                        pos_cov_m2=cov, lifecycle="mission", mode="OFFBOARD", armed=True, health=health)


def est(pos, t=T0):
    return Estimate(t, tuple(pos))


def test_on_a_straight_leg_the_slot_trails_by_p_with_the_leaders_velocity_fed_forward():
    clk = Clock()
    f = FollowerCore(1, stale_after_s=10.0, clock=clk)
    assert f.set_trajectory(traj_msg([(10.0, 0.5, 0.0, 0.0)]))
    clk.t = T0 + 4.0
    out = f.step(est((3.5, 1.4, 1.2)))
    assert out.hold is None
    # leader at x = 2 + 0.5 * 4 = 4.0; follower 0.5 m behind, 0.4 m left, same height
    assert out.desired.pos_map_m == pytest.approx((3.5, 1.4, 1.2), abs=1e-9)
    assert out.cmd.vel_map_m_s == pytest.approx((0.5, 0.0, 0.0), abs=1e-9)
    assert out.cmd.acc_map_m_s2 == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    assert out.leader_pos_map_m == pytest.approx((4.0, 1.0, 1.2))
    assert out.formation_error_m == pytest.approx(0.0, abs=1e-9)


def test_on_a_left_circle_the_left_follower_flies_the_inner_radius_slower_with_centripetal_feed_forward():
    r, v = 2.0, 0.5
    om = v / r
    clk = Clock()
    f = FollowerCore(1, stale_after_s=10.0, clock=clk)  # slot q = +0.4 (left, inside a left turn)
    f.set_trajectory(traj_msg([(20.0, v, 0.0, om)], start=(0.0, 0.0, 1.0)))
    clk.t = T0 + 8.0
    sp = f.step(None).cmd
    centre = np.array([0.0, r])
    rad = np.linalg.norm(np.array(sp.pos_map_m[:2]) - centre)
    assert rad == pytest.approx(r - 0.4, abs=1e-6)
    assert np.linalg.norm(sp.vel_map_m_s) == pytest.approx(v * (1 - 0.4 / r), rel=1e-6)
    acc = np.array(sp.acc_map_m_s2[:2])
    to_centre = centre - np.array(sp.pos_map_m[:2])
    assert np.linalg.norm(acc) == pytest.approx(v * v * (1 - 0.4 / r) / r, rel=1e-6)
    assert float(acc @ to_centre) > 0  # centripetal: towards the centre


def test_a_stale_trajectory_holds_the_last_command_with_zero_velocity_until_a_fresh_one_arrives():
    clk = Clock()
    f = FollowerCore(1, stale_after_s=1.0, clock=clk)
    f.set_trajectory(traj_msg([(30.0, 0.5, 0.0, 0.0)]))
    clk.t = T0 + 0.9
    moving = f.step(None)
    assert moving.hold is None and moving.cmd.vel_map_m_s[0] == pytest.approx(0.5)
    clk.t = T0 + 1.5  # no update for 1.5 s > 1.0 s
    held = f.step(None)
    assert held.hold == "stale"
    assert held.cmd.pos_map_m == moving.cmd.pos_map_m and held.cmd.vel_map_m_s == (0.0, 0.0, 0.0)
    clk.t = T0 + 3.0
    assert f.step(None).cmd.pos_map_m == moving.cmd.pos_map_m  # still holding, not drifting
    f.set_trajectory(traj_msg([(30.0, 0.5, 0.0, 0.0)], seq=1))
    resumed = f.step(None)
    # the slot moved on (leader at x = 3.5); the command leaves the hold point and blends in at
    # 0.5 m/s on top of the slot's own 0.5 m/s
    assert resumed.hold is None and resumed.desired.pos_map_m[0] == pytest.approx(2.0 + 1.5 - 0.5)
    assert resumed.cmd.pos_map_m == pytest.approx(moving.cmd.pos_map_m, abs=1e-6)
    assert resumed.cmd.vel_map_m_s == pytest.approx((1.0, 0.0, 0.0))
    clk.t += 0.8
    mid = f.step(None)
    assert mid.cmd.pos_map_m[0] == pytest.approx(3.4 - (1.05 - 0.4))
    # the planner keeps republishing; 1.05 m are blended out at 0.5 m/s, the last 0.25 m with an
    # exponential tail (BLEND_TAU_S 0.5 s) down to 5 mm: ~3.6 s
    for k in range(50):
        if k % 5 == 0:
            f.set_trajectory(traj_msg([(30.0, 0.5, 0.0, 0.0)], seq=2 + k))
        clk.t += 0.1
        caught_up = f.step(None)
    assert caught_up.cmd == caught_up.desired and caught_up.cmd.vel_map_m_s == pytest.approx((0.5, 0, 0))
    assert f.counters["holds"] == 1


def test_a_replan_that_moves_the_slot_is_blended_in_and_blending_can_be_switched_off():
    for rate in (0.5, 0.0):
        clk = Clock()
        f = FollowerCore(1, stale_after_s=10.0, blend_rate_m_s=rate, clock=clk)
        f.set_trajectory(traj_msg([(30.0, 0.5, 0.0, 0.0)]))
        clk.t = T0 + 1.0
        before = f.step(None)
        f.set_trajectory(traj_msg([(30.0, 0.5, 0.0, 0.0)], start=(2.0, 1.2, 1.2), seq=1))  # 0.2 m left
        clk.t = T0 + 1.04
        after = f.step(None)
        assert after.desired.pos_map_m[1] == pytest.approx(1.6)
        if rate == 0.0:
            assert after.cmd == after.desired
        else:
            assert after.cmd.pos_map_m[1] == pytest.approx(before.cmd.pos_map_m[1], abs=1e-6)  # no jump
            # 0.2 m close at min(rate, offset / BLEND_TAU_S) = 0.4 m/s: the tail slows down, no dead stop
            speed = min(rate, 0.2 / BLEND_TAU_S)
            assert after.cmd.vel_map_m_s[1] == pytest.approx(speed)
            clk.t += 0.04
            assert f.step(None).cmd.pos_map_m[1] == pytest.approx(1.4 + speed * 0.04, abs=1e-6)


def test_leader_loss_holds_at_once_even_with_a_fresh_trajectory():
    clk = Clock()
    f = FollowerCore(1, stale_after_s=5.0, clock=clk)
    f.set_trajectory(traj_msg([(30.0, 0.5, 0.0, 0.0)]))
    clk.t = T0 + 1.0
    a = f.step(None)
    clk.t = T0 + 1.2
    b = f.step(None, leader_lost=True)
    assert b.hold == "leader_lost" and b.cmd.pos_map_m == a.cmd.pos_map_m and b.cmd.vel_map_m_s == (0, 0, 0)


def test_past_the_end_the_leader_stands_and_the_follower_converges_on_its_final_slot():
    clk = Clock()
    f = FollowerCore(1, stale_after_s=100.0, clock=clk)
    f.set_trajectory(traj_msg([(2.0, 0.5, 0.0, 0.0)]))
    clk.t = T0 + 5.0
    out = f.step(None)
    assert out.hold == "ended"
    assert out.cmd.pos_map_m == pytest.approx((2.5, 1.4, 1.2))  # leader stopped at x = 3.0
    assert out.cmd.vel_map_m_s == pytest.approx((0.0, 0.0, 0.0))


def test_without_a_trajectory_it_holds_where_it_was_told_and_a_vehicle_outside_the_shape_holds():
    clk = Clock()
    f = FollowerCore(1, clock=clk)
    slot = Setpoint.hold((1.0, 2.0, 1.5), 0.3)
    out = f.step(est((1.1, 2.0, 1.4)), hold_at=slot)
    assert out.hold == "no_trajectory" and out.cmd == slot
    g = FollowerCore(9, clock=clk)
    g.set_trajectory(traj_msg([(10.0, 0.5, 0.0, 0.0)]))
    out = g.step(est((0.0, 0.0, 1.0)))
    assert out.hold == "not_in_shape" and out.cmd.pos_map_m == (0.0, 0.0, 1.0)


def test_a_trajectory_the_formation_model_refuses_is_counted_and_the_previous_one_kept():
    clk = Clock()
    f = FollowerCore(1, stale_after_s=10.0, clock=clk)
    good = traj_msg([(30.0, 0.5, 0.0, 0.0)])
    assert f.set_trajectory(good)
    # A half turn about the leader itself puts it behind every follower (p <= 0): refused.
    bad = traj_msg([(1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0, math.pi), (5.0, 0.5, 0.0, 0.0)], seq=1)
    clk.t = T0 + 2.0
    assert not f.set_trajectory(bad)
    assert f.counters["bad_trajectory"] == 1 and f.traj_msg is good
    assert f.step(None).hold is None


def test_the_safety_filter_pushes_the_command_out_of_a_neighbours_ball_and_drops_approach_velocity_only():
    clk = Clock()
    sf = SafetyFilter(1, 0.3, neighbour_timeout_s=1.0)
    sf.update(state(2, (1.1, 0.0, 1.0)), clk())
    sp = Setpoint((1.0, 0.0, 1.0), (0.5, 0.2, 0.0), (0.3, 0.0, 0.0), 0.0)
    out, rep = sf.apply(sp, clk())
    assert rep.active and rep.nearest_id == 2 and rep.nearest_m == pytest.approx(0.3)
    assert out.pos_map_m == pytest.approx((0.8, 0.0, 1.0))
    assert out.vel_map_m_s == pytest.approx((0.0, 0.2, 0.0))  # the +x part went towards the neighbour
    # the acceleration feed-forward (the path's curvature) is kept: dropped, a cornering follower flew on
    assert out.acc_map_m_s2 == pytest.approx((0.3, 0.0, 0.0))
    far = Setpoint((0.5, 0.0, 1.0), (0.5, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    same, rep = sf.apply(far, clk())
    assert same == far and not rep.active and rep.nearest_m == pytest.approx(0.6)
    assert sf.interventions == 1


def test_a_safety_push_out_stops_short_of_a_wall_instead_of_pushing_the_follower_into_it():
    from swarmpilot.comms.messages import Obstacle

    clk = Clock()
    sf = SafetyFilter(1, 0.35, neighbour_timeout_s=1.0)
    sf.set_obstacles([Obstacle(id="s3-north", source="map", origin="gcs", t_s=T0,
                               box_min_m=(0.0, 6.0, 0.0), box_max_m=(9.0, 6.2, 2.5))])
    # the squeezed front pair of /tmp/srD1: the neighbour on the inside 0.15 m away, the wall 0.4 m out
    sf.update(state(2, (5.0, 5.45, 1.2)), clk())
    sp = Setpoint((5.0, 5.6, 1.2), (-1.0, 0.0, 0.0), (0.0, 0.5, 0.0), 0.0)
    out, rep = sf.apply(sp, clk())
    assert rep.active
    assert out.pos_map_m[1] == pytest.approx(6.0 - WALL_CLEARANCE_M, abs=1e-4)  # not 5.8, 0.2 from it
    assert sf.wall_limited == 1
    # a command already nearer than the clearance is not pushed any nearer, and away from walls the
    # push-out is the full one
    sf.update(state(2, (5.0, 5.55, 1.2)), clk())
    near_wall, _ = sf.apply(Setpoint((5.0, 5.8, 1.2), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0), clk())
    assert near_wall.pos_map_m[1] == pytest.approx(5.8, abs=1e-4)
    sf.set_obstacles([])
    free, _ = sf.apply(sp, clk())
    assert free.pos_map_m[1] == pytest.approx(5.55 + 0.35, abs=1e-9)
    assert sf.wall_limited == 2


def test_the_safety_filter_carries_a_neighbour_forward_with_its_velocity_for_at_most_0_3_s():
    clk = Clock()
    sf = SafetyFilter(1, 0.35, neighbour_timeout_s=1.0)
    moving = VehicleState(id=2, t_s=clk() - 0.1, pos_map_m=(1.0, 0.0, 1.0), vel_map_m_s=(0.0, 0.5, 0.0),
                          yaw_rad=0.0, pos_cov_m2=((0.01, 0, 0), (0, 0.01, 0), (0, 0, 0.01)),
                          lifecycle="mission", mode="OFFBOARD", armed=True)
    sf.update(moving, clk())  # sent 0.1 s ago, closing on us at 0.5 m/s
    clk.t += 0.1
    assert sf.neighbours(clk())[2] == pytest.approx((1.0, 0.1, 1.0))  # 0.2 s of its velocity
    sp = Setpoint((1.0, 0.4, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    out, rep = sf.apply(sp, clk())
    assert rep.active and out.pos_map_m == pytest.approx((1.0, 0.45, 1.0))  # 0.35 from where it is now
    clk.t += 0.7  # still fresh, but no longer carried forward than 0.3 s
    assert sf.neighbours(clk())[2] == pytest.approx((1.0, 0.15, 1.0))


def test_a_command_leading_its_vehicle_is_compared_with_where_the_neighbours_will_be_by_then():
    clk = Clock()
    sf = SafetyFilter(1, 0.35, neighbour_timeout_s=1.0)
    # a formation flying +x at 0.5 m/s, lagging its slots: the command leads the vehicle by 0.09 m
    # (0.18 s); the neighbour ahead and to the side is 0.377 m from the vehicle, 0.338 m from its command
    own, vel = (1.0, 1.1, 1.5), (0.5, 0.0, 0.0)
    sp = Setpoint((1.09, 1.1, 1.5), vel, (0.0, 0.0, 0.0), 0.0)
    ahead = (1.2, 0.78, 1.5)
    moving = VehicleState(id=3, t_s=clk(), pos_map_m=ahead, vel_map_m_s=vel, yaw_rad=0.0,
                          pos_cov_m2=((0.01, 0, 0), (0, 0.01, 0), (0, 0, 0.01)), lifecycle="mission",
                          mode="OFFBOARD", armed=True)
    sf.update(moving, clk())
    out, rep = sf.apply(sp, clk(), own, vel)
    assert not rep.active and out == sp  # by then it has moved on 0.09 m too: 0.377 m apart
    # the same neighbour standing: the command is inside its ball and is pushed out
    sf.update(state(3, ahead), clk())
    out, rep = sf.apply(sp, clk(), own, vel)
    assert rep.active and float(np.linalg.norm(np.subtract(out.pos_map_m, ahead))) >= 0.35 - 1e-9


def test_a_vehicle_closing_on_a_neighbour_is_held_back_before_it_is_inside_the_ball():
    clk = Clock()
    sf = SafetyFilter(1, 0.35, neighbour_timeout_s=1.0)
    sf.update(state(2, (1.0, 0.0, 1.0)), clk())  # standing
    own, sp = (1.4, 0.0, 1.0), Setpoint((1.4, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    # the vehicle is 0.40 m away and its command 0.36 m (outside the ball), but it moves towards the
    # neighbour at 0.2 m/s: in RESPONSE_LAG_S (0.3 s) it would be 0.34 m away. The command makes no
    # progress towards it and loses its velocity towards it
    toward = Setpoint((1.36, 0.0, 1.0), (-0.2, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    out, rep = sf.apply(toward, clk(), own)
    assert not rep.active  # without the own velocity: the command alone is clear
    out, rep = sf.apply(toward, clk(), own, (-0.2, 0.0, 0.0))
    assert rep.active and out.pos_map_m == pytest.approx((1.4, 0.0, 1.0), abs=1e-9)
    assert out.vel_map_m_s == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    # the same vehicle at rest, or both moving together (a formation flying on), is left alone
    out, rep = sf.apply(sp, clk(), own, (0.0, 0.0, 0.0))
    assert not rep.active and out == sp
    sf.update(VehicleState(id=2, t_s=clk(), pos_map_m=(1.0, 0.0, 1.0), vel_map_m_s=(-0.2, 0.0, 0.0),
                           yaw_rad=0.0, pos_cov_m2=((0.01, 0, 0), (0, 0.01, 0), (0, 0, 0.01)),
                           lifecycle="mission", mode="OFFBOARD", armed=True), clk())
    out, rep = sf.apply(toward, clk(), own, (-0.2, 0.0, 0.0))
    assert not rep.active


def test_the_safety_filter_ignores_itself_stale_neighbours_and_ones_without_an_estimate():
    clk = Clock()
    sf = SafetyFilter(1, 0.3, neighbour_timeout_s=1.0)
    sf.update(state(1, (1.0, 0.0, 1.0)), clk())
    sf.update(state(3, (1.0, 0.05, 1.0), health=("no_estimate",)), clk())
    sf.update(state(4, (1.0, -0.05, 1.0), sigma2=100.0), clk())
    sf.update(state(2, (1.1, 0.0, 1.0)), clk())
    clk.t += 1.5
    sp = Setpoint((1.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    out, rep = sf.apply(sp, clk())
    assert out == sp and not rep.active and rep.nearest_id is None


def test_between_two_close_neighbours_the_command_keeps_the_separation_from_both():
    clk = Clock()
    sf = SafetyFilter(1, 0.3, neighbour_timeout_s=1.0)
    sf.update(state(2, (0.0, 0.2, 1.0)), clk())
    sf.update(state(3, (0.0, -0.2, 1.0)), clk())
    out, rep = sf.apply(Setpoint((0.05, 0.0, 1.0), (0, 0, 0), (0, 0, 0), 0.0), clk())
    for p in ((0.0, 0.2, 1.0), (0.0, -0.2, 1.0)):
        assert np.linalg.norm(np.subtract(out.pos_map_m, p)) >= 0.3 - 1e-6
    assert rep.active


def test_the_follower_applies_the_filter_with_the_formations_separation_by_default():
    clk = Clock()
    f = FollowerCore(1, stale_after_s=10.0, clock=clk)
    f.set_trajectory(traj_msg([(10.0, 0.5, 0.0, 0.0)]))
    assert f.safety.min_separation_m == pytest.approx(0.35)  # 2 * vehicle radius + 0.05 m margin
    clk.t = T0 + 2.0
    slot = f.step(None).desired.pos_map_m
    f.update_neighbour(state(2, (slot[0] + 0.1, slot[1], slot[2]), t=clk()))
    out = f.step(None)
    assert out.safety.active
    assert np.linalg.norm(np.subtract(out.cmd.pos_map_m, (slot[0] + 0.1, slot[1], slot[2]))) == \
        pytest.approx(0.35)


def test_a_command_far_ahead_is_cut_where_the_straight_path_to_it_would_enter_a_neighbours_ball():
    # the corridor run: the rear follower (0.73, 0.56, 1.40) was sent 2.6 m ahead, past the front
    # follower (1.06, 0.57, 1.20); the command point itself was clear of everyone
    clk = Clock()
    sf = SafetyFilter(4, 0.4, neighbour_timeout_s=1.0)
    front = (1.06, 0.57, 1.20)
    own = (0.63, 0.56, 1.40)  # 0.47 m from it
    sf.update(state(2, front), clk())
    sp = Setpoint((3.5, 0.78, 1.4), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    assert sf.apply(sp, clk())[1].active is False  # without the own position: the point is clear
    out, rep = sf.apply(sp, clk(), own)
    assert rep.active and rep.nearest_id == 2
    assert np.linalg.norm(np.subtract(out.pos_map_m, front)) == pytest.approx(0.4, abs=1e-4)
    assert out.pos_map_m[0] < front[0]  # stopped short, behind the front follower
    u = np.subtract(front, out.pos_map_m) / np.linalg.norm(np.subtract(front, out.pos_map_m))
    assert float(np.dot(out.vel_map_m_s, u)) == pytest.approx(0.0, abs=1e-9)  # no speed towards it
    # already closer than the separation (they hovered 0.38 m apart after takeoff): no step towards it
    close = (0.73, 0.56, 1.22)
    out, rep = sf.apply(sp, clk(), close)
    u = np.subtract(front, close) / np.linalg.norm(np.subtract(front, close))
    assert rep.active and float(np.dot(np.subtract(out.pos_map_m, close), u)) <= 1e-9
    assert np.linalg.norm(np.subtract(out.pos_map_m, front)) >= 0.4 - 1e-6
    beside = Setpoint((0.73, 1.5, 1.4), (0.0, 1.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    assert sf.apply(beside, clk(), own) == (beside, sf.apply(beside, clk(), own)[1])
    assert not sf.apply(beside, clk(), own)[1].active  # a path away from it is untouched


def test_the_command_is_kept_within_max_lead_m_of_the_own_position_and_the_leash_is_counted():
    clk = Clock()
    f = FollowerCore(1, stale_after_s=10.0, max_lead_m=1.0, clock=clk)
    f.set_trajectory(traj_msg([(10.0, 1.0, 0.0, 0.0)]))
    clk.t = T0 + 3.0
    slot = f.step(None).desired.pos_map_m  # 2 m along the leg: (4.5, 1.4, 1.2)
    back = (slot[0] - 2.5, slot[1], slot[2])  # a vehicle that lags 2.5 m
    out = f.step(est(back, clk()))
    assert out.desired.pos_map_m == pytest.approx(slot)  # the slot (formation error reference) is kept
    assert np.linalg.norm(np.subtract(out.cmd.pos_map_m, back)) == pytest.approx(1.0)
    assert out.formation_error_m == pytest.approx(2.5)
    assert f.counters["leashed"] == 1
    off = FollowerCore(1, stale_after_s=10.0, max_lead_m=0.0, clock=clk)
    off.set_trajectory(traj_msg([(10.0, 1.0, 0.0, 0.0)]))
    assert off.step(est(back, clk())).cmd.pos_map_m == pytest.approx(slot)


def test_a_replan_that_keeps_the_history_gives_the_same_slots_as_a_rebuild_from_the_start():
    import msgspec

    segs = [(1.0, 0.5, 0.0, 0.2)] * 20
    replan = segs[:6] + [(1.0, 0.4, 0.0, -0.3)] * 14  # the same first 6 s, another future
    clk = Clock()
    kept = FollowerCore(1, stale_after_s=100.0, blend_rate_m_s=0.0, clock=clk)
    kept.set_trajectory(traj_msg(segs))
    for k in range(100):  # fly 4 s along the first plan
        clk.t = T0 + 0.04 * (k + 1)
        kept.step(None)
    new = traj_msg(replan, seq=1)
    assert kept.set_trajectory(msgspec.structs.replace(traj_msg(segs), seq=1))  # a republication
    assert kept.set_trajectory(new)
    assert kept.counters["history_kept"] == 2
    fresh = FollowerCore(1, stale_after_s=100.0, blend_rate_m_s=0.0, clock=clk)
    fresh.set_trajectory(new)
    for _ in range(100):
        clk.t += 0.04
        a, b = kept.step(None), fresh.step(None)
        assert a.cmd.pos_map_m == pytest.approx(b.cmd.pos_map_m, abs=1e-9)
        assert a.cmd.vel_map_m_s == pytest.approx(b.cmd.vel_map_m_s, abs=1e-9)
    # a replan that rewrites the past is rebuilt from the start
    assert kept.set_trajectory(traj_msg([(1.0, 0.3, 0.0, 0.0)] * 20, seq=2))
    assert kept.counters["history_kept"] == 2


def test_drag_feed_forward_adds_drag_per_mass_times_the_commanded_velocity_to_the_acceleration():
    clk = Clock()
    f = FollowerCore(1, stale_after_s=10.0, drag_ff_1_s=1.0, clock=clk)
    f.set_trajectory(traj_msg([(30.0, 0.5, 0.0, 0.0)]))
    clk.t = T0 + 1.0
    out = f.step(None)
    assert out.cmd.acc_map_m_s2 == pytest.approx((0.5, 0.0, 0.0))  # 1/s * 0.5 m/s, on a straight
    assert f.last_cmd.acc_map_m_s2 == pytest.approx((0.0, 0.0, 0.0))  # blending works on the plain command
    held = FollowerCore(1, stale_after_s=10.0, drag_ff_1_s=1.0, clock=clk).step(None)
    assert held.cmd is None or held.cmd.acc_map_m_s2 == (0.0, 0.0, 0.0)


def test_the_acceleration_gain_scales_the_turns_horizontal_feed_forward_and_not_the_drag_term():
    clk = Clock()
    plain = FollowerCore(1, stale_after_s=10.0, clock=clk)
    gained = FollowerCore(1, stale_after_s=10.0, drag_ff_1_s=1.0, acc_ff_gain=1.2, clock=clk)
    for f in (plain, gained):
        f.set_trajectory(traj_msg([(30.0, 0.5, 0.1, 0.3)]))  # climbing left turn, kappa 0.6 1/m
    clk.t = T0 + 2.0
    a, b = plain.step(None).cmd, gained.step(None).cmd
    assert float(np.hypot(*a.acc_map_m_s2[:2])) > 0.1  # the slot really accelerates (a turn)
    want = np.multiply(a.acc_map_m_s2, (1.2, 1.2, 1.0)) + np.multiply(a.vel_map_m_s, 1.0)
    assert b.acc_map_m_s2 == pytest.approx(tuple(want), abs=1e-9)
    assert b.pos_map_m == pytest.approx(a.pos_map_m) and b.vel_map_m_s == pytest.approx(a.vel_map_m_s)


def test_the_slot_acceleration_feeds_forward_the_leader_braking_across_a_segment_boundary():
    clk = Clock()
    f = FollowerCore(1, stale_after_s=10.0, clock=clk)
    f.set_trajectory(traj_msg([(2.0, 1.0, 0.0, 0.0), (2.0, 0.5, 0.0, 0.0)]))  # 1 -> 0.5 m/s at T0 + 2
    clk.t = T0 + 1.0
    assert f.step(None).desired.acc_map_m_s2[0] == pytest.approx(0.0, abs=1e-9)
    clk.t = T0 + 2.0  # the 0.5 m/s drop over the 0.25 s difference window
    assert f.step(None).desired.acc_map_m_s2[0] == pytest.approx(-0.5 / ACC_WINDOW_S, rel=1e-6)


def test_lead_s_commands_the_slot_ahead_while_the_formation_error_stays_against_the_slot_now():
    clk = Clock()
    f = FollowerCore(1, stale_after_s=10.0, lead_s=0.12, blend_rate_m_s=0.0, clock=clk)
    assert f.set_trajectory(traj_msg([(10.0, 0.5, 0.0, 0.0)]))
    clk.t = T0 + 4.0
    out = f.step(est((3.5, 1.4, 1.2)))
    assert out.desired.pos_map_m == pytest.approx((3.5, 1.4, 1.2), abs=1e-9)  # the slot now
    assert out.cmd.pos_map_m == pytest.approx((3.5 + 0.5 * 0.12, 1.4, 1.2), abs=1e-9)
    assert out.cmd.vel_map_m_s == pytest.approx((0.5, 0.0, 0.0), abs=1e-9)
    assert out.formation_error_m == pytest.approx(0.0, abs=1e-9)


def _stacked_landing_spots(*obstacle_args):
    """Each of a stacked pair's daemons computes its landing spot at the end of a 2 m straight (+x)."""
    stacked = FormationShape.from_slots("stack", 0.15, [(1, 0.5, 0.0, -0.2), (2, 0.5, 0.0, 0.2)])
    spots = {}
    for vid in (1, 2):
        clk = Clock()
        f = FollowerCore(vid, stale_after_s=10.0, clock=clk)
        assert f.set_trajectory(traj_msg([(4.0, 0.5, 0.0, 0.0)], shape=stacked))
        clk.t = T0 + 5.0
        out = f.step(None)
        spots[vid] = np.add(out.desired.pos_map_m, f.landing_offset(0.6, *obstacle_args))
    return spots


def test_stacked_slots_land_on_spots_apart_along_the_final_heading_the_same_in_every_vehicle():
    spots = _stacked_landing_spots()
    # as spawned: the lower member lands under its slot, the upper one the formation's length (0 here)
    # + 0.6 m back along the final heading (+x), where the formation came from
    assert spots[1][:2] == pytest.approx((3.5, 1.0), abs=1e-9)
    assert spots[2][0] - spots[1][0] == pytest.approx(-0.6, abs=1e-9)
    assert spots[2][1] == pytest.approx(spots[1][1], abs=1e-9)


def test_a_landing_spot_is_not_spread_towards_a_wall_in_its_descent_column():
    from swarmpilot.comms.messages import Obstacle

    # final heading +x: spreading would move vehicle 1 forward 0.3 m; a wall 0.35 m ahead of the slot
    # (slot x = 2 + 0.5 * 4 - 0.5 = 3.5) stands in the way, a shelf above the slots does not
    wall = Obstacle(id="wall", source="map", origin="gcs", t_s=T0, box_min_m=(3.85, -1.0, 0.0),
                    box_max_m=(4.05, 3.0, 2.5))
    shelf = Obstacle(id="shelf", source="map", origin="gcs", t_s=T0, box_min_m=(2.6, -1.0, 2.0),
                     box_max_m=(3.0, 3.0, 2.2))
    spots = _stacked_landing_spots([wall, shelf], 0.4)
    # the upper layer's spot ahead would be in the wall: spread instead, away from it
    assert spots[1][0] == pytest.approx(3.5, abs=1e-9)  # stays 0.35 m from the wall
    assert spots[2][0] == pytest.approx(2.9, abs=1e-9)  # vehicle 2 moves back the full 0.6 m


def test_a_vehicle_too_close_loses_its_velocity_towards_the_neighbour_even_with_its_command_behind_it():
    clk = Clock()
    sf = SafetyFilter(10, 0.35, neighbour_timeout_s=1.0)
    ahead = (8.35, 3.70, 1.0)
    sf.update(state(4, ahead), clk())  # standing
    own = (8.39, 3.45, 1.0)  # 0.25 m behind it, past its own slot
    behind = Setpoint((8.44, 3.31, 1.0), (0.0, 0.4, 0.0), (0.0, 0.0, 0.0), 0.0)  # the slot's velocity
    out, rep = sf.apply(behind, clk(), own, (0.0, 0.45, 0.0))
    u = np.subtract(ahead, own) / np.linalg.norm(np.subtract(ahead, own))
    assert rep.active and out.pos_map_m == pytest.approx(behind.pos_map_m)  # the position is not the issue
    assert float(np.dot(out.vel_map_m_s, u)) == pytest.approx(0.0, abs=1e-9)
    # a neighbour moving away at 0.3 m/s may be followed at up to that speed
    sf.update(VehicleState(id=4, t_s=clk(), pos_map_m=ahead, vel_map_m_s=(0.0, 0.3, 0.0), yaw_rad=0.0,
                           pos_cov_m2=((0.01, 0, 0), (0, 0.01, 0), (0, 0, 0.01)), lifecycle="mission",
                           mode="OFFBOARD", armed=True), clk())
    out, rep = sf.apply(behind, clk(), own, (0.0, 0.45, 0.0))
    assert float(np.dot(out.vel_map_m_s, u)) == pytest.approx(0.3 * u[1], abs=1e-6)


def test_an_upper_layer_whose_spots_behind_come_near_a_wall_lands_as_far_ahead_instead():
    from swarmpilot.comms.messages import Obstacle

    # the spot behind (x 2.9) would be 0.45 m from a wall: clear of the 0.4 m, not of the 0.2 m more a
    # moving layer keeps; ahead (x 4.1) is clear
    wall = Obstacle(id="wall", source="map", origin="gcs", t_s=T0, box_min_m=(2.25, 1.3, 0.0),
                    box_max_m=(2.45, 3.0, 2.5))
    spots = _stacked_landing_spots([wall], 0.4)
    assert spots[1][:2] == pytest.approx((3.5, 1.0), abs=1e-9)  # the lower member stays
    assert spots[2][:2] == pytest.approx((4.1, 1.0), abs=1e-9)


def test_a_slot_that_stops_after_a_loop_stall_is_not_overrun_by_the_blend():
    clk = Clock()
    f = FollowerCore(1, stale_after_s=10.0, blend_rate_m_s=0.5, clock=clk)
    f.set_trajectory(traj_msg([(30.0, 0.5, 0.0, 0.0)]))
    clk.t = T0 + 1.0
    before = f.step(None)  # flying at 0.5 m/s
    # a replan that stops the leader where it is, seen only after a 0.5 s stall of the loop
    stop = traj_msg([(0.1, 0.0, 0.0, 0.0)], start=(2.5, 1.0, 1.2), seq=1)
    f.set_trajectory(stop)
    clk.t = T0 + 1.5
    after = f.step(None)
    lead = after.cmd.pos_map_m[0] - after.desired.pos_map_m[0]
    # the last command carried on for at most BLEND_LEAD_MAX_S (0.05 m at 0.5 m/s), not the whole 0.5 s
    assert before.cmd.pos_map_m[0] + 0.5 * 0.1 - after.desired.pos_map_m[0] == pytest.approx(lead, abs=1e-6)
    assert lead <= 0.5 * 0.1 + 1e-6


def test_a_replan_that_changes_only_the_future_leaves_the_command_on_the_slot_after_a_loop_gap():
    clk = Clock()
    f = FollowerCore(1, stale_after_s=10.0, blend_rate_m_s=0.5, lead_s=0.12, clock=clk)
    f.set_trajectory(traj_msg([(30.0, 0.6, 0.0, 0.0)]))
    clk.t = T0 + 2.0
    f.step(None)
    # 0.3 s later (a starved loop) a replan arrives that brakes from T0 + 3.0 on, and a republication
    replan = traj_msg([(3.0, 0.6, 0.0, 0.0), (1.0, 0.3, 0.0, 0.0)], seq=1)
    for msg in (replan, traj_msg([(3.0, 0.6, 0.0, 0.0), (1.0, 0.3, 0.0, 0.0)], seq=2)):
        clk.t += 0.3
        f.set_trajectory(msg)
        out = f.step(None)
        assert out.cmd.pos_map_m[0] == pytest.approx(out.desired.pos_map_m[0] + 0.6 * 0.12, abs=1e-9)
        assert out.cmd.vel_map_m_s[0] == pytest.approx(0.6, abs=1e-9)  # no closing rate fed forward


def test_same_motion_until_tells_a_replan_of_the_future_from_one_that_rewrites_the_past():
    from swarmpilot.daemon.follower import same_motion_until

    old = traj_msg([(30.0, 0.6, 0.0, 0.0)])
    cut = traj_msg([(3.0, 0.6, 0.0, 0.0), (1.0, 0.3, 0.0, 0.0)], seq=1)  # brakes from T0 + 3
    assert same_motion_until(old, cut, T0 + 2.9) and same_motion_until(old, old, T0 + 100.0)
    assert not same_motion_until(old, cut, T0 + 3.1)
    assert not same_motion_until(old, traj_msg([(30.0, 0.6, 0.0, 0.0)], start=(2.0, 1.05, 1.2)), T0 + 0.5)
    assert not same_motion_until(old, traj_msg([(30.0, 0.6, 0.0, 0.0)], t0=T0 + 0.1), T0 + 0.5)
    assert not same_motion_until(old, traj_msg([(30.0, 0.6, 0.0, 0.05)]), T0 + 0.5)
    short = traj_msg([(1.0, 0.6, 0.0, 0.0)])  # ends (stands) at T0 + 1
    assert not same_motion_until(short, old, T0 + 1.5) and same_motion_until(short, old, T0 + 0.9)
