"""One replan of the migrating-virtual-leader MPC: candidate turn patterns, NLP solves, safety check."""

from __future__ import annotations

import dataclasses
import itertools
import math
import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from swarmpilot.errors import InputError
from swarmpilot.formation import FormationShape, r_min_m, sinc_unnormalised, straight_slots_map_m
from swarmpilot.formation.trajectory import LeaderSegment, LeaderTrajectory
from swarmpilot.geometry import ConvexPolytope, batch_signed_point_distances
from swarmpilot.planning import nlp as nlpmod
from swarmpilot.planning import shift as shiftmod
from swarmpilot.planning.global_path import CostToGo, GridMap, merged_corners
from swarmpilot.planning.guess import Step, chase, cold_steps, legs_from_path, warm_steps
from swarmpilot.planning.params import PlannerParams
from swarmpilot.planning.types import LeaderState, Plan, PlannedTurn, PlanStatus, failed

_TURN_MIN_RAD = math.radians(1.0)
#: A cumulative turn below this is no turn (solver states carry ~1e-9 of gap-constraint noise), rad.
_A_ZERO_RAD = 1e-6
#: Hysteresis of the clearance-pair selection in a warm re-solve, m.
_PAIR_HYST_M = 0.03
# a measured follower this much beyond its radius from an obstacle still lets the plan start, m
MEASURED_START_MARGIN_M = 0.05
_IPOPT_OK = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: A warm solve aims this far inside the target sphere: it may end WARM_VIOL_TOL (m^2) outside its
#: constraint and the re-integrated trajectory adds the gaps' residuals, so plans ended 1-2 mm
#: outside, failed the exact target check and cost a second solve (corridor, 4 of 16 re-solves).
#: Cold solves (violation <= 1e-4) keep the true radius: with the margin there the U-turn arc of
#: test_c1_decides_between_a_turn_on_the_spot_and_a_u_turn_arc came out infeasible, m.
_WARM_TARGET_MARGIN_M = 0.005


# Built NLPs by (layout, solver, beta, max_iter), shared by every Planner of the process (the
# simulator, Table-I workers and tests build many planners; building one takes seconds). The only
# global mutable state of the planner; the lock makes lookups and builds safe from any thread (the
# daemon builds and solves in one thread, as CasADi objects must not be shared across threads).
_NLP_CACHE: dict[tuple[Any, ...], nlpmod.Nlp] = {}
_NLP_LOCK = threading.Lock()


def nlp_key(lay: nlpmod.Layout, params: PlannerParams) -> tuple[Any, ...]:
    """The cache key of the NLP for a layout under params (everything its build depends on)."""
    return (lay, params.solver, params.beta_1_m, params.max_iter)


def cached_nlp(lay: nlpmod.Layout, params: PlannerParams) -> nlpmod.Nlp:
    """The process-wide NLP for lay and params, built on first use (seconds of CPU)."""
    key = nlp_key(lay, params)
    with _NLP_LOCK:
        nlp = _NLP_CACHE.get(key)
        if nlp is None:
            opts = nlpmod.solver_options(params.solver, params.max_iter)
            nlp = _NLP_CACHE[key] = nlpmod.build(lay, params.beta_1_m, params.solver, opts)
        return nlp


def cached_nlps() -> list[nlpmod.Nlp]:
    """The NLPs built so far in this process (for build-time reports)."""
    with _NLP_LOCK:
        return list(_NLP_CACHE.values())


def clear_nlp_cache() -> None:
    """Forget every built NLP (benchmarks timing a build; the next replan rebuilds)."""
    with _NLP_LOCK:
        _NLP_CACHE.clear()


class _ShapeInfo:
    """Quantities of the current shape the NLP needs (envelope, offsets, limits)."""

    def __init__(self, shape: FormationShape, params: PlannerParams) -> None:
        self.shape = shape
        c, radius = shape.envelope()
        eps = params.migration_eps_m if params.migration_eps_m is not None else shape.vehicle_radius_m
        self.r_mig = radius + eps
        slots = shape.slots_leader_frame_m()
        self.o = slots[:, :2] - c[:2]          # body offsets from the envelope centre
        self.h = slots[:, 2].copy()
        self.p = shape.p_m.copy()
        # Before any turn the lateral offsets are the shape's own q. They equal o_y only when the
        # envelope centre lies on the leader's axis; a shape re-expressed from positions (not
        # re-placed by migrate) may have it off by the followers' tracking error, and a plan
        # checked with o_y then put a slot 3 cm nearer a wall than checked (corridor, c1 0, seed 1).
        self.q0 = shape.q_m.copy()
        if params.r_min_m is not None:
            self.r_min = params.r_min_m
        else:  # DESIGN 4's speed bound, raised until no two followers come closer on a steady arc
            self.r_min = _separation_r_min(shape, r_min_m(shape, params.rho_max),
                                           params.arc_separation_margin_m)
        self.q_abs_max = float(np.max(np.abs(shape.q_m)))
        # after a turn of A a follower's lateral offset is -sin A o_x + cos A o_y: at most |o|
        self.o_abs_max = max(float(np.max(np.linalg.norm(self.o, axis=1))) if len(self.o) else 0.0,
                             self.q_abs_max)
        self.lam_lb = max(params.lambda_min, lambda_floor(shape, float(shape.min_separation_m or 0.0), -1e-9))
        if params.r_min_m is None:
            self.lam_lb = _arc_lambda_floor(shape, self.r_min, self.lam_lb, params.arc_separation_margin_m)

    def q_of(self, A: np.ndarray, lam: float) -> np.ndarray:
        """(S, n) lateral offsets after a cumulative turn A (S,) at lateral scale lam."""
        A = np.asarray(A)[:, None]
        turned = -np.sin(A) * self.o[None, :, 0] + np.cos(A) * self.o[None, :, 1]
        return lam * np.where(np.abs(A) < _A_ZERO_RAD, self.q0[None, :], turned)

    def p_of(self, A: np.ndarray) -> np.ndarray:
        """(S, n) arc length behind the leader after a cumulative turn A."""
        A = np.asarray(A)[:, None]
        along = np.cos(A) * self.o[None, :, 0] + np.sin(A) * self.o[None, :, 1]
        p_turned = self.r_mig - along
        return np.where(np.abs(A) < _A_ZERO_RAD, self.p[None, :], p_turned)


def _arc_separation(shape: FormationShape, radius_m: float, lam: float = 1.0) -> float:
    """Smallest 3D distance between two followers while the leader turns steadily on radius_m
    (left and right): follower i sits at arc -p_i on the leader's circle, lam * q_i along its normal."""
    p, q, h = shape.p_m, lam * shape.q_m, shape.h_m
    best = math.inf
    for r in (radius_m, -radius_m):
        th = -p / r
        x = r * np.sin(th) - q * np.sin(th)
        y = r * (1.0 - np.cos(th)) + q * np.cos(th)
        pts = np.stack([x, y, h], axis=1)
        d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
        d[np.diag_indices(len(p))] = np.inf
        best = min(best, float(d.min()))
    return best


def _separation_r_min(shape: FormationShape, r0_m: float, margin_m: float = 0.0) -> float:
    """r0_m, or the smallest larger radius (within 1 cm) at which steady arcs keep the shape's
    minimum separation plus margin_m (paper-10 at R = 1.0 m brings followers 5 and 7 to 0.297 m <
    0.30 m)."""
    # 1e-6 m of tolerance: pairs that no curvature moves (paper-10's stacked pairs, 0.4 m apart) sit
    # exactly at a separation of 0.30 + 0.10 up to rounding, which otherwise read as "never" (128 m)
    sep = float(shape.min_separation_m or 0.0) + float(margin_m) - 1e-6
    if shape.n < 2 or _arc_separation(shape, r0_m) >= sep:
        return r0_m
    lo, hi = r0_m, 2.0 * r0_m
    while _arc_separation(shape, hi) < sep and hi < 100.0 * r0_m:
        hi *= 2.0
    while hi - lo > 0.01:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _arc_separation(shape, mid) < sep else (lo, mid)
    return hi


def _arc_lambda_floor(shape: FormationShape, r_min: float, lam_lb: float, margin_m: float) -> float:
    """lam_lb, raised until arcs of r_min keep the narrowed shape as far apart as R_min keeps the
    full one (the shape's minimum separation plus margin_m). R_min is derived for lambda = 1, but
    the NLP bends and narrows at once: corridor-10 (margin 0.10, w_lambda 20) planned slots 0.364 m
    apart on its last arc. Unchanged when even the full shape does not keep it on those arcs."""
    sep = float(shape.min_separation_m or 0.0) + float(margin_m) - 1e-6
    if shape.n < 2 or lam_lb >= 1.0 or _arc_separation(shape, r_min, lam_lb) >= sep \
            or _arc_separation(shape, r_min, 1.0) < sep:
        return lam_lb
    lo, hi = lam_lb, 1.0
    while hi - lo > 1e-3:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _arc_separation(shape, r_min, mid) < sep else (lo, mid)
    return hi


def lambda_floor(shape: FormationShape, min_separation_m: float, tol_m: float = 0.0,
                 lam_ref: float = 1.0) -> float:
    """Smallest lateral scale (<= lam_ref) at which no pair of slots is closer than
    min_separation_m + tol_m, or than it already is at lam_ref if that is less.

    Narrowing only brings slots closer. A pair that is already nearer than the separation at
    lam_ref (the bent shape a migration leaves: the pairs of one side on a 1 m arc, 0.31 m) limits
    the narrowing but never forces a widening: with a plain "1.0 when even the full shape is not"
    the loop widened the narrowed formation towards the corridor's walls after a migration
    (corridor, c1 0, seed 1: a follower from 0.43 m to 0.23 m of the wall while holding)."""
    pts = shape.slots_leader_frame_m()
    if len(pts) < 2:
        return 0.0
    lam_ref = float(min(max(lam_ref, 0.0), 1.0))

    def dist(lam: float) -> np.ndarray:
        s = pts * np.array([1.0, lam, 1.0])
        d = np.linalg.norm(s[:, None] - s[None], axis=-1)
        d[np.diag_indices(len(s))] = np.inf
        return d

    need = np.minimum(dist(lam_ref) - 1e-9, min_separation_m + tol_m)

    def ok(lam: float) -> bool:
        return bool(np.all(dist(lam) >= need))

    if ok(0.0):
        return 0.0
    lo, hi = 0.0, lam_ref
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return hi


class Planner:
    """The MPC of DESIGN 5 for one formation in one world box.

    params: PlannerParams (the mission's `planner:` section).
    shape: formation.FormationShape now (after migrations); its leader must sit on the envelope
        sphere in the direction of motion (formation.migrate guarantees it).
    bounds_min_m, bounds_max_m: (3,) world box, floor and ceiling included, m.
    Building is cheap; the CasADi solver is built on the first replan and cached per layout.
    """

    def __init__(self, params: PlannerParams, shape: FormationShape, bounds_min_m: Sequence[float],
                 bounds_max_m: Sequence[float]) -> None:
        self.params = params
        self.shape = shape
        self.bounds_min_m = np.asarray(bounds_min_m, dtype=float).reshape(3)
        self.bounds_max_m = np.asarray(bounds_max_m, dtype=float).reshape(3)
        if not (np.all(np.isfinite(self.bounds_min_m)) and np.all(np.isfinite(self.bounds_max_m))):
            raise InputError("planner bounds: must be finite")
        if np.any(self.bounds_max_m <= self.bounds_min_m):
            raise InputError("planner bounds: max_m must exceed min_m on every axis")
        self._ctg_key: Any = None
        self._ctg: CostToGo | None = None
        self._refine_rounds = 3
        self._lam_ub = 1.0
        self._fol_now: np.ndarray = np.zeros((0, 3))
        self.last_stats: dict[str, Any] = {}
        self._faces_key: Any = None
        self._faces: tuple[np.ndarray, np.ndarray] = (np.zeros((0, 1, 3)), np.zeros((0, 1)))
        self._obs_keys = np.zeros(0, dtype=np.int64)
        self._info: tuple[FormationShape, PlannerParams, _ShapeInfo] | None = None
        self._params_json: tuple[PlannerParams, str] | None = None
        # The world box as six 1 m thick slabs outside it: the floor, the ceiling and the walls of
        # the box enter the NLP and the exact check like any obstacle (clearance r_a).
        lo, hi = self.bounds_min_m, self.bounds_max_m
        slabs = []
        for ax in range(3):
            for side in (0, 1):
                a, b = lo - 1.0, hi + 1.0
                if side == 0:
                    b = b.copy()
                    b[ax] = lo[ax]
                else:
                    a = a.copy()
                    a[ax] = hi[ax]
                slabs.append(ConvexPolytope.from_box(a, b))
        self._slabs: list[ConvexPolytope] = slabs

    # ------------------------------------------------------------------ public
    def replan(self, now_s: float, leader: LeaderState, obstacles: Sequence[ConvexPolytope],
               target_pos_m: Sequence[float], target_radius_m: float, *, warm: Plan | None = None,
               shape: FormationShape | None = None, follower_pos_map_m: np.ndarray | None = None,
               cold: bool | None = None) -> Plan:
        """Plan from `leader` at absolute time now_s into the target sphere.

        obstacles: the known map, geometry.ConvexPolytope each.
        warm: the previous plan. If nothing changed since it was made (map, target, shape, parameters;
            the leader within reuse_tol_m of it; no turn passed) its re-checked rest is returned without
            solving (diagnostics["reused"]); otherwise its solver state (Plan.solver_state) shifted
            exactly to now_s on its own step grid restarts IPOPT with its multipliers
            (diagnostics["warm_shift"]; planning.shift), and if that fails or cannot apply (another
            shape, a turn passed) the plan re-gridded on its knots seeds a cold-option solve.
            None for a cold start (global path, turn patterns by estimate; the best solution is then
            polished once with its clearance pairs re-selected at it).
        shape: the formation shape now if it changed since construction (after a migration).
            Pass the unscaled shape: the plan chooses its own lateral scale (plan.lambda_lateral).
        follower_pos_map_m: (n, 3) followers' current positions, for the start check
            (default: their straight slots behind the leader).
        cold: force (True) or forbid (False) the full pattern enumeration; default: cold when
            there is no usable warm plan or the warm solve fails.
        Returns a Plan; never raises for an infeasible or failed problem (see PlanStatus).
        Raises InputError only for malformed arguments (non-finite numbers, wrong shapes).
        """
        t_wall = time.perf_counter()
        prm = self.params
        if shape is not None:
            self.shape = shape
        info = self._shape_info()
        target = np.asarray(target_pos_m, dtype=float).reshape(3)
        if not (np.all(np.isfinite(target)) and math.isfinite(target_radius_m) and target_radius_m > 0):
            raise InputError("replan: target must be finite with a positive radius")
        if not (np.all(np.isfinite(leader.pos_map_m)) and math.isfinite(leader.heading_rad)
                and math.isfinite(leader.v_h_m_s)):
            raise InputError("replan: leader state must be finite")
        obstacles = list(obstacles)

        def elapsed() -> float:
            return time.perf_counter() - t_wall

        if np.linalg.norm(leader.pos_map_m - target) <= target_radius_m:
            return Plan(status=PlanStatus.AT_TARGET, t0_s=now_s, solve_time_s=elapsed(),
                        message="the leader is inside the target sphere")
        # --- start check: followers' positions now ---
        fol = (np.asarray(follower_pos_map_m, float).reshape(-1, 3) if follower_pos_map_m is not None
               else straight_slots_map_m(self.shape, leader.pos_map_m, leader.heading_rad))
        # Measured followers (flying vehicles) are refused only when about to touch: one that tracking
        # took 0.08 m inside r_a in office's door made the loop hold there and re-plan cold (43 s,
        # two migrations, /tmp/sOa), though its slot, which the plan starts from, was clear.
        limit = prm.r_a_m - 0.05
        if follower_pos_map_m is not None:
            limit = min(limit, self.shape.vehicle_radius_m + MEASURED_START_MARGIN_M)
        why = self._start_problem(fol, obstacles, limit)
        if why:
            return failed(PlanStatus.INFEASIBLE_START, now_s, elapsed(), why)
        fingerprint = self._fingerprint(obstacles, target, target_radius_m)
        self._fol_now = fol
        if warm is not None and cold is not True and prm.reuse_tol_m > 0.0:
            reused = self._reuse(warm, now_s, leader, obstacles, target, target_radius_m, info, fingerprint)
            if reused is not None:
                return _replace(reused, solve_time_s=elapsed())
        lay = nlpmod.Layout(prm.n_steps, prm.m_steps, self.shape.n, prm.n_sub, prm.k_pairs, prm.n_faces,
                            prm.slot_speed_step_max_m_s is not None)
        nlp = self._nlp(lay)
        obs_all = obstacles + self._slabs
        self._lam_ub = self._lateral_ceiling(fol, leader, obs_all, info, warm)
        results: list[Plan] = []
        outcomes: list[str] = []
        iters = 0
        n_cand = 0

        def run(name: str, steps: list[Step], start: shiftmod.Shifted | None = None) -> None:
            nonlocal iters, n_cand
            n_cand += 1
            plan, why, it = self._solve_candidate(nlp, now_s, leader, steps, obs_all, target,
                                                  target_radius_m, info, start)
            iters += it
            if plan is None:
                outcomes.append(f"{name}: {why}")
            else:
                results.append(plan)

        warm_ok = warm is not None and warm.ok and warm.trajectory is not None and cold is not True
        if warm_ok and warm is not None:
            start = self._shifted_start(nlp, warm, now_s, leader, info) if prm.warm_shift else None
            if start is not None:  # the previous solution on its own grid, with its multipliers
                run("warm-shift", [], start)
            if not results:  # re-gridded on the plan's knots (a new shape, an edited plan, a failure)
                run("warm", warm_steps(warm.trajectory, now_s, prm.n_steps, prm.m_steps, prm.dt_s,
                                       prm.delta_min_s))
        n_warm = n_cand
        corners: list[Any] = []
        if cold is True or not results:
            # --- global path (only when the warm solve did not give a plan) ---
            ctg = self._cost_to_go(obstacles, target, leader.pos_map_m[2], info)
            poly = ctg.path(leader.pos_map_m[:2]) if ctg is not None else None
            if poly is None:
                return failed(PlanStatus.UNREACHABLE_TARGET, now_s, elapsed(),
                              "no path into the target on the known map inflated by the formation",
                              outcomes=outcomes, iterations=iters)
            corners = merged_corners(poly, math.radians(prm.corner_min_deg), 1.2)
            # Cold: turn patterns in order of estimated cost (c1 * turns + guessed flight time); a
            # pattern whose lower bound c1 * turns cannot beat the best solution so far is skipped.
            for name, steps, n_turns, _est in self._cold_candidates(leader, poly, target, corners, info):
                if n_cand >= prm.max_candidates + n_warm:
                    break
                if results and prm.max_solve_s > 0.0 and elapsed() >= prm.max_solve_s:
                    outcomes.append(f"{name}: not tried (solve budget {prm.max_solve_s:g} s spent)")
                    break
                best = min((r.cost for r in results), default=math.inf)
                if prm.c1 * n_turns >= best:
                    outcomes.append(f"{name}: skipped (c1 * turns >= best cost {best:.2f})")
                    continue
                run(name, steps)
            if not results and leader.v_h_m_s <= prm.a_max_m_s2 * prm.dt_s:
                # Stopped and nothing flies from this heading: the shape a migration left (set by
                # where the followers stood) may not fit the corridor along it, while it fits once
                # turned onto the path. Turns on the spot by less than corner_min_deg are tried
                # only now (corridor, c1 0, seed 1: a -32 degree migration left a skewed shape that
                # held for 20 s, every later replan infeasible).
                for name, steps, _n, _est in self._cold_candidates(leader, poly, target, corners, info,
                                                                   only_start_turns=True):
                    if n_cand >= 2 * prm.max_candidates + n_warm:
                        break
                    run(name, steps)
        if not results:
            return failed(PlanStatus.SOLVER_FAILED, now_s, elapsed(),
                          "no turn pattern gave a safe solution (" + "; ".join(outcomes[:4]) + ")",
                          outcomes=outcomes, iterations=iters)
        best_plan = min(results, key=lambda r: r.cost)
        if prm.warm_shift and not best_plan.diagnostics.get("warm_shift"):
            # A cold-started solution was solved with the clearance pairs of its guess: re-select
            # them at the solution and polish it (warm solver, its own multipliers), so that the
            # next replan's shifted start meets the problem it was solved for.
            start = self._shifted_start(nlp, best_plan, now_s, leader, info)
            if start is not None:
                pol, _why, it = self._solve_candidate(nlp, now_s, leader, [], obs_all, target,
                                                      target_radius_m, info, start)
                iters += it
                if pol is not None and pol.cost <= best_plan.cost + 1e-3 * abs(best_plan.cost) + 1e-6:
                    best_plan = _replace(pol, diagnostics={**pol.diagnostics, "polished": True,
                                                           "warm_shift": False})
        diag = dict(best_plan.diagnostics)
        diag["fingerprint"] = fingerprint
        diag.update({"outcomes": outcomes, "corners": len(corners),
                     "costs": [round(r.cost, 4) for r in results],
                     "horizon_s": float(best_plan.t_end_s - now_s)})
        return _replace(best_plan, solve_time_s=elapsed(), iterations=iters, candidates=n_cand,
                        diagnostics=diag)

    # ------------------------------------------------------------------ internals
    def _shape_info(self) -> _ShapeInfo:
        """_ShapeInfo of the current shape and parameters (a few ms of bisections: kept while both
        are the same objects)."""
        if self._info is None or self._info[0] is not self.shape or self._info[1] is not self.params:
            self._info = (self.shape, self.params, _ShapeInfo(self.shape, self.params))
        return self._info[2]

    def _params_text(self) -> str:
        if self._params_json is None or self._params_json[0] is not self.params:
            self._params_json = (self.params, self.params.model_dump_json())
        return self._params_json[1]

    def _fingerprint(self, obstacles, target, r_target) -> str:
        """Identity of the problem a plan solved (map, target, shape, parameters), as a short hash."""
        obs = tuple((tuple(np.round(o.aabb_min_m, 4)), tuple(np.round(o.aabb_max_m, 4)), len(o.offsets))
                    for o in obstacles)
        key = (obs, tuple(np.round(target, 4)), round(float(r_target), 4),
               tuple(np.round(self.shape.slots_leader_frame_m().reshape(-1), 4)), self._params_text())
        return format(hash(key) & 0xFFFFFFFFFFFF, "012x")

    def _reuse(self, warm: Plan, now_s, leader, obstacles, target, r_target, info, fingerprint
               ) -> Plan | None:
        """The warm plan from now_s on, when nothing changed since it was made: same problem, the
        leader where the plan put it, no turn passed meanwhile. The rest of an optimal plan is optimal
        for the rest of the problem (the virtual leader flies the plan exactly), so re-solving would
        only re-grid it; the remainder is still re-checked (speed, R_min, C_acc, target, clearance)."""
        prm = self.params
        if not warm.ok or warm.trajectory is None or warm.diagnostics.get("fingerprint") != fingerprint:
            return None
        traj = warm.trajectory
        if not (traj.knot_times_s[0] - 1e-9 <= now_s < traj.end_time_s - prm.dt_s):
            return None
        if any(tr.t_s < now_s - 1e-9 for tr in warm.turns):
            return None  # a turn is due or done: the loop migrates from the real positions, re-solve
        st = traj.state_at(now_s)
        if (np.linalg.norm(st.pos_map_m - leader.pos_map_m) > prm.reuse_tol_m
                or abs(math.remainder(st.heading_rad - leader.heading_rad, 2 * math.pi)) > 0.02
                or abs(st.v_h_m_s - leader.v_h_m_s) > 0.05):
            return None
        rest = _remainder(traj, now_s)
        if self._verify(rest, leader, target, r_target, info, warm.lambda_lateral):
            return None
        # Inside the control horizon the NLP changes speed by at most a_max * dt per step; a speed
        # step the planning steps allowed (up to a_max * delta) that has come this near is re-solved
        # (spread over control steps), not flown as a jump the followers would overshoot.
        vh = np.array([sg.v_h_m_s for sg in rest.segments])
        dv = np.abs(np.diff(np.concatenate([[leader.v_h_m_s], vh])))
        near = rest.knot_times_s[:-1] < now_s + prm.n_steps * prm.dt_s
        if np.any(near & (dv > prm.a_max_m_s2 * prm.dt_s + 1e-3)):
            return None
        clear = self._check_clearance(rest, obstacles + self._slabs, info, warm.lambda_lateral)
        if clear < prm.r_a_m - prm.check_tol_m:
            return None
        # a shape compressed to its limit (for a door) widens again once the door is behind; a
        # lambda the NLP chose by cost alone would come back the same, so it is kept
        if warm.lambda_lateral <= info.lam_lb + 0.02 and self._lateral_ceiling(
                self._fol_now, leader, obstacles + self._slabs, info, None) >= 1.0 \
                and self._check_clearance(rest, obstacles + self._slabs, info, 1.0) >= prm.r_a_m:
            return None  # the narrow part is behind: re-solve so that the shape widens again
        turns = tuple(tr for tr in warm.turns if tr.t_s >= now_s - 1e-9)
        first = rest.segments[0] if rest.segments else None
        diag = dict(warm.diagnostics)
        diag.update({"reused": True, "outcomes": [], "horizon_s": float(rest.end_time_s - now_s)})
        return dataclasses.replace(
            warm, t0_s=now_s, trajectory=rest, pieces=_pieces(rest), turns=turns, n_maneuvers=len(turns),
            turn_now_rad=first.alpha_rad if first is not None and first.alpha_rad != 0.0 else 0.0,
            min_clearance_m=clear, iterations=0, candidates=0, inputs=_inputs_of(rest), diagnostics=diag)

    def _start_problem(self, fol: np.ndarray, obstacles: list[ConvexPolytope], limit_m: float) -> str:
        prm = self.params
        lo, hi = self.bounds_min_m, self.bounds_max_m
        for k, p in enumerate(fol):
            if np.any(p < lo) or np.any(p > hi):
                return f"follower {self.shape.followers[k].id} is outside the world bounds"
        if obstacles:
            d = batch_signed_point_distances(fol, obstacles)
            i, j = np.unravel_index(int(np.argmin(d)), d.shape)
            if d[i, j] < limit_m:
                return (f"follower {self.shape.followers[i].id} is {d[i, j]:.2f} m from an obstacle, "
                        f"closer than {limit_m:.2f} m (r_a = {prm.r_a_m:.2f} m)")
        return ""

    def _lateral_ceiling(self, fol, leader, obs_all, info: _ShapeInfo, warm: Plan | None) -> float:
        """Largest lateral scale the plan may choose now. The followers still fly the path behind the
        leader (a door they are in); the plan only checks the path ahead. If the straight way from
        each follower to its slot beside the leader at full width is not clear, the shape may not
        widen beyond its present scale (the warm plan's) until they are out."""
        prm = self.params
        left = np.array([-math.sin(leader.heading_rad), math.cos(leader.heading_rad), 0.0])
        slot = leader.pos_map_m[None, :] + info.q0[:, None] * left[None, :]
        slot[:, 2] += info.h
        if len(fol) != len(slot):
            return 1.0
        f = np.linspace(0.0, 1.0, 9)[:, None, None]
        pts = (fol[None] * (1 - f) + slot[None] * f).reshape(-1, 3)
        if float(batch_signed_point_distances(pts, obs_all).min()) >= prm.r_a_m + prm.nlp_margin_m:
            return 1.0
        return warm.lambda_lateral if warm is not None and warm.ok else info.lam_lb

    def _nlp(self, lay: nlpmod.Layout) -> nlpmod.Nlp:
        return cached_nlp(lay, self.params)

    def _cost_to_go(self, obstacles, target, z, info: _ShapeInfo) -> CostToGo | None:
        prm = self.params
        z_lo = z + float(info.h.min()) - prm.r_a_m
        z_hi = z + float(info.h.max()) + prm.r_a_m
        key = (tuple(id(o) for o in obstacles), tuple(np.round(target, 6)), round(z_lo, 2), round(z_hi, 2),
               round(info.q_abs_max, 4))
        if key != self._ctg_key:
            grid = GridMap(self.bounds_min_m, self.bounds_max_m, obstacles, z_lo, z_hi, prm.grid_resolution_m)
            # half a cell of slack: a passage exactly as wide as needed must not vanish on the grid
            # (the NLP and the exact check enforce the real clearance)
            hard = prm.r_a_m + info.lam_lb * info.q_abs_max - 0.5 * prm.grid_resolution_m
            soft = prm.r_a_m + info.q_abs_max + 0.15
            self._ctg = CostToGo(grid, target, hard, soft)
            self._ctg_key = key
        return self._ctg

    def _cold_candidates(self, leader, poly, target, corners, info, only_start_turns: bool = False):
        """(name, steps, turns, estimated cost) of each turn pattern that fits the horizon, cheapest
        estimate first (c1 * turns + the guess's flight time). only_start_turns: just the patterns
        that begin with a turn on the spot onto the path, for any misalignment above 1 degree."""
        prm = self.params
        out = []
        idx = list(range(len(corners)))
        # A turn on the spot first, when the path leaves in another direction than the heading
        # (a target behind the formation) and the leader is (nearly) stopped.
        starts: list[tuple[str, np.ndarray, list[Step]]] = []
        if not only_start_turns:
            starts.append(("", leader.pos_map_m, []))
        d0 = poly[min(1, len(poly) - 1)] - poly[0]
        psi = math.atan2(d0[1], d0[0]) if np.hypot(*d0) > 1e-6 else leader.heading_rad
        alpha0 = math.remainder(psi - leader.heading_rad, 2 * math.pi)
        big = abs(alpha0) > math.radians(prm.corner_min_deg)
        if only_start_turns:  # the ones the normal enumeration left out
            big = not big and abs(alpha0) > _TURN_MIN_RAD
        if big and leader.v_h_m_s <= prm.a_max_m_s2 * prm.dt_s:
            c = leader.pos_map_m[:2] - info.r_mig * np.array([math.cos(leader.heading_rad),
                                                              math.sin(leader.heading_rad)])
            p_new = np.array([*(c + info.r_mig * np.array([math.cos(psi), math.sin(psi)])),
                              leader.pos_map_m[2]])
            starts.append(("start+", p_new, [Step(True, prm.dt_s, heading_out_rad=psi)]))
        for tag, p0, first in starts:
            extra = len(first)
            for m in range(0, min(prm.max_turns - extra, len(corners)) + 1):
                for sub in itertools.combinations(idx, m):
                    legs, heads = legs_from_path(p0, poly, float(target[2]), [corners[i] for i in sub],
                                                 info.r_mig)
                    steps = cold_steps(legs, heads, prm.n_steps - extra, prm.m_steps,
                                       0.0 if extra else leader.v_h_m_s, prm.dt_s,
                                       prm.v_cruise_frac * prm.v_h_max_m_s, prm.a_max_m_s2, prm.delta_min_s,
                                       prm.delta_max_s)
                    if steps is not None:
                        steps = first + steps
                        est = prm.c1 * (m + extra) + sum(st.tau_s for st in steps[prm.n_steps:])
                        out.append((f"{tag}turns@{list(sub)}", steps, m + extra, est))
        out.sort(key=lambda c: c[3])
        return out

    def _values(self, leader, target, target_radius_m, info) -> dict[str, Any]:
        prm = self.params
        return {
            "x0": [*leader.pos_map_m, leader.heading_rad], "v_now": leader.v_h_m_s,
            "om_now": leader.omega_rad_s, "r_mig": info.r_mig,
            "r_min": info.r_min, "a_max": prm.a_max_m_s2, "dt": prm.dt_s, "target": target,
            "r_target": target_radius_m, "r_a": prm.r_a_m + prm.nlp_margin_m, "r_s": prm.r_s_m,
            "w_obs": prm.w_obs, "c_osc": prm.c_osc, "w_omega": prm.w_omega, "w_lam": prm.w_lambda,
        }

    def _follower_points(self, sp, sphi, sA, lam, info) -> np.ndarray:
        """(S, n, 3) clearance points: each follower's lateral offset at each path sample."""
        q = info.q_of(sA, lam)
        left = np.stack([-np.sin(sphi), np.cos(sphi), np.zeros_like(sphi)], axis=1)
        pts = sp[:, None, :] + q[:, :, None] * left[:, None, :]
        pts[:, :, 2] += info.h[None, :]
        return pts

    def _shifted_start(self, nlp: nlpmod.Nlp, warm: Plan, now_s: float, leader: LeaderState,
                       info: _ShapeInfo) -> shiftmod.Shifted | None:
        """The warm plan's solver state shifted to now_s, when it belongs to this problem's NLP and
        shape and its plan was not edited (a migration restarts from re-gridded knots instead)."""
        st = warm.solver_state
        if not isinstance(st, shiftmod.SolverState) or nlp.warm_solver is None:
            return None
        if st.key != nlp_key(nlp.layout, self.params) or abs(st.r_mig_m - info.r_mig) > 1e-9:
            return None
        if abs(st.end_time_s - warm.trajectory.end_time_s) > 1e-6:
            return None
        if any(tr.t_s <= now_s + 1e-6 for tr in warm.turns):
            return None  # a turn is due or done: the loop migrates from the real positions first
        prm = self.params
        # the leader must be where that solution put it (not after a migration's pivot)
        was = shiftmod.state_at_time(nlp.layout, st, now_s, prm.dt_s)
        if was is None or np.linalg.norm(was[:3] - leader.pos_map_m) > 0.1 \
                or abs(math.remainder(was[3] - leader.heading_rad, 2 * math.pi)) > 0.01:
            return None
        base = np.array([*leader.pos_map_m, leader.heading_rad, 0.0])
        return shiftmod.shift(nlp.layout, st, now_s, prm.dt_s, prm.delta_min_s, prm.delta_max_s, base,
                              (prm.v_v_min_m_s, prm.v_v_max_m_s), prm.v_h_max_m_s)

    def _solve_candidate(self, nlp: nlpmod.Nlp, now_s, leader, steps, obstacles, target, r_target,
                         info: _ShapeInfo, start: shiftmod.Shifted | None = None):
        prm = self.params
        lay = nlp.layout
        if start is not None:
            W, Xs, _d, _l = nlpmod.unpack_x(lay, start.x0)
            taus, flags = start.taus, start.flags
            x0 = start.x0.copy()
        else:
            W, taus, flags, Xs = chase(steps, leader.pos_map_m, leader.heading_rad, info.r_mig,
                                       (prm.v_v_min_m_s, prm.v_v_max_m_s), prm.v_h_max_m_s)
            if len(W) != lay.n_steps:
                return None, f"guess has {len(W)} steps, expected {lay.n_steps}", 0
            x0 = nlpmod.pack_x(lay, W, Xs, np.clip(taus[lay.n_ctrl:], prm.delta_min_s, prm.delta_max_s),
                               1.0)
        vals = self._values(leader, target, r_target, info)
        if start is not None:
            vals["r_target"] = max(r_target - _WARM_TARGET_MARGIN_M, 0.5 * r_target)
        vals["seg_on"] = self._seg_on(lay, flags)
        vals["turn_on"] = np.asarray(flags, dtype=float)
        vals["dkappa"], vals["restart_on"] = self._curv_limits(flags, leader, info)
        vals["g_rest"] = self._g_rest(info)
        # the guess's sample points, from the same model as the NLP (states are x0's own)
        sp, sphi, sA = self._samples_of(lay, W, Xs, taus, leader, info)
        act = self._activity(lay, Xs, flags, sp, sA, info, leader)
        prefer = start.pair_ids[start.sample_map] if start is not None else None
        vals.update(self._pairs(lay, sp, sphi, sA, act, info, obstacles, lam=info.lam_lb, prefer=prefer))
        p = nlpmod.pack_params(lay, vals)
        lbx, ubx = self._bounds(lay, flags, info)
        x_init = np.clip(x0, lbx, ubx)
        mult: tuple[np.ndarray, np.ndarray] | None = None
        if start is not None:
            lam_g0 = shiftmod.carry_clearance(lay, start.lam_g0, start.pair_ids, vals["_ids"],
                                              start.sample_map)
            mult = (start.lam_x0, lam_g0)
        it_total = 0
        why = ""
        for _round in range(self._refine_rounds):
            if mult is not None and nlp.warm_solver is not None:
                slv = nlp.warm_solver
                sol = slv(x0=x_init, p=p, lbx=lbx, ubx=ubx, lbg=nlp.lbg, ubg=nlp.ubg, lam_x0=mult[0],
                          lam_g0=mult[1])
            else:
                slv = nlp.solver
                sol = slv(x0=x_init, p=p, lbx=lbx, ubx=ubx, lbg=nlp.lbg, ubg=nlp.ubg)
            stats = slv.stats()
            it = int(stats.get("iter_count", 0))
            it_total += it
            self.last_stats = stats
            ret = str(stats.get("return_status", ""))
            success = bool(stats.get("success", False)) or ret in _IPOPT_OK
            if not success:
                return None, f"solver: {ret or 'failed'} after {it} iterations", it_total
            x = np.asarray(sol["x"]).reshape(-1)
            g = np.asarray(sol["g"]).reshape(-1)
            viol = float(np.max(np.maximum(g - nlp.ubg, nlp.lbg - g)))
            if not viol <= (nlpmod.WARM_VIOL_TOL if slv is nlp.warm_solver else 1e-4):
                return None, f"constraint violation {viol:.2e} after {it} iterations", it_total
            plan, why = self._make_plan(nlp, now_s, x, p, flags, obstacles, info, leader, target, r_target)
            if plan is not None:
                state = shiftmod.SolverState(
                    nlp_key(lay, prm), now_s, info.r_mig, x, np.asarray(sol["lam_x"]).reshape(-1),
                    np.asarray(sol["lam_g"]).reshape(-1), flags.copy(), vals["_ids"], plan.t_end_s, p)
                diag = dict(plan.diagnostics)
                diag["warm_shift"] = start is not None
                return _replace(plan, solver_state=state, diagnostics=diag), "", it_total
            # the solution left the region the obstacle pairs were chosen for: reselect, resolve
            Wx, Xx, delta, lam = nlpmod.unpack_x(lay, x)
            tx = np.concatenate([np.full(lay.n_ctrl, prm.dt_s), delta])
            sp, sphi, sA = self._samples_of(lay, Wx, Xx, tx, leader, info)
            act = np.maximum(act, self._activity(lay, Xx, flags, sp, sA, info, leader))
            old_ids = vals["_ids"]
            vals.update(self._pairs(lay, sp, sphi, sA, act, info, obstacles, lam=float(lam), prefer=old_ids))
            p = nlpmod.pack_params(lay, vals)
            x_init = x
            # the next round starts at this solution with its multipliers (a pair keeps its own)
            lam_g = shiftmod.carry_clearance(lay, np.asarray(sol["lam_g"]).reshape(-1), old_ids, vals["_ids"])
            mult = (np.asarray(sol["lam_x"]).reshape(-1), lam_g)
        return None, why, it_total

    def _samples_of(self, lay, W, Xs, taus, leader, info):
        """(S, 3) leader positions, (S,) headings and (S,) cumulative turns at the clearance samples
        (numeric twin of the NLP's sampling: end-of-step samples are the states themselves)."""
        step_ids, fracs = lay.sample_steps()
        prev = np.empty((lay.n_steps, 5))
        prev[0] = (*leader.pos_map_m, leader.heading_rad, 0.0)
        prev[1:] = Xs[:-1]
        k = step_ids
        vv, vh, om, al = W[k, 0], W[k, 1], W[k, 2], W[k, 3]
        phi0 = prev[k, 3]
        psi = phi0 + al
        r = info.r_mig
        px = prev[k, 0] + r * (np.cos(psi) - np.cos(phi0))
        py = prev[k, 1] + r * (np.sin(psi) - np.sin(phi0))
        tau = taus[k] * fracs
        half = 0.5 * om * tau
        chord = vh * tau * sinc_unnormalised(half)
        sp = np.stack([px + chord * np.cos(psi + half), py + chord * np.sin(psi + half),
                       prev[k, 2] + vv * tau], axis=1)
        end = fracs >= 1.0
        sp[end] = Xs[k[end], 0:3]
        sphi = np.where(end, Xs[k, 3], psi + om * tau)
        sA = np.where(end, Xs[k, 4], prev[k, 4] + al)
        return sp, sphi, sA

    def _activity(self, lay, Xs, flags, sp, sA, info, leader) -> np.ndarray:
        """(S, n) 1 where follower i will pass sample s, 0 on the last p_i before a turn or the end."""
        step_ids, fracs = lay.sample_steps()
        ends = np.vstack([leader.pos_map_m[None, :], Xs[:, 0:3]])
        seg = np.linalg.norm(np.diff(ends[:, :2], axis=0), axis=1) * (~flags)
        arc = np.concatenate([[0.0], np.cumsum(seg)])
        s_arc = arc[step_ids] + fracs * (arc[step_ids + 1] - arc[step_ids])
        leg_end = np.empty(lay.n_steps)
        nxt = arc[-1]
        for k in range(lay.n_steps - 1, -1, -1):
            if flags[k]:
                nxt = arc[k]
            leg_end[k] = nxt
        p_i = info.p_of(sA)
        return (s_arc[:, None] <= leg_end[step_ids][:, None] - p_i + 0.05).astype(float)

    def _face_table(self, obstacles) -> tuple[np.ndarray, np.ndarray]:
        """(J, Fmax, 3) normals and (J, Fmax) offsets of the obstacles, padded (cached per map)."""
        key = tuple(id(o) for o in obstacles)
        if key != self._faces_key:
            fmax = max(len(o.offsets) for o in obstacles)
            nrm = np.zeros((len(obstacles), fmax, 3))
            off = np.full((len(obstacles), fmax), nlpmod.PAD_OFFSET)
            for j, o in enumerate(obstacles):
                nrm[j, :len(o.offsets)] = o.normals
                off[j, :len(o.offsets)] = o.offsets
            self._faces = (nrm, off)
            self._faces_key = key
            # an obstacle's identity across replans and map updates (its box and face count)
            self._obs_keys = np.array(
                [hash((tuple(np.round(o.aabb_min_m, 4)), tuple(np.round(o.aabb_max_m, 4)), len(o.offsets)))
                 & 0xFFFFFFFFFF for o in obstacles], dtype=np.int64)
        return self._faces

    def _pairs(self, lay, sp, sphi, sA, act, info, obstacles, lam, prefer=None) -> dict[str, np.ndarray]:
        """The k_pairs nearest obstacles of each sample, each with its nearest follower there and
        reduced to its n_faces faces of largest slack (a max over fewer faces is still a lower bound).
        prefer: (S, K) pair identities the previous solve used at each sample; they count as
        _PAIR_HYST_M nearer, so that a warm re-solve keeps its problem unless the geometry changed."""
        S, n, K, F = lay.n_samples, lay.n_fol, lay.k_pairs, lay.n_faces
        pair_fol = np.zeros((S, K, 3))
        pair_obs = np.broadcast_to(nlpmod.far_block(F), (S, K, F, 4)).copy()
        pair_act = np.zeros((S, K))
        ids = np.full((S, K), -1, dtype=np.int64)
        ref = np.full((S, K), -nlpmod.FAR_OFFSET)  # the far block's one face has this slack
        if obstacles:
            J = len(obstacles)
            p1 = self._follower_points(sp, sphi, sA, 1.0, info)
            p2 = self._follower_points(sp, sphi, sA, lam, info)
            d = batch_signed_point_distances(np.concatenate([p1, p2]).reshape(-1, 3), obstacles)
            d = np.minimum(d[:S * n], d[S * n:]).reshape(S, n, J)
            # a sample also sees what its neighbours see (the solution moves between iterations)
            d = np.minimum(d, np.minimum(np.roll(d, 1, axis=0), np.roll(d, -1, axis=0)))
            d = np.where(act[:, :, None] > 0.5, d, np.inf)
            if prefer is not None:
                nrm, off = self._face_table(obstacles)
                key = self._obs_keys[None, None, :] * 1024 + np.arange(n)[None, :, None]  # (1, n, J)
                was = (key[..., None] == prefer[:, None, None, :]).any(axis=-1)           # (S, n, J)
                d = np.where(was, d - _PAIR_HYST_M, d)
            # one pair per obstacle (its nearest follower), the K nearest obstacles: pairs spread
            # over both walls of a corridor instead of K twins of the same side
            near_f = np.argmin(d, axis=1)                                          # (S, J)
            d_obs = np.take_along_axis(d, near_f[:, None, :], axis=1)[:, 0, :]      # (S, J)
            kk = min(K, J)
            oj = np.argsort(d_obs, axis=1)[:, :kk]
            valid = np.take_along_axis(d_obs, oj, axis=1) <= self.params.select_range_m
            fi = np.take_along_axis(near_f, oj, axis=1)
            nrm, off = self._face_table(obstacles)
            pts = p2[np.arange(S)[:, None], fi]                                   # (S, kk, 3)
            slack = np.einsum("skfc,skc->skf", nrm[oj], pts) - off[oj]
            top = np.argsort(-slack, axis=2)[:, :, :F]
            nsel = np.take_along_axis(nrm[oj], top[..., None], axis=2)            # (S, kk, F', 3)
            bsel = np.take_along_axis(off[oj], top, axis=2)
            blk = np.zeros((S, kk, F, 4))
            blk[..., 3] = nlpmod.PAD_OFFSET
            nf = nsel.shape[2]
            blk[:, :, :nf, 0:3] = nsel
            blk[:, :, :nf, 3] = bsel
            pair_obs[:, :kk] = np.where(valid[..., None, None], blk, pair_obs[:, :kk])
            pair_fol[:, :kk, 0] = info.o[fi, 0]
            # the NLP's offset lam * (-sin A o_x + cos A o_y) is lam * o_y at A = 0: give it q there
            pair_fol[:, :kk, 1] = np.where(np.abs(sA)[:, None] < _A_ZERO_RAD, info.q0[fi], info.o[fi, 1])
            pair_fol[:, :kk, 2] = info.h[fi]
            pair_act[:, :kk] = valid
            ids[:, :kk] = np.where(valid, self._obs_keys[oj] * 1024 + fi, -1)
            ref[:, :kk] = np.where(valid, np.max(slack, axis=2), ref[:, :kk])
        return {"pair_fol": pair_fol, "pair_obs": pair_obs, "pair_act": pair_act, "pair_ref": ref,
                "_ids": ids}

    def _curv_limits(self, flags, leader, info: _ShapeInfo) -> tuple[np.ndarray, np.ndarray]:
        """C_curv's data per step: the largest curvature step (1/m; the lateral reach q_max is the
        shape's before the first turn and |o| after one) and where the path restarts straight
        (after a turn step, and at the start from rest). Zeros without the bound (no C_curv rows)."""
        prm = self.params
        flags = np.asarray(flags, dtype=bool)
        if prm.slot_speed_step_max_m_s is None:
            return np.zeros(len(flags)), np.zeros(len(flags))
        q_max = np.where(np.cumsum(flags) > 0, info.o_abs_max, info.q_abs_max)
        restart = np.zeros(len(flags))
        restart[1:] = flags[:-1]
        restart[0] = float(leader.v_h_m_s <= 1e-6)
        dk = prm.slot_speed_step_max_m_s / (np.maximum(q_max, 1e-3) * prm.v_h_max_m_s)
        return dk, restart

    def _g_rest(self, info: _ShapeInfo) -> float:
        prm = self.params
        return 2.0 * prm.v_h_max_m_s / (info.r_min * (prm.a_max_m_s2 * prm.dt_s) ** 2)

    @staticmethod
    def _seg_on(lay, flags) -> np.ndarray:
        """(S,) 0 for the first sample of a turn step (the segment before it crosses the migration)."""
        step_ids, _ = lay.sample_steps()
        on = np.ones(lay.n_samples)
        seen = set()
        for s, k in enumerate(step_ids):
            if flags[k] and k not in seen:
                on[s] = 0.0
            seen.add(int(k))
        return on

    def _bounds(self, lay, flags, info) -> tuple[np.ndarray, np.ndarray]:
        prm = self.params
        om_max = prm.v_h_max_m_s / info.r_min
        lo, hi = self.bounds_min_m, self.bounds_max_m
        lb, ub = [], []
        for k in range(lay.n_steps):
            if flags[k]:
                lb += [prm.v_v_min_m_s, 0.0, 0.0, -math.pi]
                ub += [prm.v_v_max_m_s, 0.0, 0.0, math.pi]
            else:
                lb += [prm.v_v_min_m_s, 0.0, -om_max, 0.0]
                ub += [prm.v_v_max_m_s, prm.v_h_max_m_s, om_max, 0.0]
            lb += [lo[0], lo[1], lo[2], -np.inf, -np.inf]  # the leader's knots stay in the world box
            ub += [hi[0], hi[1], hi[2], np.inf, np.inf]
        lb += [prm.delta_min_s] * lay.n_plan
        ub += [prm.delta_max_s] * lay.n_plan
        lb.append(info.lam_lb)
        ub.append(max(info.lam_lb, self._lam_ub))
        return np.array(lb), np.array(ub)

    def _make_plan(self, nlp: nlpmod.Nlp, now_s, x, p, flags, obstacles, info, leader, target, r_target
                   ) -> tuple[Plan | None, str]:
        prm = self.params
        lay = nlp.layout
        W, _X, delta, lam = nlpmod.unpack_x(lay, x)
        lam = float(lam)
        taus = np.concatenate([np.full(lay.n_ctrl, prm.dt_s), delta])
        segs = []
        for k in range(lay.n_steps):
            vv, vh, om, al = (float(v) for v in W[k])
            if flags[k]:
                vh, om = 0.0, 0.0
                if abs(al) < _TURN_MIN_RAD:
                    al = 0.0
            else:
                al = 0.0
                vh = max(vh, 0.0)
            segs.append(LeaderSegment(float(taus[k]), vh, vv, om, al))
        traj = LeaderTrajectory(now_s, tuple(leader.pos_map_m), float(leader.heading_rad), tuple(segs),
                                migration_radius_m=info.r_mig)
        why = self._verify(traj, leader, target, r_target, info, lam)
        if why:
            return None, why
        # exact check of the clearance of the followers' points along the plan
        min_clear = self._check_clearance(traj, obstacles, info, lam)
        if min_clear < prm.r_a_m - prm.check_tol_m:
            return None, f"exact check: clearance {min_clear:.3f} m < r_a"
        costs = np.asarray(nlp.cost_fn(x, p)).reshape(-1)
        turns = []
        kt = traj.knot_times_s
        for j, sg in enumerate(traj.segments):
            if sg.alpha_rad != 0.0:
                turns.append(PlannedTurn(float(kt[j]), sg.alpha_rad, traj.knots[j].copy(),
                                         traj.knots_after_turn[j].copy(),
                                         float(traj.knot_headings_rad[j] + sg.alpha_rad)))
        n_turns = len(turns)
        cost = float(costs[0]) + prm.c1 * n_turns
        turn_now = segs[0].alpha_rad if segs[0].alpha_rad != 0.0 else 0.0
        inputs = np.column_stack([W[:, 0], W[:, 1], W[:, 2], taus, W[:, 3]])
        return Plan(status=PlanStatus.OK, t0_s=now_s, solve_time_s=0.0, trajectory=traj,
                    pieces=_pieces(traj), turns=tuple(turns), n_maneuvers=n_turns, turn_now_rad=turn_now,
                    lambda_lateral=lam,
                    min_clearance_m=min_clear, cost=cost, inputs=inputs, t_end_s=traj.end_time_s,
                    diagnostics={"cost_terms": {"obstacle": float(costs[1]), "time": float(costs[2]),
                                                "oscillation": float(costs[3]), "lambda": float(costs[4]),
                                                "turns": prm.c1 * n_turns}}), ""

    def _verify(self, traj: LeaderTrajectory, leader, target, r_target, info: _ShapeInfo,
                lam: float = 1.0) -> str:
        """Why the executable trajectory breaks C_inputs, C_acc or C_target (beyond solver
        tolerance), or "" when it satisfies them."""
        prm = self.params
        tol = 1e-3
        vh = np.array([s.v_h_m_s for s in traj.segments])
        vv = np.array([s.v_v_m_s for s in traj.segments])
        om = np.array([s.omega_rad_s for s in traj.segments])
        tau = np.array([s.duration_s for s in traj.segments])
        if np.any(vh > prm.v_h_max_m_s + tol) or np.any(vv > prm.v_v_max_m_s + tol) \
                or np.any(vv < prm.v_v_min_m_s - tol):
            return "check: speed limit exceeded"
        if np.any(np.abs(om) * info.r_min > vh + tol):
            return "check: turning radius below R_min"
        dv = np.diff(np.concatenate([[leader.v_h_m_s], vh]))
        # the leader stands during a turn: it must have slowed to a stop before it (as the NLP)
        turning = np.array([s.alpha_rad != 0.0 for s in traj.segments])
        tau_acc = np.where(turning, prm.dt_s, tau)
        if np.any(np.abs(dv) > prm.a_max_m_s2 * tau_acc + tol):
            return "check: acceleration limit exceeded"
        miss = float(np.linalg.norm(traj.knots[-1] - target)) - r_target
        if miss > 1e-3:
            return f"check: the plan ends {miss:.3f} m outside the target"
        if prm.slot_speed_step_max_m_s is None:
            return ""
        dk, restart = self._curv_limits(turning, leader, info)
        v_p = np.concatenate([[leader.v_h_m_s], vh[:-1]])
        om_p = np.concatenate([[leader.omega_rad_s], om[:-1]])
        bad = lam * np.abs(om * v_p - om_p * vh) - dk * vh * v_p > nlpmod.CURV_EPS + tol
        g_rest = np.where(restart > 0, 0.0, self._g_rest(info))
        bad |= lam * np.abs(om) - dk * vh - g_rest * v_p ** 2 > nlpmod.CURV_REST_EPS + tol
        if np.any(bad):
            return "check: curvature step limit exceeded"
        return ""

    def _check_clearance(self, traj: LeaderTrajectory, obstacles, info: _ShapeInfo, lam: float) -> float:
        """Smallest exact distance of the followers' path points to the obstacles (followers reach
        a path point at arc s only if s <= end of its leg - p_i)."""
        if not obstacles:
            return math.inf
        kt = traj.knot_times_s
        t = np.linspace(kt[0], kt[-1], max(50, int((kt[-1] - kt[0]) / 0.05)))
        smp = traj.sample(t)
        # cumulative turn and leg end (arc) at each sample time
        turn_t = [(float(kt[j]), sg.alpha_rad) for j, sg in enumerate(traj.segments) if sg.alpha_rad != 0.0]
        A = np.zeros_like(t)
        for tm, al in turn_t:
            A += np.where(t >= tm, al, 0.0)
        arc = smp.arc_length_m
        leg_end = np.full_like(t, traj.total_arc_length_m)
        for tm, _ in reversed(turn_t):
            s_turn = traj.sample(np.array([tm])).arc_length_m[0]
            leg_end = np.where(t < tm, s_turn, leg_end)
        pts = self._follower_points(smp.pos_map_m, smp.heading_rad, A, lam, info)
        p_i = info.p_of(A)
        reach = arc[:, None] <= leg_end[:, None] - p_i + 1e-6
        d = batch_signed_point_distances(pts.reshape(-1, 3), obstacles).min(axis=1).reshape(pts.shape[:2])
        d = np.where(reach, d, np.inf)
        return float(d.min())


def _pieces(traj: LeaderTrajectory) -> tuple[LeaderTrajectory, ...]:
    """The trajectory split at its turns: each piece starts where the previous turn put the leader
    (the turn segment itself becomes a hover of the same duration at the start of its piece)."""
    segs = traj.segments
    if not segs:
        return (traj,)
    starts = sorted({0, *(k for k, sg in enumerate(segs) if sg.alpha_rad != 0.0)})
    out = []
    for a, b in zip(starts, [*starts[1:], len(segs)], strict=True):
        first = (dataclasses.replace(segs[a], alpha_rad=0.0), *segs[a + 1:b])
        out.append(LeaderTrajectory(float(traj.knot_times_s[a]), tuple(traj.knots_after_turn[a]),
                                    float(traj.headings_after_turn_rad[a]), first))
    return tuple(out)


def _remainder(traj: LeaderTrajectory, t_s: float) -> LeaderTrajectory:
    """traj from t_s on (t_s inside it): the current segment shortened, its turn kept only if it
    has not started yet."""
    kt, segs = traj.knot_times_s, traj.segments
    j = int(np.clip(np.searchsorted(kt, t_s, side="right") - 1, 0, len(segs) - 1))
    st = traj.state_at(t_s)
    cur = segs[j]
    if t_s > kt[j] + 1e-9:
        cur = dataclasses.replace(cur, duration_s=float(kt[j + 1] - t_s), alpha_rad=0.0)
        pos, head = tuple(st.pos_map_m), float(traj.headings_after_turn_rad[j] + cur.omega_rad_s
                                                * (t_s - kt[j]))
    else:
        pos, head = tuple(traj.knots[j]), float(traj.knot_headings_rad[j])
    return LeaderTrajectory(float(t_s), pos, head, (cur, *segs[j + 1:]),
                            migration_radius_m=traj.migration_radius_m)


def _inputs_of(traj: LeaderTrajectory) -> np.ndarray:
    return np.array([[s.v_v_m_s, s.v_h_m_s, s.omega_rad_s, s.duration_s, s.alpha_rad] for s in traj.segments])


def _replace(plan: Plan, **kw: Any) -> Plan:
    return dataclasses.replace(plan, **kw)
