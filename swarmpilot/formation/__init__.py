"""Pure formation mathematics: shapes (p, q, h), leader path, follower states, migration."""

from swarmpilot.formation.follower import FollowerStates, advance_path, follower_desired_states
from swarmpilot.formation.mathutil import sinc_unnormalised
from swarmpilot.formation.migration import migrate, reframe_shape
from swarmpilot.formation.path import LeaderPath
from swarmpilot.formation.shape import (
    FollowerSlot,
    FormationError,
    FormationShape,
    check_singularity,
    follower_speed_factors,
    r_min_m,
    spread_apart_xy,
    stack_layers,
    straight_slots_map_m,
)
from swarmpilot.formation.trajectory import (
    LeaderSamples,
    LeaderSegment,
    LeaderState,
    LeaderTrajectory,
    brake_to_rest,
)

__all__ = [
    "brake_to_rest",
    "FollowerSlot",
    "FollowerStates",
    "FormationError",
    "FormationShape",
    "LeaderPath",
    "LeaderSamples",
    "LeaderSegment",
    "LeaderState",
    "LeaderTrajectory",
    "advance_path",
    "check_singularity",
    "follower_desired_states",
    "follower_speed_factors",
    "migrate",
    "r_min_m",
    "spread_apart_xy",
    "stack_layers",
    "reframe_shape",
    "sinc_unnormalised",
    "straight_slots_map_m",
]
