"""The ground-station CLI against stub daemons and planner candidates over real Zenoh (loopback)."""

from __future__ import annotations

import json
import time

from swarmpilot.gcs.cli import main


def wait_until(pred, timeout: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.05)
    return pred()


def test_status_json_lists_every_vehicle_and_the_leader_with_its_epoch(bus, capsys):
    for vid in ("1", "2"):
        bus.swarm.start("daemon_stub", vid, preflight_s=0.0)
    bus.swarm.start("candidate", "gcs", priority=0)
    time.sleep(1.0)
    assert main(["status", "--json", "--wait", "1.5", "--expect", "2", *bus.cli_args()]) == 0
    snap = json.loads(capsys.readouterr().out)
    assert [v["id"] for v in snap["vehicles"]] == [1, 2]
    assert {v["lifecycle"] for v in snap["vehicles"]} == {"ready"}
    assert snap["vehicles"][0]["battery_frac"] == 0.8 and snap["vehicles"][1]["pos_map_m"] == [2.0, 2.0, 0.0]
    assert snap["leader"]["planner_id"] == "gcs" and snap["leader"]["epoch"] >= 1
    assert snap["planners"] == [{"id": "gcs", "priority": 0}]
    assert main(["status", "--once", "--wait", "1.0", *bus.cli_args()]) == 0
    table = capsys.readouterr().out
    assert "leader: gcs  epoch" in table and "ready" in table


def test_status_once_fails_when_fewer_vehicles_than_expected(bus, capsys):
    bus.swarm.start("daemon_stub", "1", preflight_s=0.0)
    assert main(["status", "--once", "--wait", "1.0", "--expect", "3", *bus.cli_args()]) == 1


def test_mission_start_takes_off_every_slot_and_starts_after_preflight(bus, capsys):
    procs = [bus.swarm.start("daemon_stub", str(v), preflight_s=1.5) for v in (1, 2, 3, 4)]
    bus.swarm.start("candidate", "gcs", priority=0)
    rc = main(["mission", "start", "config/missions/corridor.yaml", "--timeout", "20", *bus.cli_args()])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "corridor started" in out
    for p in procs:
        p.wait_for(lambda e: e["ev"] == "lifecycle" and e["state"] == "mission", timeout=5)
        assert p.wait_for("mission")["name"] == "corridor"
        # takeoff was refused while in preflight, then accepted once: never executed twice
        oks = [e for e in p.events if e["ev"] == "command" and e["kind"] == "takeoff" and e["ok"]]
        assert len(oks) == 1


def test_mission_start_reports_the_missing_vehicle_and_fails(bus, capsys):
    for v in (1, 2, 3):
        bus.swarm.start("daemon_stub", str(v), preflight_s=0.0)
    bus.swarm.start("candidate", "gcs", priority=0)
    rc = main(["mission", "start", "config/missions/corridor.yaml", "--timeout", "2", *bus.cli_args()])
    assert rc == 1
    assert "[4]" in capsys.readouterr().err


def test_a_bad_mission_file_is_a_one_line_error_before_any_network_use(capsys, tmp_path):
    bad = tmp_path / "m.yaml"
    bad.write_text("version: 1\nname: x\n")
    assert main(["mission", "start", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "m.yaml" in err


def test_hold_land_abort_are_acknowledged_per_vehicle_and_rejections_reported(bus, capsys):
    v1 = bus.swarm.start("daemon_stub", "1", preflight_s=0.0)
    bus.swarm.start("daemon_stub", "2", preflight_s=0.0, reject=["land"])
    # On the ground, hold is not accepted: every vehicle says why.
    assert main(["hold", *bus.cli_args()]) == 1
    out = capsys.readouterr().out
    assert "vehicle 1: hold rejected: hold is not accepted in state ready" in out
    assert "vehicle 2: hold rejected" in out
    # Put them in the air through the bus, then command one vehicle and all.
    bus.hub.publish_mission(_mission_msg())
    assert wait_until(lambda: any(e["ev"] == "mission" for e in v1.events))
    for vid in (1, 2):
        assert wait_until(
            lambda vid=vid: [a.result for a in bus.hub.send_command("takeoff", vid, 1.0)] == ["accepted"],
            timeout=10,
        )
    assert main(["hold", "--vehicle", "1", *bus.cli_args()]) == 0
    assert "vehicle 1: hold accepted" in capsys.readouterr().out
    assert main(["land", *bus.cli_args()]) == 1  # vehicle 2 refuses land
    out = capsys.readouterr().out
    assert "vehicle 1: land accepted" in out and "vehicle 2: land rejected: refused by test" in out
    assert main(["abort", "--vehicle", "2", *bus.cli_args()]) == 0
    v1.wait_for(lambda e: e["ev"] == "lifecycle" and e["state"] == "landed", timeout=5)


def test_a_command_to_a_vehicle_that_is_not_there_times_out_and_fails(bus, capsys):
    bus.swarm.start("daemon_stub", "1", preflight_s=0.0)
    assert main(["land", "--vehicle", "7", "--timeout", "0.5", *bus.cli_args()]) == 1
    assert "vehicle 7: land not acknowledged within 0.5 s (not on the bus)" in capsys.readouterr().out
    assert main(["land", "--vehicle", "seven", *bus.cli_args()]) == 2


def test_map_add_list_remove_round_trip_through_the_daemons_replicas(bus, capsys):
    bus.swarm.start("daemon_stub", "1", preflight_s=0.0)
    bus.swarm.start("daemon_stub", "2", preflight_s=0.0)
    assert main(["map", "add", "crate", "--box", "1,1,0", "2,2,1.5", *bus.cli_args()]) == 0
    assert "stored by the swarm" in capsys.readouterr().out
    assert main(["map", "add", "rock", "--vertices", "5,5,0;6,5,0;5.5,6,0;5.5,5.5,2", *bus.cli_args()]) == 0
    capsys.readouterr()
    assert main(["map", "list", "--json", *bus.cli_args()]) == 0
    items = json.loads(capsys.readouterr().out)
    assert [(o["id"], o["source"]) for o in items] == [("crate", "operator"), ("rock", "operator")]
    assert items[0]["box_max_m"] == [2.0, 2.0, 1.5]
    assert main(["map", "remove", "crate", *bus.cli_args()]) == 0
    capsys.readouterr()
    assert main(["map", "list", *bus.cli_args()]) == 0
    out = capsys.readouterr().out
    assert "rock" in out and "crate" not in out
    assert main(["map", "remove", "crate", *bus.cli_args()]) == 1
    assert main(["map", "add", "bad", "--box", "1,1", "2,2,2", *bus.cli_args()]) == 2
    assert "--box MIN" in capsys.readouterr().err


def _mission_msg():
    from swarmpilot.comms.convert import mission_to_msg
    from swarmpilot.config import load_mission

    return mission_to_msg(load_mission("config/missions/corridor.yaml"), "hub", time.time())
