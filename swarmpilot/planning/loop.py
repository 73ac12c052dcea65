"""Receding-horizon mission loop around the Planner: replans, warm starts, migrations, map, hold."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from swarmpilot.errors import InputError
from swarmpilot.formation import (
    FormationError,
    FormationShape,
    LeaderPath,
    LeaderSegment,
    LeaderTrajectory,
    brake_to_rest,
    follower_desired_states,
    migrate,
    reframe_shape,
    straight_slots_map_m,
)
from swarmpilot.formation.shape import FollowerSlot
from swarmpilot.geometry.batch import batch_signed_point_distances
from swarmpilot.planning.params import PlannerParams
from swarmpilot.planning.planner import Planner, lambda_floor
from swarmpilot.planning.types import LeaderState, Plan, PlanStatus, failed

_TURN_MIN_RAD = math.radians(1.0)
_HOLD_STEP_S = 0.1          # braking profile resolution when holding, s
_MAX_BACKOFF = 8.0          # retry period of failed replans grows up to this multiple of replan_period_s
_BLOCK_DT_S = 0.1           # sampling of the executed trajectory when a new obstacle is checked, s


class LoopStatus(str, enum.Enum):
    """What the loop is doing after a step."""

    FLYING = "flying"                          # following a plan
    WAITING_TO_TURN = "waiting_to_turn"        # leader stopped at a turn, waiting for followers to stop
    HOLDING = "holding"                        # no safe plan: leader holds, followers hold their slots
    REACHED_TARGET = "reached_target"          # leader inside the target sphere
    INFEASIBLE_START = "infeasible_start"      # holding: a vehicle is inside r_a of an obstacle
    UNREACHABLE_TARGET = "unreachable_target"  # holding: no path into the target on the known map


_HOLD_STATUS = {
    PlanStatus.INFEASIBLE_START: LoopStatus.INFEASIBLE_START,
    PlanStatus.UNREACHABLE_TARGET: LoopStatus.UNREACHABLE_TARGET,
    PlanStatus.SOLVER_FAILED: LoopStatus.HOLDING,
}


@dataclass(frozen=True)
class Migration:
    """An executed migration: at t_s the heading turned by alpha_rad, the leader jumped from
    pos_before_map_m to pos_after_map_m and the followers' slots became `shape`."""

    t_s: float
    alpha_rad: float
    pos_before_map_m: np.ndarray
    pos_after_map_m: np.ndarray
    heading_after_rad: float
    shape: Any


@dataclass(frozen=True)
class LoopStep:
    """Output of MissionPlannerLoop.step.

    status: LoopStatus.  leader: the virtual leader's state now.
    trajectory: formation.LeaderTrajectory the followers follow now: it starts at the last
        migration (or the mission start; before it the path is the straight line behind) and
        runs to the end of the current plan piece (or stays put when holding).
    shape: formation.FormationShape of the slots now (after migrations, lateral scale applied).
    plan: the Plan made in this step, or None if no replan happened.
    migration: the Migration executed in this step, or None.
    message: one line when holding or failing.
    """

    status: LoopStatus
    leader: LeaderState
    trajectory: Any
    shape: Any
    plan: Plan | None = None
    migration: Migration | None = None
    message: str = ""


def _shape_from_arrays(like: FormationShape, p: np.ndarray, q: np.ndarray, h: np.ndarray,
                       min_separation_m: float) -> FormationShape:
    slots = tuple(FollowerSlot(f.id, float(pi), float(qi), float(hi))
                  for f, pi, qi, hi in zip(like.followers, p, q, h, strict=True))
    return FormationShape(like.name, like.vehicle_radius_m, slots, min_separation_m)


def _approach(x: np.ndarray | float, goal: np.ndarray | float, step: float):
    """Move x towards goal by at most `step` per component."""
    return np.asarray(x) + np.clip(np.asarray(goal) - np.asarray(x), -step, step)


class MissionPlannerLoop:
    """Pure, clock-injected receding-horizon loop of one mission (no I/O, no threads).

    Call step(now_s, follower positions, velocities) at any rate >= 1 / params.replan_period_s;
    it replans when the period elapsed, a turn was executed or the map changed, executes a
    migration when the plan turns now and the followers are stopped near their slots, and holds
    with a clear status when no safe plan exists. add_obstacle() registers a late obstacle.

    shape: the formation file's shape; at construction its (p, q, h) are taken at the start pose
    and the leader is re-placed on the envelope sphere (DESIGN 4), so the first step's leader is
    not exactly start_pos_map_m. Follower arrays passed to step() are in shape.ids order.
    stop_speed_m_s / stop_slot_error_m: a turn waits until every follower is slower than this and
    this close to its slot; after turn_wait_timeout_s it is executed anyway (migrating from the
    followers' real positions moves no one). lateral_rate_m_s bounds how fast the lateral offsets
    change when the plan narrows or restores the shape (and how fast post-migration residuals
    decay). hold_decel_m_s2 (None: 2 * a_max) is the braking of a hold along the current arc.
    block_check_s: a late obstacle that comes within r_a of a slot of the executed trajectory in the
    next block_check_s makes the loop brake at once (that step publishes the braking trajectory) and
    replan on the next step: a replan takes 0.1-6 s in flight, the followers meanwhile fly on.
    """

    def __init__(self, params: PlannerParams, shape: Any, bounds_min_m: Any, bounds_max_m: Any,
                 obstacles: dict[str, Any], target_pos_m: Any, target_radius_m: float,
                 start_pos_map_m: Any, start_heading_rad: float, *, planner: Planner | None = None,
                 stop_speed_m_s: float = 0.05, stop_slot_error_m: float = 0.15,
                 turn_wait_timeout_s: float = 10.0, lateral_rate_m_s: float | None = None,
                 hold_decel_m_s2: float | None = None, stall_s: float = 3.0,
                 separation_margin_m: float | None = None, block_check_s: float = 3.0) -> None:
        self.params = params
        target = np.asarray(target_pos_m, dtype=float).reshape(3)
        start = np.asarray(start_pos_map_m, dtype=float).reshape(3)
        if not (np.all(np.isfinite(target)) and np.all(np.isfinite(start))
                and math.isfinite(start_heading_rad)):
            raise InputError("mission loop: start and target must be finite")
        if not (math.isfinite(target_radius_m) and target_radius_m > 0.0):
            raise InputError(f"mission loop: target radius must be > 0, got {target_radius_m!r}")
        if lateral_rate_m_s is None:
            lateral_rate_m_s = params.lateral_rate_m_s
        for name, v in (("stop_speed_m_s", stop_speed_m_s), ("stop_slot_error_m", stop_slot_error_m),
                        ("turn_wait_timeout_s", turn_wait_timeout_s), ("lateral_rate_m_s", lateral_rate_m_s),
                        ("stall_s", stall_s), ("block_check_s", block_check_s)):
            if not (math.isfinite(v) and v > 0.0):
                raise InputError(f"mission loop: {name} must be > 0, got {v!r}")
        self._planner = planner or Planner(params, shape, bounds_min_m, bounds_max_m)
        self._obstacles: dict[str, Any] = dict(obstacles)
        self._obs_list = list(self._obstacles.values())
        self._target = target
        self._r_target = float(target_radius_m)
        # the planner aims a little inside the sphere: its C_target holds only to the solver's
        # tolerance, and a plan ending on the surface must still count as arrival
        self._r_plan = self._r_target - min(0.05, 0.25 * self._r_target)
        self._ids = tuple(shape.ids)
        self._r_v = float(shape.vehicle_radius_m)
        self._eps = params.migration_eps_m if params.migration_eps_m is not None else self._r_v
        self._stop_v = float(stop_speed_m_s)
        self._stop_err = float(stop_slot_error_m)
        self._wait_timeout = float(turn_wait_timeout_s)
        self._lat_rate = float(lateral_rate_m_s)
        self._hold_decel = float(hold_decel_m_s2) if hold_decel_m_s2 else 2.0 * params.a_max_m_s2
        self._stall_s = float(stall_s)
        self._block_s = float(block_check_s)
        self._new_obstacles: list[Any] = []
        self.blocked_brakes = 0  # late obstacles that made the loop brake before replanning
        self._progress: tuple[float, np.ndarray] | None = None  # (t, pos) at the last 0.1 m of progress
        self._force_cold = False
        # the formation file's shape at the start pose; the leader re-placed on the envelope sphere
        # The planner narrows the shape down to its minimum separation; with the file's default
        # (two radii, the collision distance) tracking noise alone would then be a collision. So
        # the lateral scale never goes below what keeps separation_margin_m more than that: the
        # loop raises the planner's lambda_min to it (the shape itself keeps the file's minimum,
        # which the planner also uses for R_min) and clamps what it executes.
        self._sep_real = float(shape.min_separation_m)
        if separation_margin_m is None:
            separation_margin_m = params.shape_separation_margin_m
        self._sep = self._sep_real + max(float(separation_margin_m), 0.0)
        self._base_params = params
        slots = straight_slots_map_m(shape, start, start_heading_rad)
        lead, nominal = migrate(slots, self._ids, float(start[2]), float(start_heading_rad), self._eps,
                                self._r_v, name=shape.name, min_separation_m=self._sep_real)
        self._nominal: FormationShape = nominal      # unscaled shape the planner plans for
        self._residual = np.zeros((3, nominal.n))    # (p, q, h) left by a migration from real positions
        self._lam = 1.0
        self._lam_goal = 1.0
        self._lam_floor = lambda_floor(nominal, self._sep, 1e-6)
        self._start_pose = (lead, float(start_heading_rad))
        self._traj: LeaderTrajectory | None = None   # executed: since the last migration, to the next turn
        self._path: LeaderPath | None = None
        self._plan: Plan | None = None               # last OK plan (warm start)
        self._warm: Plan | None = None
        self._turn: tuple[float, float] | None = None  # (t_s, alpha_rad) pending at the end of _traj
        self._wait_since: float | None = None
        self._t_replan = -math.inf
        self._need_replan = True
        self._fails = 0
        self._hold: tuple[LoopStatus, str] | None = None
        self._reached = False
        self._final = False     # committed to the last approach: the plan ends in the target soon
        self._last_now: float | None = None
        self.migrations: list[Migration] = []
        self.stall_restarts = 0

    # ------------------------------------------------------------------ public
    @property
    def obstacles(self) -> dict[str, Any]:
        """The known map (id -> ConvexPolytope), late obstacles included."""
        return dict(self._obstacles)

    @property
    def nominal_shape(self) -> FormationShape:
        """The unscaled shape now (after migrations), as the planner sees it."""
        return self._nominal

    def add_obstacle(self, obstacle_id: str, polytope: Any) -> None:
        """A late obstacle became known: add it to the map; the next step replans around it."""
        self._obstacles[str(obstacle_id)] = polytope
        self._obs_list = list(self._obstacles.values())
        self._new_obstacles.append(polytope)
        self._need_replan = True

    def step(self, now_s: float, follower_pos_map_m: Any, follower_vel_map_m_s: Any) -> LoopStep:
        """Advance the loop to now_s (non-decreasing) with the followers' positions and velocities."""
        now = float(now_s)
        fol = np.asarray(follower_pos_map_m, dtype=float)
        vel = np.asarray(follower_vel_map_m_s, dtype=float)
        n = len(self._ids)
        if fol.shape != (n, 3) or vel.shape != (n, 3):
            raise InputError(f"mission loop: follower positions and velocities must be ({n}, 3)")
        if not (math.isfinite(now) and np.all(np.isfinite(fol)) and np.all(np.isfinite(vel))):
            raise InputError("mission loop: time and follower states must be finite")
        if self._last_now is not None and now < self._last_now - 1e-9:
            raise InputError(f"mission loop: time went backwards ({now:.3f} s < {self._last_now:.3f} s)")
        dt = 0.0 if self._last_now is None else now - self._last_now
        self._last_now = now
        if self._traj is None:
            lead, head = self._start_pose
            self._traj = LeaderTrajectory(now, tuple(lead), head, ())
            self._path = LeaderPath(now, lead, head)
        self._ramp_shape(dt)

        plan: Plan | None = None
        migration: Migration | None = None
        st = self._traj.state_at(now)
        if not self._reached and np.linalg.norm(st.pos_map_m - self._target) <= self._r_target:
            self._reached = True
        blocked = False
        if self._new_obstacles:
            new, self._new_obstacles = self._new_obstacles, []
            if not self._reached and self._hold is None and self._blocks_path(now, new):
                self._set_hold(now, LoopStatus.HOLDING, "a new obstacle blocks the path: braking, replanning")
                self.blocked_brakes += 1
                # the previous solution runs through the obstacle: warm starts from it ended infeasible
                # after 20-50 iterations each (srU2); start from the global path around it instead
                self._force_cold = True
                blocked = True
                st = self._traj.state_at(now)
        if not self._reached and not blocked:
            self._check_stall(now, st)
            waiting = self._turn is not None and now >= self._turn[0] - 1e-9
            if waiting:
                migration = self._maybe_migrate(now, st, fol, vel)
                if migration is not None:
                    st = self._traj.state_at(now)
            period = self.params.replan_period_s * min(2.0 ** self._fails, _MAX_BACKOFF)
            due = self._need_replan or (now - self._t_replan >= period - 1e-9 and not self._final)
            if due and not (self._turn is not None and now >= self._turn[0] - 1e-9
                            and not self._need_replan):
                plan = self._replan(now, st, fol)
                st = self._traj.state_at(now)
        # the loop's own copy of the executed path, for slot errors and migrations
        if migration is None:
            self._path.append(now, st.pos_map_m, st.heading_rad)
        status, message = self._status(now)
        leader = LeaderState.of(st)
        return LoopStep(status, leader, self._traj, self.shape_now(), plan=plan, migration=migration,
                        message=message)

    def shape_now(self) -> FormationShape:
        """The executed shape: nominal with the lateral scale applied, plus any migration residual."""
        base = self._nominal
        if self._lam < 1.0:
            try:
                base = self._nominal.scaled_lateral(max(self._lam, self._lam_floor))
            except FormationError:
                base = self._nominal
        if not np.any(self._residual):
            return base
        try:
            return _shape_from_arrays(base, base.p_m + self._residual[0], base.q_m + self._residual[1],
                                      base.h_m + self._residual[2], self._sep_real)
        except FormationError:
            return base

    # ------------------------------------------------------------------ internals
    def _status(self, now: float) -> tuple[LoopStatus, str]:
        if self._reached:
            return LoopStatus.REACHED_TARGET, ""
        if self._hold is not None:
            return self._hold
        if self._turn is not None and now >= self._turn[0] - 1e-9:
            return LoopStatus.WAITING_TO_TURN, ""
        return LoopStatus.FLYING, ""

    def _check_stall(self, now: float, st: Any) -> None:
        """A warm-started MPC can settle in a local optimum that postpones all motion past its control
        steps, replan after replan. Flying (not turning, not holding) with < 0.1 m of progress for
        stall_s: the next replan is cold (global path, every turn pattern)."""
        pos = np.asarray(st.pos_map_m, dtype=float)
        if self._progress is None or np.linalg.norm(pos - self._progress[1]) >= 0.1:
            self._progress = (now, pos.copy())
            return
        waiting = self._turn is not None and now >= self._turn[0] - 1e-9
        if self._hold is not None or waiting or self._final:
            self._progress = (now, pos.copy())
            return
        if now - self._progress[0] >= self._stall_s:
            self._force_cold = True
            self._need_replan = True
            self.stall_restarts += 1
            self._progress = (now, pos.copy())

    def _blocks_path(self, now: float, polytopes: list[Any]) -> bool:
        """True if a follower slot of the executed trajectory comes within r_a of one of polytopes
        in the next block_check_s (up to the trajectory's end or its pending turn)."""
        traj, path = self._traj, self._path.copy()
        t_end = min(max(traj.end_time_s, now), now + self._block_s)
        t_turn = path.append_trajectory(traj, t_end)
        if t_turn is not None:
            t_end = min(t_end, t_turn)
        times = np.append(np.arange(now, t_end, _BLOCK_DT_S), t_end)
        des = follower_desired_states(self.shape_now(), path, leader_arc_m=path.arc_at_time(times),
                                      leader_z_m=path.z_at_time(times))
        pts = np.asarray(des.pos_map_m, dtype=float).reshape(-1, 3)
        return bool(np.min(batch_signed_point_distances(pts, polytopes)) < self.params.r_a_m)

    def _ramp_shape(self, dt: float) -> None:
        qmax = float(np.max(np.abs(self._nominal.q_m))) if self._nominal.n else 0.0
        if self._lam != self._lam_goal:
            step = self._lat_rate * dt / qmax if qmax > 1e-9 else 1.0
            self._lam = float(_approach(self._lam, self._lam_goal, step))
        if np.any(self._residual):
            self._residual = _approach(self._residual, 0.0, self._lat_rate * dt)

    def _slots_now(self) -> np.ndarray:
        return follower_desired_states(self.shape_now(), self._path).pos_map_m

    def _maybe_migrate(self, now: float, st: Any, fol: np.ndarray, vel: np.ndarray) -> Migration | None:
        """Execute the pending turn once every follower is stopped near its slot (or on timeout)."""
        if self._wait_since is None:
            self._wait_since = now
        stopped = float(np.max(np.linalg.norm(vel, axis=1))) <= self._stop_v
        near = float(np.max(np.linalg.norm(fol - self._slots_now(), axis=1))) <= self._stop_err
        if not ((stopped and near) or now - self._wait_since >= self._wait_timeout):
            return None
        if self._turn is None:
            return None
        alpha = self._turn[1]
        head_new = float(st.heading_rad + alpha)
        shape = self._nominal
        try:
            lead_new, real = migrate(fol, self._ids, float(st.pos_map_m[2]), head_new, self._eps, self._r_v,
                                     name=shape.name, min_separation_m=self._sep_real)
        except FormationError as exc:
            self._set_hold(now, LoopStatus.HOLDING, f"migration impossible: {exc}")
            return None
        # the nominal (unscaled) geometry as it stands now, re-expressed in the turned frame
        nominal_pos = follower_desired_states(shape, self._path).pos_map_m
        try:
            nominal_new = reframe_shape(nominal_pos, self._ids, lead_new, head_new, self._r_v,
                                        name=shape.name, min_separation_m=shape.min_separation_m)
        except FormationError:
            nominal_new = real
        # after a turn the lateral axis is another one: the scale continues on the new shape, never
        # below what keeps its slots apart (the residual carries the real positions meanwhile)
        self._lam_floor = lambda_floor(nominal_new, self._sep, 1e-6, lam_ref=self._lam)
        self._lam = max(self._lam, self._lam_floor)
        self._lam_goal = max(self._lam_goal, self._lam_floor)
        try:
            base = nominal_new if self._lam == 1.0 else nominal_new.scaled_lateral(self._lam)
        except FormationError:
            base = nominal_new
        self._nominal = nominal_new
        self._residual = np.stack([real.p_m - base.p_m, real.q_m - base.q_m, real.h_m - base.h_m])
        self._traj = LeaderTrajectory(now, tuple(lead_new), head_new, ())
        self._path.reset(lead_new, head_new, now)
        # warm start: the rest of the plan after the turn, re-timed to start now from the real pose
        self._warm = None
        if self._plan is not None and self._plan.trajectory is not None:
            self._warm = self._remainder_after_turn(self._plan, now, lead_new, head_new)
        self._turn = None
        self._wait_since = None
        self._need_replan = True
        mig = Migration(now, float(alpha), np.asarray(st.pos_map_m, float).copy(), lead_new.copy(), head_new,
                        self.shape_now())
        self.migrations.append(mig)
        return mig

    def _remainder_after_turn(self, plan: Plan, now: float, lead: np.ndarray, head: float) -> Plan | None:
        segs = plan.trajectory.segments
        j = next((k for k, sg in enumerate(segs) if sg.alpha_rad != 0.0), None)
        if j is None:
            return None
        first = LeaderSegment(segs[j].duration_s, 0.0, segs[j].v_v_m_s, 0.0, 0.0)
        _, radius = self._nominal.envelope()
        traj = LeaderTrajectory(now, tuple(lead), head, (first, *segs[j + 1:]),
                                migration_radius_m=float(radius) + self._eps)
        return replace(plan, trajectory=traj, t0_s=now)

    def _replan(self, now: float, st: Any, fol: np.ndarray) -> Plan:
        leader = LeaderState.of(st)
        warm = self._warm if self._warm is not None else self._plan
        kw: dict[str, Any] = {}
        if self._force_cold:
            warm, kw = None, {"cold": True}
        self._warm = None
        self._force_cold = False
        self._need_replan = False
        self._t_replan = now
        self._apply_lambda_floor()
        try:
            plan = self._planner.replan(now, leader, self._obs_list, self._target, self._r_plan, warm=warm,
                                        shape=self._nominal, follower_pos_map_m=fol, **kw)
        except Exception as exc:  # a planner bug must not take the vehicles down: hold and say why
            plan = failed(PlanStatus.SOLVER_FAILED, now, 0.0, f"planner error: {type(exc).__name__}: {exc}")
        if plan.ok:
            self._adopt(plan, now)
        elif plan.status is PlanStatus.AT_TARGET:
            self._reached = True
            self._hold = None
        else:
            self._fails += 1
            self._plan = None
            self._set_hold(now, _HOLD_STATUS.get(plan.status, LoopStatus.HOLDING),
                           f"{plan.status.value}: {plan.message}")
        return plan

    def _apply_lambda_floor(self) -> None:
        """The planner's lambda_min raised to the separation floor of the shape now."""
        base = self._base_params
        if not isinstance(getattr(self._planner, "params", None), PlannerParams):
            return
        want = min(max(base.lambda_min, self._lam_floor), 1.0)
        if self._planner.params.lambda_min != want:
            self._planner.params = base.model_copy(update={"lambda_min": want})

    def _adopt(self, plan: Plan, now: float) -> None:
        segs = plan.trajectory.segments
        kt = plan.trajectory.knot_times_s
        j = next((k for k, sg in enumerate(segs) if abs(sg.alpha_rad) >= _TURN_MIN_RAD), None)
        # turns below 1 degree are not maneuvers: fly them as no turn (the pivot is < 1 cm)
        head = segs if j is None else segs[:j]
        piece = [replace(sg, alpha_rad=0.0) if sg.alpha_rad != 0.0 else sg for sg in head]
        if j is None:  # it ends in the target, at speed: brake to rest along the same path
            piece = list(brake_to_rest(piece, self.params.a_max_m_s2, self.params.dt_s))
        self._traj = self._splice(now, piece)
        self._turn = None if j is None else (float(kt[j]), float(segs[j].alpha_rad))
        if self._turn is not None and self._turn[0] < now:
            self._turn = (now, self._turn[1])
        self._lam_goal = max(float(plan.lambda_lateral), self._lam_floor)
        self._plan = plan
        self._fails = 0
        self._hold = None
        # Final approach: a turn-free plan that ends in the target within one horizon is flown to
        # the end without periodic replans (only a map change replans). Near the target the time
        # cost no longer rewards progress in the control steps (every planning step sits at
        # delta_min), so replanning there would keep postponing the arrival.
        prm = self.params
        horizon = prm.n_steps * prm.dt_s + prm.m_steps * prm.delta_min_s + prm.replan_period_s
        self._final = j is None and math.isfinite(plan.t_end_s) and plan.t_end_s - now <= horizon

    def _splice(self, now: float, new_segs: list[LeaderSegment]) -> LeaderTrajectory:
        """The executed trajectory up to now, then new_segs (which start from its state at now)."""
        old = self._traj
        kt = old.knot_times_s
        keep: list[LeaderSegment] = []
        for j, sg in enumerate(old.segments):
            if kt[j + 1] <= now + 1e-12:
                keep.append(sg)
            else:
                if kt[j] < now:
                    keep.append(replace(sg, duration_s=now - float(kt[j])))
                break
        if old.end_time_s < now - 1e-12:
            keep.append(LeaderSegment(now - old.end_time_s, 0.0, 0.0, 0.0))
        return LeaderTrajectory(old.t0_s, old.start_pos_map_m, old.start_heading_rad,
                                tuple(keep + list(new_segs)), migration_radius_m=old.migration_radius_m)

    def _set_hold(self, now: float, status: LoopStatus, message: str) -> None:
        """Safest action without a plan: brake to a stop along the current arc, then stand."""
        self._final = False
        st = self._traj.state_at(now)
        v, kappa = float(st.v_h_m_s), 0.0
        if v > 1e-6:
            kappa = float(st.omega_rad_s) / v
        segs = []
        while v > 1e-6:
            v_next = max(v - self._hold_decel * _HOLD_STEP_S, 0.0)
            v_mid = 0.5 * (v + v_next)
            segs.append(LeaderSegment(_HOLD_STEP_S, v_mid, 0.0, kappa * v_mid))
            v = v_next
        self._traj = self._splice(now, segs)
        self._turn = None
        self._wait_since = None
        self._hold = (status, message.splitlines()[0] if message else status.value)
