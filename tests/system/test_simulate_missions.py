"""`swarmpilot simulate` on the shipped missions: the planner loop, plant and evaluation together.

The corridor run is in the fast set (about 3 s of CPU, 30 s of wall time on the loaded 2-core
machine: a cold solve, then a warm replan every 0.5 s of simulated time); the other missions are
slow tests (`scripts/test.sh --slow`). Each distinct run happens once per module.
"""

import json
from pathlib import Path

import pytest

from swarmpilot.evaluation.trajectories import HEADER, read_trajectories_csv
from swarmpilot.gcs.cli import main

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = ROOT / "config" / "missions"

pytestmark = pytest.mark.system


@pytest.fixture(scope="module")
def simulate(tmp_path_factory):
    """simulate(mission, *args) -> (exit code, run dir, summary); each distinct run happens once."""
    cache: dict = {}
    root = tmp_path_factory.mktemp("simulate")

    def run(mission, *extra):
        key = (mission, *extra)
        if key not in cache:
            out = root / ("-".join(key).replace("--", "").replace(" ", "") or mission)
            rc = main(["simulate", str(MISSIONS / f"{mission}.yaml"), "--out", str(out), "--quiet", *extra])
            cache[key] = (rc, out, json.loads((out / "summary.json").read_text()))
        return cache[key]

    return run


def _check_clean_arrival(summary, radius_m=0.15):
    why = summary.get("message") or summary.get("first_collision")
    assert summary["exit_status"] == "reached_target", why
    assert summary["reached_target"] and not summary["collided"]
    assert summary["min_obstacle_distance_m"] >= radius_m
    assert summary["min_inter_vehicle_distance_m"] >= 2 * radius_m
    assert summary["formation_error_m"]["max"] < 0.3
    assert summary["planner_solve_ms"]["p50"] is not None and summary["replans"] >= 5


def test_corridor_is_flown_to_the_target_with_no_collision_and_writes_the_contract_files(simulate):
    rc, out, s = simulate("corridor", "--seed", "1")
    assert rc == 0
    _check_clean_arrival(s)
    assert len(s["vehicles"]) == 4 and all(v["path_length_m"] > 5.0 for v in s["vehicles"])
    assert (out / "trajectories.csv").read_text().splitlines()[0] == ",".join(HEADER)
    traj = read_trajectories_csv(out / "trajectories.csv")
    assert traj.vehicle_ids[0] == 0 and traj.sample_rate_hz() >= 10.0 and traj.t_s[0] == 0.0
    for f in ("paths.png", "profiles.png", "costs.png"):
        assert (out / f).stat().st_size > 0


@pytest.mark.slow
def test_corridor_turns_its_corners_by_migrations_when_turns_are_free(simulate):
    # three 90-degree corners in a 1.5 m corridor: the paper's Fig. 5 turns them by migrations. At the
    # default c1 (75) corridor.yaml's planner bends the formation through every corner instead (as
    # fast: 25.15 s); with c1 = 0 (Table I's first column) it turns on the spot
    rc, _, s = simulate("corridor", "--seed", "1", "--c1", "0")
    assert rc == 0
    _check_clean_arrival(s)
    assert s["maneuvers"] >= 1, "no migration: the planner bent the formation through every corner"
    assert len(s["migrations"]) == s["maneuvers"]


@pytest.mark.slow
def test_office_narrows_through_the_door_and_avoids_the_late_panel(simulate):
    rc, out, s = simulate("office", "--seed", "2")
    assert rc == 0
    _check_clean_arrival(s)
    assert [o["id"] for o in s["sensed_obstacles"]] == ["late-panel"]
    events = json.loads((out / "events.json").read_text())
    scales = [r["lateral_scale"] for r in events["replans"] if r["lateral_scale"] is not None]
    assert min(scales) < 1.0  # the 1.0 m door is narrower than the 0.8 m + bodies formation with margins


@pytest.mark.slow
def test_corridor_10_flies_the_3d_formation_to_the_target(simulate):
    rc, _, s = simulate("corridor-10", "--seed", "3")
    assert rc == 0
    _check_clean_arrival(s)
    assert len(s["vehicles"]) == 10


@pytest.mark.slow
def test_classic_leader_follower_does_not_do_better_than_migration_in_the_corridor(simulate):
    _, _, mig = simulate("corridor", "--seed", "1")
    _, _, classic = simulate("corridor", "--seed", "1", "--no-migration")
    assert classic["maneuvers"] == 0 and classic["max_turns"] == 0
    assert not classic["collided"]  # failing to pass is fine, crashing is not
    if classic["reached_target"] and mig["reached_target"]:
        assert classic["flight_time_s"] >= mig["flight_time_s"] - 0.5


@pytest.mark.slow
def test_in_the_tight_corner_only_the_migrating_leader_gets_through(simulate):
    _, _, mig = simulate("tight-corner", "--seed", "4")
    _check_clean_arrival(mig)
    assert mig["maneuvers"] >= 1
    rc, _, classic = simulate("tight-corner", "--seed", "4", "--no-migration", "--max-time", "60")
    assert rc == 1 and not classic["reached_target"] and not classic["collided"]
    assert classic["maneuvers"] == 0
