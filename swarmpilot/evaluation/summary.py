"""summary.json (DESIGN 8) computed from a trajectories table, the world, the shape and the slots."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmpilot.errors import InputError
from swarmpilot.evaluation.records import EXIT_STATUSES, RunEvents
from swarmpilot.evaluation.trajectories import LEADER_ID, Trajectories

SLOT_TOLERANCE_M = 0.3  # a follower counts as in formation within this distance of its slot
MANEUVER_MIN_ALPHA_RAD = math.radians(1.0)  # smaller turns are not counted as maneuvers
AIRBORNE_HEIGHT_M = 0.1  # above the floor: below it a vehicle is landed and not evaluated
STOP_SPEED_M_S = 0.05  # below this a follower is considered stopped (curvature is not defined)
CURVATURE_STEP_M = 0.25  # arc-length resampling step for curvature, filters hover jitter


@dataclass(frozen=True)
class EvalObstacle:
    """An obstacle of the true world (hidden ones included: they are physically there)."""

    id: str
    polytope: object  # swarmpilot.geometry.ConvexPolytope


@dataclass(frozen=True)
class EvalScene:
    """What the metrics need to know about a mission besides the trajectories."""

    mission: str
    obstacles: tuple[EvalObstacle, ...]
    bounds_min_m: tuple[float, float, float]
    bounds_max_m: tuple[float, float, float]
    vehicle_radius_m: float
    target_pos_m: tuple[float, float, float]
    target_radius_m: float

    @classmethod
    def from_mission(cls, mission) -> EvalScene:
        """From a swarmpilot.config Mission (all obstacles, hidden ones included)."""
        world = mission.world
        return cls(
            mission=str(mission.name),
            obstacles=tuple(EvalObstacle(str(o.id), o.polytope) for o in world.obstacles),
            bounds_min_m=tuple(float(v) for v in world.bounds.min_m),
            bounds_max_m=tuple(float(v) for v in world.bounds.max_m),
            vehicle_radius_m=float(mission.formation.vehicle_radius_m),
            target_pos_m=tuple(float(v) for v in mission.target_pos_m),
            target_radius_m=float(mission.target_radius_m),
        )


def _num(v: float | None, nd: int = 4) -> float | None:
    if v is None or not math.isfinite(v):
        return None
    return round(float(v), nd)


def obstacle_distances(points_m: np.ndarray, obstacles: Sequence[EvalObstacle]) -> np.ndarray:
    """(P, K) distances from points to obstacle surfaces (0 inside), via the geometry batch call."""
    from swarmpilot.geometry import batch_point_distances

    if not obstacles:
        return np.full((points_m.shape[0], 0), np.inf)
    polys = [o.polytope for o in obstacles]
    out = np.empty((points_m.shape[0], len(polys)))
    step = 4096
    for a in range(0, points_m.shape[0], step):
        out[a:a + step] = np.asarray(batch_point_distances(points_m[a:a + step], polys), dtype=float)
    return out


def path_length_m(pos_m: np.ndarray) -> float:
    if pos_m.shape[0] < 2:
        return 0.0
    return float(np.sum(np.linalg.norm(np.diff(pos_m, axis=0), axis=1)))


def _resample_by_arc(pos_m: np.ndarray, step_m: float) -> np.ndarray:
    seg = np.linalg.norm(np.diff(pos_m, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] < step_m:
        return pos_m[[0, -1]]
    s_new = np.arange(0.0, s[-1] + 1e-9, step_m)
    return np.stack([np.interp(s_new, s, pos_m[:, d]) for d in range(3)], axis=1)


def path_turning_and_length(t_s: np.ndarray, pos_m: np.ndarray, stop_speed_m_s: float = STOP_SPEED_M_S,
                            step_m: float = CURVATURE_STEP_M) -> tuple[float, float]:
    """(total turning angle, rad; arc length it spans, m) over the moving pieces of a path.

    The path is split where the vehicle stops (a turn in place during a migration has no arc
    length and is counted as a maneuver instead); each moving piece is resampled every step_m of
    arc length and the angles between successive chords are summed.
    """
    if pos_m.shape[0] < 3:
        return 0.0, path_length_m(pos_m)
    speed = np.linalg.norm(np.gradient(pos_m, t_s, axis=0), axis=1)
    moving = speed > stop_speed_m_s
    turning = length = 0.0
    k = 0
    n = len(moving)
    while k < n:
        if not moving[k]:
            k += 1
            continue
        j = k
        while j < n and moving[j]:
            j += 1
        piece = pos_m[k:j]
        if piece.shape[0] >= 2:
            res = _resample_by_arc(piece, step_m)
            chords = np.diff(res, axis=0)
            norms = np.linalg.norm(chords, axis=1)
            ok = norms > 1e-9
            chords, norms = chords[ok], norms[ok]
            if chords.shape[0] >= 2:
                cosang = np.sum(chords[1:] * chords[:-1], axis=1) / (norms[1:] * norms[:-1])
                turning += float(np.sum(np.arccos(np.clip(cosang, -1.0, 1.0))))
                # the angles span the arc between the first and the last chord's midpoints
                length += float(np.sum(norms) - 0.5 * (norms[0] + norms[-1]))
        k = j
    return turning, length


def mean_path_curvature_1_m(t_s: np.ndarray, pos_m: np.ndarray) -> float:
    """Mean curvature along a path's moving pieces: total turning / length, 1/m."""
    turning, length = path_turning_and_length(t_s, pos_m)
    return turning / length if length >= CURVATURE_STEP_M else 0.0


def _percentiles(values: Sequence[float]) -> dict[str, float | None]:
    """The solve-time distribution: p50/p95/max (DESIGN 8) plus count, the first (cold) solve and
    the p50 of the others (the warm replans), ms."""
    if not values:
        return {"p50": None, "p95": None, "max": None, "count": 0, "first": None, "warm_p50": None}
    arr = np.asarray(values, dtype=float)
    return {"p50": _num(np.percentile(arr, 50), 3), "p95": _num(np.percentile(arr, 95), 3),
            "max": _num(np.max(arr), 3), "count": int(arr.size), "first": _num(arr[0], 3),
            "warm_p50": _num(np.percentile(arr[1:], 50), 3) if arr.size > 1 else None}


def compute_summary(scene: EvalScene, traj: Trajectories, slots: Trajectories | None,
                    events: RunEvents) -> dict:
    """The summary.json dictionary (DESIGN 8 keys first, then a few extras).

    traj: all vehicles incl. the virtual leader (id 0); slots: the followers' commanded slot
    positions at the same times (None if unknown: then formation error is null and arrival
    only needs the leader in the target).
    """
    if LEADER_ID not in traj.vehicle_ids:
        raise InputError("trajectories: the virtual leader (vehicle_id 0) is missing")
    fids = traj.follower_ids
    if not fids:
        raise InputError("trajectories: no followers")
    if events.end_status is not None and events.end_status not in EXIT_STATUSES:
        raise InputError(f"end_status must be one of {', '.join(EXIT_STATUSES)}")
    t = traj.t_s
    fpos = traj.select(fids).pos_map_m  # (T, F, 3)
    lead = traj.positions(LEADER_ID)
    if slots is not None:
        if slots.n_samples != traj.n_samples or not np.allclose(slots.t_s, t, atol=1e-6):
            raise InputError("slots: must be sampled at the trajectories' times")
        spos = slots.select(fids).pos_map_m
        slot_err = np.linalg.norm(fpos - spos, axis=2)  # (T, F)
    else:
        slot_err = None

    r = scene.vehicle_radius_m
    bmin, bmax = np.asarray(scene.bounds_min_m), np.asarray(scene.bounds_max_m)
    airborne = (fpos[:, :, 2] - bmin[2]) > AIRBORNE_HEIGHT_M  # (T, F)

    # Obstacle clearance of the followers' centres over the airborne samples.
    n_t, n_f = fpos.shape[:2]
    pts = fpos.reshape(-1, 3)
    air_flat = airborne.reshape(-1)
    d_obs = np.full((n_t * n_f,), np.inf)
    nearest = np.full((n_t * n_f,), -1)
    if scene.obstacles and air_flat.any():
        dk = obstacle_distances(pts[air_flat], scene.obstacles)
        d_obs[air_flat] = dk.min(axis=1)
        nearest[air_flat] = dk.argmin(axis=1)
    d_obs = d_obs.reshape(n_t, n_f)
    nearest = nearest.reshape(n_t, n_f)
    d_bounds = np.minimum(fpos - bmin, bmax - fpos).min(axis=2)
    d_bounds = np.where(airborne, d_bounds, np.inf)

    # Inter-vehicle distance between followers (both airborne).
    d_pair = np.full((n_t,), np.inf)
    pair_at = [(-1, -1)] * n_t
    if n_f >= 2:
        diff = fpos[:, :, None, :] - fpos[:, None, :, :]
        dd = np.linalg.norm(diff, axis=3)
        both = airborne[:, :, None] & airborne[:, None, :]
        iu = np.triu_indices(n_f, 1)
        dd = np.where(both, dd, np.inf)[:, iu[0], iu[1]]
        d_pair = dd.min(axis=1)
        arg = dd.argmin(axis=1)
        pair_at = [(fids[iu[0][a]], fids[iu[1][a]]) for a in arg]

    hit_obs = d_obs < r
    hit_bounds = d_bounds < r
    hit_pair = d_pair < 2.0 * r
    coll_t = hit_obs.any(axis=1) | hit_bounds.any(axis=1) | hit_pair
    first_collision = None
    if coll_t.any():
        k = int(np.argmax(coll_t))
        if hit_obs[k].any():
            j = int(np.argmax(hit_obs[k]))
            what = scene.obstacles[int(nearest[k, j])].id
            vid = fids[j]
        elif hit_bounds[k].any():
            j = int(np.argmax(hit_bounds[k]))
            what, vid = "world-bounds", fids[j]
        else:
            vid, other = pair_at[k]
            what = f"vehicle-{other}"
        first_collision = {"t_s": _num(t[k], 3), "vehicle_id": int(vid), "with": what}
    collided = first_collision is not None

    # Arrival: leader in the target sphere and every follower near its slot.
    in_target = np.linalg.norm(lead - np.asarray(scene.target_pos_m), axis=1) <= scene.target_radius_m
    in_slots = (slot_err <= SLOT_TOLERANCE_M).all(axis=1) if slot_err is not None else np.ones(n_t, bool)
    arrived = in_target & in_slots
    arrival_k = int(np.argmax(arrived)) if arrived.any() else None
    reached = arrival_k is not None

    if collided:
        status = "collision"
    elif reached:
        status = "reached_target"
    elif events.end_status is not None and events.end_status != "reached_target":
        status = events.end_status
    else:
        status = "timeout"

    # Evaluate up to arrival (what happens after, e.g. landing, is not the mission's flight).
    end = (arrival_k + 1) if reached else n_t
    vehicles = []
    curv = []
    for j, vid in enumerate(fids):
        mask = airborne[:end, j]
        p = fpos[:end, j][mask]
        ts = t[:end][mask]
        vehicles.append({"id": int(vid), "path_length_m": _num(path_length_m(p), 3)})
        curv.append(mean_path_curvature_1_m(ts, p) if p.shape[0] >= 3 else 0.0)
    maneuvers = sum(1 for m in events.migrations if abs(m.alpha_rad) > MANEUVER_MIN_ALPHA_RAD
                    and m.t_s <= t[end - 1] + 1e-9)
    if slot_err is not None:
        err = slot_err[:end][airborne[:end]]
        form_err = {"mean": _num(err.mean()) if err.size else None,
                    "max": _num(err.max()) if err.size else None}
    else:
        form_err = {"mean": None, "max": None}

    return {
        "mission": scene.mission,
        "exit_status": status,
        "reached_target": bool(reached),
        "collided": bool(collided),
        "flight_time_s": _num(t[arrival_k] - t[0], 3) if reached else None,
        "maneuvers": int(maneuvers),
        "min_obstacle_distance_m": _num(float(d_obs.min()) if d_obs.size else None),
        "min_inter_vehicle_distance_m": _num(float(d_pair.min()) if n_f >= 2 else None),
        "mean_curvature_1_m": _num(float(np.mean(curv))),
        "formation_error_m": form_err,
        "planner_solve_ms": _percentiles([r_.solve_ms for r_ in events.replans]),
        "vehicles": vehicles,
        # extras (not in the DESIGN 8 contract, useful to read a run)
        "duration_s": _num(t[-1] - t[0], 3),
        "min_bounds_distance_m": _num(float(d_bounds.min())),
        "first_collision": first_collision,
        "replans": len(events.replans),
        "migrations": [{"t_s": _num(m.t_s, 3), "alpha_deg": _num(math.degrees(m.alpha_rad), 2)}
                       for m in events.migrations],
    }


def write_summary(path: str | Path, summary: dict) -> None:
    Path(path).write_text(json.dumps(summary, indent=1) + "\n")
