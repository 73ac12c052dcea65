"""`sim run`'s tables: ground truth, the executed leader and the commanded slots on one time grid.

Inputs are what the run recorded: the simulator's ground-truth lines (sim time, stamped with the
wall-clock time they were read, or carrying `wall_s` themselves), the leader trajectories the ground
station accepted over Zenoh (with their reception times), and the daemons' flight logs (`tick.desired`
is the commanded slot, `plan` records give solve times). Output: swarmpilot.evaluation's Trajectories
(vehicle 0 = the virtual leader as executed), slots and RunEvents, so the summary is computed by the
same code as `simulate`'s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarmpilot.errors import InputError
from swarmpilot.evaluation.records import MigrationEvent, ReplanEvent, RunEvents
from swarmpilot.evaluation.trajectories import LEADER_ID, Trajectories

GRID_HZ = 20.0
MOVE_EPS_M = 1e-3


@dataclass(frozen=True)
class GroundTruthLine:
    """One ground-truth sample of every vehicle: sim time, wall time, per-instance pose."""

    t_sim_s: float
    wall_s: float
    pos_map_m: dict[int, tuple[float, float, float]]  # instance -> position
    yaw_rad: dict[int, float]
    crashed: dict[int, bool]


def parse_ground_truth(obj: Any, wall_read_s: float) -> GroundTruthLine | None:
    """A sitl ground-truth JSON line ({"schema": 1, "vehicles": [...]}) or None if malformed."""
    try:
        if obj.get("schema") != 1:
            return None
        rows = obj["vehicles"]
        t = float(rows[0]["t_s"])
        pos, yaw, crashed = {}, {}, {}
        for r in rows:
            i = int(r["instance"])
            p = tuple(float(x) for x in r["pos_map_m"])
            if len(p) != 3 or not all(math.isfinite(x) for x in p):
                return None
            pos[i] = p
            yaw[i] = float(r["yaw_rad"])
            crashed[i] = bool(r.get("crashed", False))
        wall = float(obj.get("wall_s", wall_read_s))
        return GroundTruthLine(t, wall, pos, yaw, crashed)  # type: ignore[arg-type]
    except (AttributeError, KeyError, IndexError, TypeError, ValueError):
        return None


def sim_to_wall(lines: Sequence[GroundTruthLine], window_s: float = 0.5) -> np.ndarray:
    """Wall time of each line. With read stamps, wall - t_sim is the lower envelope of (read - t_sim)
    over a sliding window: reading only ever adds delay, and the simulator may slip behind real time."""
    t = np.array([ln.t_sim_s for ln in lines])
    w = np.array([ln.wall_s for ln in lines])
    off = w - t
    out = np.empty_like(off)
    j0 = 0
    j1 = 0
    n = len(lines)
    for k in range(n):
        while t[j0] < t[k] - window_s:
            j0 += 1
        while j1 < n and t[j1] <= t[k] + window_s:
            j1 += 1
        out[k] = off[j0:j1].min()
    return t + out


def _interp_rows(t_grid: np.ndarray, t: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Linear interpolation of rows of v (T, k) at t_grid, clamped at the ends; NaN rows are skipped."""
    out = np.empty((t_grid.shape[0], v.shape[1]))
    for c in range(v.shape[1]):
        ok = np.isfinite(v[:, c])
        if not ok.any():
            out[:, c] = np.nan
            continue
        out[:, c] = np.interp(t_grid, t[ok], v[ok, c])
    return out


def leader_on_grid(
    t_grid: np.ndarray, received: Sequence[tuple[float, Any]], start_pos_m: np.ndarray, start_yaw_rad: float
) -> tuple[np.ndarray, np.ndarray]:
    """The executed leader: at each time, the newest accepted trajectory (by reception) evaluated there;
    before the first one, the mission's start pose. received: (wall reception time, LeaderTrajectory msg)."""
    pos = np.tile(np.asarray(start_pos_m, float), (t_grid.shape[0], 1))
    yaw = np.full(t_grid.shape[0], float(start_yaw_rad))
    if not received:
        return pos, yaw
    recv_t = np.array([r for r, _ in received])
    idx = np.searchsorted(recv_t, t_grid, side="right") - 1
    cache: dict[int, Any] = {}
    for i in np.unique(idx):
        if i < 0:
            continue
        ft = cache.get(int(i))
        if ft is None:
            ft = received[int(i)][1].to_formation()
            cache[int(i)] = ft
        mask = idx == i
        s = ft.sample(t_grid[mask])
        pos[mask] = s.pos_map_m
        yaw[mask] = s.heading_rad
    return pos, yaw


def executed_migrations(
    received: Sequence[tuple[float, Any]], t_end_wall_s: float
) -> list[tuple[float, Any, int]]:
    """(wall time, formation trajectory, segment) of each turn that was flown: it falls before the next
    trajectory replaced its plan (and before the end). The same turn repeated by a replan counts once."""
    out: list[tuple[float, Any, int]] = []
    for k, (_, msg) in enumerate(received):
        if not msg.migrations:
            continue
        until = received[k + 1][0] if k + 1 < len(received) else t_end_wall_s
        ft = None
        for m in msg.migrations:
            if m.t_s <= until and not any(abs(m.t_s - t) < 1e-3 for t, _, _ in out):
                ft = ft or msg.to_formation()
                out.append((m.t_s, ft, m.segment))
    return out


def build_tables(
    mission: Any,
    instance_of: dict[int, int],
    gt: Sequence[GroundTruthLine],
    received: Sequence[tuple[float, Any]],
    desired: dict[int, tuple[np.ndarray, np.ndarray]],
    plans: Sequence[dict[str, Any]],
    end_status: str | None,
    notes: dict[str, Any] | None = None,
    t_end_wall_s: float | None = None,
    t_start_wall_s: float | None = None,
) -> tuple[Trajectories, Trajectories | None, RunEvents]:
    """instance_of: vehicle id -> sitl instance; desired: vehicle id -> (wall t (T,), slot pos (T, 3));
    t_end_wall_s: end of the evaluated flight (sim run: when the first vehicle began to land, so a
    landing's last centimetres above the floor are not taken for a collision with the bounds);
    t_start_wall_s: where the table starts if the leader never moved (sim run: the mission start, so
    the takeoff is not evaluated either)."""
    if len(gt) < 2:
        raise InputError("sim run: fewer than 2 ground-truth samples (did the simulator run?)")
    wall = sim_to_wall(gt)
    fids = [f.id for f in mission.formation.followers]
    t0w, t1w = float(wall[0]), float(wall[-1])
    if t_end_wall_s is not None and t0w + 1.0 / GRID_HZ < t_end_wall_s < t1w:
        t1w = float(t_end_wall_s)
    grid = np.arange(t0w, t1w + 1e-9, 1.0 / GRID_HZ)
    lpos, lyaw = leader_on_grid(grid, received, mission.start_pos_m, mission.start_yaw_rad)
    moved = np.linalg.norm(lpos - lpos[0], axis=1) > MOVE_EPS_M
    moved |= np.abs(np.unwrap(lyaw) - lyaw[0]) > MOVE_EPS_M
    if moved.any():
        k0 = int(np.argmax(moved))
    elif t_start_wall_s is not None:
        k0 = min(int(np.searchsorted(grid, t_start_wall_s)), grid.shape[0] - 2)
    else:
        k0 = 0
    if k0 > 0 and moved.any():
        k0 -= 1  # keep the last sample at rest: t_s = 0 is the leader's first move
    grid, lpos, lyaw = grid[k0:], lpos[k0:], lyaw[k0:]
    t_first_move = float(grid[0])

    ids = (LEADER_ID, *fids)
    pos = np.empty((grid.shape[0], len(ids), 3))
    yaw = np.empty((grid.shape[0], len(ids)))
    pos[:, 0], yaw[:, 0] = lpos, lyaw
    for j, vid in enumerate(fids, start=1):
        inst = instance_of[vid]
        p = np.array([ln.pos_map_m[inst] for ln in gt])
        y = np.unwrap(np.array([ln.yaw_rad[inst] for ln in gt]))
        pos[:, j] = _interp_rows(grid, wall, p)
        yaw[:, j] = np.interp(grid, wall, y)
    yaw = (yaw + math.pi) % (2 * math.pi) - math.pi
    t_rel = grid - t_first_move
    traj = Trajectories(t_rel, ids, pos, yaw)

    slots = None
    if all(vid in desired and np.isfinite(desired[vid][1]).any() for vid in fids):
        spos = pos.copy()
        for j, vid in enumerate(fids, start=1):
            td, pd = desired[vid]
            spos[:, j] = _interp_rows(grid, td, pd)  # clamped: holds the first/last commanded slot
        slots = Trajectories(t_rel, ids, spos, yaw.copy())

    events = RunEvents(end_status=end_status, notes=dict(notes or {}))
    for tw, ft, seg in executed_migrations(received, t1w):
        before = ft.knots[seg] if hasattr(ft, "knots") else None
        after = ft.knots_after_turn[seg] if hasattr(ft, "knots_after_turn") else None
        alpha = ft.segments[seg].alpha_rad
        b = tuple(float(x) for x in (before if before is not None else (np.nan,) * 3))
        a = tuple(float(x) for x in (after if after is not None else (np.nan,) * 3))
        events.migrations.append(MigrationEvent(tw - t_first_move, float(alpha), b, a))  # type: ignore[arg-type]
    for r in plans:
        ms = r.get("solve_ms")
        if isinstance(ms, (int, float)) and not isinstance(ms, bool) and math.isfinite(ms):
            events.replans.append(
                ReplanEvent(float(r["t_s"]) - t_first_move, float(ms), str(r.get("status", "")))
            )
    events.notes.setdefault("t_first_move_wall_s", t_first_move)
    # Largest step of the executed leader between samples: v_max / GRID_HZ normally, up to the pivot of a
    # migration; more means a trajectory arrived with its start in the past (planned from a stale time).
    steps = np.linalg.norm(np.diff(lpos, axis=0), axis=1) if lpos.shape[0] > 1 else np.zeros(1)
    k = int(np.argmax(steps))
    events.notes["leader_max_step_m"] = {"m": round(float(steps[k]), 4), "t_s": round(float(t_rel[k + 1]), 3)
                                         if lpos.shape[0] > 1 else 0.0}
    return traj, slots, events
