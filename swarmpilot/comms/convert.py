"""Conversions between the LeaderTrajectory/ShapeMsg messages and swarmpilot.formation's types."""

from __future__ import annotations

from swarmpilot.comms.messages import LeaderTrajectory, MigrationMsg, SegmentMsg, ShapeMsg, SlotMsg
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
                            t0_s=traj.t0_s, start_pos_map_m=tuple(traj.start_pos_map_m),
                            start_heading_rad=traj.start_heading_rad, start_v_h_m_s=float(v0),
                            dt_s=dt_s, segments=segs, shape=shape_to_msg(shape, lateral_scale),
                            migration_radius_m=traj.migration_radius_m, migrations=migrations)
