"""Reading the daemons' JSON-lines flight logs (schema in docs/daemon.md) for replay and sim run."""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from swarmpilot.errors import InputError

SCHEMA_VERSION = 1


@dataclass
class FlightLog:
    """One node's records in file order. bad_lines: lines that were not a v1 JSON object (skipped);
    newer: records of another schema version (skipped, readers must not guess their meaning)."""

    path: Path
    records: list[dict[str, Any]] = field(default_factory=list)
    bad_lines: int = 0
    newer: int = 0

    def of_type(self, kind: str) -> list[dict[str, Any]]:
        return [r for r in self.records if r.get("type") == kind]

    @property
    def node_id(self) -> str:
        for r in self.records:
            if r.get("type") == "start" and r.get("node_id") is not None:
                return str(r["node_id"])
        stem = self.path.stem
        return stem[len("flight-") :] if stem.startswith("flight-") else stem

    @property
    def vehicle_id(self) -> int | None:
        for r in self.records:
            if r.get("type") == "start":
                v = r.get("vehicle_id")
                return int(v) if isinstance(v, int) and not isinstance(v, bool) else None
        return None

    def last_run(self) -> FlightLog:
        """Only the records of the last run (the file is appended; each run begins with `start`)."""
        starts = [i for i, r in enumerate(self.records) if r.get("type") == "start"]
        if not starts:
            return self
        return FlightLog(self.path, self.records[starts[-1] :], self.bad_lines, self.newer)


def parse_lines(lines: Iterable[str], path: Path) -> FlightLog:
    log = FlightLog(Path(path))
    for line in lines:
        line = line.strip()
        if not line:
            continue
        try:
            rec = json.loads(line)
        except ValueError:
            log.bad_lines += 1  # e.g. the last line of a killed process, cut in the middle
            continue
        if not isinstance(rec, dict) or not isinstance(rec.get("type"), str) or not _finite(rec.get("t_s")):
            log.bad_lines += 1
            continue
        if rec.get("v") != SCHEMA_VERSION:
            log.newer += 1
            continue
        log.records.append(rec)
    return log


def read_flight_log(path: str | Path) -> FlightLog:
    p = Path(path)
    try:
        with p.open(encoding="utf-8", errors="replace") as f:
            return parse_lines(f, p)
    except OSError as exc:
        raise InputError(f"{p}: cannot read ({exc.strerror})") from None


def flight_logs_in(path: str | Path) -> list[FlightLog]:
    """A flight-log file, or every flight-*.jsonl in a directory (a run's flight/ folder)."""
    p = Path(path)
    if p.is_dir():
        files = sorted(p.glob("flight-*.jsonl")) or sorted(p.glob("*.jsonl"))
        if not files:
            raise InputError(f"{p}: no flight-*.jsonl files")
        return [read_flight_log(f) for f in files]
    if not p.exists():
        raise InputError(f"{p}: no such file or directory")
    return [read_flight_log(p)]


def _finite(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _vec3(x: Any) -> np.ndarray | None:
    if isinstance(x, (list, tuple)) and len(x) == 3 and all(_finite(v) for v in x):
        return np.asarray(x, dtype=float)
    return None


@dataclass(frozen=True)
class TickSeries:
    """A vehicle's tick records as arrays (NaN where a record had no value)."""

    t_s: np.ndarray  # (T,) wall clock
    est_pos_map_m: np.ndarray  # (T, 3)
    desired_pos_map_m: np.ndarray  # (T, 3)
    cmd_pos_map_m: np.ndarray  # (T, 3)
    leader_pos_map_m: np.ndarray  # (T, 3)
    formation_error_m: np.ndarray  # (T,)
    lifecycle: tuple[str, ...]
    hold: tuple[str | None, ...]


def tick_series(log: FlightLog) -> TickSeries:
    ticks = [r for r in log.records if r.get("type") == "tick"]
    n = len(ticks)
    t = np.array([float(r["t_s"]) for r in ticks]) if n else np.zeros(0)

    def pos(key: str) -> np.ndarray:
        out = np.full((n, 3), np.nan)
        for i, r in enumerate(ticks):
            sub = r.get(key)
            v = _vec3(sub.get("pos_map_m")) if isinstance(sub, dict) else None
            if v is not None:
                out[i] = v
        return out

    fe = (
        np.array(
            [float(r["formation_error_m"]) if _finite(r.get("formation_error_m")) else np.nan for r in ticks]
        )
        if n
        else np.zeros(0)
    )
    order = np.argsort(t, kind="stable")
    return TickSeries(
        t[order],
        pos("est")[order],
        pos("desired")[order],
        pos("cmd")[order],
        pos("leader")[order],
        fe[order],
        tuple(str(ticks[i].get("lifecycle")) for i in order),
        tuple(ticks[i].get("hold") for i in order),
    )


def iter_plan_records(logs: Iterable[FlightLog]) -> Iterator[dict[str, Any]]:
    """Every planner `plan` record of every node, in time order."""
    recs = [r for log in logs for r in log.records if r.get("type") == "plan"]
    yield from sorted(recs, key=lambda r: float(r["t_s"]))
