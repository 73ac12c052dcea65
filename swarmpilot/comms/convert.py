"""Conversions between messages and the pure types: trajectories and shapes (swarmpilot.formation),
missions and obstacles (swarmpilot.config)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from swarmpilot.comms.messages import (
    LeaderTrajectory,
    MigrationMsg,
    Mission,
    Obstacle,
    SegmentMsg,
    ShapeMsg,
    SlotMsg,
)
from swarmpilot.errors import InputError
from swarmpilot.formation import FollowerSlot, FormationShape, LeaderSegment
from swarmpilot.formation import LeaderTrajectory as FormationTrajectory


def shape_to_msg(shape: FormationShape, lateral_scale: float = 1.0) -> ShapeMsg:
    return ShapeMsg(followers=tuple(SlotMsg(f.id, f.p_m, f.q_m, f.h_m) for f in shape.followers),
                    lateral_scale=float(lateral_scale), vehicle_radius_m=shape.vehicle_radius_m,
                    name=shape.name[:64], min_separation_m=shape.min_separation_m)


def shape_from_msg(msg: ShapeMsg, scaled: bool = False) -> FormationShape:
    """The unscaled shape, or with scaled=True the one to fly now (every q times lateral_scale)."""
    shape = FormationShape(msg.name, msg.vehicle_radius_m,
                           tuple(FollowerSlot(f.id, f.p_m, f.q_m, f.h_m) for f in msg.followers),
                           msg.min_separation_m)
    return shape.scaled_lateral(msg.lateral_scale) if scaled and msg.lateral_scale != 1.0 else shape


def trajectory_from_msg(msg: LeaderTrajectory) -> FormationTrajectory:
    segs = tuple(LeaderSegment(s.duration_s, max(s.v_h_m_s, 0.0), s.v_v_m_s, s.omega_rad_s, s.alpha_rad)
                 for s in msg.segments)
    return FormationTrajectory(msg.t0_s, msg.start_pos_map_m, msg.start_heading_rad, segs,
                               msg.migration_radius_m)


def trajectory_to_msg(traj: FormationTrajectory, shape: FormationShape, *, epoch: int, seq: int,
                      planner_id: str, planner_priority: int, dt_s: float, lateral_scale: float = 1.0,
                      start_v_h_m_s: float | None = None) -> LeaderTrajectory:
    segs = tuple(SegmentMsg(s.duration_s, s.v_h_m_s, s.v_v_m_s, s.omega_rad_s, s.alpha_rad)
                 for s in traj.segments)
    t_knots = traj.knot_times_s
    migrations = tuple(MigrationMsg(j, float(t_knots[j]), s.alpha_rad)
                       for j, s in enumerate(traj.segments) if s.alpha_rad != 0.0)
    v0 = traj.segments[0].v_h_m_s if start_v_h_m_s is None and traj.segments else (start_v_h_m_s or 0.0)
    return LeaderTrajectory(epoch=epoch, seq=seq, planner_id=planner_id, planner_priority=planner_priority,
                            t0_s=traj.t0_s, start_pos_map_m=_v3(traj.start_pos_map_m),
                            start_heading_rad=traj.start_heading_rad, start_v_h_m_s=float(v0),
                            dt_s=dt_s, segments=segs, shape=shape_to_msg(shape, lateral_scale),
                            migration_radius_m=traj.migration_radius_m, migrations=migrations)


# --- missions and obstacles (swarmpilot.config) --------------------------------------------------
def obstacle_to_msg(ob: Any, origin: str, t_s: float, source: str = "map") -> Obstacle:
    """A config.world.Obstacle as an Obstacle message (a box stays a box, else its vertices)."""
    poly = ob.polytope
    if ob.kind == "box":
        return Obstacle(id=ob.id, source=source, origin=origin, t_s=t_s,  # type: ignore[arg-type]
                        box_min_m=_v3(poly.aabb_min_m), box_max_m=_v3(poly.aabb_max_m))
    return Obstacle(id=ob.id, source=source, origin=origin, t_s=t_s,  # type: ignore[arg-type]
                    vertices_m=tuple(_v3(v) for v in poly.vertices_m))


def obstacle_from_msg(msg: Obstacle) -> Any:
    """The config.world.Obstacle (convex polytope) an Obstacle message describes."""
    from swarmpilot.config.world import Obstacle as WorldObstacle
    from swarmpilot.geometry import ConvexPolytope

    if msg.vertices_m is not None:
        return WorldObstacle(msg.id, ConvexPolytope.from_vertices(np.array(msg.vertices_m, float)), False,
                             "polyhedron")
    lo, hi = msg.box_min_m, msg.box_max_m
    if lo is None or hi is None:  # Obstacle's own validation makes this unreachable
        raise InputError(f"obstacle {msg.id}: neither vertices nor a box")
    return WorldObstacle(msg.id, ConvexPolytope.from_box(lo, hi), False, "box")


def mission_to_msg(mission: Any, issuer: str, t_s: float) -> Mission:
    """A loaded config.Mission as the Mission message: known obstacles only (hidden ones are for the
    simulator to reveal), every numeric planner parameter (so all candidates plan alike)."""
    planner = {k: float(v) for k, v in mission.planner.model_dump().items()
               if isinstance(v, (int, float)) and not isinstance(v, bool)}
    return Mission(name=mission.name, issuer=issuer, t_s=t_s, start_pos_map_m=_v3(mission.start_pos_m),
                   start_yaw_rad=float(mission.start_yaw_rad), target_pos_map_m=_v3(mission.target_pos_m),
                   target_radius_m=float(mission.target_radius_m), shape=shape_to_msg(mission.formation),
                   world_ref=str(mission.world_path)[:1024], bounds_min_m=_v3(mission.world.bounds.min_m),
                   bounds_max_m=_v3(mission.world.bounds.max_m),
                   obstacles=tuple(obstacle_to_msg(o, issuer, t_s) for o in mission.world.known_obstacles),
                   sensing_range_m=float(mission.sensing_range_m), planner=planner)


def mission_from_msg(msg: Mission, extra_obstacles: Iterable[Obstacle] = ()) -> Any:
    """A config.Mission rebuilt from the message (what a planner candidate flies); `extra_obstacles`
    (the shared map now) are added, a later one replacing an obstacle of the same id. Raises
    ConfigError (one line) if the planner parameters are refused."""
    from pydantic import ValidationError

    from swarmpilot.config.mission import Mission as ConfigMission
    from swarmpilot.config.world import Bounds, World
    from swarmpilot.errors import ConfigError
    from swarmpilot.planning.params import PlannerParams
    from swarmpilot.schema import first_error_line

    obstacles = {o.id: o for o in msg.obstacles}
    for o in extra_obstacles:
        obstacles[o.id] = o
    world = World(Bounds(np.array(msg.bounds_min_m, float), np.array(msg.bounds_max_m, float)),
                  tuple(obstacle_from_msg(o) for o in obstacles.values()))
    fields = PlannerParams.model_fields
    params: dict[str, Any] = {}
    for k, v in msg.planner.items():
        if k not in fields:
            continue  # a newer ground station's parameter: the defaults of this version apply
        params[k] = int(v) if fields[k].annotation is int else float(v)
    try:
        planner = PlannerParams(**params)
    except ValidationError as exc:
        raise ConfigError(f"mission {msg.name}: planner.{first_error_line(exc)}") from None
    return ConfigMission(name=msg.name, path=None, world_path=Path(msg.world_ref), formation_path=Path(""),
                         world=world, formation=shape_from_msg(msg.shape),
                         start_pos_m=np.array(msg.start_pos_map_m, float), start_yaw_rad=msg.start_yaw_rad,
                         target_pos_m=np.array(msg.target_pos_map_m, float),
                         target_radius_m=msg.target_radius_m, sensing_range_m=msg.sensing_range_m,
                         global_fix=None, planner=planner)


def _v3(v: Any) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))
