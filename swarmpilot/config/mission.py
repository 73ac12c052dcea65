"""Mission files (DESIGN 8): world + formation + start/target + planner overrides, checked for feasibility."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import Field, ValidationError

from swarmpilot.config.formation_file import formation_from_mapping
from swarmpilot.config.world import World, check_version, world_from_mapping
from swarmpilot.config.yamlio import display_path, load_yaml_mapping
from swarmpilot.errors import ConfigError
from swarmpilot.formation import FormationShape, spread_apart_xy, stack_layers, straight_slots_map_m
from swarmpilot.geometry import Sphere, box_distances_m, gjk_distance
from swarmpilot.planning.params import PlannerParams
from swarmpilot.schema import Float, Str, StrictModel, Vec3, first_error_line

# Headings tried when checking that the formation fits around the target (its final heading is free).
_TARGET_HEADINGS = 72
# Spawn points at least this far apart horizontally (2 radii + 0.1 m), m. Two vehicles climbing side by
# side 0.4 m apart drifted together to contact (0.30 m, corridor-10 in sim run, /tmp/srT4), but in
# corridor-10's 1.8 m the pairwise spread to 0.5-0.6 m scatters its ten spawn points up to 1.2-1.5 m from
# their slots (then flown across the others), against a 0.4 m grid at 0.4.
SPAWN_SPACING_M = 0.4
# between spawn points of slots at different heights: the lower one hovers while the other climbs past
# it, and a vehicle just up drifts 0.1-0.15 m (1 Hz fixes); at paper-4's 0.4 m rows vehicle 4 climbed
# past vehicle 2 at 0.29 m (the planner-kill drill)
SPAWN_CLIMB_SPACING_M = 0.6
SPAWN_CLIMB_DZ_M = 0.05  # slots whose heights differ by more than this count as climbing past
SPAWN_LAYER_GAP_M = 0.6  # between the spawn grids of stacked layers, along the start heading, m
SPAWN_WALL_CLEARANCE_M = 0.35  # a spawn point is not moved nearer a wall than this (centre to wall), m


class _Start(StrictModel):
    position_m: Vec3
    yaw_deg: Float = 0.0


class _Target(StrictModel):
    position_m: Vec3
    radius_m: Float = Field(gt=0.0)


class _GlobalFix(StrictModel):
    rate_hz: Float = Field(1.0, gt=0.0, le=100.0)
    sigma_m: Float = Field(0.05, gt=0.0)


class _Mission(StrictModel):
    version: int
    name: Str = Field(min_length=1)
    world: Str = Field(min_length=1)
    formation: Str = Field(min_length=1)
    start: _Start
    target: _Target
    sensing_range_m: Float = Field(2.0, gt=0.0)
    global_fix: _GlobalFix | None = None
    planner: PlannerParams = Field(default_factory=PlannerParams)


@dataclass(frozen=True)
class GlobalFix:
    """An occasional imprecise absolute fix (onboard map-based localization): rate, Hz; 1-sigma, m."""

    rate_hz: float
    sigma_m: float


@dataclass(frozen=True, eq=False)
class Mission:
    """A validated mission. Positions are in the map frame (ENU), m."""

    name: str
    path: Path | None
    world_path: Path
    formation_path: Path
    world: World
    formation: FormationShape
    start_pos_m: np.ndarray  # the virtual leader's start pose, in the air
    start_yaw_rad: float
    target_pos_m: np.ndarray
    target_radius_m: float
    sensing_range_m: float
    global_fix: GlobalFix | None
    planner: PlannerParams

    def start_slots_map_m(self) -> np.ndarray:
        """(n, 3) follower slots at the start pose (straight history behind the leader)."""
        return straight_slots_map_m(self.formation, self.start_pos_m, self.start_yaw_rad)

    def spawn_positions_map_m(self) -> np.ndarray:
        """(n, 3) where the vehicles stand before takeoff: landed (z = floor) under their slots, moved
        apart to SPAWN_SPACING_M where slots are stacked or close (paper-10's pairs share x, y: spawned
        on one spot, all ten collided at t = 0.05 s, /tmp/srY2). They climb where they stand and then
        fly to their slots."""
        spawn = self.start_slots_map_m().copy()
        top, floor = float(spawn[:, 2].max()), float(self.world.bounds.min_m[2])
        climb = [o.polytope for o in self.world.obstacles  # what a climb to the slots could touch
                 if o.polytope.aabb_min_m[2] < top and o.polytope.aabb_max_m[2] > floor]
        lo = np.array([p.aabb_min_m[:2] for p in climb]).reshape(-1, 2)
        hi = np.array([p.aabb_max_m[:2] for p in climb]).reshape(-1, 2)
        lo_b, hi_b = np.asarray(self.world.bounds.min_m[:2]), np.asarray(self.world.bounds.max_m[:2])

        def clearance(xy: np.ndarray) -> float:
            walls = float(min(np.min(xy - lo_b), np.min(hi_b - xy)))
            return min([walls, *box_distances_m(lo, hi, xy)])

        # Stacked slots (same x, y): upper layers spawn a formation length + SPAWN_LAYER_GAP_M ahead
        spawn[:, :2] = stack_layers(spawn, self.start_yaw_rad, SPAWN_LAYER_GAP_M)
        # moved apart, but never nearer a wall than SPAWN_WALL_CLEARANCE_M (or the slot's own clearance)
        dz = np.abs(spawn[:, 2][:, None] - spawn[:, 2][None, :])
        spacing = np.where(dz > SPAWN_CLIMB_DZ_M, SPAWN_CLIMB_SPACING_M, SPAWN_SPACING_M)
        spawn[:, :2] = spread_apart_xy(spawn[:, :2], spacing, self.start_yaw_rad,
                                       clearance_fn=clearance, min_clearance_m=SPAWN_WALL_CLEARANCE_M)
        spawn[:, 2] = self.world.bounds.min_m[2]
        return spawn


def _slot_problem(world: World, pos_m: np.ndarray, radius_m: float) -> str | None:
    """Why a vehicle of this radius cannot stand at pos_m, or None if it can."""
    if not world.bounds.contains(pos_m, margin_m=radius_m):
        return "is outside the world bounds"
    for ob in world.obstacles:
        if gjk_distance(Sphere(pos_m, radius_m), ob.polytope)[0] <= 0.0:
            return f"is inside obstacle {ob.id!r}"
    return None


def _point_problem(world: World, pos_m: np.ndarray) -> str | None:
    if not world.bounds.contains(pos_m):
        return "is outside the world bounds"
    for ob in world.obstacles:
        if bool(ob.polytope.contains(pos_m)):
            return f"is inside obstacle {ob.id!r}"
    return None


def _fmt(v: np.ndarray) -> str:
    return "(" + ", ".join(f"{x:.2f}" for x in v) + ")"


def _check_pose(world: World, shape: FormationShape, leader_m: np.ndarray, yaw_rad: float) -> str | None:
    why = _point_problem(world, leader_m)
    if why:
        return f"the leader point {_fmt(leader_m)} {why}"
    for slot, pos in zip(shape.followers, straight_slots_map_m(shape, leader_m, yaw_rad), strict=True):
        why = _slot_problem(world, pos, shape.vehicle_radius_m)
        if why:
            return f"follower {slot.id}'s slot at {_fmt(pos)} {why}"
    return None


def mission_from_mapping(data: dict[str, Any], name: str, path: Path) -> Mission:
    check_version(data, name)
    try:
        model = _Mission.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{name}: {first_error_line(exc)}") from None
    base = path.parent
    world_path = (base / model.world).resolve()
    formation_path = (base / model.formation).resolve()
    wp, wdata = load_yaml_mapping(world_path)
    world = world_from_mapping(wdata, display_path(world_path), wp)
    _, fdata = load_yaml_mapping(formation_path)
    shape = formation_from_mapping(fdata, display_path(formation_path))

    start = np.array(model.start.position_m, float)
    yaw = math.radians(model.start.yaw_deg)
    why = _check_pose(world, shape, start, yaw)
    if why:
        raise ConfigError(f"{name}: start: {why}")
    target = np.array(model.target.position_m, float)
    why = _point_problem(world, target)
    if why:
        raise ConfigError(f"{name}: target.position_m: the target {_fmt(target)} {why}")
    headings = np.linspace(0.0, 2 * math.pi, _TARGET_HEADINGS, endpoint=False)
    if all(_check_pose(world, shape, target, float(h)) for h in headings):
        raise ConfigError(
            f"{name}: target.position_m: the formation fits around {_fmt(target)} at no heading "
            "(a slot is inside an obstacle or outside the bounds)"
        )
    gf = model.global_fix
    mission = Mission(
        name=model.name,
        path=path,
        world_path=world_path,
        formation_path=formation_path,
        world=world,
        formation=shape,
        start_pos_m=start,
        start_yaw_rad=yaw,
        target_pos_m=target,
        target_radius_m=model.target.radius_m,
        sensing_range_m=model.sensing_range_m,
        global_fix=GlobalFix(gf.rate_hz, gf.sigma_m) if gf is not None else None,
        planner=model.planner,
    )
    # the spawn points (slots moved apart) must stand clear too: checked at the slots' height
    for slot, sp, pos in zip(shape.followers, mission.spawn_positions_map_m(), mission.start_slots_map_m(),
                             strict=True):
        why = _slot_problem(world, np.array([sp[0], sp[1], pos[2]]), shape.vehicle_radius_m)
        if why:
            raise ConfigError(f"{name}: start: follower {slot.id}'s spawn point {_fmt(sp[:2])} (moved "
                              f"{SPAWN_SPACING_M:g} m from stacked neighbours) {why}")
    return mission


def load_mission(path: str | os.PathLike[str]) -> Mission:
    """Load a mission with its world and formation (paths relative to the mission file).
    Raises ConfigError with one line naming the file, the field and the problem."""
    resolved, data = load_yaml_mapping(path)
    return mission_from_mapping(data, display_path(Path(path)), resolved)
