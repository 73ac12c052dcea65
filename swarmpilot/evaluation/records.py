"""Run events beside the trajectories: executed migrations and replans (events.json)."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

from swarmpilot.errors import InputError

SCHEMA_VERSION = 1

# Runtime statuses a runner may report besides what the trajectories show (DESIGN 8).
EXIT_STATUSES = ("reached_target", "collision", "timeout", "infeasible_start", "unreachable_target",
                 "aborted")


@dataclass(frozen=True)
class MigrationEvent:
    """One executed turning maneuver: the leader jumped, the heading turned by alpha_rad."""

    t_s: float
    alpha_rad: float
    leader_before_map_m: tuple[float, float, float]
    leader_after_map_m: tuple[float, float, float]


@dataclass(frozen=True)
class ReplanEvent:
    """One planner call: when (s from first move), how long it took, the cost and status it gave."""

    t_s: float
    solve_ms: float
    status: str
    cost: float | None = None
    planned_maneuvers: int | None = None
    lateral_scale: float | None = None


@dataclass
class RunEvents:
    """Everything the summary needs that is not a vehicle pose; written as DIR/events.json."""

    migrations: list[MigrationEvent] = field(default_factory=list)
    replans: list[ReplanEvent] = field(default_factory=list)
    end_status: str | None = None  # runner's verdict if the run ended early (timeout, aborted, ...)
    notes: dict[str, object] = field(default_factory=dict)

    def to_json(self) -> dict:
        def clean(v):
            return None if isinstance(v, float) and not math.isfinite(v) else v

        return {
            "schema_version": SCHEMA_VERSION,
            "end_status": self.end_status,
            "migrations": [asdict(m) for m in self.migrations],
            "replans": [{k: clean(v) for k, v in asdict(r).items()} for r in self.replans],
            "notes": self.notes,
        }

    @classmethod
    def from_json(cls, data: dict) -> RunEvents:
        if not isinstance(data, dict) or data.get("schema_version") != SCHEMA_VERSION:
            raise InputError(f"events: schema_version must be {SCHEMA_VERSION}")
        try:
            migrations = [MigrationEvent(float(m["t_s"]), float(m["alpha_rad"]),
                                         tuple(m["leader_before_map_m"]), tuple(m["leader_after_map_m"]))
                          for m in data.get("migrations", [])]
            replans = [ReplanEvent(**r) for r in data.get("replans", [])]
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"events: malformed entry ({exc})") from None
        end = data.get("end_status")
        if end is not None and end not in EXIT_STATUSES:
            raise InputError(f"events: end_status must be one of {', '.join(EXIT_STATUSES)}")
        return cls(migrations, replans, end, dict(data.get("notes", {})))

    def write(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_json(), indent=1))

    @classmethod
    def read(cls, path: str | Path) -> RunEvents:
        try:
            return cls.from_json(json.loads(Path(path).read_text()))
        except OSError as exc:
            raise InputError(f"{path}: cannot read ({exc.strerror})") from None
        except json.JSONDecodeError as exc:
            raise InputError(f"{path}: not JSON ({exc.msg} at line {exc.lineno})") from None
