"""Slow `sim run` missions (scripts/test.sh --slow): office (door narrowing, a late panel sensed by a
follower and avoided), corridor-10 (ten vehicles), and a failover drill (the elected planner is
SIGKILLed in flight; another candidate takes over with a higher epoch and the mission completes).
Office and the failover drill fly the shipped missions (office.yaml, corridor.yaml: the cameras'
relative localization and a 1 Hz / 5 cm fix); corridor-10 flies its -uwb variant (a 10 Hz / 2 cm fix,
no cameras): ten daemons fusing camera frames starve two cores (see corridor-10-uwb.yaml)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location(
    "sim_run_corridor", Path(__file__).with_name("test_sim_run_corridor.py")
)
_corridor = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_corridor)
sim_run, check_clean_arrival = _corridor.sim_run, _corridor.check_clean_arrival

pytestmark = [pytest.mark.system, pytest.mark.slow]


def test_office_passes_the_door_and_avoids_the_late_panel_a_follower_published(tmp_path):
    rc, s = sim_run(tmp_path / "office", "office", "--max-time", "300")
    check_clean_arrival(rc, s)
    sensed = []
    for f in (tmp_path / "office" / "flight").glob("flight-*.jsonl"):
        for line in f.read_text().splitlines():
            rec = json.loads(line) if line.startswith("{") else {}
            if rec.get("type") == "obstacle":
                sensed.append(rec["id"])
    assert "late-panel" in sensed  # a follower sensed it and published it on the map


def test_corridor_10_flies_ten_vehicles_to_the_target(tmp_path):
    rc, s = sim_run(tmp_path / "c10", "corridor-10-uwb", "--max-time", "300", "--camera-rate", "0",
                    "--candidates", "gcs", first_instance=30)
    check_clean_arrival(rc, s)
    assert len(s["vehicles"]) == 10


def test_killing_the_elected_planner_in_flight_hands_over_and_the_mission_completes(tmp_path):
    rc, s = sim_run(tmp_path / "failover", "corridor", "--max-time", "240", "--kill-leader-after", "8")
    assert s["killed_leader"] is not None and s["killed_leader"]["process"] == "planner-gcs"
    check_clean_arrival(rc, s)
    assert s["leader_changes"] >= 2 and len(s["epochs"]) >= 2 and s["epochs"][-1] > s["epochs"][0]
    changes = json.loads((tmp_path / "failover" / "events.json").read_text())["notes"]["leader_changes"]
    killed_at = s["killed_leader"]["wall_s"]
    after = [c for c in changes if c["wall_s"] > killed_at]
    assert after and after[0]["planner_id"] != "gcs"
    assert after[0]["wall_s"] - killed_at <= 2.0  # failover budget (issue 4)
