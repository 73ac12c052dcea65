"""Followers' desired states (position, velocity, acceleration, yaw) from the leader path (DESIGN 4)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmpilot.formation.mathutil import wrap_angles
from swarmpilot.formation.migration import reframe_shape
from swarmpilot.formation.path import LeaderPath
from swarmpilot.formation.shape import FormationShape
from swarmpilot.formation.trajectory import LeaderTrajectory


@dataclass(frozen=True, eq=False)
class FollowerStates:
    """Desired states, one row per follower in ``ids`` order; (..., n, 3) / (..., n) when vectorised in time.

    speed_factor is 1 - q_i * kappa(s_i): horizontal speed over the leader's, <= 0 means singular.
    """

    pos_map_m: np.ndarray
    vel_map_m_s: np.ndarray
    acc_map_m_s2: np.ndarray
    yaw_rad: np.ndarray
    yaw_rate_rad_s: np.ndarray | None = None
    speed_factor: np.ndarray | None = None
    ids: tuple[int, ...] = ()


def follower_desired_states(
    shape: FormationShape,
    path: LeaderPath,
    v_h_m_s=0.0,
    v_v_m_s=0.0,
    a_h_m_s2=0.0,
    a_v_m_s2=0.0,
    *,
    leader_arc_m=None,
    leader_z_m=None,
    fixed_yaw_rad=None,
    lateral_rate_m_s=None,
    lateral_acc_m_s2=None,
    curvature_window_m=None,
) -> FollowerStates:
    """Every follower's desired state, exactly DESIGN 4, with the exact time derivatives.

    s_i = s_L - p_i;  xy_i = P(s_i) + q_i * n(s_i);  z_i = z_L + h_i;  yaw_i = phi(s_i) (or fixed_yaw_rad)
    v_i = (1 - q_i k) v_h T + v_v e_z;   a_i = (1 - q_i k) (k v_h^2 n + a_h T) + a_v e_z
    with T, n the path's tangent and left normal and k its curvature at s_i (piecewise constant).

    The leader defaults to the path's latest sample (append the leader's pose now, then call): this
    serves a closed-loop simulator (append what the leader executed) and a daemon (``append_trajectory``
    of the latest LeaderTrajectory up to now; speeds from ``traj.state_at(now)``). ``leader_arc_m`` /
    ``leader_z_m`` and the leader rates may instead be arrays of shape (T,) (with ``path.arc_at_time``)
    to evaluate many times at once; outputs are then (T, n, 3) and (T, n).

    While the shape deforms (q_i scaled by lambda(t), DESIGN 5), pass dq_i/dt and d2q_i/dt2 as
    ``lateral_rate_m_s`` / ``lateral_acc_m_s2`` (broadcast to (..., n)); they add q' n to the velocity
    and q'' n - 2 q' k v_h T to the acceleration.

    ``curvature_window_m`` (w > 0) adds the rate of f over the arc s_i - w .. s_i + w to the tangential
    acceleration, v_h^2 (f(s_i + w) - f(s_i - w)) / 2w: k is piecewise constant, so a follower off the
    path's axis changes speed in a step where k does, and the central difference spreads that step's
    acceleration over the window (for a feed-forward; the exact velocity is unchanged).
    """
    s_l = np.asarray(path.end_arc_m if leader_arc_m is None else leader_arc_m, dtype=float)
    z_l = np.asarray(path.end_pos_map_m[2] if leader_z_m is None else leader_z_m, dtype=float)
    v_h = np.asarray(v_h_m_s, dtype=float)[..., None]
    v_v = np.asarray(v_v_m_s, dtype=float)[..., None]
    a_h = np.asarray(a_h_m_s2, dtype=float)[..., None]
    a_v = np.asarray(a_v_m_s2, dtype=float)[..., None]
    p, q, h = shape.p_m, shape.q_m, shape.h_m

    x, y, phi, kap = path._eval(s_l[..., None] - p)
    c, sn = np.cos(phi), np.sin(phi)
    f = 1.0 - q * kap
    lead = np.broadcast_shapes(x.shape, v_h.shape, v_v.shape, a_h.shape, a_v.shape, z_l[..., None].shape)

    pos = np.empty(lead + (3,))
    pos[..., 0] = x - q * sn
    pos[..., 1] = y + q * c
    pos[..., 2] = z_l[..., None] + h
    fv = f * v_h
    vel = np.empty_like(pos)
    vel[..., 0] = fv * c
    vel[..., 1] = fv * sn
    vel[..., 2] = v_v
    an = f * kap * v_h * v_h
    at = f * a_h
    if lateral_rate_m_s is not None or lateral_acc_m_s2 is not None:
        qd = np.asarray(0.0 if lateral_rate_m_s is None else lateral_rate_m_s, dtype=float)
        qdd = np.asarray(0.0 if lateral_acc_m_s2 is None else lateral_acc_m_s2, dtype=float)
        vel[..., 0] -= qd * sn
        vel[..., 1] += qd * c
        an = an + qdd
        at = at - 2.0 * qd * kap * v_h
    if curvature_window_m is not None and curvature_window_m > 0.0:
        w = float(curvature_window_m)
        kap_ahead = path._eval(s_l[..., None] - p + w)[3]
        kap_behind = path._eval(s_l[..., None] - p - w)[3]
        at = at - q * (kap_ahead - kap_behind) / (2.0 * w) * v_h * v_h
    acc = np.empty_like(pos)
    acc[..., 0] = at * c - an * sn
    acc[..., 1] = at * sn + an * c
    acc[..., 2] = a_v
    if fixed_yaw_rad is None:
        yaw = np.broadcast_to(wrap_angles(phi), lead).copy()
        yaw_rate = np.broadcast_to(kap * v_h, lead).copy()
    else:
        yaw = np.broadcast_to(wrap_angles(fixed_yaw_rad), lead).copy()
        yaw_rate = np.zeros(lead)
    return FollowerStates(pos, vel, acc, yaw, yaw_rate, np.broadcast_to(f, lead).copy(), shape.ids)


def advance_path(
    shape: FormationShape, path: LeaderPath, traj: LeaderTrajectory, t_s: float
) -> tuple[FormationShape, tuple[float, ...]]:
    """Append ``traj`` to ``path`` up to t_s, applying its migrations so that no follower moves.

    At each turn the followers' desired positions just before it are re-expressed in the new leader
    frame (``reframe_shape``) and the path is reset behind the turned leader. Returns the shape to use
    from now on and the migration times applied. For a daemon: call each tick with the latest
    trajectory, then ``follower_desired_states(shape, path, *traj.state_at(t_s)[2:4])``. Raises
    FormationError if a migration would put the leader behind a follower (p <= 0) or followers closer
    than the shape's minimum separation; the path then ends just before that turn.
    """
    applied: list[float] = []
    while (t_m := path.append_trajectory(traj, t_s)) is not None:
        pos = follower_desired_states(shape, path).pos_map_m
        st = traj.state_at(t_m)
        shape = reframe_shape(
            pos,
            shape.ids,
            st.pos_map_m,
            st.heading_rad,
            shape.vehicle_radius_m,
            name=shape.name,
            min_separation_m=shape.min_separation_m,
        )
        path.reset(st.pos_map_m, st.heading_rad, t_m)
        applied.append(t_m)
    return shape, tuple(applied)
