"""Value types of the planner API: leader state, plan status, planned turns and the plan itself."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any

import numpy as np


class PlanStatus(str, enum.Enum):
    """Outcome of one replan. Anything but OK/AT_TARGET means: hold (the plan has no trajectory)."""

    OK = "ok"
    AT_TARGET = "at_target"                    # the leader is already inside the target sphere
    INFEASIBLE_START = "infeasible_start"      # a vehicle is already closer than r_a (or out of bounds)
    UNREACHABLE_TARGET = "unreachable_target"  # no path to the target exists in the inflated map
    SOLVER_FAILED = "solver_failed"            # no candidate NLP converged to a checked-safe solution


@dataclass(frozen=True)
class LeaderState:
    """Virtual-leader state the planner starts from (map frame, ENU).

    pos_map_m: (3,) leader position, m.  heading_rad: direction of motion, CCW from +x.
    v_h_m_s: current horizontal speed (C_acc starts from it), m/s.  v_v_m_s: vertical speed, m/s.
    omega_rad_s: current turn rate (C_curv starts from the curvature omega / v_h), rad/s.
    """

    pos_map_m: np.ndarray
    heading_rad: float
    v_h_m_s: float = 0.0
    v_v_m_s: float = 0.0
    omega_rad_s: float = 0.0

    @classmethod
    def of(cls, st: Any) -> LeaderState:
        """From a trajectory's state (formation.LeaderState: the same fields, plus arc length)."""
        return cls(st.pos_map_m, st.heading_rad, st.v_h_m_s, st.v_v_m_s, st.omega_rad_s)

    def __post_init__(self) -> None:
        p = np.asarray(self.pos_map_m, dtype=float).reshape(3)
        object.__setattr__(self, "pos_map_m", p)


@dataclass(frozen=True)
class PlannedTurn:
    """One migration of the virtual leader in a plan: at time t_s the formation is stopped, the
    heading turns by alpha_rad and the leader jumps from pos_before_map_m to pos_after_map_m
    (DESIGN 4, computed for followers at their straight slots; the loop recomputes it from the
    followers' real positions with formation.migrate when it executes the turn)."""

    t_s: float
    alpha_rad: float
    pos_before_map_m: np.ndarray
    pos_after_map_m: np.ndarray
    heading_after_rad: float


@dataclass(frozen=True)
class Plan:
    """Result of Planner.replan. Never raises for a failed plan: check `status`.

    status: PlanStatus.  message: one line explaining a non-OK status (empty when OK).
    trajectory: the whole planned leader motion, a formation.LeaderTrajectory from the replan time to
        the end of the plan, every migration included as a segment with alpha_rad != 0 (v_h = 0, its
        migration_radius_m pivots the leader as in DESIGN 4); execute it up to the first turn, migrate
        from the followers' real positions, replan. None unless OK.
    pieces: the same motion split at the turns: pieces[j + 1] starts where turn j put the leader
        (each a LeaderTrajectory without turns). Empty unless OK.
    turns: the planned migrations, in time order (len == n_maneuvers).
    t0_s: the replan time; every time in the plan is absolute (same clock as t0_s).
    solve_time_s: wall time of the whole replan (all candidate NLPs, checks, global path), s.
    n_maneuvers: number of turns (|alpha| > 1 deg) in the plan.
    turn_now_rad: the turn to execute now (the plan's first step is a turn and the leader is
        stopped), else 0.0.
    lambda_lateral: lateral scale of the shape chosen for this plan (1 = nominal, >= lambda_min).
    min_clearance_m: smallest predicted vehicle-centre-to-obstacle distance along the plan
        (followers from DESIGN 4 on the planned path, exact GJK distance), m; inf without obstacles.
    cost: CF(X) of the chosen solution (obstacle + time + oscillation + c1 turns + lambda penalty).
    iterations: solver iterations summed over the NLPs solved in this replan.
    candidates: how many turn patterns were solved.
    inputs: (N+M, 5) array [v_v, v_h, omega, tau, alpha] of the chosen solution (the decision
        vector X with dt filled in for the control steps); the warm start of the next replan.
    t_end_s: time at which the leader reaches the target in this plan.
    solver_state: the solver's final point and multipliers (planning.shift.SolverState), from which
        the next replan restarts the NLP exactly shifted; None when the plan was not solved.
    """

    status: PlanStatus
    t0_s: float
    solve_time_s: float
    message: str = ""
    trajectory: Any | None = None
    pieces: tuple[Any, ...] = ()
    turns: tuple[PlannedTurn, ...] = ()
    n_maneuvers: int = 0
    turn_now_rad: float = 0.0
    lambda_lateral: float = 1.0
    min_clearance_m: float = float("inf")
    cost: float = float("inf")
    iterations: int = 0
    candidates: int = 0
    inputs: np.ndarray | None = None
    t_end_s: float = float("nan")
    diagnostics: dict[str, Any] = field(default_factory=dict)
    solver_state: Any | None = field(default=None, repr=False, compare=False)

    @property
    def ok(self) -> bool:
        """True when the plan carries a trajectory to execute."""
        return self.status is PlanStatus.OK


def failed(status: PlanStatus, t0_s: float, solve_time_s: float, message: str, **diag: Any) -> Plan:
    """A failure plan: no trajectory, a one-line reason."""
    return Plan(status=status, t0_s=t0_s, solve_time_s=solve_time_s, message=message, diagnostics=diag)
