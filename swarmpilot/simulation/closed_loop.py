"""The in-process closed loop: MissionPlannerLoop + follower plant + late-obstacle sensing + recorder."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarmpilot.errors import InputError
from swarmpilot.evaluation.records import MigrationEvent, ReplanEvent, RunEvents
from swarmpilot.evaluation.summary import EvalScene, compute_summary
from swarmpilot.evaluation.trajectories import LEADER_ID, Trajectories
from swarmpilot.simulation.plant import FollowerPlant, PlantParams

# Loop statuses that end a run if they persist (the loop holds; nothing will change on its own).
_GIVE_UP = {"infeasible_start": "infeasible_start", "unreachable_target": "unreachable_target",
            "holding": "timeout"}


@dataclass(frozen=True)
class SimOptions:
    """How to simulate a mission.

    c1: override of the planner's turn penalty (None: the mission's).  seed: plant noise seed.
    no_migration: the classic leader-follower baseline (planner max_turns = 0, R_min of DESIGN 4).
    dt_s: simulation and recording step, s (20 Hz by default; the contract needs >= 10 Hz).
    max_time_s: simulated-time limit, s (None: 60 s + 8 s per metre of start-target distance).
    settle_s: after the leader reached the target, time allowed for followers to reach their slots.
    give_up_s: an infeasible_start / unreachable_target status lasting this long ends the run.
    hold_give_up_s: a hold (no safe plan, the loop retrying) lasting this long ends it as a timeout.
    planner_overrides: extra PlannerParams fields (validated).
    """

    c1: float | None = None
    seed: int = 0
    no_migration: bool = False
    dt_s: float = 0.05
    max_time_s: float | None = None
    settle_s: float = 10.0
    give_up_s: float = 5.0
    hold_give_up_s: float = 20.0
    plant: PlantParams = field(default_factory=PlantParams)
    planner_overrides: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (0.0 < self.dt_s <= 0.1):
            raise InputError(f"dt_s must be in (0, 0.1] s (>= 10 Hz recording), got {self.dt_s!r}")
        if self.c1 is not None and not (math.isfinite(self.c1) and self.c1 >= 0.0):
            raise InputError(f"--c1 must be a finite number >= 0, got {self.c1!r}")
        if self.max_time_s is not None and not (self.max_time_s > 0.0):
            raise InputError(f"max_time_s must be > 0, got {self.max_time_s!r}")


@dataclass
class SimResult:
    scene: EvalScene
    traj: Trajectories
    slots: Trajectories
    events: RunEvents
    summary: dict  # compute_summary(...) plus `extras`
    extras: dict  # what the simulator adds to summary.json (seed, c1, sensed obstacles, ...)
    hidden_ids: tuple[str, ...]
    wall_time_s: float


def planner_params_for(mission, options: SimOptions):
    """The mission's PlannerParams with the run's overrides applied (and validated)."""
    from swarmpilot.planning.params import PlannerParams

    data = mission.planner.model_dump()
    data.update(options.planner_overrides)
    if options.c1 is not None:
        data["c1"] = float(options.c1)
    if options.no_migration:
        data["max_turns"] = 0
    try:
        return PlannerParams(**data)
    except ValueError as exc:
        raise InputError(f"planner parameters: {str(exc).splitlines()[0]}") from None


def default_loop_factory(mission, params):
    """A MissionPlannerLoop on the mission's known map (hidden obstacles are added when sensed)."""
    from swarmpilot.planning import MissionPlannerLoop, Planner

    known = {o.id: o.polytope for o in mission.world.known_obstacles}
    # the built CasADi NLPs are shared by every Planner of the process (planning.planner.cached_nlp),
    # so the hundreds of missions of a Table-I worker build each layout once
    planner = Planner(params, mission.formation, mission.world.bounds.min_m, mission.world.bounds.max_m)
    return MissionPlannerLoop(params, mission.formation, mission.world.bounds.min_m,
                              mission.world.bounds.max_m, known, mission.target_pos_m,
                              mission.target_radius_m, mission.start_pos_m, mission.start_yaw_rad,
                              planner=planner)


def _status_name(status: Any) -> str:
    return str(getattr(status, "value", status))


def simulate_mission(mission, options: SimOptions | None = None, *,
                     loop_factory: Callable[[Any, Any], Any] | None = None,
                     progress: Callable[[float, str], None] | None = None) -> SimResult:
    """Fly a mission in simulated time and evaluate it (DESIGN 8 summary from the simulated vehicles).

    The vehicles start in the air at their slots of the start pose (no takeoff). The planner loop
    is stepped every dt_s (it replans at its own replan_period_s of simulated time); the followers
    track their curvilinear setpoints (with feed-forward) through the plant; a hidden obstacle is
    handed to the loop once any follower is within the mission's sensing range of it.
    """
    from swarmpilot.formation import LeaderPath, follower_desired_states
    from swarmpilot.geometry import batch_point_distances

    options = options or SimOptions()
    wall0 = time.perf_counter()
    cpu0 = time.process_time()
    params = planner_params_for(mission, options)
    loop = (loop_factory or default_loop_factory)(mission, params)
    shape = mission.formation
    ids = tuple(shape.ids)
    dt = options.dt_s
    start_slots = np.asarray(mission.start_slots_map_m(), dtype=float)
    plant = FollowerPlant(start_slots, np.full(len(ids), mission.start_yaw_rad), options.plant,
                          seed=options.seed)
    scene = EvalScene.from_mission(mission)
    hidden = {o.id: o.polytope for o in mission.world.hidden_obstacles}
    all_polys = [o.polytope for o in mission.world.obstacles]
    hidden_ids = tuple(hidden)
    dist_goal = float(np.linalg.norm(np.asarray(mission.target_pos_m) - np.asarray(mission.start_pos_m)))
    t_max = options.max_time_s or (60.0 + 8.0 * dist_goal)
    r_v = float(shape.vehicle_radius_m)
    bmin = np.asarray(mission.world.bounds.min_m, dtype=float)
    bmax = np.asarray(mission.world.bounds.max_m, dtype=float)

    path: LeaderPath | None = None
    cur_shape = shape
    q_prev: np.ndarray | None = None
    v_h_prev = v_v_prev = 0.0
    rec_t: list[float] = []
    rec_lead: list[np.ndarray] = []
    rec_lead_yaw: list[float] = []
    rec_f: list[np.ndarray] = []
    rec_f_yaw: list[np.ndarray] = []
    rec_slots: list[np.ndarray] = []
    rec_slot_yaw: list[np.ndarray] = []
    events = RunEvents()
    t_first_move: float | None = None
    t_reached: float | None = None
    bad_since: dict[str, float] = {}
    end_status: str | None = None
    notes: dict[str, Any] = {"sensed": []}
    k = 0
    while True:
        t = k * dt
        step = loop.step(t, plant.pos_map_m.copy(), plant.vel_map_m_s.copy())
        status = _status_name(step.status)
        leader = step.leader
        lpos = np.asarray(leader.pos_map_m, dtype=float)
        lhead = float(leader.heading_rad)
        if step.plan is not None:
            pl = step.plan
            events.replans.append(ReplanEvent(
                t_s=t, solve_ms=1000.0 * float(pl.solve_time_s), status=_status_name(pl.status),
                cost=float(pl.cost) if math.isfinite(pl.cost) else None,
                planned_maneuvers=int(pl.n_maneuvers), lateral_scale=float(pl.lambda_lateral)))
        if step.migration is not None:
            m = step.migration
            events.migrations.append(MigrationEvent(
                float(m.t_s), float(m.alpha_rad), tuple(float(v) for v in m.pos_before_map_m),
                tuple(float(v) for v in m.pos_after_map_m)))
        if step.shape is not None:
            cur_shape = step.shape
        if path is None or step.migration is not None:
            path = LeaderPath(t, lpos, lhead)
        else:
            path.append(t, lpos, lhead)
        v_h, v_v = float(leader.v_h_m_s), float(leader.v_v_m_s)
        a_h = (v_h - v_h_prev) / dt if k > 0 else 0.0
        a_v = (v_v - v_v_prev) / dt if k > 0 else 0.0
        v_h_prev, v_v_prev = v_h, v_v
        # a deforming shape (door narrowing): feed the lateral offsets' rate forward too
        q_now = np.asarray(cur_shape.q_m, dtype=float)
        q_rate = None
        if (q_prev is not None and step.migration is None and q_prev.shape == q_now.shape
                and not np.array_equal(q_prev, q_now)):
            q_rate = (q_now - q_prev) / dt
        q_prev = q_now
        des = follower_desired_states(cur_shape, path, v_h, v_v, a_h, a_v, lateral_rate_m_s=q_rate)
        order = [cur_shape.index_of(i) for i in ids]
        pos_d, vel_d = des.pos_map_m[order], des.vel_map_m_s[order]
        acc_d, yaw_d = des.acc_map_m_s2[order], des.yaw_rad[order]

        if t_first_move is None and (v_h > 1e-6 or abs(v_v) > 1e-6):
            t_first_move = t
        rec_t.append(t)
        rec_lead.append(lpos.copy())
        rec_lead_yaw.append(lhead)
        rec_f.append(plant.pos_map_m.copy())
        rec_f_yaw.append(plant.yaw_rad.copy())
        rec_slots.append(pos_d.copy())
        rec_slot_yaw.append(np.asarray(yaw_d, dtype=float).copy())

        # --- what ends the run ---------------------------------------------------------------
        fp = plant.pos_map_m
        if all_polys:
            d_obs = batch_point_distances(fp, all_polys)
            if np.min(d_obs) < r_v:
                break  # collision: the summary names it
        if np.min(np.minimum(fp - bmin, bmax - fp)) < r_v:
            break
        if len(ids) >= 2:
            dd = np.linalg.norm(fp[:, None, :] - fp[None, :, :], axis=2)
            dd[np.diag_indices(len(ids))] = np.inf
            if np.min(dd) < 2.0 * r_v:
                break
        in_target = np.linalg.norm(lpos - np.asarray(mission.target_pos_m)) <= mission.target_radius_m
        if in_target:
            if t_reached is None:
                t_reached = t
            if np.max(np.linalg.norm(fp - pos_d, axis=1)) <= 0.3:
                break  # arrived: the leader is in the target and every follower at its slot
            if t - t_reached > options.settle_s:
                end_status = "timeout"
                break
        if status in _GIVE_UP:
            bad_since.setdefault(status, t)
            limit = options.hold_give_up_s if status == "holding" else options.give_up_s
            if t - bad_since[status] >= limit:
                end_status = _GIVE_UP[status]
                notes["message"] = (f"holding for {limit:g} s without a safe plan: {step.message}"
                                    if status == "holding" else step.message)
                break
        else:
            bad_since.clear()
        if t >= t_max:
            end_status = "timeout"
            notes["message"] = f"simulated time limit {t_max:.0f} s reached (loop status {status})"
            break
        if progress is not None and k % 20 == 0:
            progress(t, status)

        # --- sensing of hidden obstacles, then the plant -------------------------------------
        if hidden:
            polys = list(hidden.values())
            d_h = batch_point_distances(fp, polys).min(axis=0)
            for oid, d in zip(list(hidden), d_h, strict=True):
                if d <= mission.sensing_range_m:
                    loop.add_obstacle(oid, hidden.pop(oid))
                    notes["sensed"].append({"id": oid, "t_s": round(t, 3)})
        plant.step(dt, pos_d, vel_d, acc_d, yaw_d)
        k += 1

    t_arr = np.asarray(rec_t)
    first = 0
    if t_first_move is not None:
        first = max(0, int(np.searchsorted(t_arr, t_first_move)) - 1)
    t0 = t_arr[first]
    sl = slice(first, None)
    lead = np.asarray(rec_lead)[sl][:, None, :]
    fol = np.asarray(rec_f)[sl]
    traj = Trajectories(t_arr[sl] - t0, (LEADER_ID, *ids), np.concatenate([lead, fol], axis=1),
                        np.concatenate([np.asarray(rec_lead_yaw)[sl][:, None], np.asarray(rec_f_yaw)[sl]],
                                       axis=1))
    slots = Trajectories(t_arr[sl] - t0, ids, np.asarray(rec_slots)[sl], np.asarray(rec_slot_yaw)[sl])
    events.migrations = [MigrationEvent(m.t_s - t0, m.alpha_rad, m.leader_before_map_m,
                                        m.leader_after_map_m) for m in events.migrations]
    events.replans = [ReplanEvent(r.t_s - t0, r.solve_ms, r.status, r.cost, r.planned_maneuvers,
                                  r.lateral_scale) for r in events.replans]
    for s in notes["sensed"]:
        s["t_s"] = round(s["t_s"] - t0, 3)
    events.end_status = end_status
    events.notes = notes
    extras: dict[str, Any] = {"seed": options.seed, "c1": params.c1, "max_turns": params.max_turns,
                              "no_migration": options.no_migration, "sensed_obstacles": notes["sensed"]}
    if "message" in notes:
        extras["message"] = notes["message"]
    wall = time.perf_counter() - wall0
    extras["wall_time_s"] = round(wall, 2)
    extras["cpu_time_s"] = round(time.process_time() - cpu0, 2)
    summary = {**compute_summary(scene, traj, slots, events), **extras}
    return SimResult(scene, traj, slots, events, summary, extras, hidden_ids, wall)
