"""The shipped configuration loads into typed objects with the values the files state."""

import math
import pathlib

import numpy as np
import pytest

from swarmpilot.config import ConfigError, load_formation, load_mission, load_world
from swarmpilot.gcs.cli import main
from swarmpilot.planning.params import PlannerParams

ROOT = pathlib.Path(__file__).resolve().parents[3]
MISSIONS = sorted((ROOT / "config" / "missions").glob("*.yaml"))


def test_every_shipped_mission_passes_config_check(capsys):
    assert len(MISSIONS) >= 3
    rc = main(["config", "check", *map(str, MISSIONS)])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert err == ""
    assert out.count(": ok, mission") == len(MISSIONS)


def test_config_check_summarises_the_corridor_mission(capsys):
    assert main(["config", "check", str(ROOT / "config/missions/corridor.yaml")]) == 0
    out = capsys.readouterr().out
    assert "obstacles: 10 (0 hidden)" in out
    assert "bounds: [0, 0, 0] .. [10, 10, 2.5] m" in out
    assert "4 followers, vehicle radius 0.15 m" in out
    assert "R_min 1.000 m" in out
    dist = math.dist([1.6, 1.0, 1.2], [2.75, 8.8, 1.2])
    assert f"start to target: {dist:.2f} m" in out


def test_corridor_mission_loads_world_formation_and_poses():
    m = load_mission(ROOT / "config/missions/corridor.yaml")
    assert m.name == "corridor"
    assert len(m.world.obstacles) == 10
    assert m.world.obstacle("s2-east").polytope.contains(np.array([8.1, 3.0, 1.0]))
    assert m.formation.ids == (1, 2, 3, 4)
    np.testing.assert_allclose(m.start_pos_m, [1.6, 1.0, 1.2])
    assert m.start_yaw_rad == 0.0
    np.testing.assert_allclose(m.target_pos_m, [2.75, 8.8, 1.2])
    assert m.target_radius_m == 0.4
    assert m.sensing_range_m == 2.0
    assert m.global_fix is not None and m.global_fix.rate_hz == 1.0 and m.global_fix.sigma_m == 0.05
    # the mission's real-flight planner settings over the defaults, the rest untouched
    assert m.planner == PlannerParams(w_lambda=200.0, v_h_max_m_s=0.7, a_max_m_s2=0.35, r_a_m=0.3,
                                     lateral_rate_m_s=0.1)


def test_start_slots_are_behind_the_leader_and_rows_at_different_heights_spawn_0_6_m_apart_on_the_floor():
    m = load_mission(ROOT / "config/missions/corridor.yaml")
    slots = m.start_slots_map_m()
    expected = np.array([[1.1, 1.4, 1.2], [1.1, 0.6, 1.55], [0.7, 1.4, 1.55], [0.7, 0.6, 1.2]])
    np.testing.assert_allclose(slots, expected, atol=1e-12)
    spawn = m.spawn_positions_map_m()
    # each same-side pair differs in height (one climbs past the other): 0.6 m between the rows instead
    # of 0.4, each row moved 0.1 m along the start heading, the lateral offsets kept
    np.testing.assert_allclose(spawn[:, :2], expected[:, :2] + [[0.1, 0], [0.1, 0], [-0.1, 0], [-0.1, 0]],
                               atol=1e-9)
    np.testing.assert_allclose(spawn[:, 2], 0.0)


def test_office_world_has_one_hidden_obstacle_and_a_polyhedron():
    w = load_world(ROOT / "config/worlds/office.yaml")
    assert [o.id for o in w.hidden_obstacles] == ["late-panel"]
    cabinet = w.obstacle("cabinet")
    assert cabinet.kind == "polyhedron"
    assert cabinet.polytope.contains(np.array([11.5, 7.0, 1.0]))
    assert not cabinet.polytope.contains(np.array([11.5, 7.0, 2.1]))


def test_ten_vehicle_formation_loads_with_its_3d_offsets():
    f = load_formation(ROOT / "config/formations/paper-10.yaml")
    assert f.n == 10
    assert sorted(set(np.round(f.h_m, 6))) == [-0.2, 0.2]


def test_planner_overrides_in_a_mission_replace_the_defaults(tmp_path):
    text = (ROOT / "config/missions/corridor.yaml").read_text()
    text = text.replace("../worlds/", str(ROOT / "config/worlds") + "/")
    text = text.replace("../formations/", str(ROOT / "config/formations") + "/")
    p = tmp_path / "m.yaml"
    text = "\n".join(ln for ln in text.splitlines() if not ln.startswith("planner:"))
    p.write_text(text + "\nplanner: {c1: 300, n_steps: 12}\n")
    m = load_mission(p)
    assert m.planner.c1 == 300.0 and m.planner.n_steps == 12
    assert m.planner.dt_s == PlannerParams().dt_s


def test_a_mission_file_given_to_load_world_is_refused_with_a_clear_line():
    with pytest.raises(ConfigError, match=r"corridor.yaml: bounds: required key is missing"):
        load_world(ROOT / "config/missions/corridor.yaml")


def test_stacked_slots_spawn_in_layers_ahead_inside_the_corridor_and_spaced_slots_spawn_under_them():
    root = ROOT / "config" / "missions"
    m = load_mission(root / "corridor-10.yaml")  # paper-10: five pairs share x, y
    s = m.spawn_positions_map_m()
    d = np.linalg.norm(s[:, None, :2] - s[None, :, :2], axis=-1) + np.eye(len(s)) * 9
    assert d.min() >= 0.47 - 1e-3 and np.all(s[:, 2] == 0.0)  # paper-10's own in-layer grid
    assert np.all((s[:, 1] > 0.35) & (s[:, 1] < 1.85))  # between the corridor walls (0.2, 2.0) + radius
    # the lower member of each pair under its slot, the upper one the formation's length (0.5 m) + 0.6 m
    # ahead (+x), so each layer stands as the shape's own grid and the layers 0.6 m apart
    slots = m.start_slots_map_m()
    for k, slot in enumerate(m.formation.followers):
        shift = 0.0 if slot.h_m < 0 else 1.1
        assert s[k, :2] == pytest.approx(slots[k, :2] + (shift, 0.0), abs=1e-9), slot.id
    m4 = load_mission(root / "tight-corner.yaml")  # paper-4: rows 0.4 m apart, one height per row
    front_row = m4.spawn_positions_map_m()[[0, 1], :2]
    assert front_row == pytest.approx(m4.start_slots_map_m()[[0, 1], :2] + (0.1, 0.0))
