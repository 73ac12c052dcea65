"""swarmpilot-sitl builds one shared simulation from a world or a mission, on PX4's multi-vehicle ports."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sitl import Simulator, ports_for_instance
from sitl.cli import _parser, build, main
from sitl.simulator import personality_class
from swarmpilot.config import load_mission
from swarmpilot.errors import InputError

ROOT = Path(__file__).resolve().parents[3]
CORRIDOR = str(ROOT / "config/missions/corridor.yaml")
CORRIDOR_WORLD = str(ROOT / "config/worlds/corridor.yaml")


def test_ports_follow_px4_for_the_first_ten_instances_and_design_8_from_ten_on() -> None:
    p0, p9, p10, p42 = (ports_for_instance(i) for i in (0, 9, 10, 42))
    assert (p0.companion_listen, p0.companion_send, p0.gcs_listen, p0.gcs_send) == (14580, 14540, 18570, 14550)
    assert (p9.companion_listen, p9.companion_send, p9.gcs_listen) == (14589, 14549, 18579)
    assert (p10.companion_listen, p10.companion_send, p10.gcs_listen, p10.gcs_send) == (15590, 15550, 18580, 14550)
    assert (p42.companion_listen, p42.companion_send) == (15622, 15582)
    with pytest.raises(ValueError):
        ports_for_instance(-1)


def test_mission_spawns_one_landed_vehicle_under_each_formation_slot() -> None:
    sim = build(_parser().parse_args(["--mission", CORRIDOR, "--first-instance", "3"]))
    m = load_mission(CORRIDOR)
    want = m.spawn_positions_map_m()
    assert sim.n == len(want) == 4
    got = np.array([sim.ground_truth(i).pos_map_m for i in range(sim.n)])
    assert got == pytest.approx(want, abs=1e-9)
    assert [st.sysid for st in sim.stacks] == [4, 5, 6, 7]
    assert all(sim.ground_truth(i).landed for i in range(sim.n))
    assert sim.radii == pytest.approx([m.formation.vehicle_radius_m] * 4)
    assert sim.world.obstacle_ids == [o.id for o in m.world.obstacles]


def test_world_with_n_vehicles_places_them_clear_of_obstacles_in_one_shared_simulation() -> None:
    sim = build(_parser().parse_args(["--world", CORRIDOR_WORLD, "--vehicles", "3", "--speed-factor", "2"]))
    assert isinstance(sim, Simulator) and sim.n == 3 and sim.speed_factor == 2.0
    pos = np.array([sim.ground_truth(i).pos_map_m for i in range(3)])
    lifted = pos + np.array([0.0, 0.0, 0.3])
    assert (sim.world.clearances(lifted, sim.radii) > 0).all()
    assert len({tuple(p) for p in pos.round(3)}) == 3


@pytest.mark.parametrize("argv, words", [
    (["--world", CORRIDOR_WORLD, "--vehicles", "0"], "--vehicles"),
    (["--world", CORRIDOR_WORLD, "--wind", "1,x,0"], "--wind"),
    (["--world", CORRIDOR_WORLD, "--spawn", "1,1", "--vehicles", "2"], "--spawn"),
    (["--world", CORRIDOR_WORLD, "--autopilot", "nosuchpilot"], "nosuchpilot"),
    (["--world", CORRIDOR_WORLD, "--speed-factor", "0"], "speed_factor"),
])
def test_bad_command_lines_exit_2_with_a_one_line_reason(argv, words, capsys) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err


def test_personalities_resolve_by_name() -> None:
    from sitl.px4 import Px4FlightStack

    assert personality_class("px4") is Px4FlightStack
    with pytest.raises(InputError):
        personality_class("../etc")


class _StepClock:
    """A wall clock that advances a fixed amount per reading (no dependence on the machine's speed)."""

    def __init__(self, tick_s: float) -> None:
        self.t = 100.0
        self.tick_s = tick_s

    def __call__(self) -> float:
        self.t += self.tick_s
        return self.t


@pytest.mark.parametrize("speed", [0.5, 4.0])
def test_the_shared_clock_runs_at_the_speed_factor(speed: float) -> None:
    sim = Simulator(vehicles=[(0.0, 0.0, 0.0), (2.0, 0.0, 0.0)], transport="loopback", gcs_link=False,
                    clock=_StepClock(0.002), speed_factor=speed)
    sim.start()
    try:
        sim.wait(1.0, timeout_s=120.0)
    finally:
        sim.stop()
    assert sim.t >= 1.0
    assert sim.real_time_factor() == pytest.approx(speed, rel=0.1)
