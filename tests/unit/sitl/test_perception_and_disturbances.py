"""Per-vehicle obstacle perception (range, line of sight, only to that vehicle), wind and gusts, battery."""

from __future__ import annotations

import numpy as np
import pytest

from sitl import Simulator, SimWorld, SpawnPose, Wind
from sitl.testing import LoopbackPilot
from swarmpilot.config import load_world

HIDDEN_WORLD = """
version: 1
bounds: {min_m: [0, 0, 0], max_m: [20, 10, 3]}
obstacles:
  - {id: screen, box: {min_m: [4.0, 0, 0], max_m: [4.2, 10, 3]}}
  - {id: late, box: {min_m: [2.0, 4.0, 0], max_m: [2.2, 6.0, 3]}, hidden: true}
  - {id: behind, box: {min_m: [5.0, 4.0, 0], max_m: [5.2, 6.0, 3]}, hidden: true}
"""


def _world(tmp_path, sensing_range_m: float = 2.0) -> SimWorld:
    p = tmp_path / "w.yaml"
    p.write_text(HIDDEN_WORLD)
    return SimWorld(load_world(str(p)), sensing_range_m)


def test_hidden_obstacles_are_sensed_within_range_and_in_line_of_sight_only(tmp_path) -> None:
    w = _world(tmp_path)
    ids = w.obstacle_ids
    eyes = np.array([
        [1.0, 5.0, 1.0],   # 1 m from 'late'
        [3.5, 5.0, 1.0],   # 1.3 m from 'late', 1.5 m from 'behind' but the screen is in between
        [4.5, 5.0, 1.0],   # 0.5 m from 'behind', 'late' 2.3 m away
        [10.0, 5.0, 1.0],  # nothing near
    ])
    got = [sorted(ids[k] for k in ks) for ks in w.sense(eyes)]
    assert got == [["late"], ["late"], ["behind"], []]
    # Visible obstacles are never "sensed": only hidden ones are reported.
    assert all("screen" not in g for g in got)


def test_a_hidden_obstacle_is_reported_once_and_only_to_the_vehicle_that_senses_it(tmp_path) -> None:
    sim = Simulator(world=_world(tmp_path), vehicles=[SpawnPose((1.0, 5.0, 0.0)), SpawnPose((10.0, 5.0, 0.0))],
                    transport="loopback", gcs_link=False, first_instance=2)
    seen: list[tuple[int, dict]] = []
    sim.perception_callbacks.append(lambda i, msg: seen.append((i, msg)))
    sim.run_for(1.0)
    assert [(i, m["id"], m["instance"]) for i, m in seen] == [(0, "late", 2)]
    msg = seen[0][1]
    assert msg["schema"] == 1 and msg["type"] == "obstacle"
    verts = np.array(msg["vertices_m"])
    assert verts.shape == (8, 3) and verts.min(axis=0) == pytest.approx([2.0, 4.0, 0.0])
    assert sim.perception_log == [msg]


def _hover(wind: Wind, seconds: float, seed: int = 0) -> tuple[LoopbackPilot, list]:
    p = LoopbackPilot(Simulator(vehicles=[(0.0, 0.0, 0.0)], transport="loopback", gcs_link=False, wind=wind,
                                seed=seed))
    p.wait_ready()
    p.stream(2552, pos=(0.0, 0.0, -1.5))
    p.run(1.0)
    p.cmd(176, 1, 6)
    p.cmd(400, 1)
    p.run(3.5)
    rows = []
    for _ in range(int(seconds / 0.1)):
        p.run(0.1)
        gt = p.sim.ground_truth(0)
        rows.append((gt.roll_rad, gt.pitch_rad, *gt.pos_map_m))
    return p, rows


def test_steady_wind_tilts_the_hovering_vehicle_into_the_wind_and_gusts_shake_it() -> None:
    _, calm = _hover(Wind(), 3.0)
    _, windy = _hover(Wind(mean_map_m_s=(3.0, 0.0, 0.0)), 3.0)  # 3 m/s towards map east
    _, gusty = _hover(Wind(gust_sigma_m_s=1.5, gust_tau_s=1.0), 3.0, seed=1)
    calm, windy, gusty = np.array(calm), np.array(windy), np.array(gusty)
    # Drag 1 N/(m/s) on 1 kg: holding against 3 m/s needs atan(3 / 9.81) = 17 degrees of lean.
    lean = np.degrees(np.abs(windy[:, :2]).max(axis=1)).mean()
    assert lean == pytest.approx(17.0, abs=3.0)
    assert np.degrees(np.abs(calm[:, :2]).max(axis=1)).mean() < 2.0
    # Gusts move it about more than calm air does.
    assert gusty[:, 2:4].std(axis=0).max() > 3 * calm[:, 2:4].std(axis=0).max()


def test_battery_drains_while_flying_and_reports_it() -> None:
    p, _ = _hover(Wind(), 8.0)
    p.cmd(512, 147)  # REQUEST_MESSAGE BATTERY_STATUS: a fresh one (the stream runs at 0.5 Hz)
    p.run(0.04)
    b = p.last("BATTERY_STATUS")
    st = p.sim.stacks[0]
    # About hover_current_a (10 A) while armed, 0.3 A before.
    armed_s = p.sim.t - st.t_arm
    expected_mah = (10.0 * armed_s + 0.3 * st.t_arm) / 3.6
    assert b.current_consumed == pytest.approx(expected_mah, rel=0.25)
    assert b.current_battery == pytest.approx(1000, rel=0.2)  # cA
    assert 98 <= b.battery_remaining <= 99
    first = p.of_type("BATTERY_STATUS")[0][1]
    assert sum(b.voltages[:4]) < sum(first.voltages[:4])
    assert st.battery_mah == pytest.approx(b.current_consumed, abs=1)


def test_global_fixes_come_at_the_mission_rate_only_for_airborne_vehicles_with_the_configured_noise() -> None:
    sim = Simulator(vehicles=[(0.0, 0.0, 0.0), (3.0, 0.0, 0.0)], transport="loopback", gcs_link=False,
                    global_fix=(10.0, 0.05), seed=4)
    p = LoopbackPilot(sim, 0)
    fixes: list[tuple[int, dict]] = []
    truth: list[np.ndarray] = []  # the vehicle's true position when each fix was sent

    def on_msg(i: int, m: dict) -> None:
        if m["type"] == "global_fix":
            fixes.append((i, m))
            truth.append(np.asarray(sim.ground_truth(i).pos_map_m))

    sim.perception_callbacks.append(on_msg)
    p.wait_ready()
    sim.run_for(1.0)
    assert fixes == []  # both on the ground: no fixes
    p.stream(2552, pos=(0.0, 0.0, -1.5))
    p.run(1.0)
    p.cmd(176, 1, 6)
    p.cmd(400, 1)
    p.run(4.0)  # vehicle 0 climbs and hovers; vehicle 1 stays on the ground
    t_air = [m["t_s"] for i, m in fixes if i == 0]
    assert {i for i, _ in fixes} == {0}
    fixes.clear()
    truth.clear()
    p.run(10.0)
    assert {i for i, _ in fixes} == {0}
    assert len(fixes) == pytest.approx(100, abs=2)  # 10 Hz
    # truth + N(0, 0.05 m) per axis (the hovering vehicle itself drifts: its estimate is flow-based)
    err = np.array([m["pos_map_m"] for _, m in fixes]) - np.array(truth)
    assert np.abs(err.mean(axis=0)).max() < 0.02
    assert np.std(err, axis=0) == pytest.approx([0.05, 0.05, 0.05], abs=0.015)
    m = fixes[0][1]
    assert m["schema"] == 1 and m["instance"] == 0 and m["sigma_m"] == 0.05 and len(t_air) > 0


def test_a_global_fix_rate_or_sigma_that_is_not_a_positive_finite_number_is_refused() -> None:
    from swarmpilot.errors import InputError

    for bad in ((0.0, 0.05), (10.0, -1.0), (float("nan"), 0.05), (100.0, 0.05)):
        with pytest.raises(InputError, match="global_fix"):
            Simulator(vehicles=[(0.0, 0.0, 0.0)], transport="loopback", gcs_link=False, global_fix=bad)
