"""The derived R_min keeps followers apart on curves; `swarmpilot plan` writes the documented JSON."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from swarmpilot.config import load_mission
from swarmpilot.formation import r_min_m
from swarmpilot.gcs.cli import main
from swarmpilot.planning.planner import _arc_separation, _separation_r_min

MISSIONS = Path(__file__).resolve().parents[3] / "config" / "missions"


def test_paper_10_needs_a_larger_radius_than_the_speed_bound_to_keep_its_separation():
    shape = load_mission(MISSIONS / "corridor-10.yaml").formation
    r0 = r_min_m(shape, 1.4)
    assert _arc_separation(shape, r0) < shape.min_separation_m  # 0.297 m < 0.30 m at 1.0 m
    r = _separation_r_min(shape, r0)
    assert r0 < r <= r0 + 0.05
    assert _arc_separation(shape, r) >= shape.min_separation_m


def test_a_margin_up_to_the_stacked_pairs_spacing_gives_a_finite_radius_on_the_migrated_shape():
    # paper-10's stacked pairs are 0.40 m apart whatever the curvature: a margin of 0.10 over the
    # 0.30 m minimum is reachable (R ~ 2.03 m), also for the shape re-placed at the start pose,
    # whose heights carry rounding (1.45 - 1.25); a margin of 0.12 is not (no radius keeps 0.42 m)
    from swarmpilot.formation import migrate, straight_slots_map_m

    shape = load_mission(MISSIONS / "corridor-10.yaml").formation
    slots = straight_slots_map_m(shape, [1.8, 1.1, 1.25], 0.0)
    _, placed = migrate(slots, shape.ids, 1.25, 0.0, None, shape.vehicle_radius_m,
                        min_separation_m=shape.min_separation_m)
    r0 = r_min_m(placed, 1.4)
    for s in (shape, placed):
        r = _separation_r_min(s, r0, 0.10)
        assert 1.9 < r < 2.2
        assert _arc_separation(s, r) >= 0.40 - 1e-6
        assert _arc_separation(s, r - 0.05) < 0.40 - 1e-6
    assert _separation_r_min(placed, r0, 0.12) >= 100.0 * r0


def test_paper_4_keeps_the_speed_bound_radius():
    shape = load_mission(MISSIONS / "corridor.yaml").formation
    r0 = r_min_m(shape, 1.4)
    assert _separation_r_min(shape, r0) == r0


def test_plan_command_rejects_a_missing_mission_in_one_line(tmp_path, capsys):
    assert main(["plan", str(tmp_path / "nope.yaml"), "--json", str(tmp_path / "o.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope.yaml" in err[0]
    assert not (tmp_path / "o.json").exists()


@pytest.mark.slow
def test_plan_command_writes_status_maneuvers_trajectory_and_clearance(tmp_path):
    out = tmp_path / "plan.json"
    assert main(["plan", str(MISSIONS / "corridor.yaml"), "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["status"] == "ok" and doc["solve_time_s"] > 0
    assert isinstance(doc["maneuvers"], int) and len(doc["turns"]) == doc["maneuvers"]
    assert doc["min_clearance_m"] >= 0.25 - 0.02
    rows = doc["trajectory"]
    assert doc["trajectory_columns"] == ["t_s", "x_m", "y_m", "z_m", "yaw_rad"]
    assert len(rows) > 50 and all(len(r) == 5 for r in rows)
    assert rows[0][0] == 0.0 and rows[-1][0] == pytest.approx(doc["flight_time_s"], abs=1e-3)
    assert abs(rows[-1][1] - 2.75) < 0.5 and abs(rows[-1][2] - 8.8) < 0.5
