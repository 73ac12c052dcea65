"""Key expressions of DESIGN 7: builders and parsers agree, and bad names are refused."""

from __future__ import annotations

import pytest

from swarmpilot.comms.keys import Keys, ParsedKey, vehicle_node_id
from swarmpilot.errors import InputError


def test_builders_follow_design_7_under_the_swarm_prefix():
    k = Keys("lab")
    assert k.vehicle_state(3) == "swarmpilot/lab/vehicle/3/state"
    assert k.leader_trajectory() == "swarmpilot/lab/leader/trajectory"
    assert k.obstacle("wall-a") == "swarmpilot/lab/map/obstacle/wall-a"
    assert k.map_all() == "swarmpilot/lab/map/**"
    assert k.mission() == "swarmpilot/lab/mission"
    assert k.cmd("all") == "swarmpilot/lab/cmd/all"
    assert k.cmd(7) == k.cmd("7") == "swarmpilot/lab/cmd/7"
    assert k.alive_vehicle(2) == "swarmpilot/lab/alive/vehicle/2"
    assert k.alive_planner("gcs", 0) == "swarmpilot/lab/alive/planner/gcs/0"


def test_parse_inverts_every_builder():
    k = Keys("lab")
    assert k.parse(k.vehicle_state(12)) == ParsedKey("vehicle_state", vehicle_id=12)
    assert k.parse(k.leader_trajectory()) == ParsedKey("leader_trajectory")
    assert k.parse(k.obstacle("rock.1")) == ParsedKey("obstacle", obstacle_id="rock.1")
    assert k.parse(k.mission()) == ParsedKey("mission")
    assert k.parse(k.cmd("all")) == ParsedKey("cmd", target="all")
    assert k.parse(k.cmd(4)) == ParsedKey("cmd", target="4")
    assert k.parse(k.alive_vehicle(5)) == ParsedKey("alive_vehicle", vehicle_id=5)
    assert k.parse(k.alive_planner("v2", 3)) == ParsedKey("alive_planner", node_id="v2", priority=3)


@pytest.mark.parametrize("key", [
    "swarmpilot/other/vehicle/1/state",  # another swarm
    "swarmpilot/lab/vehicle/01/state",  # non-canonical id
    "swarmpilot/lab/vehicle/0/state",
    "swarmpilot/lab/vehicle/x/state",
    "swarmpilot/lab/alive/planner/gcs/high",
    "swarmpilot/lab/alive/planner/gcs",
    "swarmpilot/lab/cmd/everyone",
    "swarmpilot/lab/unknown",
    "swarmpilot/lab",
])
def test_parse_returns_none_for_foreign_or_malformed_keys(key):
    assert Keys("lab").parse(key) is None


@pytest.mark.parametrize("bad", ["", "a/b", "a*", "$x", "a b", "@x", "x" * 65])
def test_names_that_would_break_a_key_are_refused(bad):
    with pytest.raises(InputError):
        Keys(bad)
    with pytest.raises(InputError):
        Keys("lab").obstacle(bad)


def test_vehicle_ids_and_priorities_are_range_checked():
    with pytest.raises(InputError, match="vehicle id"):
        Keys("lab").vehicle_state(0)
    with pytest.raises(InputError, match="priority"):
        Keys("lab").alive_planner("gcs", 1000)
    assert vehicle_node_id(7) == "7"


def test_planner_ready_tokens_name_the_planner_and_the_mission_as_one_safe_chunk():
    from swarmpilot.comms.keys import mission_chunk

    k = Keys("lab")
    assert k.alive_ready("gcs", "corridor-10") == "swarmpilot/lab/alive/ready/gcs/corridor-10"
    assert k.parse(k.alive_ready("v1", "office")) == ParsedKey("alive_ready", node_id="v1", mission="office")
    assert mission_chunk("my mission/2*") == "my_mission_2_" and mission_chunk("_x") == "m_x"
    assert k.parse(k.alive_ready("gcs", "a b")) == ParsedKey("alive_ready", node_id="gcs", mission="a_b")
    assert k.alive_planners() == "swarmpilot/lab/alive/planner/**"  # ready tokens are not candidates
    assert k.parse("swarmpilot/lab/alive/ready/gcs") is None
