"""Receding-horizon mission loop around the Planner: replans, warm starts, migrations, map, hold."""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarmpilot.planning.params import PlannerParams
from swarmpilot.planning.planner import Planner
from swarmpilot.planning.types import LeaderState, Plan


class LoopStatus(str, enum.Enum):
    """What the loop is doing after a step."""

    FLYING = "flying"                          # following a plan
    WAITING_TO_TURN = "waiting_to_turn"        # leader stopped at a turn, waiting for followers to stop
    HOLDING = "holding"                        # no safe plan: leader holds, followers hold their slots
    REACHED_TARGET = "reached_target"          # leader inside the target sphere
    INFEASIBLE_START = "infeasible_start"      # holding: a vehicle is inside r_a of an obstacle
    UNREACHABLE_TARGET = "unreachable_target"  # holding: no path into the target on the known map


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


class MissionPlannerLoop:
    """Pure, clock-injected receding-horizon loop of one mission (no I/O, no threads).

    Call step(now_s, follower positions, velocities) at any rate >= 1 / params.replan_period_s;
    it replans when the period elapsed, a turn was executed or the map changed, executes a
    migration when the plan turns now and the followers are stopped near their slots, and holds
    with a clear status when no safe plan exists. add_obstacle() registers a late obstacle.
    """

    def __init__(self, params: PlannerParams, shape: Any, bounds_min_m: Any, bounds_max_m: Any,
                 obstacles: dict[str, Any], target_pos_m: Any, target_radius_m: float,
                 start_pos_map_m: Any, start_heading_rad: float, *, planner: Planner | None = None,
                 stop_speed_m_s: float = 0.05, stop_slot_error_m: float = 0.15,
                 turn_wait_timeout_s: float = 10.0) -> None:
        raise NotImplementedError("MissionPlannerLoop: in progress (issue 5)")
