"""summary.json metrics on hand-made trajectories with known answers."""

import math

import numpy as np
import pytest

from swarmpilot.evaluation.records import MigrationEvent, ReplanEvent, RunEvents
from swarmpilot.evaluation.summary import (
    EvalObstacle,
    EvalScene,
    compute_summary,
    mean_path_curvature_1_m,
)
from swarmpilot.evaluation.trajectories import Trajectories

OFFSETS = np.array([[0.0, 0.0, 0.0], [-0.5, 0.4, 0.0], [-0.5, -0.4, 0.0]])  # leader, two followers


def _straight(speed=1.0, t_end=5.0, y=1.5, z=1.2, dt=0.05):
    t = np.arange(0.0, t_end + 1e-9, dt)
    lead = np.stack([1.0 + speed * t, np.full_like(t, y), np.full_like(t, z)], axis=1)
    pos = lead[:, None, :] + OFFSETS[None, :, :]
    return Trajectories(t, (0, 1, 2), pos, np.zeros((len(t), 3)))


def _scene(obstacles=(), target=(5.0, 1.5, 1.2), radius=0.4):
    return EvalScene("hand", tuple(obstacles), (0.0, 0.0, 0.0), (10.0, 3.0, 2.5), 0.15,
                     target, radius)


def _box(oid, lo, hi):
    from swarmpilot.geometry import ConvexPolytope

    return EvalObstacle(oid, ConvexPolytope.from_box(np.asarray(lo, float), np.asarray(hi, float)))


def test_straight_flight_reaches_the_target_with_known_time_length_and_zero_error():
    traj = _straight()
    s = compute_summary(_scene(), traj, traj.select((1, 2)), RunEvents())
    assert s["exit_status"] == "reached_target" and s["reached_target"] and not s["collided"]
    # leader at x = 1 + t enters the sphere around x = 5 (r = 0.4) at t = 3.6 s
    assert s["flight_time_s"] == pytest.approx(3.6, abs=0.051)
    assert s["maneuvers"] == 0
    assert s["mean_curvature_1_m"] == pytest.approx(0.0, abs=1e-6)
    assert s["formation_error_m"] == {"mean": 0.0, "max": 0.0}
    assert s["min_inter_vehicle_distance_m"] == pytest.approx(0.8)
    # followers evaluated up to arrival: 3.6 m each
    assert [v["id"] for v in s["vehicles"]] == [1, 2]
    assert s["vehicles"][0]["path_length_m"] == pytest.approx(3.6, abs=0.06)
    for key in ("mission", "exit_status", "reached_target", "collided", "flight_time_s", "maneuvers",
                "min_obstacle_distance_m", "min_inter_vehicle_distance_m", "mean_curvature_1_m",
                "formation_error_m", "planner_solve_ms", "vehicles"):
        assert key in s


def test_follower_off_its_slot_blocks_arrival_and_gives_a_timeout():
    traj = _straight()
    slots = traj.select((1, 2))
    shifted = slots.pos_map_m.copy()
    shifted[:, 0, 1] += 0.5  # follower 1 is always 0.5 m from its slot
    slots = Trajectories(slots.t_s, slots.vehicle_ids, shifted, slots.yaw_rad)
    s = compute_summary(_scene(), traj, slots, RunEvents())
    assert not s["reached_target"] and s["exit_status"] == "timeout" and s["flight_time_s"] is None
    assert s["formation_error_m"]["max"] == pytest.approx(0.5)
    assert s["formation_error_m"]["mean"] == pytest.approx(0.25)


def test_a_runner_verdict_is_kept_when_the_target_was_not_reached():
    traj = _straight(t_end=2.0)
    s = compute_summary(_scene(), traj, None, RunEvents(end_status="unreachable_target"))
    assert s["exit_status"] == "unreachable_target" and not s["reached_target"]
    s = compute_summary(_scene(), traj, None, RunEvents())
    assert s["exit_status"] == "timeout"


def test_clearance_to_a_wall_is_the_distance_from_the_nearest_centre():
    wall = _box("wall", (0.0, 2.5, 0.0), (10.0, 2.7, 2.5))
    traj = _straight(y=1.5)  # follower 1 at y = 1.9: 0.6 m from the wall
    s = compute_summary(_scene([wall]), traj, None, RunEvents())
    assert s["min_obstacle_distance_m"] == pytest.approx(0.6, abs=1e-6)
    assert not s["collided"] and s["exit_status"] == "reached_target"


def test_passing_through_an_obstacle_is_a_collision_naming_it():
    pillar = _box("pillar", (3.0, 1.7, 0.0), (3.3, 2.2, 2.5))
    traj = _straight(y=1.5)
    s = compute_summary(_scene([pillar]), traj, None, RunEvents())
    assert s["collided"] and s["exit_status"] == "collision" and s["min_obstacle_distance_m"] == 0.0
    assert s["first_collision"]["with"] == "pillar" and s["first_collision"]["vehicle_id"] == 1
    # follower 1 (x = 0.5 + t) first comes within 0.15 m of the pillar face x = 3.0 at t = 2.35 s
    assert s["first_collision"]["t_s"] == pytest.approx(2.35, abs=0.051)


def test_two_followers_closer_than_two_radii_collide():
    traj = _straight()
    pos = traj.pos_map_m.copy()
    pos[40:, 2, 1] = pos[40:, 1, 1] - 0.25  # follower 2 comes within 0.25 m of follower 1 at t = 2 s
    traj = Trajectories(traj.t_s, traj.vehicle_ids, pos, traj.yaw_rad)
    s = compute_summary(_scene(), traj, None, RunEvents())
    assert s["collided"] and s["first_collision"]["with"] == "vehicle-2"
    assert s["min_inter_vehicle_distance_m"] == pytest.approx(0.25)
    assert s["first_collision"]["t_s"] == pytest.approx(2.0)


def test_landed_samples_are_not_evaluated_but_touching_the_ceiling_is_a_collision():
    traj = _straight(z=0.0)  # standing on the floor the whole time
    s = compute_summary(_scene(target=(5.0, 1.5, 0.0)), traj, None, RunEvents())
    assert not s["collided"]
    traj = _straight(z=2.4)  # 0.1 m under the 2.5 m ceiling, radius 0.15
    s = compute_summary(_scene(target=(5.0, 1.5, 2.4)), traj, None, RunEvents())
    assert s["collided"] and s["first_collision"]["with"] == "world-bounds"


def test_only_migrations_above_one_degree_count_as_maneuvers_and_solve_times_are_summarised():
    p = (1.0, 1.0, 1.0)
    ev = RunEvents(
        migrations=[MigrationEvent(1.0, math.radians(90), p, p), MigrationEvent(2.0, math.radians(0.5), p, p),
                    MigrationEvent(3.0, -math.radians(45), p, p)],
        replans=[ReplanEvent(0.5 * k, float(k + 1), "ok", cost=10.0 - k) for k in range(100)],
    )
    s = compute_summary(_scene(), _straight(), None, ev)
    assert s["maneuvers"] == 2
    assert s["planner_solve_ms"]["max"] == 100.0
    assert s["planner_solve_ms"]["p50"] == pytest.approx(50.5)
    assert s["planner_solve_ms"]["p95"] == pytest.approx(95.05)
    assert s["planner_solve_ms"]["count"] == 100 and s["planner_solve_ms"]["first"] == 1.0
    assert s["planner_solve_ms"]["warm_p50"] == pytest.approx(51.0)  # of 2 .. 100


def test_mean_curvature_of_a_circle_is_one_over_its_radius():
    t = np.linspace(0.0, 10.0, 401)
    th = 0.5 * t  # 1 m/s on a circle of radius 2
    pos = np.stack([2 * np.cos(th), 2 * np.sin(th), np.ones_like(t)], axis=1)
    assert mean_path_curvature_1_m(t, pos) == pytest.approx(0.5, rel=0.02)


def test_a_turn_in_place_while_stopped_adds_no_curvature():
    # east 2 m, stop for 1 s, then north 2 m: a migration corner, not a curve
    t1 = np.linspace(0, 2, 41)
    leg1 = np.stack([t1, 0 * t1, 1 + 0 * t1], axis=1)
    stop = np.repeat(leg1[-1:], 20, axis=0)
    leg2 = np.stack([2 + 0 * t1, t1, 1 + 0 * t1], axis=1)
    pos = np.concatenate([leg1, stop, leg2[1:]])
    t = np.arange(len(pos)) * 0.05
    assert mean_path_curvature_1_m(t, pos) == pytest.approx(0.0, abs=1e-6)


def test_hover_jitter_does_not_inflate_curvature():
    rng = np.random.default_rng(1)
    t = np.arange(0, 10, 0.05)
    pos = np.stack([0.5 * t, np.zeros_like(t), np.ones_like(t)], axis=1) + rng.normal(0, 0.002, (len(t), 3))
    assert mean_path_curvature_1_m(t, pos) < 0.2
