"""The follower's control law (no I/O): leader trajectory + own estimate + neighbours -> one setpoint.

Pure apart from the injected clock: the daemon feeds it accepted trajectories and neighbour states
and calls step() every tick; tests drive it with a fake clock.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarmpilot.comms.messages import LeaderTrajectory, Obstacle, VehicleState
from swarmpilot.errors import InputError
from swarmpilot.formation import (
    FormationShape,
    LeaderPath,
    advance_path,
    follower_desired_states,
    spread_apart_xy,
    stack_layers,
)
from swarmpilot.geometry import box_distances_m

HOLD_REASONS = ("no_trajectory", "stale", "ended", "leader_lost", "not_in_shape", "command")
# A neighbour state this uncertain (1-sigma, m) is no position: the safety filter ignores it.
MAX_NEIGHBOUR_SIGMA_M = 5.0
# The filter keeps at least two radii plus this (m): two radii is contact,
# which the corridor run reached (3D 0.30 m) with the filter never stepping in.
SAFETY_MARGIN_M = 0.05
# A neighbour's state is carried forward with its velocity by at most this (s); older is no better.
MAX_EXTRAPOLATION_S = 0.3
# A safety push-out does not take a command nearer an obstacle than this (m): the planner's default r_a.
WALL_CLEARANCE_M = 0.25


@dataclass(frozen=True)
class Estimate:
    """The vehicle's own state in the map frame."""

    t_s: float
    pos_map_m: tuple[float, float, float]
    vel_map_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    autopilot_t_s: float | None = None  # the autopilot's own time stamp of the estimate (time since boot)
    source: str = "autopilot"  # or "onboard_kf" (daemon/estimator.py)
    pos_cov_m2: tuple[tuple[float, float, float], ...] | None = None  # None: the autopilot gives none


@dataclass(frozen=True)
class Setpoint:
    """Map-frame (ENU) setpoint with feed-forward: what goes to the bridge's streamer."""

    pos_map_m: tuple[float, float, float]
    vel_map_m_s: tuple[float, float, float]
    acc_map_m_s2: tuple[float, float, float]
    yaw_rad: float

    @staticmethod
    def hold(pos_map_m, yaw_rad: float) -> Setpoint:
        p = tuple(float(v) for v in pos_map_m)
        return Setpoint(p, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), float(yaw_rad))  # type: ignore[arg-type]

    def as_dict(self) -> dict:
        return {"pos_map_m": list(self.pos_map_m), "vel_map_m_s": list(self.vel_map_m_s),
                "acc_map_m_s2": list(self.acc_map_m_s2), "yaw_rad": self.yaw_rad}


@dataclass(frozen=True)
class SafetyReport:
    active: bool = False
    nearest_id: int | None = None
    nearest_m: float | None = None


@dataclass(frozen=True)
class FollowerOutput:
    """One tick: the commanded setpoint, the curvilinear slot before the filter, why it holds."""

    cmd: Setpoint | None
    desired: Setpoint | None
    hold: str | None  # one of HOLD_REASONS, None when following
    leader_pos_map_m: tuple[float, float, float] | None = None
    leader_heading_rad: float | None = None
    leader_v_h_m_s: float | None = None
    safety: SafetyReport = field(default_factory=SafetyReport)
    formation_error_m: float | None = None
    t_s: float | None = None  # the time the slot was evaluated for


def _t3(a) -> tuple[float, float, float]:
    return (float(a[0]), float(a[1]), float(a[2]))


ACC_WINDOW_S = 0.25  # the leader's acceleration is differenced over this window, s
BLEND_TAU_S = 0.5  # the command's offset from the slot decays exponentially over its last part, s
BLEND_LEAD_MAX_S = 0.1  # a blend carries the last command on by its velocity for at most this, s


def ramp_toward(cur: np.ndarray, goal: np.ndarray, max_speed_m_s: float, tau_s: float, dt_s: float,
                snap_m: float) -> tuple[np.ndarray, np.ndarray]:
    """cur moved towards goal at max_speed_m_s, slowing over its last tau_s (an exponential tail), for
    dt_s: (new, its velocity). Reached in this step, or within snap_m: goal, at rest."""
    d = np.subtract(goal, cur)
    n = float(np.linalg.norm(d))
    speed = min(max_speed_m_s, n / tau_s)
    step = speed * dt_s
    if step >= n or n < snap_m:
        return np.array(goal, dtype=float), np.zeros(3)
    return cur + d * (step / n), d * (speed / n)


def same_motion_until(a: LeaderTrajectory, b: LeaderTrajectory, t_s: float) -> bool:
    """True if trajectories a and b move the leader (and the shape) identically up to time t_s: b is
    a republication of a, or a replan that changes only what comes after t_s. The segment running at
    t_s may be cut short in b (a replan starts mid-segment) as long as both still run it at t_s."""
    if (a.t0_s, a.start_pos_map_m, a.start_heading_rad, a.start_v_h_m_s, a.shape, a.migration_radius_m) != (
            b.t0_s, b.start_pos_map_m, b.start_heading_rad, b.start_v_h_m_s, b.shape, b.migration_radius_m):
        return False
    t = a.t0_s
    for sa, sb in zip(a.segments, b.segments, strict=False):
        if t >= t_s:
            return True
        if sa != sb:
            same_inputs = (sa.v_h_m_s, sa.v_v_m_s, sa.omega_rad_s, sa.alpha_rad) == (
                sb.v_h_m_s, sb.v_v_m_s, sb.omega_rad_s, sb.alpha_rad)
            return same_inputs and sa.alpha_rad == 0.0 and t + min(sa.duration_s, sb.duration_s) >= t_s
        t += sa.duration_s
    return t >= t_s or len(a.segments) == len(b.segments)


def _ahead(sp: Setpoint, lead_s: float) -> Setpoint:
    """The setpoint extrapolated lead_s ahead with its own velocity and acceleration."""
    if lead_s <= 0.0:
        return sp
    v, a = np.asarray(sp.vel_map_m_s, dtype=float), np.asarray(sp.acc_map_m_s2, dtype=float)
    return Setpoint(_t3(np.asarray(sp.pos_map_m) + v * lead_s + 0.5 * a * lead_s ** 2), _t3(v + a * lead_s),
                    sp.acc_map_m_s2, sp.yaw_rad)


def with_feed_forward(cmd: Setpoint, drag_1_s: float, acc_gain: float = 1.0) -> Setpoint:
    """The path's horizontal acceleration times acc_gain, plus the acceleration that cancels linear drag
    at the commanded velocity (drag / mass, 1/s).

    PX4's velocity loop learns drag only through its integrator (MPC_XY_VEL_I_ACC 0.4): with SIH's
    1 N/(m/s) per kg a vehicle told to fly 1 m/s with position and velocity feed-forward flew 0.5-0.75 m
    behind its setpoint for whole straights (/tmp/srJ9), enough to cut corners into walls. The same
    loop subtracts MPC_XY_VEL_D_ACC times the measured acceleration, so in a turn it delivers only
    1 / (1 + D) of the feed-forward; acc_gain = 1 + D gives it back (corner tracking errors of
    -0.13 s^2 x the lateral acceleration, outwards, /tmp/srD3)."""
    acc = np.array(cmd.acc_map_m_s2, dtype=float)
    acc[:2] *= acc_gain
    acc += np.multiply(cmd.vel_map_m_s, drag_1_s)
    return Setpoint(cmd.pos_map_m, cmd.vel_map_m_s, _t3(acc), cmd.yaw_rad)


# how far ahead the safety filter looks for a vehicle closing on a neighbour: about PX4's position-loop
# response (dead time + rise) at these gains, s
RESPONSE_LAG_S = 0.3
LAND_LAYER_MARGIN_M = 0.2  # extra wall clearance of a whole layer's landing spots, m
# ... or as much as its slot has, less this: a final heading 0.01 rad off a corridor's axis took 0.012 m
# from a spot 1.2 m behind a slot 0.40 m from the wall, and ten vehicles spread pairwise (/tmp/s15t_2)
LAND_LAYER_SLACK_M = 0.05
LAND_LAYER_GAP_M = 0.6  # between stacked layers' landing grids, along the final heading, m (as spawn's)


def _lead_time_s(own_pos_map_m, own_vel_map_m_s, cmd_pos_map_m: np.ndarray) -> float:
    """How long the vehicle takes to fly to its command at its present velocity (the command's lead
    along the motion over its speed), 0..RESPONSE_LAG_S; 0 without a position or while nearly still."""
    if own_pos_map_m is None or own_vel_map_m_s is None:
        return 0.0
    v = np.asarray(own_vel_map_m_s, dtype=float)
    v2 = float(v @ v)
    if v2 < 0.1 ** 2:
        return 0.0
    return min(max(float((cmd_pos_map_m - np.asarray(own_pos_map_m, dtype=float)) @ v) / v2, 0.0),
               RESPONSE_LAG_S)


class SafetyFilter:
    """Keeps the commanded position at least min_separation_m from every fresh neighbour: a command
    inside a neighbour's ball is pushed out radially and loses its velocity towards it (the
    acceleration feed-forward, the path's curvature, stays: without it a follower flies straight on
    out of a corner into the wall)."""

    def __init__(self, vehicle_id: int, min_separation_m: float, neighbour_timeout_s: float) -> None:
        if not (min_separation_m > 0 and math.isfinite(min_separation_m)):
            raise InputError(f"min_separation_m: must be > 0, got {min_separation_m!r}")
        self.vehicle_id = vehicle_id
        self.min_separation_m = float(min_separation_m)
        self.neighbour_timeout_s = float(neighbour_timeout_s)
        # id -> (received at, pos, vel, stamp: the state's time, no later than its arrival)
        self._neighbours: dict[int, tuple[float, np.ndarray, np.ndarray, float]] = {}
        self.interventions = 0
        self.wall_limited = 0  # push-outs shortened because they led towards an obstacle
        self.wall_clearance_m = WALL_CLEARANCE_M
        self._boxes = ObstacleBoxes.of(())
        self.map_revision = -1  # of the map the boxes were made from (the daemon's MapStore.revision)

    def set_obstacles(self, obstacles: Sequence[Obstacle], revision: int = -1) -> None:
        """The mapped obstacles push-outs must not lead towards (revision: of the map they came from)."""
        self._boxes = ObstacleBoxes.of(obstacles)
        self.map_revision = revision

    def _wall_clearance(self, pos: np.ndarray) -> float:
        return self._boxes.clearance_m(pos)

    def update(self, state: VehicleState, now_s: float) -> None:
        if state.id == self.vehicle_id:
            return
        sigma2 = max(state.pos_cov_m2[0][0], state.pos_cov_m2[1][1], state.pos_cov_m2[2][2])
        if "no_estimate" in state.health or sigma2 > MAX_NEIGHBOUR_SIGMA_M ** 2:
            self._neighbours.pop(state.id, None)
            return
        self._neighbours[state.id] = (now_s, np.array(state.pos_map_m, dtype=float),
                                      np.array(state.vel_map_m_s, dtype=float), min(float(state.t_s), now_s))

    def neighbours(self, now_s: float) -> dict[int, np.ndarray]:
        """Fresh neighbours' positions carried forward to now with their velocity (at most
        MAX_EXTRAPOLATION_S): states come at 10 Hz plus latency, and two followers closing at 0.5 m/s
        while the shape narrows were 0.05-0.1 m nearer than their last states said (/tmp/mainD7: a
        pair at 0.4 m spacing met at 0.306 m, contact at 0.30 m)."""
        return {i: p for i, (p, _v) in self._fresh(now_s).items()}

    def _fresh(self, now_s: float) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """Fresh neighbours: (position carried forward to now, velocity)."""
        return {i: (p + v * min(max(now_s - stamp, 0.0), MAX_EXTRAPOLATION_S), v)
                for i, (t, p, v, stamp) in self._neighbours.items() if now_s - t <= self.neighbour_timeout_s}

    def apply(self, sp: Setpoint, now_s: float, own_pos_map_m=None,
              own_vel_map_m_s=None) -> tuple[Setpoint, SafetyReport]:
        fresh = self._fresh(now_s)
        near = {i: p for i, (p, _v) in fresh.items()}
        if not near:
            return sp, SafetyReport()
        pos = np.array(sp.pos_map_m, dtype=float)
        vel = np.array(sp.vel_map_m_s, dtype=float)
        acc = np.array(sp.acc_map_m_s2, dtype=float)
        d_min = self.min_separation_m
        active = False
        # The command is where this vehicle will be once it has flown the lead it has over its own
        # position; the neighbours are compared where they will be by then (carried on by their
        # velocity for that long, at most RESPONSE_LAG_S). Against their present positions a formation
        # that lagged its slots by 0.09 m while accelerating had a follower's command 0.35 m from the
        # lagging one ahead (0.46 m apart in truth): it braked and the one behind met it at 0.30 m
        # (/tmp/s40t_1, s40t_2).
        lead_s = _lead_time_s(own_pos_map_m, own_vel_map_m_s, pos)
        ahead = {i: p + v * lead_s for i, (p, v) in fresh.items()} if lead_s > 0.0 else near
        # A few passes settle the push-outs from several neighbours (each pass is exact for one).
        for _ in range(3):
            moved = False
            for nid in sorted(ahead):
                p_n = ahead[nid]
                d = pos - p_n
                dist = float(np.linalg.norm(d))
                if dist >= d_min - 1e-9:
                    continue
                if dist < 1e-6:  # on top of it: push away along the own position, else +z
                    ref = None if own_pos_map_m is None else np.asarray(own_pos_map_m, dtype=float) - p_n
                    d = ref if ref is not None and np.linalg.norm(ref) > 1e-6 else np.array([0.0, 0.0, 1.0])
                    dist = float(np.linalg.norm(d))
                u = d / dist
                pos = p_n + u * d_min
                toward = float(vel @ u)  # velocity towards it dropped; the acceleration (the path's
                if toward < 0.0:          # curvature) kept, see _clip_path (/tmp/srM3)
                    vel -= toward * u
                moved = active = True
            if not moved:
                break
        if active and self._boxes.ids:
            pos = self._keep_off_walls(np.array(sp.pos_map_m, dtype=float), pos)
        if own_pos_map_m is not None:
            own_vel = None if own_vel_map_m_s is None else np.asarray(own_vel_map_m_s, dtype=float)
            drift = {i: v * lead_s for i, (_p, v) in fresh.items()} if lead_s > 0.0 else None
            pos, cut = self._clip_path(np.asarray(own_pos_map_m, dtype=float), pos, near, vel, acc,
                                       own_vel, {i: v for i, (_p, v) in fresh.items()}, drift)
            active = active or cut
        dists = {nid: float(np.linalg.norm(pos - p)) for nid, p in near.items()}
        nid = min(dists, key=dists.__getitem__)
        if active:
            self.interventions += 1
            sp = Setpoint(_t3(pos), _t3(vel), _t3(acc), sp.yaw_rad)
        return sp, SafetyReport(active, nid, dists[nid])


    def _keep_off_walls(self, orig: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """The push-out from orig to pos shortened so the command stays at least
        min(wall_clearance_m, orig's clearance) from every obstacle. A squeezed formation's outer
        follower pushed 0.17 m out by its neighbour in a corner flew into the wall (/tmp/srD1); a
        neighbour closer than the margin is not yet a collision, a wall at r_a soon is."""
        floor = min(self.wall_clearance_m, self._wall_clearance(orig))
        if self._wall_clearance(pos) >= floor:
            return pos
        # the largest fraction of the push that keeps the floor (each box's distance is convex along it)
        lo, hi = 0.0, 1.0
        for _ in range(20):
            mid = 0.5 * (lo + hi)
            if self._wall_clearance(orig + mid * (pos - orig)) >= floor:
                lo = mid
            else:
                hi = mid
        self.wall_limited += 1
        return orig + lo * (pos - orig)

    def _clip_path(self, own: np.ndarray, pos: np.ndarray, near: dict[int, np.ndarray],
                   vel: np.ndarray, acc: np.ndarray, own_vel: np.ndarray | None = None,
                   near_vel: dict[int, np.ndarray] | None = None,
                   drift: dict[int, np.ndarray] | None = None) -> tuple[np.ndarray, bool]:
        """Shorten the command where the straight path from the own position to it enters a
        neighbour's ball: a command far ahead (a lagging vehicle) may lie clear of every neighbour
        while the vehicle flies through one on its way there (the corridor run's rear follower).
        With the own velocity, a vehicle that will be inside a neighbour's ball within RESPONSE_LAG_S
        (both carried on by their velocities) counts as inside it now: the autopilot takes that long to
        act, and a follower overshooting its slot by 0.08 m at 0.18 m/s while the formation braked met
        its neighbour at 0.30 m with its command still 0.36 m away (/tmp/s10k). drift: how far each
        neighbour moves while this vehicle flies to its command; the path is tested relative to it."""
        d_min = self.min_separation_m
        cut = False
        for nid in sorted(near):
            seg = pos - own
            a = float(seg @ seg)
            if a < 1e-12:
                break
            w = own - near[nid]
            if own_vel is not None and float(w @ w) >= d_min ** 2:
                wf = w + (own_vel - (near_vel or {}).get(nid, np.zeros(3))) * RESPONSE_LAG_S
                if float(wf @ wf) < d_min ** 2 and float(wf @ wf) < float(w @ w):
                    w = wf  # closing: about to be too close
            if float(w @ w) < d_min ** 2:
                # already too close: no progress towards it, only sideways or away
                u = -w / max(float(np.linalg.norm(w)), 1e-9)
                toward = float(seg @ u)
                if toward > 0.0:
                    pos = pos - toward * u
                    for v in (vel, acc):
                        tv = float(v @ u)
                        if tv > 0.0:
                            v -= tv * u
                    cut = True
                # Nor a velocity towards it faster than it moves away, wherever the command is: the
                # autopilot flies the fed-forward velocity plus the position error, and a rear follower
                # 0.2 m past its slot while the formation braked, its command behind it, still flew on at
                # 0.25 m/s into the one ahead (/tmp/s13t_2).
                nv = (near_vel or {}).get(nid)
                v_away = max(0.0, float(nv @ u)) if nv is not None else 0.0
                tv = float(vel @ u)
                if tv > v_away:
                    vel -= (tv - v_away) * u
                    cut = True
                continue
            rel = seg - drift[nid] if drift is not None and nid in drift else seg
            a_rel = float(rel @ rel)
            if a_rel < 1e-12:
                continue  # it keeps its distance to this neighbour
            b = 2.0 * float(rel @ w)
            c = float(w @ w) - d_min ** 2
            disc = b * b - 4.0 * a_rel * c
            if disc <= 0.0:
                continue
            s_in = (-b - math.sqrt(disc)) / (2.0 * a_rel)  # where the path enters the ball, 0..1
            if not (0.0 <= s_in < 1.0):
                continue
            # The position is shortened and the velocity towards the neighbour dropped; the
            # acceleration feed-forward stays: dropping its part towards the neighbour removed the
            # centripetal acceleration of an outer follower in a corner (the chord to its command
            # passed the inner one) and it flew straight on into the wall (/tmp/srM2).
            pos = own + seg * max(0.0, s_in - 1e-6)
            u = (near[nid] - pos) / max(float(np.linalg.norm(near[nid] - pos)), 1e-9)
            toward = float(vel @ u)
            if toward > 0.0:
                vel -= toward * u
            cut = True
        return pos, cut


@dataclass(frozen=True)
class ObstacleBoxes:
    """Axis-aligned bounding boxes of mapped obstacles (conservative for any convex shape), m."""

    ids: tuple[str, ...]
    min_m: np.ndarray  # (k, 3)
    max_m: np.ndarray  # (k, 3)

    @classmethod
    def of(cls, obstacles: Sequence[Obstacle]) -> ObstacleBoxes:
        vs = [np.asarray(ob.vertices_map_m(), dtype=float) for ob in obstacles]
        lo = np.array([v.min(axis=0) for v in vs]).reshape(-1, 3)
        hi = np.array([v.max(axis=0) for v in vs]).reshape(-1, 3)
        return cls(tuple(ob.id for ob in obstacles), lo, hi)

    def column(self, top_z_m: float, floor_z_m: float = 0.0) -> ObstacleBoxes:
        """The boxes reaching into heights floor_z_m..top_z_m: what a vertical descent from top_z_m, or a
        climb to it, could touch."""
        keep = (self.min_m[:, 2] < top_z_m) & (self.max_m[:, 2] > floor_z_m)
        return ObstacleBoxes(tuple(i for i, k in zip(self.ids, keep, strict=True) if k), self.min_m[keep],
                             self.max_m[keep])

    def distances_m(self, point_m) -> np.ndarray:
        """(k,) distances to each box: 3D for a 3D point, horizontal (footprints) for an (x, y) one."""
        p = np.asarray(point_m, dtype=float)
        d = p.shape[-1]
        return box_distances_m(self.min_m[:, :d], self.max_m[:, :d], p)

    def clearance_m(self, point_m) -> float:
        """Distance to the nearest box, m (inf with none)."""
        return float(self.distances_m(point_m).min()) if self.ids else math.inf


def leash(sp: Setpoint, own_pos_map_m, max_lead_m: float) -> tuple[Setpoint, bool]:
    """Keep the commanded position within max_lead_m of the own position (0: off)."""
    if max_lead_m <= 0.0 or own_pos_map_m is None:
        return sp, False
    own = np.asarray(own_pos_map_m, dtype=float)
    d = np.subtract(sp.pos_map_m, own)
    n = float(np.linalg.norm(d))
    if n <= max_lead_m:
        return sp, False
    return Setpoint(_t3(own + d * (max_lead_m / n)), sp.vel_map_m_s, sp.acc_map_m_s2, sp.yaw_rad), True


class FollowerCore:
    """Curvilinear leader-follower setpoints for one vehicle (DESIGN 4) with hold and safety rules.

    set_trajectory() takes a LeaderTrajectory the election gate accepted; step(estimate, leader_lost)
    returns the setpoint to stream now. Hold (the last command, zero velocity) when no trajectory
    yet, none received for stale_after_s, the planner's token vanished, or this vehicle is not in
    the trajectory's shape. Past the trajectory's end the leader stands still at its end, so the
    follower converges on its final slot and the output reports hold='ended'.
    """

    def __init__(self, vehicle_id: int, *, stale_after_s: float = 1.0,
                 min_separation_m: float | None = None, neighbour_timeout_s: float = 1.0,
                 max_speed_m_s: float = 2.0, blend_rate_m_s: float = 0.5, max_lead_m: float = 0.0,
                 drag_ff_1_s: float = 0.0, acc_ff_gain: float = 1.0, lead_s: float = 0.0,
                 clock: Callable[[], float]) -> None:
        self.vehicle_id = vehicle_id
        self.stale_after_s = float(stale_after_s)
        self.max_speed_m_s = float(max_speed_m_s)
        self._clock = clock
        self._min_sep_cfg = min_separation_m
        self.safety = SafetyFilter(vehicle_id, min_separation_m or 0.3, neighbour_timeout_s)
        self.traj_msg: LeaderTrajectory | None = None
        self._traj = None  # formation.LeaderTrajectory
        self._shape: FormationShape | None = None
        self._path: LeaderPath | None = None
        self._received_s: float | None = None
        self.last_cmd: Setpoint | None = None
        self.counters: dict[str, int] = {"bad_trajectory": 0, "tick_error": 0, "holds": 0, "history_kept": 0,
                                         "leashed": 0}
        self._hold: str | None = None
        self.blend_rate_m_s = float(blend_rate_m_s)
        self.max_lead_m = float(max_lead_m)
        self.drag_ff_1_s = float(drag_ff_1_s)
        self.acc_ff_gain = float(acc_ff_gain)
        self.lead_s = float(lead_s)
        self._offset = np.zeros(3)  # command - slot, decaying at blend_rate_m_s
        self._following = False
        self._switched = False  # a new trajectory since the last step
        self._continuous = True  # every switch since the last step kept the motion up to that step
        self._last_step_s: float | None = None

    # inputs ------------------------------------------------------------------------------------
    def _same_history(self, msg: LeaderTrajectory) -> bool:
        """True if `msg` describes the same leader motion as the current trajectory up to where the
        path has been built (a republication, or a replan that changes only the future)."""
        old, path = self.traj_msg, self._path
        if old is None or path is None or len(path) == 0:
            return False
        return same_motion_until(old, msg, path.end_t_s)

    def set_trajectory(self, msg: LeaderTrajectory) -> bool:
        """Adopt a gate-accepted trajectory; False (and counted) if the formation model refuses it.
        The leader path is rebuilt from the trajectory's start unless the history so far is unchanged
        (rebuilding a long plan costs tens of ms; republications and most replans keep the history)."""
        try:
            same = self._same_history(msg)
            old = self.traj_msg
            republished = same and old is not None and self._traj is not None and old.segments == msg.segments
            traj = self._traj if republished else msg.to_formation()
            if same:
                self.counters["history_kept"] += 1
                shape, path = self._shape, self._path
            else:
                shape = msg.formation_shape()
                path = LeaderPath()
                shape, _ = advance_path(shape, path, traj, self._clock())
        except (InputError, ValueError, IndexError):
            self.counters["bad_trajectory"] += 1
            return False
        self._continuous = same and (self._continuous or not self._switched)
        self.traj_msg, self._traj, self._shape, self._path = msg, traj, shape, path
        self._received_s = self._clock()
        self._switched = True
        if self._min_sep_cfg is None and shape is not None:
            # the shape's own value defaults to two radii (contact): keep a margin above that
            sep = max(shape.min_separation_m or 0.0, 2.0 * shape.vehicle_radius_m + SAFETY_MARGIN_M)
            self.safety.min_separation_m = float(sep)
        return True

    def update_neighbour(self, state: VehicleState) -> None:
        self.safety.update(state, self._clock())

    @property
    def trajectory_age_s(self) -> float | None:
        return None if self._received_s is None else self._clock() - self._received_s

    @property
    def shape(self) -> FormationShape | None:
        return self._shape

    def hold_reason(self, leader_lost: bool) -> str | None:
        if self._traj is None:
            return "no_trajectory"
        if leader_lost:
            return "leader_lost"
        age = self.trajectory_age_s
        if age is not None and age > self.stale_after_s:
            return "stale"
        return None

    # control -----------------------------------------------------------------------------------
    def desired_now(self, now: float | None = None) -> tuple[Setpoint, tuple] | None:
        """This vehicle's curvilinear slot now (and the leader state), None if not in the shape."""
        if self._traj is None or self._path is None or self._shape is None:
            return None
        now = self._clock() if now is None else now
        shape, _ = advance_path(self._shape, self._path, self._traj, now)
        self._shape = shape
        if self.vehicle_id not in shape.ids:
            return None
        st = self._traj.state_at(now)
        # The leader's inputs are constant per segment, so its acceleration is the speed change across
        # a segment boundary: central difference over ACC_WINDOW_S (feed-forward of the braking into a
        # corner, without which the outer followers overshot outward, /tmp/srK6).
        h = 0.5 * ACC_WINDOW_S
        ahead, behind = self._traj.state_at(now + h), self._traj.state_at(now - h)
        a_h = (ahead.v_h_m_s - behind.v_h_m_s) / ACC_WINDOW_S
        a_v = (ahead.v_v_m_s - behind.v_v_m_s) / ACC_WINDOW_S
        # The same window for the speed steps of followers off the path's axis where its curvature
        # steps: a rear follower at q = -0.5 whose slot braked from 0.6 to 0.37 m/s in one step at a
        # corner overshot it by 0.19 m towards the one ahead (/tmp/s32t_2, 0.308 m; contact at 0.30 m).
        w_m = h * abs(st.v_h_m_s)
        des = follower_desired_states(shape, self._path, st.v_h_m_s, st.v_v_m_s, a_h, a_v,
                                      curvature_window_m=w_m if w_m > 1e-4 else None)
        k = shape.index_of(self.vehicle_id)
        vel = np.array(des.vel_map_m_s[k], dtype=float)
        acc = np.array(des.acc_map_m_s2[k], dtype=float)
        speed = float(np.linalg.norm(vel))
        if speed > self.max_speed_m_s:
            vel *= self.max_speed_m_s / speed
        sp = Setpoint(_t3(des.pos_map_m[k]), _t3(vel), _t3(acc), float(des.yaw_rad[k]))
        return sp, (st.pos_map_m, st.heading_rad, st.v_h_m_s)

    def step(self, estimate: Estimate | None, leader_lost: bool = False,
             hold_at: Setpoint | None = None) -> FollowerOutput:
        """The setpoint for now. hold_at: where to hold when there is nothing to follow yet (the slot)."""
        now = self._clock()
        own = estimate.pos_map_m if estimate is not None else None
        reason = self.hold_reason(leader_lost)
        desired = None
        leader = None
        if self._traj is not None:
            try:
                got = self.desired_now(now)
            except (InputError, ValueError, FloatingPointError):
                self.counters["tick_error"] += 1
                got = None
            if got is None:
                reason = reason or "not_in_shape"
            else:
                desired, leader = got
        if reason is None and self._traj is not None and now > self._traj.end_time_s:
            reason = "ended"
        dt = 0.0 if self._last_step_s is None else max(0.0, now - self._last_step_s)
        self._last_step_s = now
        if reason is None or (reason == "ended" and desired is not None):
            cmd = self._blend(_ahead(desired, self.lead_s), dt) if desired is not None else None
            self._following = True
        else:
            self._following = False
            self._offset[:] = 0.0
            base = self.last_cmd if self.last_cmd is not None else hold_at
            if base is None and estimate is not None:
                base = Setpoint.hold(estimate.pos_map_m, estimate.yaw_rad)
            cmd = Setpoint.hold(base.pos_map_m, base.yaw_rad) if base is not None else None
        if reason is not None and self._hold is None:
            self.counters["holds"] += 1
        self._hold = reason
        report = SafetyReport()
        if cmd is not None:
            if reason is None or reason == "ended":
                cmd, leashed = leash(cmd, own, self.max_lead_m)
                self.counters["leashed"] += int(leashed)
            cmd, report = self.safety.apply(cmd, now, own,
                                            estimate.vel_map_m_s if estimate is not None else None)
            self.last_cmd = cmd
            if (self.drag_ff_1_s > 0.0 or self.acc_ff_gain != 1.0) and reason in (None, "ended"):
                cmd = with_feed_forward(cmd, self.drag_ff_1_s, self.acc_ff_gain)
        err = None
        if estimate is not None and desired is not None:
            err = float(np.linalg.norm(np.subtract(estimate.pos_map_m, desired.pos_map_m)))
        return FollowerOutput(cmd, desired, reason,
                              _t3(leader[0]) if leader else None,
                              float(leader[1]) if leader else None,
                              float(leader[2]) if leader else None, report, err, now)

    def _blend(self, desired: Setpoint, dt: float) -> Setpoint:
        """Continuity of the command: where it would jump (a replan that moved the slot, a changed
        lateral scale, leaving a hold), the jump becomes an offset that decays at blend_rate_m_s, with
        its rate fed forward. The slot itself (`desired`, the formation error's reference) is untouched."""
        if self.blend_rate_m_s <= 0.0:
            return desired
        switched = self._switched and not (self._continuous and self._following)
        # A receding-horizon replan (or a republication) that keeps the motion up to the last step is
        # continuous: the offset is not measured again. Measured against the last command carried on
        # for BLEND_LEAD_MAX_S, every replan after a 0.2-0.3 s loop gap at 0.6 m/s left a fresh 0.06 m
        # offset whose closing rate (0.12 m/s) was fed forward, and a rear follower ran 0.2 m ahead of
        # its slot into the one ahead (/tmp/s23t_1, 0.307 m; contact at 0.30 m).
        if (switched or not self._following) and self.last_cmd is not None:
            # where the last command was heading by now, against the new slot; carried on for at most
            # BLEND_LEAD_MAX_S: after a 0.5 s loop stall at the formation's stop the last command's
            # 0.5 m/s put the blended command 0.2 m past the stopped slot, and the rear follower
            # overshot 0.24 m into the one ahead (/tmp/s19t_2)
            ahead = np.add(self.last_cmd.pos_map_m,
                           np.multiply(self.last_cmd.vel_map_m_s, min(dt, BLEND_LEAD_MAX_S)))
            jump = np.subtract(ahead, desired.pos_map_m)
            self._offset = jump if 0.01 < float(np.linalg.norm(jump)) < 5.0 else np.zeros(3)
            dt = 0.0  # the offset is measured now: it starts decaying from here
        self._switched = False
        if float(np.linalg.norm(self._offset)) <= 1e-9:
            return desired
        # The offset closes at blend_rate_m_s, slowing down over its last BLEND_TAU_S (an exponential
        # tail): cut off at full rate, the command's velocity stopped dead and the vehicles overshot
        # a 0.18 m lateral step by 0.1 m into their neighbours (/tmp/srK3).
        self._offset, rate = ramp_toward(self._offset, np.zeros(3), self.blend_rate_m_s, BLEND_TAU_S, dt,
                                         0.005)
        if not self._offset.any():
            return desired
        return Setpoint(_t3(np.add(desired.pos_map_m, self._offset)), _t3(np.add(desired.vel_map_m_s, rate)),
                        desired.acc_map_m_s2, desired.yaw_rad)

    def landing_offset(self, spacing_m: float, obstacles: Sequence[Obstacle] = (),
                       wall_clearance_m: float = 0.0) -> np.ndarray:
        """Horizontal move from this vehicle's final slot to its landing spot, so that no two landing
        spots are closer than spacing_m: each close pair moves apart by half the deficit (every daemon
        computes the same from the same trajectory). Stacked slots that hover safely apart in height
        can stand 0.33 m apart horizontally after a corner; landed side by side, a neighbour descending
        on PX4's own drifting LAND hold touched the other (/tmp/srQ1, srQ2). No spot is moved nearer
        than wall_clearance_m (or its slot's clearance, if less) to an obstacle in its descent column."""
        return landing_offset_of(self.vehicle_id, self._shape, self._path, spacing_m, obstacles,
                                 wall_clearance_m)

    def reset_hold(self, sp: Setpoint) -> None:
        """Make `sp` the position to hold from (after takeoff, or a commanded hold)."""
        self.last_cmd = sp


def landing_offset_of(vehicle_id: int, shape: FormationShape | None, path: LeaderPath | None,
                      spacing_m: float, obstacles: Sequence[Obstacle] = (), wall_clearance_m: float = 0.0,
                      bounds_m: tuple[Any, Any] | None = None) -> np.ndarray:
    """FollowerCore.landing_offset for a given shape and path: pure, so the daemon can run it off its
    loop (ten daemons spreading ten landing spots at once stalled their setpoint streams, /tmp/s10p).

    Stacked slots first land as they were spawned: the upper layers fly a formation length +
    LAND_LAYER_GAP_M back along the final heading (formation.stack_layers), or as far ahead, when every
    such spot is clear (walls and bounds_m (min, max) by wall_clearance_m + LAND_LAYER_MARGIN_M);
    spread pairwise only, paper-10's ten spots in a 1.8 m corridor moved up to 0.8 m sideways through
    each other and two vehicles met (/tmp/s10q)."""
    push = np.zeros(3)
    if shape is None or path is None or vehicle_id not in shape.ids:
        return push
    slots = np.asarray(follower_desired_states(shape, path, 0.0, 0.0).pos_map_m, dtype=float)
    boxes = ObstacleBoxes.of(obstacles).column(float(slots[:, 2].max()))
    heading = float(path.end_heading_rad)

    lo_b, hi_b = (None, None) if bounds_m is None else (np.asarray(bounds_m[0], float)[:2],
                                                         np.asarray(bounds_m[1], float)[:2])

    def clearance(xy: np.ndarray) -> float:  # inf with no boxes and no bounds: nothing limits a spot
        c = boxes.clearance_m(xy)
        return c if lo_b is None else min(c, float(np.min(xy - lo_b)), float(np.min(hi_b - xy)))

    start = slots[:, :2]
    # behind (where the formation came from, so flown through), else ahead; a moving layer's safety
    # push-outs act on its leading vehicles, so its spots keep LAND_LAYER_MARGIN_M more (ahead, 0.49 m
    # from corridor-10's end wall, vehicle 3 was pushed on into it, /tmp/s14t_1)
    for direction in (heading + math.pi, heading):
        layered = stack_layers(slots, direction, LAND_LAYER_GAP_M)
        moved = np.linalg.norm(layered - start, axis=1) > 1e-9
        if moved.any() and all(clearance(layered[k]) >= min(wall_clearance_m + LAND_LAYER_MARGIN_M,
                                                             clearance(start[k]) - LAND_LAYER_SLACK_M)
                               for k in np.flatnonzero(moved)):
            start = layered
            break
    # stacked slots left in place separate along the final heading
    spots = spread_apart_xy(start, spacing_m, heading, clearance_fn=clearance,
                            min_clearance_m=wall_clearance_m)
    k = shape.index_of(vehicle_id)
    push[:2] = spots[k] - slots[k, :2]
    return push
