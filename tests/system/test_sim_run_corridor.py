"""`swarmpilot sim run` on the corridor: simulator, one swarmpilotd per vehicle, planner candidates and
the ground station as separate processes over MAVLink and Zenoh on loopback (sitl instances 30-33).
The mission is corridor.yaml itself: paper-4-checker, the simulated camera rings' detections of the neighbours
fused by every daemon, a 1 Hz / 5 cm absolute fix, the mission's real-flight planner settings.

This flies in real time (about 1.5 minutes of wall clock). It needs the CPU to keep the simulator in
real time: the summary's sim_real_time_factor says whether it did, and the assertion messages show it.
"""

from __future__ import annotations

import json

import pytest

from swarmpilot.comms.zconfig import free_tcp_ports
from swarmpilot.gcs.cli import main

# slow until it has been seen passing on CI hardware (it was written on a machine at load ~10 where the
# simulator ran at 0.2-0.4 x real time); then drop `slow` so CI runs it (about 2 minutes).
pytestmark = [pytest.mark.system, pytest.mark.slow]


def sim_run(out, mission: str, *extra: str, first_instance: int = 30):
    port = min(free_tcp_ports(1)[0], 17480)  # this process + planners + vehicles, consecutive
    rc = main(
        [
            "sim",
            "run",
            f"config/missions/{mission}.yaml",
            "--out",
            str(out),
            "--first-instance",
            str(first_instance),
            "--zenoh-port",
            str(port),
            "--swarm",
            f"sys{port}",
            "--quiet",
            "--no-plots",
            *extra,
        ]
    )
    return rc, json.loads((out / "summary.json").read_text())


def check_clean_arrival(rc: int, s: dict) -> None:
    why = (
        f"exit {s['exit_status']}, real-time factor {s.get('sim_real_time_factor')}, trajectories "
        f"{s.get('trajectories_received')}, first collision {s.get('first_collision')}"
    )
    assert rc == 0 and s["exit_status"] == "reached_target", why
    assert s["reached_target"] and not s["collided"] and not s["crashed_vehicles"], why
    assert s["formation_error_m"]["mean"] is not None and s["formation_error_m"]["mean"] <= 0.15, why
    assert s["min_obstacle_distance_m"] > 0.15 and s["min_inter_vehicle_distance_m"] > 0.3, why


def test_corridor_is_flown_to_the_target_by_the_whole_system_on_loopback(tmp_path):
    rc, s = sim_run(tmp_path / "corridor", "corridor", "--max-time", "180")
    check_clean_arrival(rc, s)
    assert s["leader_changes"] >= 1 and s["trajectories_received"] > 10
    notes = json.loads((tmp_path / "corridor" / "events.json").read_text())["notes"]
    assert all(code == 0 for code in notes["exit_codes"].values()), notes["exit_codes"]
