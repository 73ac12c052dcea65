"""Pure MPC planner for the migrating virtual leader (CasADi): one replan, and the receding-horizon loop.

    planner = Planner(params, shape, bounds_min_m, bounds_max_m)
    plan = planner.replan(now_s, LeaderState(pos, heading, v_h), obstacles, target_pos_m, target_radius_m,
                          warm=previous_plan)
    if plan.ok: execute plan.trajectory (a formation.LeaderTrajectory) else hold.

MissionPlannerLoop wraps it for a whole mission (replan period, warm starts, migrations, late obstacles,
door narrowing, hold on failure); the in-process simulator and the daemon's planner service drive it.
"""

from swarmpilot.planning.loop import LoopStatus, LoopStep, Migration, MissionPlannerLoop
from swarmpilot.planning.params import PlannerParams
from swarmpilot.planning.planner import Planner
from swarmpilot.planning.types import LeaderState, Plan, PlannedTurn, PlanStatus

__all__ = [
    "LeaderState", "LoopStatus", "LoopStep", "Migration", "MissionPlannerLoop", "Plan", "PlanStatus",
    "PlannedTurn", "Planner", "PlannerParams",
]
