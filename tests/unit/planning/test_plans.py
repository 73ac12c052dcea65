"""Every plan the planner returns is checked independently: inputs, accelerations, target, the stop
before every turn, and the clearance of the followers flown with the formation model (DESIGN 4) along
the plan; warm starts keep the optimum; failures hold without a trajectory."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from swarmpilot.config import load_mission
from swarmpilot.formation import (
    FormationShape,
    LeaderPath,
    LeaderSegment,
    LeaderTrajectory,
    follower_desired_states,
    migrate,
    r_min_m,
    reframe_shape,
    straight_slots_map_m,
)
from swarmpilot.geometry import ConvexPolytope, batch_signed_point_distances
from swarmpilot.planning import LeaderState, Plan, Planner, PlannerParams, PlanStatus
from swarmpilot.planning.planner import _arc_separation, _ShapeInfo, lambda_floor

MISSIONS = Path(__file__).resolve().parents[3] / "config" / "missions"
SHAPE = FormationShape.from_slots("paper-4", 0.15, [(1, 0.5, 0.4, 0.0), (2, 0.5, -0.4, 0.0),
                                                   (3, 0.9, 0.4, 0.2), (4, 0.9, -0.4, 0.2)])
TOL = 2e-3


def _box(lo, hi) -> ConvexPolytope:
    return ConvexPolytope.from_box(np.asarray(lo, float), np.asarray(hi, float))


def _start(shape: FormationShape, pos, yaw: float, eps=None):
    """Leader re-placed on the envelope sphere (DESIGN 4), as at a mission start."""
    slots = straight_slots_map_m(shape, np.asarray(pos, float), yaw)
    lead, sh = migrate(slots, shape.ids, float(pos[2]), yaw, eps, shape.vehicle_radius_m, name=shape.name,
                       min_separation_m=shape.min_separation_m)
    return np.asarray(lead, float).reshape(3), sh, slots


def follower_positions(plan: Plan, shape: FormationShape, dt_s: float = 0.02) -> np.ndarray:
    """(T, n, 3) followers along the plan, flown with the formation model: arc-length following of
    the planned leader path, the migrations applied from where the followers stand."""
    shp = shape.scaled_lateral(plan.lambda_lateral) if plan.lambda_lateral != 1.0 else shape
    out = []
    pieces = plan.pieces
    for j, piece in enumerate(pieces):
        path = LeaderPath(keep_m=None)
        path.reset(piece.start_pos_map_m, piece.start_heading_rad, piece.t0_s)
        path.append_trajectory(piece, piece.end_time_s)
        ts = np.arange(piece.t0_s, piece.end_time_s + 1e-9, dt_s)
        st = follower_desired_states(shp, path, leader_arc_m=path.arc_at_time(ts),
                                     leader_z_m=path.z_at_time(ts))
        pos = st.pos_map_m
        out.append(pos)
        if j + 1 < len(pieces):  # migration: the followers stay, the leader jumps (plan's pivot)
            nxt = pieces[j + 1]
            shp = reframe_shape(pos[-1], shp.ids, np.asarray(nxt.start_pos_map_m), nxt.start_heading_rad,
                                shp.vehicle_radius_m, min_separation_m=shp.min_separation_m)
    return np.concatenate(out)


def check_plan(plan: Plan, prm: PlannerParams, shape: FormationShape, leader: LeaderState,
               obstacles, target, r_target, bounds) -> float:
    """Assert C_inputs, C_acc, C_target, stop-before-turn; return the followers' min clearance."""
    assert plan.ok and plan.trajectory is not None
    traj = plan.trajectory
    r_min = prm.r_min_m or r_min_m(shape, prm.rho_max)
    v_prev = leader.v_h_m_s
    for k, sg in enumerate(traj.segments):
        assert -TOL <= sg.v_h_m_s <= prm.v_h_max_m_s + TOL
        assert prm.v_v_min_m_s - TOL <= sg.v_v_m_s <= prm.v_v_max_m_s + TOL
        assert abs(sg.omega_rad_s) * r_min <= sg.v_h_m_s + TOL, f"segment {k} turns tighter than R_min"
        if sg.alpha_rad != 0.0:
            # the leader stands during a turn: it slows to what one control step allows before it,
            # however long the turn step lasts (it used to stop dead from a_max * delta)
            assert sg.v_h_m_s == 0.0 and sg.omega_rad_s == 0.0, "a turn only while stopped"
            assert v_prev <= prm.a_max_m_s2 * prm.dt_s + TOL, f"segment {k}: no stop from speed"
        else:
            assert abs(sg.v_h_m_s - v_prev) <= prm.a_max_m_s2 * sg.duration_s + TOL, f"segment {k}: C_acc"
        v_prev = sg.v_h_m_s
    assert np.linalg.norm(traj.knots[-1] - np.asarray(target)) <= r_target + TOL
    assert plan.n_maneuvers == sum(1 for sg in traj.segments if abs(sg.alpha_rad) > math.radians(1.0))
    pos = follower_positions(plan, shape).reshape(-1, 3)
    lo, hi = bounds
    assert np.all(pos >= np.asarray(lo) - TOL) and np.all(pos <= np.asarray(hi) + TOL)
    if not obstacles:
        return math.inf
    return float(batch_signed_point_distances(pos, obstacles).min())


def _open_box_case(c1=75.0, start=(2.0, 3.0, 1.2), **kw):
    prm = PlannerParams(c1=c1, **kw)
    lead, shape, slots = _start(SHAPE, list(start), 0.0)
    pl = Planner(prm, shape, [0, 0, 0], [12, 6, 3])
    return prm, shape, pl, LeaderState(lead, 0.0), slots


def test_a_plan_past_a_pillar_satisfies_every_constraint_and_keeps_r_a():
    prm, shape, pl, leader, slots = _open_box_case()
    obs = [_box([5.0, 2.4, 0.0], [5.6, 3.4, 3.0])]
    target = [9.0, 3.2, 1.2]
    plan = pl.replan(0.0, leader, obs, target, 0.4, follower_pos_map_m=slots)
    assert plan.status is PlanStatus.OK, plan.message
    clear = check_plan(plan, prm, shape, leader, obs, target, 0.4, ([0, 0, 0], [12, 6, 3]))
    assert clear >= prm.r_a_m - prm.check_tol_m
    assert plan.min_clearance_m >= prm.r_a_m - prm.check_tol_m
    assert plan.solve_time_s > 0 and plan.iterations > 0


def _slot_speed_steps(plan: Plan, shape: FormationShape, dt_s: float = 0.02) -> float:
    """Largest step of a follower's speed over the leader's, v_i / v_L (curvature steps only: samples
    next to a step of the leader's own speed are left out), flown with the formation model."""
    pos = follower_positions(plan, shape, dt_s)
    ts = plan.t0_s + dt_s * (np.arange(len(pos) - 1) + 0.5)
    v_lead = np.array([plan.trajectory.state_at(t).v_h_m_s for t in ts])
    v_fol = np.linalg.norm(np.diff(pos[:, :, :2], axis=0), axis=2) / dt_s
    ratio = v_fol / np.maximum(v_lead, 1e-9)[:, None]
    steady = np.abs(np.diff(v_lead)) < 1e-9
    use = (v_lead[1:] > 0.2) & (v_lead[:-1] > 0.2) & steady
    use[1:] &= steady[:-1]
    use[:-1] &= steady[1:]
    return float(np.abs(np.diff(ratio, axis=0))[use].max())


def test_a_follower_slot_speed_steps_by_no_more_than_the_bound_where_the_path_bends():
    # v_i = v_L (1 - lambda q kappa): a step of the path's curvature steps the slots' speeds (Table I:
    # 0.45 m/s, and two followers met). C_curv bounds it at v_h_max; the paper's model does not.
    obs = [_box([5.0, 2.4, 0.0], [5.6, 3.4, 3.0])]
    steps = {}
    for bound in (None, 0.1):
        prm, shape, pl, leader, slots = _open_box_case(slot_speed_step_max_m_s=bound)
        plan = pl.replan(0.0, leader, obs, [9.0, 3.2, 1.2], 0.4, follower_pos_map_m=slots)
        assert plan.ok, plan.message
        check_plan(plan, prm, shape, leader, obs, [9.0, 3.2, 1.2], 0.4, ([0, 0, 0], [12, 6, 3]))
        steps[bound] = _slot_speed_steps(plan, shape) * prm.v_h_max_m_s
    assert steps[0.1] <= 0.1 + 0.02  # the slack at low speed (nlp.CURV_EPS) and sampling
    assert steps[None] >= 0.15


def test_a_warm_start_from_the_plan_itself_keeps_the_optimum():
    prm, shape, pl, leader, slots = _open_box_case(reuse_tol_m=0.0)  # really re-solve
    obs = [_box([5.0, 2.4, 0.0], [5.6, 3.4, 3.0])]
    target = [9.0, 3.2, 1.2]
    cold = pl.replan(0.0, leader, obs, target, 0.4, follower_pos_map_m=slots)
    assert cold.ok, cold.message
    warm = pl.replan(0.0, leader, obs, target, 0.4, warm=cold, follower_pos_map_m=slots)
    assert warm.ok, warm.message
    assert warm.candidates == 1
    assert warm.cost == pytest.approx(cold.cost, rel=0.02, abs=0.05)
    assert warm.t_end_s == pytest.approx(cold.t_end_s, abs=0.3)


def test_a_receding_horizon_re_solve_restarts_at_the_shifted_solution_and_keeps_its_cost():
    """Re-solving every period (no reuse) from the exactly shifted previous solution and its
    multipliers: every plan passes the checks, costs what the re-gridded cold-started solve costs,
    and takes fewer IPOPT iterations in total."""
    obs = [_box([5.0, 2.4, 0.0], [5.6, 3.4, 3.0])]
    target = [9.0, 3.2, 1.2]
    runs = {}
    for shift_on in (True, False):
        prm, shape, pl, leader, slots = _open_box_case(reuse_tol_m=0.0, warm_shift=shift_on)
        plan = pl.replan(0.0, leader, obs, target, 0.4, follower_pos_map_m=slots)
        assert plan.ok, plan.message
        its, costs = [], []
        for k in range(1, 5):
            st = plan.trajectory.state_at(0.5 * k)
            now = LeaderState.of(st)
            nxt = pl.replan(0.5 * k, now, obs, target, 0.4, warm=plan)
            assert nxt.ok, nxt.message
            assert bool(nxt.diagnostics.get("warm_shift")) is shift_on
            assert check_plan(nxt, prm, shape, now, obs, target, 0.4, ([0, 0, 0], [12, 6, 3])) >= \
                prm.r_a_m - prm.check_tol_m
            its.append(nxt.iterations)
            costs.append(nxt.cost)
            plan = nxt
        runs[shift_on] = (its, costs)
    assert sum(runs[True][0]) < sum(runs[False][0])
    np.testing.assert_allclose(runs[True][1], runs[False][1], rtol=0.02, atol=0.05)


def test_an_unchanged_problem_keeps_the_rest_of_the_plan_and_a_new_obstacle_forces_a_solve():
    prm, shape, pl, leader, slots = _open_box_case()
    obs = [_box([5.0, 2.4, 0.0], [5.6, 3.4, 3.0])]
    target = [9.0, 3.2, 1.2]
    plan = pl.replan(0.0, leader, obs, target, 0.4, follower_pos_map_m=slots)
    assert plan.ok, plan.message
    st = plan.trajectory.state_at(0.5)
    now = LeaderState.of(st)
    kept = pl.replan(0.5, now, obs, target, 0.4, warm=plan)
    assert kept.ok and kept.diagnostics.get("reused") and kept.iterations == 0
    assert kept.trajectory.knot_times_s[0] == pytest.approx(0.5)
    assert kept.t_end_s == pytest.approx(plan.t_end_s, abs=1e-9)
    for t in np.linspace(0.5, plan.t_end_s, 25):
        np.testing.assert_allclose(kept.trajectory.state_at(t).pos_map_m,
                                   plan.trajectory.state_at(t).pos_map_m, atol=1e-6)
    check_plan(kept, prm, shape, now, obs, target, 0.4, ([0, 0, 0], [12, 6, 3]))
    # a late obstacle across the planned path: the plan is not kept
    late = [*obs, _box([7.0, 2.0, 0.0], [7.2, 4.2, 3.0])]
    fresh = pl.replan(0.5, now, late, target, 0.4, warm=plan)
    assert not fresh.diagnostics.get("reused")
    if fresh.ok:
        assert check_plan(fresh, prm, shape, now, late, target, 0.4, ([0, 0, 0], [12, 6, 3])) >= \
            prm.r_a_m - prm.check_tol_m


def test_a_target_behind_the_formation_is_reached_by_a_turn_on_the_spot_when_turns_are_free():
    prm, shape, pl, leader, slots = _open_box_case(c1=0.0, start=(7.0, 3.0, 1.2))
    target = [4.0, 3.0, 1.2]
    plan = pl.replan(0.0, leader, [], target, 0.4, follower_pos_map_m=slots)
    assert plan.ok, plan.message
    assert plan.n_maneuvers >= 1 and plan.turns[0].t_s == pytest.approx(0.0)
    assert plan.turn_now_rad == pytest.approx(plan.turns[0].alpha_rad)
    check_plan(plan, prm, shape, leader, [], target, 0.4, ([0, 0, 0], [12, 6, 3]))
    # a re-solve while that turn is due is not restarted from the shifted solution (the loop
    # migrates first; a shifted start would carry the turn once more)
    solving = Planner(prm.model_copy(update={"reuse_tol_m": 0.0}), shape, [0, 0, 0], [12, 6, 3])
    again = solving.replan(0.0, leader, [], target, 0.4, warm=plan, follower_pos_map_m=slots)
    assert again.ok and not again.diagnostics.get("reused") and not again.diagnostics.get("warm_shift")
    assert again.n_maneuvers == plan.n_maneuvers


def test_a_spent_solve_budget_flies_the_first_safe_plan_instead_of_trying_more_turn_patterns():
    target = [4.0, 3.0, 1.2]
    full = _open_box_case(c1=0.0, start=(7.0, 3.0, 1.2))
    budget = _open_box_case(c1=0.0, start=(7.0, 3.0, 1.2), max_solve_s=1e-6)
    plans = [pl.replan(0.0, leader, [], target, 0.4, follower_pos_map_m=slots)
             for _prm, _shape, pl, leader, slots in (full, budget)]
    assert plans[0].ok and plans[0].candidates >= 2
    assert plans[1].ok and plans[1].candidates < plans[0].candidates
    assert any("solve budget" in o for o in plans[1].diagnostics["outcomes"])
    prm, shape, _pl, leader, _slots = budget
    check_plan(plans[1], prm, shape, leader, [], target, 0.4, ([0, 0, 0], [12, 6, 3]))


def test_a_solver_that_cannot_converge_gives_solver_failed_and_no_trajectory():
    # a small layout (its NLP builds fast) and 5 iterations: IPOPT stops before converging
    prm, shape, pl, leader, slots = _open_box_case(max_iter=5, n_steps=8, m_steps=4, n_sub=2)
    obs = [_box([5.0, 2.4, 0.0], [5.6, 3.4, 3.0])]
    plan = pl.replan(0.0, leader, obs, [9.0, 3.2, 1.2], 0.4, follower_pos_map_m=slots)
    assert plan.status is PlanStatus.SOLVER_FAILED
    assert plan.trajectory is None and plan.pieces == () and plan.message


def _mission_plan(name: str, c1: float | None = None):
    m = load_mission(MISSIONS / f"{name}.yaml")
    prm = m.planner if c1 is None else m.planner.model_copy(update={"c1": c1})
    lead, shape, slots = _start(m.formation, m.start_pos_m, m.start_yaw_rad, prm.migration_eps_m)
    pl = Planner(prm, shape, m.world.bounds.min_m, m.world.bounds.max_m)
    obs = [o.polytope for o in m.world.obstacles if not o.hidden]
    leader = LeaderState(lead, m.start_yaw_rad)
    plan = pl.replan(0.0, leader, obs, m.target_pos_m, m.target_radius_m, follower_pos_map_m=slots)
    return m, prm, shape, leader, obs, plan


@pytest.mark.slow
@pytest.mark.parametrize("name", ["corridor", "tight-corner", "office", "corridor-10"])
def test_the_shipped_missions_get_a_plan_that_passes_every_check(name):
    m, prm, shape, leader, obs, plan = _mission_plan(name)
    assert plan.ok, plan.message
    clear = check_plan(plan, prm, shape, leader, obs, m.target_pos_m, m.target_radius_m,
                       (m.world.bounds.min_m, m.world.bounds.max_m))
    assert clear >= prm.r_a_m - prm.check_tol_m - 0.02


@pytest.mark.slow
def test_the_tight_corner_is_passed_only_with_a_migration_whatever_c1():
    # 1.35 m wide, the shape may not compress: no arc of R_min fits, a stop-and-turn does
    for c1 in (0.0, 1000.0):
        m, prm, shape, leader, obs, plan = _mission_plan("tight-corner", c1=c1)
        assert plan.ok, plan.message
        assert plan.n_maneuvers >= 1 and plan.lambda_lateral == 1.0
        assert any("turns@[]" in o for o in plan.diagnostics["outcomes"])  # the turn-free try failed
        check_plan(plan, prm, shape, leader, obs, m.target_pos_m, m.target_radius_m,
                   (m.world.bounds.min_m, m.world.bounds.max_m))


def test_c1_decides_between_a_turn_on_the_spot_and_a_u_turn_arc():
    free = _open_box_case(c1=0.0, start=(7.0, 3.0, 1.2))
    costly = _open_box_case(c1=1000.0, start=(7.0, 3.0, 1.2))
    plans = []
    for prm, shape, pl, leader, slots in (free, costly):
        plan = pl.replan(0.0, leader, [], [4.0, 3.0, 1.2], 0.4, follower_pos_map_m=slots)
        assert plan.ok, plan.message
        check_plan(plan, prm, shape, leader, [], [4.0, 3.0, 1.2], 0.4, ([0, 0, 0], [12, 6, 3]))
        plans.append(plan)
    assert plans[0].n_maneuvers >= 1
    assert plans[1].n_maneuvers == 0


@pytest.mark.slow
def test_the_shape_does_not_widen_while_followers_are_still_in_the_door_and_a_late_panel_is_avoided():
    m, prm, shape, leader, known, plan = _mission_plan("office")
    assert plan.ok and plan.lambda_lateral < 0.9, "the 1.0 m door needs a compressed shape"
    every = [o.polytope for o in m.world.obstacles]  # the late panel is now known
    t = 6.0  # the leader is past the door, the rear followers are still in it
    st = plan.trajectory.state_at(t)
    now = LeaderState.of(st)
    fol = follower_positions(plan, shape, dt_s=0.02)[int(round(t / 0.02))]
    nxt = Planner(prm, shape, m.world.bounds.min_m, m.world.bounds.max_m).replan(
        t, now, every, m.target_pos_m, m.target_radius_m, warm=plan, follower_pos_map_m=fol)
    assert nxt.ok, nxt.message
    assert nxt.lambda_lateral <= plan.lambda_lateral + 1e-6
    clear = check_plan(nxt, prm, shape, now, every, m.target_pos_m, m.target_radius_m,
                       (m.world.bounds.min_m, m.world.bounds.max_m))
    assert clear >= prm.r_a_m - prm.check_tol_m - 0.02


# --- shapes a migration leaves (set by where the followers stood), the narrowed shape on arcs ---

def _pair_distances(shape: FormationShape, lam: float) -> np.ndarray:
    pts = shape.slots_leader_frame_m() * np.array([1.0, lam, 1.0])
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    return d[np.triu_indices(len(pts), 1)]


def test_a_shape_whose_envelope_centre_is_off_the_leader_axis_is_checked_where_it_flies():
    # The leader 0.15 m left of the followers' centre line, as after a migration from real
    # positions. With the offsets from the envelope centre (+-0.4 m instead of +0.25 / -0.55) the
    # exact check saw the right-hand followers 0.15 m farther from a wall on the right than the
    # formation model flies them (corridor, c1 0, seed 1: 0.282 m checked, 0.252 m flown).
    slots = straight_slots_map_m(SHAPE, np.array([2.0, 3.0, 1.2]), 0.0)
    lead = np.array([2.2, 3.15, 1.2])
    shape = reframe_shape(slots, SHAPE.ids, lead, 0.0, 0.15, min_separation_m=SHAPE.min_separation_m)
    c, _ = shape.envelope()
    assert abs(c[1]) > 0.14  # the precondition of the old model is really broken
    wall = [ConvexPolytope.from_box(np.array([0.0, 0.0, 0.0]), np.array([12.0, 2.3, 3.0]))]
    prm = PlannerParams()
    pl = Planner(prm, shape, [0, 0, 0], [12, 6, 3])
    info = _ShapeInfo(shape, prm)
    traj = LeaderTrajectory(0.0, tuple(lead), 0.0, (LeaderSegment(6.0, 0.5, 0.0, 0.0),),
                            migration_radius_m=info.r_mig)
    plan = Plan(status=PlanStatus.OK, t0_s=0.0, solve_time_s=0.0, trajectory=traj, pieces=(traj,),
                lambda_lateral=1.0)
    for lam in (1.0, 0.7):
        flown = batch_signed_point_distances(
            follower_positions(dataclasses.replace(plan, lambda_lateral=lam), shape).reshape(-1, 3),
            wall).min()
        assert pl._check_clearance(traj, wall, info, lam) == pytest.approx(flown, abs=0.01)
    assert flown == pytest.approx(3.15 - 0.55 * 0.7 - 2.3, abs=0.01)


def test_the_lateral_offsets_before_a_turn_are_the_shapes_own():
    slots = straight_slots_map_m(SHAPE, np.array([2.0, 3.0, 1.2]), 0.0)
    shape = reframe_shape(slots, SHAPE.ids, [2.2, 3.1, 1.2], 0.0, 0.15, min_separation_m=0.3)
    info = _ShapeInfo(shape, PlannerParams())
    assert np.allclose(info.q_of(np.zeros(1), 0.7)[0], 0.7 * shape.q_m)
    assert np.allclose(info.p_of(np.zeros(1))[0], shape.p_m)


def test_narrowing_after_a_migration_never_widens_the_shape_and_never_brings_a_pair_closer():
    # a bent shape: followers 1 and 3 (one side) 0.32 m apart, below the 0.40 m separation floor
    bent = FormationShape.from_slots("bent", 0.15, [(1, 0.5, 0.4, 0.0), (2, 0.5, -0.4, 0.0),
                                                   (3, 0.75, 0.35, 0.2), (4, 0.9, -0.4, 0.2)], 0.3)
    sep = 0.40
    assert _pair_distances(bent, 1.0).min() < sep
    for lam_ref in (0.6, 0.8, 1.0):
        lam = lambda_floor(bent, sep, 1e-6, lam_ref=lam_ref)
        assert lam <= lam_ref + 1e-9
        need = np.minimum(_pair_distances(bent, lam_ref), sep)
        assert np.all(_pair_distances(bent, lam) >= need - 1e-6)
        if lam > 0.01:
            assert np.any(_pair_distances(bent, lam - 0.01) < need - 1e-6)
    # a shape that keeps the separation: the floor is where the side-by-side pairs reach it
    assert lambda_floor(SHAPE, sep, 1e-6) == pytest.approx(0.5, abs=1e-5)
    assert lambda_floor(SHAPE, sep, 1e-6, lam_ref=0.8) == pytest.approx(0.5, abs=1e-5)


def test_narrowing_is_limited_to_what_keeps_the_arc_separation_at_r_min():
    shape = load_mission(MISSIONS / "corridor-10.yaml").formation
    prm = PlannerParams(arc_separation_margin_m=0.10)
    info = _ShapeInfo(shape, prm)
    plain = lambda_floor(shape, shape.min_separation_m, -1e-9)
    assert info.lam_lb > plain + 0.02
    assert _arc_separation(shape, info.r_min, info.lam_lb) >= 0.40 - 1e-6
    assert _arc_separation(shape, info.r_min, info.lam_lb - 0.01) < 0.40 - 1e-6
    # paper-4 narrows to 0.5 (side by side pairs 0.4 m apart), which its arcs allow: unchanged
    p4 = load_mission(MISSIONS / "corridor.yaml").formation
    info4 = _ShapeInfo(p4, PlannerParams(lambda_min=0.5))
    assert info4.lam_lb == pytest.approx(0.5)
    assert info4.r_min >= r_min_m(p4, 1.4)
