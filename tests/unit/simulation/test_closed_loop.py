"""Closed-loop harness with a scripted planner loop (a test double): plant, sensing, collisions, records."""

import numpy as np
import pytest

from swarmpilot.config import load_mission
from swarmpilot.evaluation.trajectories import HEADER
from swarmpilot.formation import LeaderSegment, LeaderTrajectory
from swarmpilot.planning import LeaderState, LoopStatus, LoopStep
from swarmpilot.simulation.closed_loop import SimOptions, simulate_mission
from swarmpilot.simulation.plant import PlantParams

FORMATION = """version: 1
name: two
vehicle_radius_m: 0.15
followers:
  - {id: 1, p_m: 0.5, q_m: 0.4, h_m: 0.0}
  - {id: 2, p_m: 0.5, q_m: -0.4, h_m: 0.0}
"""


class StraightLoop:
    """Leader straight ahead at `speed` from t = 1 s (ramp at 0.5 m/s^2); holds at the target."""

    def __init__(self, mission, speed=0.8):
        self.shape = mission.formation
        segs = [LeaderSegment(1.0, 0.0, 0.0, 0.0)]
        n = 10
        for i in range(n):  # ramp up in 10 steps
            segs.append(LeaderSegment(speed / 0.5 / n, speed * (i + 1) / n, 0.0, 0.0))
        dist = float(np.linalg.norm(mission.target_pos_m - mission.start_pos_m))
        segs.append(LeaderSegment(max(dist - speed * speed / 1.0, 0.0) / speed, speed, 0.0, 0.0))
        self.traj = LeaderTrajectory(0.0, tuple(mission.start_pos_m), mission.start_yaw_rad, tuple(segs))
        self.target, self.r = mission.target_pos_m, mission.target_radius_m
        self.added = []
        self.replans = 0

    def add_obstacle(self, oid, poly):
        self.added.append(oid)

    def step(self, now_s, pos, vel):
        st = self.traj.state_at(now_s)
        if np.linalg.norm(st.pos_map_m - self.target) <= self.r:
            self.traj = LeaderTrajectory(now_s, tuple(st.pos_map_m), st.heading_rad, ())
            st = self.traj.state_at(now_s)
        leader = LeaderState.of(st)
        plan = None
        if now_s >= 0.5 * self.replans:
            self.replans += 1

            class P:  # what the harness reads of a Plan
                solve_time_s, status, cost, n_maneuvers, lambda_lateral = 0.002, "ok", 10.0 - now_s, 0, 1.0

            plan = P()
        status = LoopStatus.REACHED_TARGET if st.v_h_m_s == 0 and now_s > 2 else LoopStatus.FLYING
        return LoopStep(status, leader, self.traj, self.shape, plan=plan)


def _mission(tmp_path, obstacles="", target=(8.0, 3.0, 1.2)):
    (tmp_path / "f.yaml").write_text(FORMATION)
    (tmp_path / "w.yaml").write_text(
        "version: 1\nbounds: {min_m: [0, 0, 0], max_m: [12, 6, 2.5]}\nobstacles:\n" + (obstacles or "  []\n"))
    (tmp_path / "m.yaml").write_text(
        "version: 1\nname: unit\nworld: w.yaml\nformation: f.yaml\n"
        "start: {position_m: [2.0, 3.0, 1.2], yaw_deg: 0}\n"
        f"target: {{position_m: {list(target)}, radius_m: 0.4}}\n"
        "sensing_range_m: 2.0\n")
    return load_mission(tmp_path / "m.yaml")


def test_straight_flight_reaches_the_target_with_a_real_but_small_formation_error(tmp_path):
    mission = _mission(tmp_path)
    res = simulate_mission(mission, SimOptions(seed=1), loop_factory=lambda m, p: StraightLoop(m))
    s = res.summary
    assert s["exit_status"] == "reached_target" and s["maneuvers"] == 0
    assert 0.0 < s["formation_error_m"]["mean"] < 0.05
    assert s["formation_error_m"]["max"] < 0.3
    # t_s starts at the leader's first move (1 s of standing is cut) and is sampled at 20 Hz
    assert res.traj.t_s[0] == 0.0 and res.traj.sample_rate_hz() == pytest.approx(20.0)
    assert res.traj.vehicle_ids == (0, 1, 2)
    # 6 m less the 0.4 m target radius, at 0.8 m/s after a 1 s ramp: about 7.5 s
    assert 7.0 < s["flight_time_s"] < 8.5
    assert s["planner_solve_ms"]["p50"] == pytest.approx(2.0)


def test_same_seed_gives_the_same_run_and_another_seed_a_different_one(tmp_path):
    mission = _mission(tmp_path)
    opts = SimOptions(seed=5, plant=PlantParams(accel_noise_m_s2=0.3))
    a = simulate_mission(mission, opts, loop_factory=lambda m, p: StraightLoop(m))
    b = simulate_mission(mission, opts, loop_factory=lambda m, p: StraightLoop(m))
    c = simulate_mission(mission, SimOptions(seed=6, plant=PlantParams(accel_noise_m_s2=0.3)),
                         loop_factory=lambda m, p: StraightLoop(m))
    np.testing.assert_array_equal(a.traj.pos_map_m, b.traj.pos_map_m)
    assert not np.array_equal(a.traj.pos_map_m, c.traj.pos_map_m)


def test_a_hidden_obstacle_is_handed_to_the_loop_when_a_follower_comes_within_sensing_range(tmp_path):
    obs = "  - {id: late, box: {min_m: [6.0, 4.5, 0], max_m: [6.5, 5.5, 2.5]}, hidden: true}\n"
    mission = _mission(tmp_path, obs)
    loops = []

    def factory(m, p):
        loops.append(StraightLoop(m))
        return loops[-1]

    res = simulate_mission(mission, SimOptions(), loop_factory=factory)
    assert loops[0].added == ["late"]
    sensed = res.summary["sensed_obstacles"][0]
    k = int(np.argmin(np.abs(res.traj.t_s - sensed["t_s"])))
    # at that time follower 1 (y = 3.4) is about 2 m from the box's corner region
    p1 = res.traj.positions(1)[k]
    d = np.hypot(max(6.0 - p1[0], 0.0), 4.5 - p1[1])
    assert d == pytest.approx(2.0, abs=0.1)
    assert res.summary["exit_status"] == "reached_target"


def test_flying_into_an_obstacle_stops_the_run_as_a_collision_naming_it(tmp_path):
    obs = "  - {id: pillar, box: {min_m: [5.0, 3.2, 0], max_m: [5.4, 3.6, 2.5]}}\n"
    mission = _mission(tmp_path, obs)
    res = simulate_mission(mission, SimOptions(), loop_factory=lambda m, p: StraightLoop(m))
    s = res.summary
    assert s["exit_status"] == "collision" and s["collided"]
    assert s["first_collision"]["with"] == "pillar" and s["first_collision"]["vehicle_id"] == 1
    assert s["min_obstacle_distance_m"] < 0.15


def test_a_run_that_never_arrives_times_out(tmp_path):
    mission = _mission(tmp_path)

    class Stuck(StraightLoop):
        def step(self, now_s, pos, vel):
            st = self.traj.state_at(0.0)
            leader = LeaderState(st.pos_map_m, st.heading_rad)
            return LoopStep(LoopStatus.HOLDING, leader, self.traj, self.shape)

    res = simulate_mission(mission, SimOptions(max_time_s=3.0), loop_factory=lambda m, p: Stuck(m))
    assert res.summary["exit_status"] == "timeout" and res.summary["flight_time_s"] is None
    assert res.traj.t_s[-1] == pytest.approx(3.0)


def test_a_hold_that_lasts_ends_the_run_as_a_timeout_naming_the_reason(tmp_path):
    mission = _mission(tmp_path)

    class Holding(StraightLoop):
        def step(self, now_s, pos, vel):
            st = self.traj.state_at(0.0)
            return LoopStep(LoopStatus.HOLDING, LeaderState(st.pos_map_m, st.heading_rad), self.traj,
                            self.shape, message="solver_failed: no turn pattern gave a safe solution")

    res = simulate_mission(mission, SimOptions(max_time_s=100.0, hold_give_up_s=2.0),
                           loop_factory=lambda m, p: Holding(m))
    s = res.summary
    assert s["exit_status"] == "timeout" and "no turn pattern" in s["message"]
    assert res.traj.t_s[-1] == pytest.approx(2.0)


def test_trajectories_written_have_the_contract_header(tmp_path):
    from swarmpilot.evaluation.rundir import summarize_run_dir, write_run_dir

    mission = _mission(tmp_path)
    res = simulate_mission(mission, SimOptions(), loop_factory=lambda m, p: StraightLoop(m))
    out = tmp_path / "run"
    summary = write_run_dir(out, res.scene, res.traj, res.slots, res.events, plots=True)
    assert (out / "trajectories.csv").read_text().splitlines()[0] == ",".join(HEADER)
    for f in ("summary.json", "paths.png", "profiles.png", "costs.png", "events.json", "slots.csv"):
        assert (out / f).stat().st_size > 0
    # recomputing from the files gives the same metrics (one implementation for simulate and sim run)
    again = summarize_run_dir(out, res.scene)
    for key in ("exit_status", "flight_time_s", "maneuvers", "min_inter_vehicle_distance_m"):
        assert again[key] == summary[key]
    assert again["formation_error_m"]["max"] == pytest.approx(summary["formation_error_m"]["max"], abs=2e-4)


class TurnPlanner:
    """A scripted Planner for the real MissionPlannerLoop: east, stop, +90 deg migration, north.
    Warm replans return the warm plan's tail (the shifted previous solution), as an ideal MPC would."""

    def __init__(self):
        self.calls = 0

    @staticmethod
    def _plan(now, traj):
        from swarmpilot.planning import Plan, PlanStatus

        first = traj.segments[0].alpha_rad if traj.segments else 0.0
        return Plan(status=PlanStatus.OK, t0_s=now, solve_time_s=0.003, trajectory=traj, cost=5.0,
                    n_maneuvers=sum(s.alpha_rad != 0.0 for s in traj.segments), turn_now_rad=first,
                    t_end_s=traj.end_time_s)

    def replan(self, now_s, leader, obstacles, target_pos_m, target_radius_m, *, warm=None, **kw):
        self.calls += 1
        if warm is None:
            segs = (LeaderSegment(1.0, 0.25, 0.0, 0.0), LeaderSegment(4.0, 0.5, 0.0, 0.0),
                    LeaderSegment(1.0, 0.25, 0.0, 0.0), LeaderSegment(1.0, 0.0, 0.0, 0.0),
                    LeaderSegment(0.5, 0.0, 0.0, 0.0, np.pi / 2), LeaderSegment(1.0, 0.25, 0.0, 0.0),
                    LeaderSegment(4.0, 0.5, 0.0, 0.0))
            return self._plan(now_s, LeaderTrajectory(now_s, tuple(leader.pos_map_m), leader.heading_rad,
                                                      segs, migration_radius_m=0.55))
        tr = warm.trajectory
        kt = tr.knot_times_s
        segs = []
        for j, sg in enumerate(tr.segments):
            if kt[j + 1] <= now_s + 1e-12:
                continue
            alpha = sg.alpha_rad if kt[j] >= now_s - 1e-12 else 0.0
            segs.append(LeaderSegment(float(kt[j + 1] - max(kt[j], now_s)), sg.v_h_m_s, sg.v_v_m_s,
                                      sg.omega_rad_s, alpha))
        return self._plan(now_s, LeaderTrajectory(now_s, tuple(leader.pos_map_m), leader.heading_rad,
                                                  tuple(segs), migration_radius_m=0.55))


def test_the_real_loop_migrates_in_closed_loop_once_the_simulated_followers_have_stopped(tmp_path):
    from swarmpilot.planning import MissionPlannerLoop

    mission = _mission(tmp_path, target=(4.0, 5.8, 1.2))
    planner = TurnPlanner()

    def factory(m, p):
        return MissionPlannerLoop(p, m.formation, m.world.bounds.min_m, m.world.bounds.max_m, {},
                                  m.target_pos_m, m.target_radius_m, m.start_pos_m, m.start_yaw_rad,
                                  planner=planner)

    res = simulate_mission(mission, SimOptions(seed=2), loop_factory=factory)
    s = res.summary
    assert s["exit_status"] == "reached_target" and not s["collided"]
    assert s["maneuvers"] == 1 and s["migrations"][0]["alpha_deg"] == pytest.approx(90.0)
    t_mig = s["migrations"][0]["t_s"]
    # the leader stopped at 7 s after its first move; the migration waited for the followers to stop
    assert 7.0 <= t_mig < 9.0
    k = int(np.searchsorted(res.traj.t_s, t_mig))
    speeds = [np.linalg.norm(np.diff(res.traj.positions(i)[k - 1:k + 1], axis=0)) / 0.05 for i in (1, 2)]
    assert max(speeds) < 0.1
    # followers do not move at the migration: the formation error stays small across it
    assert s["formation_error_m"]["max"] < 0.2
    # then the formation flew north without rotating: follower 1 (left) is now behind, on the same side
    p1 = res.traj.positions(1)
    assert p1[-1, 1] > 4.5 and abs(p1[-1, 0] - p1[k, 0]) < 0.1
    assert planner.calls >= 10
