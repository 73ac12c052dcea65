"""Table-I study: seeded scenarios, resumable runs, aggregation against hand-made records."""

import json
from pathlib import Path

import numpy as np
import pytest

from swarmpilot.config import load_mission
from swarmpilot.errors import InputError
from swarmpilot.evaluation import table1
from swarmpilot.evaluation.scenarios import generate_scenario

ROOT = Path(__file__).resolve().parents[3]
FORMATION = ROOT / "config" / "formations" / "paper-4.yaml"


def test_a_scenario_is_reproducible_from_seed_and_index_and_loads_as_a_mission(tmp_path):
    a = generate_scenario(tmp_path / "a", 3, 5, FORMATION)
    b = generate_scenario(tmp_path / "b", 3, 5, FORMATION)
    c = generate_scenario(tmp_path / "c", 3, 6, FORMATION)
    assert a.world_path.read_text() == b.world_path.read_text()
    assert a.world_path.read_text() != c.world_path.read_text()
    m = load_mission(a.mission_path)
    assert len(m.world.obstacles) >= 5
    # the target is off the start heading (a change of direction is needed)
    d = m.target_pos_m - m.start_pos_m
    bearing = np.arctan2(d[1], d[0]) - m.start_yaw_rad
    assert abs((bearing + np.pi) % (2 * np.pi) - np.pi) >= np.radians(45) - 1e-6


def _fake_run(task):
    man = 2 if task.c1 < 50 else (1 if task.c1 < 300 else 0)
    return {"scenario": task.scenario, "c1": task.c1, "exit_status": "reached_target", "reached_target": True,
            "collided": False, "flight_time_s": 10.0 + man, "maneuvers": man,
            "min_obstacle_distance_m": 1.0 - 0.001 * task.c1 / 10, "mean_curvature_1_m": 0.1 * (2 - man),
            "wall_s": 0.0}


def test_study_appends_each_run_and_resumes_without_redoing_finished_ones(tmp_path, monkeypatch):
    calls = []

    def fake(task, memo=None):
        calls.append((task.scenario, task.c1))
        return _fake_run(task)

    monkeypatch.setattr(table1, "run_task", fake)
    out = tmp_path / "study"
    recs = table1.run_study(out, 2, seed=1, jobs=1, c1_values=(0.0, 1000.0), progress=False)
    assert len(recs) == 4 and len(calls) == 4
    # an interrupted run leaves a torn line; resuming skips what is done and redoes nothing else
    lines = (out / "runs.jsonl").read_text().splitlines()
    (out / "runs.jsonl").write_text("\n".join(lines[:3]) + "\n" + lines[3][:10])
    calls.clear()
    recs = table1.run_study(out, 3, seed=1, jobs=1, c1_values=(0.0, 1000.0), progress=False)
    assert sorted(calls) == [(1, 1000.0), (2, 0.0), (2, 1000.0)]
    assert len(recs) == 6
    assert len(table1.load_done(out)) == 6  # the torn line did not swallow the next record
    with pytest.raises(InputError, match="seed"):
        table1.run_study(out, 3, seed=2, jobs=1, c1_values=(0.0,), progress=False)
    # nor with other run settings than the recorded runs had
    with pytest.raises(InputError, match="replan-period"):
        table1.run_study(out, 3, seed=1, jobs=1, c1_values=(0.0,), progress=False,
                         planner_overrides={"replan_period_s": 1.0})


def test_planner_overrides_reach_every_run(tmp_path, monkeypatch):
    seen = []
    monkeypatch.setattr(table1, "run_task",
                        lambda t, memo=None: seen.append(t.planner_overrides) or _fake_run(t))
    table1.run_study(tmp_path / "s", 1, seed=1, jobs=1, c1_values=(0.0, 75.0), progress=False,
                     planner_overrides={"replan_period_s": 1.0})
    assert seen == [(("replan_period_s", 1.0),)] * 2


def test_aggregate_counts_maneuvers_and_means_over_reached_runs():
    recs = [_fake_run(table1.Task(i, c, "", 0, None)) for i in range(4) for c in (0.0, 150.0, 1000.0)]
    recs.append({"scenario": 9, "c1": 0.0, "exit_status": "collision", "reached_target": False,
                 "collided": True, "maneuvers": 2, "min_obstacle_distance_m": 0.05})
    rows = {r["c1"]: r for r in table1.aggregate(recs, (0.0, 150.0, 1000.0))}
    assert (rows[0.0]["maneuvers_2plus"], rows[0.0]["maneuvers_1"], rows[0.0]["maneuvers_0"]) == (4, 0, 0)
    assert rows[150.0]["maneuvers_1"] == 4 and rows[1000.0]["maneuvers_0"] == 4
    assert rows[0.0]["collisions"] == 1 and rows[0.0]["success_rate"] == pytest.approx(0.8)
    assert rows[0.0]["mean_min_obstacle_distance_m"] == pytest.approx(1.0)  # the collided run is excluded
    assert rows[0.0]["failures"] == {"collision": 1}


def test_outputs_hold_our_table_and_the_papers(tmp_path):
    recs = [_fake_run(table1.Task(i, c, "", 0, None)) for i in range(3) for c in table1.C1_VALUES]
    data = table1.write_outputs(tmp_path, recs, {"scenarios": 3, "seed": 0, "jobs": 1})
    md = (tmp_path / "table1.md").read_text()
    assert "| 1000 | 38 | 175 | 87 | 1.09 | 5.04 |" in md  # the paper's last row
    assert len(data["rows"]) == 7
    assert json.loads((tmp_path / "table1.json").read_text())["paper"][0]["c1"] == 0
    assert (tmp_path / "fig11.png").stat().st_size > 0


def test_a_scenario_mission_carries_the_table1_cost_setting_and_flies_above_floor_and_ceiling_reach(tmp_path):
    from swarmpilot.evaluation.scenarios import TABLE1_PLANNER, GeneratorParams

    m = load_mission(generate_scenario(tmp_path, 7, 0, FORMATION).mission_path)
    for name, value in TABLE1_PLANNER:
        assert getattr(m.planner, name) == pytest.approx(value)
    # floor and ceiling (obstacles to the planner) lie beyond r_s from every follower's height
    z = m.start_pos_m[2]
    h = [f.h_m for f in m.formation.followers]
    gp = GeneratorParams()
    assert z + min(h) > m.planner.r_s_m and gp.size_m[2] - (z + max(h)) > m.planner.r_s_m
