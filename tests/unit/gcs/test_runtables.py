"""sim run's tables: wall-time alignment of ground truth, the executed leader, flown migrations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmpilot.comms.messages import LeaderTrajectory
from swarmpilot.config import load_mission
from swarmpilot.formation import LeaderSegment
from swarmpilot.formation import LeaderTrajectory as FT
from swarmpilot.gcs.runtables import (
    GroundTruthLine,
    build_tables,
    executed_migrations,
    leader_on_grid,
    parse_ground_truth,
    sim_to_wall,
)

W0 = 1.8e9


def _line(t_sim, wall, pos=None):
    pos = pos or {30: (1.0, 1.0, 0.0)}
    return GroundTruthLine(t_sim, wall, pos, {i: 0.0 for i in pos}, {i: False for i in pos})


def test_wall_time_is_the_lower_envelope_of_read_delays_and_follows_a_slipping_simulator():
    rng = np.random.default_rng(1)
    t = np.arange(0.0, 20.0, 0.05)
    true_wall = W0 + t + np.where(t > 10, 0.2 * (t - 10) / 10, 0.0)  # slips 0.2 s over the last 10 s
    read = true_wall + rng.uniform(0.0, 0.03, t.shape)  # polling adds 0..30 ms
    read[::7] = true_wall[::7] + 0.001  # some reads come right after the write
    est = sim_to_wall([_line(a, b) for a, b in zip(t, read, strict=True)])
    assert np.max(np.abs(est - true_wall)) < 0.025
    assert np.median(np.abs(est - true_wall)) < 0.005


def test_a_line_with_its_own_wall_stamp_is_used_as_is_and_malformed_lines_are_refused():
    good = {
        "schema": 1,
        "wall_s": W0 + 3,
        "vehicles": [
            {
                "t_s": 1.0,
                "instance": 30,
                "pos_map_m": [1, 2, 0],
                "yaw_rad": 0.1,
                "armed": False,
                "crashed": False,
            }
        ],
    }
    ln = parse_ground_truth(good, W0 + 9)
    assert ln is not None and ln.wall_s == W0 + 3 and ln.pos_map_m[30] == (1.0, 2.0, 0.0)
    assert parse_ground_truth({"schema": 2, "vehicles": []}, W0) is None
    assert parse_ground_truth({"schema": 1, "vehicles": [{"t_s": 1.0}]}, W0) is None
    assert parse_ground_truth([1, 2], W0) is None
    bad = dict(good, vehicles=[dict(good["vehicles"][0], pos_map_m=[1, "x", 0])])
    assert parse_ground_truth(bad, W0) is None


def _msg(ft, epoch=1, seq=0):
    shape = load_mission("config/missions/corridor.yaml").formation
    return LeaderTrajectory.from_formation(
        ft, shape, epoch=epoch, seq=seq, planner_id="gcs", planner_priority=0, dt_s=0.25
    )


def test_the_executed_leader_switches_to_each_trajectory_when_it_was_received():
    a = FT(W0, (0.0, 0.0, 1.0), 0.0, (LeaderSegment(10.0, 1.0, 0.0, 0.0),))
    b = FT(W0 + 2.0, (2.0, 0.0, 1.0), math.pi / 2, (LeaderSegment(10.0, 0.5, 0.0, 0.0),))
    received = [(W0 + 0.1, _msg(a)), (W0 + 2.05, _msg(b, seq=1))]
    grid = np.array([W0 - 1.0, W0 + 1.0, W0 + 2.04, W0 + 4.05])
    pos, yaw = leader_on_grid(grid, received, np.array([9.0, 9.0, 9.0]), 0.3)
    np.testing.assert_allclose(pos[0], [9, 9, 9])  # before any trajectory: the mission's start pose
    assert yaw[0] == pytest.approx(0.3)
    np.testing.assert_allclose(pos[1], [1.0, 0, 1], atol=1e-9)
    np.testing.assert_allclose(pos[2], [2.04, 0, 1], atol=1e-9)  # still the first plan
    np.testing.assert_allclose(pos[3], [2.0, 1.025, 1], atol=1e-9)  # the replan, 2.05 s into it
    assert yaw[3] == pytest.approx(math.pi / 2)


def test_only_turns_flown_before_the_next_replan_count_and_a_repeated_turn_counts_once():
    turn = LeaderSegment(0.0, 0.0, 0.0, 0.0, math.radians(90))
    a = FT(
        W0,
        (0.0, 0.0, 1.0),
        0.0,
        (LeaderSegment(1.0, 0.5, 0.0, 0.0), turn, LeaderSegment(1.0, 0.5, 0.0, 0.0)),
        migration_radius_m=0.8,
    )
    late = FT(W0, (0.0, 0.0, 1.0), 0.0, (LeaderSegment(5.0, 0.5, 0.0, 0.0), turn), migration_radius_m=0.8)
    received = [
        (W0, _msg(a)),
        (W0 + 0.5, _msg(a, seq=1)),
        (W0 + 1.5, _msg(late, seq=2)),
        (W0 + 2.0, _msg(a, seq=3)),
    ]
    flown = executed_migrations(received, W0 + 10.0)
    assert [(round(t - W0, 6), seg) for t, _, seg in flown] == [(1.0, 1)]  # late's turn at +5 s was replaced


def test_build_tables_puts_the_leader_first_move_at_zero_and_samples_everyone_together():
    mission = load_mission("config/missions/corridor.yaml")
    ids = [f.id for f in mission.formation.followers]
    inst = {vid: 30 + k for k, vid in enumerate(ids)}
    gt = []
    for k in range(200):  # 10 s at 20 Hz, vehicles rising at 0.1 m/s
        t = 0.05 * k
        gt.append(_line(t, W0 + t, {30 + j: (float(j), 0.0, 0.1 * t) for j in range(len(ids))}))
    ft = FT(W0 + 3.0, tuple(mission.start_pos_m), mission.start_yaw_rad, (LeaderSegment(5.0, 0.4, 0.0, 0.0),))
    received = [(W0 + 1.0, _msg(ft))]
    desired = {
        vid: (np.array([W0, W0 + 10]), np.array([[float(j), 0.0, 0.0], [float(j), 0.0, 1.0]]))
        for j, vid in enumerate(ids)
    }
    plans = [{"t_s": W0 + 3.5, "solve_ms": 12.5, "status": "ok"}, {"t_s": W0 + 4.0, "solve_ms": None}]
    traj, slots, events = build_tables(mission, inst, gt, received, desired, plans, None)
    assert traj.vehicle_ids == (0, *ids)
    assert traj.t_s[0] == pytest.approx(0.0) and traj.t_s[1] > 0
    assert traj.t_s[0] + events.notes["t_first_move_wall_s"] == pytest.approx(W0 + 3.0, abs=0.051)
    assert traj.sample_rate_hz() == pytest.approx(20.0)
    np.testing.assert_allclose(traj.positions(0)[0], mission.start_pos_m, atol=0.03)
    # ground truth interpolated: vehicle index j rises as 0.1 * t_sim
    k = 40
    t_sim = traj.t_s[k] + events.notes["t_first_move_wall_s"] - W0
    assert traj.positions(ids[2])[k, 2] == pytest.approx(0.1 * t_sim, abs=1e-6)
    assert slots is not None and slots.positions(ids[1])[k, 2] == pytest.approx(0.1 * t_sim, abs=1e-6)
    assert events.notes["leader_max_step_m"]["m"] == pytest.approx(0.4 / 20.0, abs=1e-6)  # no jump
    # plan records without a solve time (no replan that step) are not replans
    assert [r.solve_ms for r in events.replans] == [12.5]
    assert events.replans[0].t_s == pytest.approx(W0 + 3.5 - events.notes["t_first_move_wall_s"])


def test_without_any_leader_motion_the_table_starts_at_the_mission_start_not_at_takeoff():
    mission = load_mission("config/missions/corridor.yaml")
    ids = [f.id for f in mission.formation.followers]
    inst = {vid: 30 + k for k, vid in enumerate(ids)}
    gt = [
        _line(0.05 * k, W0 + 0.05 * k, {30 + j: (float(j), 0.0, min(1.2, 0.1 * 0.05 * k)) for j in range(4)})
        for k in range(400)
    ]
    traj, _, events = build_tables(
        mission, inst, gt, [], {}, [], "timeout", t_start_wall_s=W0 + 12.0, t_end_wall_s=W0 + 15.0
    )
    assert events.notes["t_first_move_wall_s"] == pytest.approx(W0 + 12.0, abs=0.051)
    assert traj.t_s[-1] == pytest.approx(3.0, abs=0.11)  # within two 20 Hz samples
    assert traj.positions(ids[0])[0, 2] == pytest.approx(1.2)  # already at altitude: no takeoff in the table
