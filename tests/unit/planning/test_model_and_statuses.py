"""The symbolic leader model against closed-form arcs, and the planner's cheap failure statuses."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from swarmpilot.formation import FormationShape, LeaderSegment, LeaderTrajectory, straight_slots_map_m
from swarmpilot.geometry import ConvexPolytope
from swarmpilot.planning import LeaderState, Planner, PlannerParams, PlanStatus
from swarmpilot.planning.model import arc, sinc, turn

SHAPE = FormationShape.from_slots("paper-4", 0.15, [(1, 0.5, 0.4, 0.0), (2, 0.5, -0.4, 0.0),
                                                   (3, 0.9, 0.4, 0.2), (4, 0.9, -0.4, 0.2)])


def _box(lo, hi) -> ConvexPolytope:
    return ConvexPolytope.from_box(np.asarray(lo, float), np.asarray(hi, float))


def _eval_arc(pos, phi, vh, vv, om, tau):
    sym = ca.SX.sym("u", 4)
    out, phi_e = arc(ca.DM(pos), phi, sym[0], sym[1], sym[2], sym[3])
    f = ca.Function("f", [sym], [ca.vertcat(out, phi_e)])
    return np.asarray(f([vh, vv, om, tau])).reshape(-1)


@pytest.mark.parametrize("omega", [0.7, -1.3, 1e-5, 0.0])
def test_arc_matches_a_circle_of_radius_v_over_omega(omega):
    pos, phi, vh, vv, tau = np.array([1.0, 2.0, 1.0]), 0.4, 0.8, 0.1, 1.7
    got = _eval_arc(pos, phi, vh, vv, omega, tau)
    if abs(omega) > 1e-9:
        r = vh / omega
        centre = pos[:2] + r * np.array([-math.sin(phi), math.cos(phi)])
        phi_e = phi + omega * tau
        xy = centre + r * np.array([math.sin(phi_e), -math.cos(phi_e)])
    else:
        xy = pos[:2] + vh * tau * np.array([math.cos(phi), math.sin(phi)])
    np.testing.assert_allclose(got[:2], xy, atol=1e-9)
    assert got[2] == pytest.approx(pos[2] + vv * tau, abs=1e-12)
    assert got[3] == pytest.approx(phi + omega * tau, abs=1e-12)


def test_sinc_has_finite_value_and_derivatives_at_zero():
    x = ca.SX.sym("x")
    f = ca.Function("f", [x], [sinc(x), ca.jacobian(sinc(x), x), ca.hessian(sinc(x), x)[0]])
    for v in (0.0, 1e-8, -1e-4, 2e-3):
        val, d1, d2 = (float(a) for a in f(v))
        assert math.isfinite(val) and math.isfinite(d1) and math.isfinite(d2)
        assert val == pytest.approx(1.0 - v * v / 6.0, abs=1e-9)
        assert d2 == pytest.approx(-1.0 / 3.0, abs=1e-3)


def test_symbolic_model_agrees_with_the_numeric_leader_trajectory():
    segs = [LeaderSegment(1.0, 0.5, 0.1, 0.3), LeaderSegment(0.5, 0.0, 0.0, 0.0, alpha_rad=1.2),
            LeaderSegment(2.0, 0.9, -0.05, -0.4)]
    r_mig = 0.77
    traj = LeaderTrajectory(0.0, (1.0, 1.0, 1.0), 0.2, tuple(segs), migration_radius_m=r_mig)
    pos, phi = ca.DM([1.0, 1.0, 1.0]), 0.2
    for sg in segs:
        pos, phi = turn(pos, phi, sg.alpha_rad, r_mig)
        pos, phi = arc(pos, phi, sg.v_h_m_s, sg.v_v_m_s, sg.omega_rad_s, sg.duration_s)
    np.testing.assert_allclose(np.asarray(ca.evalf(pos)).reshape(-1), traj.knots[-1], atol=1e-9)
    assert float(ca.evalf(phi)) == pytest.approx(traj.knot_headings_rad[-1], abs=1e-12)


def _planner(**kw) -> Planner:
    return Planner(PlannerParams(**kw), SHAPE, [0, 0, 0], [12, 6, 3])


def test_a_leader_inside_the_target_gets_at_target_and_no_trajectory():
    plan = _planner().replan(0.0, LeaderState(np.array([5.0, 3.0, 1.2]), 0.0), [], [5.1, 3.0, 1.2], 0.4)
    assert plan.status is PlanStatus.AT_TARGET
    assert plan.trajectory is None and not plan.ok


def test_a_follower_inside_an_obstacle_gives_infeasible_start():
    # follower 1 sits 0.4 m left of the leader line, 0.5 m behind: a box over it
    obs = [_box([1.3, 2.9, 0.0], [1.7, 3.6, 3.0])]
    plan = _planner().replan(0.0, LeaderState(np.array([2.0, 3.0, 1.2]), 0.0), obs, [9.0, 3.0, 1.2], 0.4)
    assert plan.status is PlanStatus.INFEASIBLE_START
    assert plan.trajectory is None and "follower 1" in plan.message


def test_a_target_behind_a_full_wall_is_unreachable():
    obs = [_box([6.0, 0.0, 0.0], [6.2, 6.0, 3.0])]
    plan = _planner().replan(0.0, LeaderState(np.array([2.0, 3.0, 1.2]), 0.0), obs, [9.0, 3.0, 1.2], 0.4)
    assert plan.status is PlanStatus.UNREACHABLE_TARGET
    assert plan.trajectory is None and plan.message


def test_non_finite_leader_state_is_an_input_error():
    from swarmpilot.errors import InputError

    with pytest.raises(InputError):
        _planner().replan(0.0, LeaderState(np.array([np.nan, 3.0, 1.2]), 0.0), [], [9.0, 3.0, 1.2], 0.4)


def test_a_flying_follower_a_little_inside_r_a_does_not_stop_the_plan_but_one_about_to_touch_does():
    # r_a 0.3 m (the shipped missions'); a wall 0.22 m from follower 1's measured position (inside
    # r_a - 0.05, beyond its radius 0.15 + 0.05): the slot the plan starts from is clear; tracking took
    # the vehicle in, and holding would not take it out
    leader = LeaderState(np.array([2.0, 3.0, 1.2]), 0.0)
    fol = straight_slots_map_m(SHAPE, leader.pos_map_m, 0.0)
    far = [_box([0.0, fol[0, 1] + 0.55, 0.0], [9.0, fol[0, 1] + 0.75, 3.0])]  # clear of every slot
    near = fol.copy()
    near[0, 1] += 0.33  # the measured follower 1: 0.22 m from `far`
    plan = _planner(r_a_m=0.3).replan(0.0, leader, far, [6.0, 3.0, 1.2], 0.4, follower_pos_map_m=near)
    assert plan.status is not PlanStatus.INFEASIBLE_START, plan.message
    touching = fol.copy()
    touching[0, 1] += 0.38  # 0.17 m: 2 cm from contact
    plan = _planner(r_a_m=0.3).replan(0.0, leader, far, [6.0, 3.0, 1.2], 0.4, follower_pos_map_m=touching)
    assert plan.status is PlanStatus.INFEASIBLE_START and "follower 1" in plan.message
    slot_near = [_box([0.0, fol[0, 1] + 0.15, 0.0], [9.0, fol[0, 1] + 0.35, 3.0])]  # the slot itself
    plan = _planner(r_a_m=0.3).replan(0.0, leader, slot_near, [6.0, 3.0, 1.2], 0.4)
    assert plan.status is PlanStatus.INFEASIBLE_START
