"""Zenoh key expressions of DESIGN 7 (all under swarmpilot/<swarm>/): builders and parsers."""

from __future__ import annotations

import re
from dataclasses import dataclass

from swarmpilot.errors import InputError

PREFIX = "swarmpilot"
ALL_TARGET = "all"  # cmd/all addresses every vehicle

# One key chunk: no '/', wildcards ('*', '$'), selector characters ('?', '#') or a leading '@'.
_CHUNK_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]{0,63}$")
MAX_VEHICLE_ID = 65535
MAX_PRIORITY = 999


def check_chunk(value: str, what: str) -> str:
    """A name used inside a key (swarm, node id, obstacle id): 1-64 of [A-Za-z0-9_.+-]."""
    if not isinstance(value, str) or not _CHUNK_RE.match(value):
        raise InputError(f"{what}: {value!r} is not a valid name (1-64 characters of A-Z a-z 0-9 _ . + -)")
    return value


def mission_chunk(name: str) -> str:
    """A mission name as one key chunk: characters a chunk may not hold become '_' (64 at most)."""
    text = re.sub(r"[^A-Za-z0-9_.+-]", "_", str(name))[:64] or "_"
    return text if text[0].isalnum() else "m" + text[:63]


def check_vehicle_id(vid: int) -> int:
    if type(vid) is not int or not 1 <= vid <= MAX_VEHICLE_ID:
        raise InputError(f"vehicle id: must be an integer in [1, {MAX_VEHICLE_ID}], got {vid!r}")
    return vid


def check_priority(priority: int) -> int:
    if type(priority) is not int or not 0 <= priority <= MAX_PRIORITY:
        raise InputError(f"planner priority: must be an integer in [0, {MAX_PRIORITY}], got {priority!r}")
    return priority


def vehicle_node_id(vid: int) -> str:
    """A vehicle daemon's node id (sender name, planner candidate id) is its decimal vehicle id."""
    return str(check_vehicle_id(vid))


@dataclass(frozen=True)
class ParsedKey:
    """What a concrete key names: kind plus the ids it carries (vehicle, obstacle, target, node)."""

    kind: str  # vehicle_state, leader_trajectory, obstacle, mission, cmd, alive_vehicle, alive_planner,
    # alive_ready, election_epoch
    vehicle_id: int | None = None
    obstacle_id: str | None = None
    target: str | None = None  # cmd target: "all" or a vehicle id as text
    node_id: str | None = None
    priority: int | None = None
    mission: str | None = None  # alive_ready: the mission (its key chunk) the planner's solver is built for


class Keys:
    """Key expressions for one swarm. Planner tokens carry the priority: alive/planner/<id>/<priority>."""

    def __init__(self, swarm: str) -> None:
        self.swarm = check_chunk(swarm, "swarm name")
        self.root = f"{PREFIX}/{self.swarm}"

    # builders -------------------------------------------------------------------------------
    def vehicle_state(self, vid: int) -> str:
        return f"{self.root}/vehicle/{check_vehicle_id(vid)}/state"

    def vehicle_states(self) -> str:
        return f"{self.root}/vehicle/*/state"

    def leader_trajectory(self) -> str:
        return f"{self.root}/leader/trajectory"

    def obstacle(self, oid: str) -> str:
        return f"{self.root}/map/obstacle/{check_chunk(oid, 'obstacle id')}"

    def obstacles(self) -> str:
        return f"{self.root}/map/obstacle/*"

    def map_all(self) -> str:
        return f"{self.root}/map/**"

    def mission(self) -> str:
        return f"{self.root}/mission"

    def cmd(self, target: int | str) -> str:
        return f"{self.root}/cmd/{self._target(target)}"

    def alive_vehicle(self, vid: int) -> str:
        return f"{self.root}/alive/vehicle/{check_vehicle_id(vid)}"

    def alive_vehicles(self) -> str:
        return f"{self.root}/alive/vehicle/*"

    def alive_planner(self, node_id: str, priority: int) -> str:
        return f"{self.root}/alive/planner/{check_chunk(node_id, 'planner id')}/{check_priority(priority)}"

    def alive_planners(self) -> str:
        return f"{self.root}/alive/planner/**"

    def alive_ready(self, node_id: str, mission: str) -> str:
        """A planner candidate whose solver for this mission is built (it can plan it now)."""
        return f"{self.root}/alive/ready/{check_chunk(node_id, 'planner id')}/{mission_chunk(mission)}"

    def alive_readies(self) -> str:
        return f"{self.root}/alive/ready/**"

    def election_epoch(self, node_id: str) -> str:
        """Queryable of each election participant (not in DESIGN 7's table: an addition)."""
        return f"{self.root}/election/epoch/{check_chunk(node_id, 'node id')}"

    def election_epochs(self) -> str:
        return f"{self.root}/election/epoch/*"

    @staticmethod
    def _target(target: int | str) -> str:
        if target == ALL_TARGET:
            return ALL_TARGET
        if isinstance(target, str) and target.isdigit():
            target = int(target)
        return str(check_vehicle_id(target))  # type: ignore[arg-type]

    # parser ---------------------------------------------------------------------------------
    def parse(self, key: str) -> ParsedKey | None:
        """Name a concrete key of this swarm, or None for a key that is not ours or malformed."""
        key = str(key)
        if not key.startswith(self.root + "/"):
            return None
        parts = key[len(self.root) + 1 :].split("/")
        try:
            return self._parse_parts(parts)
        except (InputError, ValueError):
            return None

    def _parse_parts(self, parts: list[str]) -> ParsedKey | None:
        match parts:
            case ["vehicle", vid, "state"]:
                return ParsedKey("vehicle_state", vehicle_id=_parse_vid(vid))
            case ["leader", "trajectory"]:
                return ParsedKey("leader_trajectory")
            case ["map", "obstacle", oid]:
                return ParsedKey("obstacle", obstacle_id=check_chunk(oid, "obstacle id"))
            case ["mission"]:
                return ParsedKey("mission")
            case ["cmd", target]:
                return ParsedKey("cmd", target=self._target(target))
            case ["alive", "vehicle", vid]:
                return ParsedKey("alive_vehicle", vehicle_id=_parse_vid(vid))
            case ["election", "epoch", nid]:
                return ParsedKey("election_epoch", node_id=check_chunk(nid, "node id"))
            case ["alive", "ready", nid, mission]:
                return ParsedKey("alive_ready", node_id=check_chunk(nid, "planner id"),
                                 mission=check_chunk(mission, "mission"))
            case ["alive", "planner", nid, prio]:
                if not prio.isdigit():
                    return None
                return ParsedKey("alive_planner", node_id=check_chunk(nid, "planner id"),
                                 priority=check_priority(int(prio)))
        return None


def _parse_vid(text: str) -> int:
    if not text.isdigit() or (len(text) > 1 and text[0] == "0"):
        raise InputError(f"vehicle id: {text!r} is not a canonical integer")
    return check_vehicle_id(int(text))
