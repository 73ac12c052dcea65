"""Pure formation mathematics: shapes (p, q, h), leader path, follower states, migration."""

from swarmpilot.formation.shape import (
    FollowerSlot,
    FormationError,
    FormationShape,
    check_singularity,
    follower_speed_factors,
    r_min_m,
    straight_slots_map_m,
)

__all__ = [
    "FollowerSlot",
    "FormationError",
    "FormationShape",
    "check_singularity",
    "follower_speed_factors",
    "r_min_m",
    "straight_slots_map_m",
]
