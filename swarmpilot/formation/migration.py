"""Migrating virtual leader (DESIGN 4): re-place the leader on the followers' sphere, keep followers still."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from swarmpilot.formation.shape import FollowerSlot, FormationError, FormationShape, _finite


def _positions(follower_pos_map_m, ids: Sequence[int]) -> np.ndarray:
    pos = np.asarray(follower_pos_map_m, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] == 0:
        raise FormationError(f"follower positions must be an (n, 3) array, got shape {pos.shape}")
    if not np.all(np.isfinite(pos)):
        raise FormationError("follower positions must be finite")
    if len(ids) != pos.shape[0]:
        raise FormationError(f"{len(ids)} follower ids for {pos.shape[0]} positions")
    return pos


def reframe_shape(
    follower_pos_map_m,
    ids: Sequence[int],
    leader_pos_map_m,
    heading_rad: float,
    vehicle_radius_m: float,
    *,
    name: str = "migrated",
    min_separation_m: float | None = None,
) -> FormationShape:
    """The (p, q, h) that put the followers exactly where they are for a leader at this pose (straight).

    d = P_L - pos_i;  p_i = cos(psi) d_x + sin(psi) d_y;  q_i = sin(psi) d_x - cos(psi) d_y;
    h_i = z_i - z_L (DESIGN 4, the paper's sign typo fixed). Raises FormationError if some p_i <= 0.
    """
    pos = _positions(follower_pos_map_m, ids)
    lp = np.asarray(leader_pos_map_m, dtype=float).reshape(3)
    psi = _finite(heading_rad, "heading_rad")
    c, s = math.cos(psi), math.sin(psi)
    dx = lp[0] - pos[:, 0]
    dy = lp[1] - pos[:, 1]
    p = c * dx + s * dy
    q = s * dx - c * dy
    h = pos[:, 2] - lp[2]
    slots = tuple(
        FollowerSlot(int(i), float(pi), float(qi), float(hi))
        for i, pi, qi, hi in zip(ids, p, q, h, strict=True)
    )
    return FormationShape(name, vehicle_radius_m, slots, min_separation_m)


def migrate(
    follower_pos_map_m,
    ids: Sequence[int],
    leader_z_m: float,
    new_heading_rad: float,
    eps_m: float | None,
    vehicle_radius_m: float,
    *,
    name: str = "migrated",
    min_separation_m: float | None = None,
) -> tuple[np.ndarray, FormationShape]:
    """Place the virtual leader at C_xy + (R_f + eps) dir(psi), z unchanged; recompute (p, q, h).

    C, R_f: the minimum enclosing sphere of the followers' positions. eps_m None means the vehicle
    radius. Every p_i >= eps > 0 since the followers' horizontal offsets from C are at most R_f.
    The leader-to-C horizontal distance R_f + eps is the pivot radius of later turns
    (LeaderTrajectory.migration_radius_m).
    """
    from swarmpilot.geometry import min_enclosing_sphere

    pos = _positions(follower_pos_map_m, ids)
    z = _finite(leader_z_m, "leader_z_m")
    psi = _finite(new_heading_rad, "new_heading_rad")
    eps = _finite(vehicle_radius_m if eps_m is None else eps_m, "eps_m")
    if eps <= 0.0:
        raise FormationError(f"eps_m must be > 0 so that every p > 0, got {eps:g}")
    center, radius = min_enclosing_sphere(pos)
    center = np.asarray(center, dtype=float).reshape(3)
    reach = float(radius) + eps
    leader = np.array([center[0] + reach * math.cos(psi), center[1] + reach * math.sin(psi), z])
    shape = reframe_shape(
        pos, ids, leader, psi, vehicle_radius_m, name=name, min_separation_m=min_separation_m
    )
    return leader, shape
