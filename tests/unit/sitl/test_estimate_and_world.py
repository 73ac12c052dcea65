"""The simulated estimate drifts from the truth; collisions with walls, vehicles, floor and bounds are
reported from ground truth and a crashed vehicle says so over MAVLink; the ground-truth file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sitl import Simulator, SimWorld, SpawnPose
from sitl.link import mavlink as M
from sitl.testing import LoopbackPilot
from swarmpilot.config import load_world

ARM, MODE = M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_SET_MODE
POS = 2552

WALL_WORLD = """
version: 1
bounds: {min_m: [0, 0, 0], max_m: [10, 10, 3]}
obstacles:
  - {id: wall-a, box: {min_m: [0, 4.0, 0], max_m: [10, 4.2, 3]}}
"""


def _world(tmp_path, text: str = WALL_WORLD) -> SimWorld:
    p = tmp_path / "w.yaml"
    p.write_text(text)
    return SimWorld(load_world(str(p)))


def _offboard(p: LoopbackPilot, n: float = 0.0, e: float = 0.0, alt: float = 1.5, settle_s: float = 5.0) -> None:
    p.wait_ready()
    p.stream(POS, pos=(n, e, -alt))
    p.run(1.0)
    p.cmd(MODE, 1, 6)
    p.cmd(ARM, 1)
    p.run(settle_s)


def test_local_position_estimate_drifts_away_from_ground_truth_while_hovering() -> None:
    sim = Simulator(vehicles=[(0.0, 0.0, 0.0)], transport="loopback", gcs_link=False, seed=0)
    p = LoopbackPilot(sim)
    _offboard(p, settle_s=4.0)
    errs = []
    for _ in range(5):
        p.run(2.0)
        est = p.last("LOCAL_POSITION_NED")
        err = np.array([est.x, est.y, est.z]) - sim.local_truth_ned(0)
        errs.append(float(np.linalg.norm(err[:2])))
    # The reported estimate holds the setpoint while the true vehicle wanders off it.
    assert abs(est.x) < 0.1 and abs(est.y) < 0.1
    assert errs[-1] > 0.15  # flow velocity bias random walk: several cm/s after ~15 s airborne
    assert errs[-1] > 3 * errs[0] and errs[-1] > errs[2]
    # What a client sees is not the ground truth.
    gt = sim.ground_truth(0)
    assert np.hypot(gt.pos_map_m[0] - est.y, gt.pos_map_m[1] - est.x) == pytest.approx(errs[-1], abs=0.05)


def test_flying_into_a_wall_crashes_the_vehicle_and_it_says_so_over_mavlink(tmp_path) -> None:
    sim = Simulator(world=_world(tmp_path), vehicles=[SpawnPose((5.0, 2.0, 0.0))], transport="loopback",
                    gcs_link=False)
    p = LoopbackPilot(sim)
    _offboard(p, settle_s=4.0)
    assert not sim.collisions
    p.stream(POS, pos=(5.0, 0.0, -1.5))  # 5 m north (map +y) through the wall at y = 4
    p.run(4.0)
    assert [(c.kind, c.other, c.vehicle) for c in sim.collisions] == [("obstacle", "wall-a", 0)]
    c = sim.collisions[0]
    assert 3.7 < c.pos_map_m[1] < 4.0  # the sphere (r 0.15) touched the wall's face
    st = sim.stacks[0]
    assert st.crashed and not st.armed
    assert any(t.startswith("Crash detected: obstacle wall-a") for t in p.texts())
    p.run(3.0)
    gt = sim.ground_truth(0)
    assert gt.crashed and gt.landed and gt.pos_map_m[1] < 4.0  # fell down at the wall
    assert p.last("HEARTBEAT").system_status == M.MAV_STATE_EMERGENCY
    assert p.last("EXTENDED_SYS_STATE").landed_state == M.MAV_LANDED_STATE_ON_GROUND
    # It stays crashed: no arming, no mode change, no second report.
    t = sim.t
    p.cmd(ARM, 1)
    p.cmd(MODE, 1, 4, 3)
    p.run(0.2)
    assert p.acks(ARM, since=t) == [M.MAV_RESULT_DENIED]
    assert p.acks(MODE, since=t) == [M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED]
    assert len(sim.collisions) == 1


def test_flight_termination_from_height_is_a_floor_crash() -> None:
    p = LoopbackPilot(Simulator(vehicles=[(0.0, 0.0, 0.0)], transport="loopback", gcs_link=False,
                                param_overrides={"COM_OBL_RC_ACT": 6}))
    _offboard(p, alt=3.0)
    p.stream(None)  # offboard loss -> action 6: terminate (motors off)
    p.run(3.0)
    assert [(c.kind, c.vehicle) for c in p.sim.collisions] == [("floor", 0)]
    assert p.sim.ground_truth(0).crashed


def test_gentle_landing_is_not_a_crash() -> None:
    p = LoopbackPilot(Simulator(vehicles=[(0.0, 0.0, 0.0)], transport="loopback", gcs_link=False))
    _offboard(p, alt=1.0, settle_s=4.0)
    p.stream(None)
    p.cmd(M.MAV_CMD_NAV_LAND)
    p.run(6.0)
    gt = p.sim.ground_truth(0)
    assert gt.landed and not gt.crashed and not p.sim.collisions


def test_vehicle_vehicle_and_bounds_contacts_are_detected_from_ground_truth(tmp_path) -> None:
    w = _world(tmp_path)
    pos = np.array([[1.0, 1.0, 1.0], [1.25, 1.0, 1.0], [5.0, 2.0, 1.0], [9.9, 2.0, 1.0], [5.0, 2.0, 2.9]])
    r = np.full(5, 0.15)
    got = {(c.vehicle, c.kind, c.other) for c in w.check_collisions(0.0, pos, r, np.ones(5, dtype=bool))}
    assert got == {(0, "vehicle", "1"), (1, "vehicle", "0"), (3, "bounds", "bounds"), (4, "bounds", "bounds")}
    # Only vehicles still alive are reported.
    alive = np.array([False, False, True, True, True])
    assert {c.vehicle for c in w.check_collisions(0.0, pos, r, alive)} == {3, 4}


def test_ground_truth_file_has_every_vehicle_and_the_collisions(tmp_path) -> None:
    path = tmp_path / "gt.jsonl"
    sim = Simulator(world=_world(tmp_path), vehicles=[SpawnPose((5.0, 3.5, 0.0)), SpawnPose((2.0, 2.0, 0.0))],
                    transport="loopback", gcs_link=False, ground_truth_path=str(path), first_instance=4)
    sim.open()
    p = LoopbackPilot(sim)
    _offboard(p, n=1.0, settle_s=4.0)  # vehicle 0 climbs and moves 1 m north into the wall
    sim.close()
    lines = [json.loads(s) for s in path.read_text().splitlines()]
    assert len(lines) == pytest.approx(sim.t * 20, abs=2)
    assert all(ln["schema"] == 1 and [v["instance"] for v in ln["vehicles"]] == [4, 5] for ln in lines)
    colls = [c for ln in lines for c in ln["collisions"]]
    assert [(c["instance"], c["kind"], c["other"]) for c in colls] == [(4, "obstacle", "wall-a")]
    last = lines[-1]["vehicles"]
    assert last[0]["crashed"] and not last[1]["crashed"]
    assert last[1]["pos_map_m"] == pytest.approx([2.0, 2.0, 0.0], abs=1e-3)
    assert lines[-1]["t_s"] == pytest.approx(sim.t, abs=0.06)
