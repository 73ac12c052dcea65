"""Message types on the Zenoh bus: frozen msgspec Structs, validated when built and when decoded.

Each type carries SCHEMA_VERSION (checked in the envelope, see codec.py) and is encoded array-like
(fields by position, no names on the wire). Every float must be finite and in a plausible range;
a violation raises InputError (a ValueError) naming the field, so bad data is never published and
a bad sample is dropped by the decoder. Times `t_s` are wall-clock seconds since the Unix epoch
(the swarm's shared time base, see codec.py); positions are in the map frame (ENU), metres.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, Literal

import msgspec

from swarmpilot.comms.keys import (
    ALL_TARGET,
    MAX_PRIORITY,
    MAX_VEHICLE_ID,
    check_chunk,
    check_vehicle_id,
)
from swarmpilot.errors import InputError

Vec3 = tuple[float, float, float]

# Plausibility bounds (not flight limits): anything outside is corrupt data.
MAX_POS_M = 1.0e5
MAX_VEL_M_S = 100.0
MAX_ANGLE_RAD = 1.0e3  # unwrapped headings may exceed 2 pi
MAX_T_S = 1.0e11
MAX_EPOCH = 2**53
MAX_TEXT = 256
MAX_SEGMENTS = 1000  # ~46 kB encoded: fits the 64 kB default payload limit
STOPPED_V_H_M_S = 1e-9  # as swarmpilot.formation: solver noise around a stop

LIFECYCLE_STATES = ("configuration", "link", "preflight", "ready", "takeoff", "formation", "mission",
                    "hold", "landing", "landed", "fault")
COMMAND_KINDS = ("takeoff", "start", "hold", "land", "abort")
ACK_RESULTS = ("accepted", "rejected", "error")
OBSTACLE_SOURCES = ("map", "sensed", "operator")

# ---------------------------------------------------------------------------------------------
# field checks (raise InputError "field: problem")


def _num(name: str, x: float, lo: float, hi: float) -> None:
    if (type(x) is float or type(x) is int) and lo <= x <= hi:
        return  # the common case, without building names (NaN fails the comparison)
    if not isinstance(x, (int, float)) or isinstance(x, bool) or not math.isfinite(x):
        raise InputError(f"{name}: must be a finite number, got {x!r}")
    if not lo <= x <= hi:
        raise InputError(f"{name}: must be in [{lo}, {hi}], got {x!r}")


def _vec(name: str, v: tuple[float, ...], bound: float) -> None:
    # every element's name is built only when one fails: ten daemons decode ~180 states a second each
    if all((type(x) is float or type(x) is int) and -bound <= x <= bound for x in v):
        return
    for i, x in enumerate(v):
        _num(f"{name}[{i}]", x, -bound, bound)


def _int(name: str, x: int, lo: int, hi: int) -> None:
    if type(x) is not int or not lo <= x <= hi:
        raise InputError(f"{name}: must be an integer in [{lo}, {hi}], got {x!r}")


def _text(name: str, s: str, max_len: int = MAX_TEXT) -> None:
    if len(s) > max_len:
        raise InputError(f"{name}: longer than {max_len} characters")


def _one_of(name: str, s: str, allowed: tuple[str, ...]) -> None:
    if s not in allowed:
        raise InputError(f"{name}: must be one of {', '.join(allowed)}, got {s!r}")


def _time(name: str, t: float) -> None:
    _num(name, t, 0.0, MAX_T_S)


class _Msg(msgspec.Struct, frozen=True, array_like=True, forbid_unknown_fields=True):
    SCHEMA_VERSION: ClassVar[int] = 1
    KIND: ClassVar[str] = ""  # short type tag in the envelope

    def sender(self) -> str:
        """The node this message claims to come from (checked against the roster)."""
        raise NotImplementedError


# ---------------------------------------------------------------------------------------------
class VehicleState(_Msg, frozen=True):
    """One vehicle's estimate and status, published by its daemon at 10-50 Hz."""

    KIND: ClassVar[str] = "vs"

    id: int  # vehicle id (MAVLink system id), 1..65535
    t_s: float  # wall-clock time of the estimate
    pos_map_m: Vec3
    vel_map_m_s: Vec3
    yaw_rad: float
    pos_cov_m2: tuple[Vec3, Vec3, Vec3]  # 3x3 position covariance, row-major
    lifecycle: str  # one of LIFECYCLE_STATES
    mode: str  # autopilot flight mode as the bridge reports it, e.g. "OFFBOARD"
    armed: bool
    battery_v: float | None = None  # None: unknown
    battery_frac: float | None = None  # remaining charge 0..1, None: unknown
    health: tuple[str, ...] = ()  # active problems; empty = healthy
    leader_id: str = ""  # the planner whose trajectory this vehicle follows ("" = none yet)
    leader_epoch: int = 0  # that planner's epoch (0 = none); lets late candidates learn the epoch
    formation_error_m: float | None = None  # distance from the commanded slot, None if not flying

    def __post_init__(self) -> None:
        check_vehicle_id(self.id)
        _time("t_s", self.t_s)
        _vec("pos_map_m", self.pos_map_m, MAX_POS_M)
        _vec("vel_map_m_s", self.vel_map_m_s, MAX_VEL_M_S)
        _num("yaw_rad", self.yaw_rad, -MAX_ANGLE_RAD, MAX_ANGLE_RAD)
        for i, row in enumerate(self.pos_cov_m2):
            _vec(f"pos_cov_m2[{i}]", row, 1.0e6)
            if row[i] < 0:
                raise InputError(f"pos_cov_m2[{i}][{i}]: variance must be >= 0, got {row[i]!r}")
        _one_of("lifecycle", self.lifecycle, LIFECYCLE_STATES)
        _text("mode", self.mode, 32)
        if self.battery_v is not None:
            _num("battery_v", self.battery_v, 0.0, 100.0)
        if self.battery_frac is not None:
            _num("battery_frac", self.battery_frac, 0.0, 1.0)
        if len(self.health) > 32:
            raise InputError("health: more than 32 entries")
        for i, h in enumerate(self.health):
            _text(f"health[{i}]", h, 64)
        if self.leader_id:
            check_chunk(self.leader_id, "leader_id")
        _int("leader_epoch", self.leader_epoch, 0, MAX_EPOCH)
        if self.formation_error_m is not None:
            _num("formation_error_m", self.formation_error_m, 0.0, MAX_POS_M)

    def sender(self) -> str:
        return str(self.id)


# ---------------------------------------------------------------------------------------------
class SegmentMsg(msgspec.Struct, frozen=True, array_like=True, forbid_unknown_fields=True):
    """Constant leader inputs for one step: first the turn alpha (formation stopped), then the arc.

    Same rules as swarmpilot.formation.LeaderSegment: v_h >= 0, a turn only with v_h == 0."""

    duration_s: float
    v_h_m_s: float
    v_v_m_s: float
    omega_rad_s: float
    alpha_rad: float = 0.0

    def __post_init__(self) -> None:
        _num("duration_s", self.duration_s, 0.0, 600.0)
        _num("v_h_m_s", self.v_h_m_s, -STOPPED_V_H_M_S, MAX_VEL_M_S)
        _num("v_v_m_s", self.v_v_m_s, -MAX_VEL_M_S, MAX_VEL_M_S)
        _num("omega_rad_s", self.omega_rad_s, -100.0, 100.0)
        _num("alpha_rad", self.alpha_rad, -2 * math.pi, 2 * math.pi)
        if self.alpha_rad != 0.0 and abs(self.v_h_m_s) > STOPPED_V_H_M_S:
            raise InputError(f"alpha_rad: a turn needs v_h_m_s == 0, got {self.v_h_m_s!r}")


class SlotMsg(msgspec.Struct, frozen=True, array_like=True, forbid_unknown_fields=True):
    """A follower's curvilinear coordinates: p behind along the path, q left, h up (m)."""

    id: int
    p_m: float
    q_m: float
    h_m: float

    def __post_init__(self) -> None:
        check_vehicle_id(self.id)
        _num("p_m", self.p_m, 0.0, 1.0e3)
        if self.p_m <= 0.0:
            raise InputError(f"p_m: must be > 0 (behind the leader), got {self.p_m!r}")
        _num("q_m", self.q_m, -1.0e3, 1.0e3)
        _num("h_m", self.h_m, -1.0e3, 1.0e3)


class ShapeMsg(msgspec.Struct, frozen=True, array_like=True, forbid_unknown_fields=True):
    """Formation shape (swarmpilot.formation.FormationShape) and the lateral compression lambda
    currently applied to every q (DESIGN 5, deformable shape)."""

    followers: tuple[SlotMsg, ...]
    lateral_scale: float = 1.0
    vehicle_radius_m: float = 0.15
    name: str = ""
    min_separation_m: float | None = None  # None: 2 * vehicle_radius_m

    def __post_init__(self) -> None:
        if not 1 <= len(self.followers) <= 256:
            raise InputError(f"followers: must have 1..256 entries, got {len(self.followers)}")
        ids = [f.id for f in self.followers]
        if len(set(ids)) != len(ids):
            raise InputError("followers: duplicate follower id")
        _num("lateral_scale", self.lateral_scale, 0.0, 10.0)
        _num("vehicle_radius_m", self.vehicle_radius_m, 1.0e-3, 100.0)
        _text("name", self.name, 64)
        if self.min_separation_m is not None:
            _num("min_separation_m", self.min_separation_m, 0.0, 1.0e3)


class MigrationMsg(msgspec.Struct, frozen=True, array_like=True, forbid_unknown_fields=True):
    """A turning maneuver (virtual-leader migration, DESIGN 4) at the start of segment `segment`,
    at absolute time t_s; it repeats that segment's alpha for readers that only want the turns."""

    segment: int
    t_s: float
    alpha_rad: float

    def __post_init__(self) -> None:
        _int("segment", self.segment, 0, MAX_SEGMENTS - 1)
        _time("t_s", self.t_s)
        _num("alpha_rad", self.alpha_rad, -2 * math.pi, 2 * math.pi)


class LeaderTrajectory(_Msg, frozen=True):
    """The elected planner's virtual-leader plan: a function of absolute time from t0_s."""

    KIND: ClassVar[str] = "lt"

    epoch: int  # leadership term (election.py); followers reject older epochs
    seq: int  # increases with every publication within a term
    planner_id: str
    planner_priority: int  # lets followers break a same-epoch tie by (priority, id)
    t0_s: float  # wall-clock time at which the start state holds
    start_pos_map_m: Vec3
    start_heading_rad: float
    start_v_h_m_s: float
    dt_s: float  # nominal control step (segments may have other durations)
    segments: tuple[SegmentMsg, ...]
    shape: ShapeMsg  # the formation in the leader frame at t0
    migration_radius_m: float = 0.0  # a turn pivots the leader about the point this far behind it
    migrations: tuple[MigrationMsg, ...] = ()  # one per segment with alpha != 0, in order

    def __post_init__(self) -> None:
        _int("epoch", self.epoch, 1, MAX_EPOCH)
        _int("seq", self.seq, 0, MAX_EPOCH)
        check_chunk(self.planner_id, "planner_id")
        _int("planner_priority", self.planner_priority, 0, MAX_PRIORITY)
        _time("t0_s", self.t0_s)
        _vec("start_pos_map_m", self.start_pos_map_m, MAX_POS_M)
        _num("start_heading_rad", self.start_heading_rad, -MAX_ANGLE_RAD, MAX_ANGLE_RAD)
        _num("start_v_h_m_s", self.start_v_h_m_s, -MAX_VEL_M_S, MAX_VEL_M_S)
        _num("dt_s", self.dt_s, 1.0e-3, 60.0)
        if not 1 <= len(self.segments) <= MAX_SEGMENTS:
            raise InputError(f"segments: must have 1..{MAX_SEGMENTS} entries, got {len(self.segments)}")
        _num("migration_radius_m", self.migration_radius_m, 0.0, 1.0e3)
        turns = [j for j, sg in enumerate(self.segments) if sg.alpha_rad != 0.0]
        if [m.segment for m in self.migrations] != turns:
            raise InputError(f"migrations: must list the turning segments {turns}, "
                             f"got {[m.segment for m in self.migrations]}")
        for m in self.migrations:
            if m.alpha_rad != self.segments[m.segment].alpha_rad:
                raise InputError(f"migrations: alpha of segment {m.segment} differs from the segment's")

    def sender(self) -> str:
        return self.planner_id

    @property
    def duration_s(self) -> float:
        return sum(s.duration_s for s in self.segments)

    @property
    def t_end_s(self) -> float:
        return self.t0_s + self.duration_s

    def to_formation(self) -> Any:
        """The swarmpilot.formation.LeaderTrajectory this message describes (raises FormationError,
        an InputError, if the formation model refuses it)."""
        from swarmpilot.comms.convert import trajectory_from_msg

        return trajectory_from_msg(self)

    def formation_shape(self) -> Any:
        """The swarmpilot.formation.FormationShape to fly now (lateral scale applied)."""
        from swarmpilot.comms.convert import shape_from_msg

        return shape_from_msg(self.shape, scaled=True)

    @classmethod
    def from_formation(cls, traj: Any, shape: Any, *, epoch: int, seq: int, planner_id: str,
                       planner_priority: int, dt_s: float, lateral_scale: float = 1.0,
                       start_v_h_m_s: float | None = None) -> LeaderTrajectory:
        """Build the message from a formation LeaderTrajectory and the unscaled FormationShape."""
        from swarmpilot.comms.convert import trajectory_to_msg

        return trajectory_to_msg(traj, shape, epoch=epoch, seq=seq, planner_id=planner_id,
                                 planner_priority=planner_priority, dt_s=dt_s,
                                 lateral_scale=lateral_scale, start_v_h_m_s=start_v_h_m_s)


# ---------------------------------------------------------------------------------------------
class Obstacle(_Msg, frozen=True):
    """One convex obstacle on the shared map: an axis-aligned box or a vertex list (map frame, m).

    Published as a Zenoh PUT on map/obstacle/<id>; removal is a Zenoh DELETE on the same key with
    an ObstacleRemoval attachment. Later `t_s` wins when merging (last writer wins).
    """

    KIND: ClassVar[str] = "ob"

    id: str
    source: str  # one of OBSTACLE_SOURCES: from the mission's map, sensed by a vehicle, added by hand
    origin: str  # node id that published it
    t_s: float
    box_min_m: Vec3 | None = None
    box_max_m: Vec3 | None = None
    vertices_m: tuple[Vec3, ...] | None = None

    def __post_init__(self) -> None:
        check_chunk(self.id, "obstacle id")
        _one_of("source", self.source, OBSTACLE_SOURCES)
        check_chunk(self.origin, "origin")
        _time("t_s", self.t_s)
        is_box = self.box_min_m is not None or self.box_max_m is not None
        if is_box == (self.vertices_m is not None):
            raise InputError("obstacle: needs exactly one of box (min and max) or vertices")
        if is_box:
            if self.box_min_m is None or self.box_max_m is None:
                raise InputError("obstacle: a box needs both box_min_m and box_max_m")
            _vec("box_min_m", self.box_min_m, MAX_POS_M)
            _vec("box_max_m", self.box_max_m, MAX_POS_M)
            for axis, a, b in zip("xyz", self.box_min_m, self.box_max_m, strict=True):
                if not b > a:
                    raise InputError(f"box_max_m: must exceed box_min_m on axis {axis}")
        elif self.vertices_m is not None:
            if not 4 <= len(self.vertices_m) <= 1024:
                raise InputError(f"vertices_m: must have 4..1024 vertices, got {len(self.vertices_m)}")
            for i, v in enumerate(self.vertices_m):
                _vec(f"vertices_m[{i}]", v, MAX_POS_M)

    def sender(self) -> str:
        return self.origin

    def vertices_map_m(self) -> tuple[Vec3, ...]:
        """All vertices (the 8 corners for a box)."""
        if self.vertices_m is not None:
            return self.vertices_m
        lo, hi = self.box_min_m or (0.0, 0.0, 0.0), self.box_max_m or (0.0, 0.0, 0.0)
        return tuple((x, y, z) for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2]))


class ObstacleRemoval(_Msg, frozen=True):
    """Attachment of a map DELETE: who removed obstacle `id`, and when."""

    KIND: ClassVar[str] = "od"

    id: str
    origin: str
    t_s: float

    def __post_init__(self) -> None:
        check_chunk(self.id, "obstacle id")
        check_chunk(self.origin, "origin")
        _time("t_s", self.t_s)

    def sender(self) -> str:
        return self.origin


# ---------------------------------------------------------------------------------------------
class Mission(_Msg, frozen=True):
    """What the ground station asks the swarm to fly; the planner owns it once received."""

    KIND: ClassVar[str] = "mi"

    name: str
    issuer: str  # node id of the ground station
    t_s: float
    start_pos_map_m: Vec3  # the virtual leader's start pose, in the air
    start_yaw_rad: float
    target_pos_map_m: Vec3
    target_radius_m: float
    shape: ShapeMsg
    world_ref: str  # the world file as the ground station names it (informative)
    bounds_min_m: Vec3
    bounds_max_m: Vec3
    obstacles: tuple[Obstacle, ...] = ()  # the known map at mission start
    sensing_range_m: float = 0.0
    planner: dict[str, float] = {}  # planner overrides of the mission file (DESIGN 8), numeric

    def __post_init__(self) -> None:
        check_chunk(self.name, "mission name")
        check_chunk(self.issuer, "issuer")
        _time("t_s", self.t_s)
        _vec("start_pos_map_m", self.start_pos_map_m, MAX_POS_M)
        _num("start_yaw_rad", self.start_yaw_rad, -MAX_ANGLE_RAD, MAX_ANGLE_RAD)
        _vec("target_pos_map_m", self.target_pos_map_m, MAX_POS_M)
        _num("target_radius_m", self.target_radius_m, 1.0e-3, MAX_POS_M)
        _text("world_ref", self.world_ref, 1024)
        _vec("bounds_min_m", self.bounds_min_m, MAX_POS_M)
        _vec("bounds_max_m", self.bounds_max_m, MAX_POS_M)
        if any(not b > a for a, b in zip(self.bounds_min_m, self.bounds_max_m, strict=True)):
            raise InputError("bounds_max_m: must exceed bounds_min_m on every axis")
        if len(self.obstacles) > 10_000:
            raise InputError("obstacles: more than 10000 entries")
        _num("sensing_range_m", self.sensing_range_m, 0.0, MAX_POS_M)
        for k, v in self.planner.items():
            _text("planner key", k, 64)
            _num(f"planner.{k}", v, -1.0e9, 1.0e9)

    def sender(self) -> str:
        return self.issuer


# ---------------------------------------------------------------------------------------------
class Command(_Msg, frozen=True):
    """An operator command, sent as a Zenoh query on cmd/<target>; each vehicle replies a CommandAck."""

    KIND: ClassVar[str] = "cm"

    kind: Literal["takeoff", "start", "hold", "land", "abort"]
    target: str  # "all" or a vehicle id as text
    request_id: str  # unique per request; a vehicle treats a repeated id as the same request
    issuer: str
    t_s: float

    def __post_init__(self) -> None:
        _one_of("kind", self.kind, COMMAND_KINDS)
        if self.target != ALL_TARGET:
            if not self.target.isdigit() or not 1 <= int(self.target) <= MAX_VEHICLE_ID:
                raise InputError(f"target: must be 'all' or a vehicle id, got {self.target!r}")
        check_chunk(self.request_id, "request_id")
        check_chunk(self.issuer, "issuer")
        _time("t_s", self.t_s)

    def sender(self) -> str:
        return self.issuer


class CommandAck(_Msg, frozen=True):
    """A vehicle's answer to a Command: accepted (and being executed), rejected with a reason, error."""

    KIND: ClassVar[str] = "ca"

    request_id: str
    vehicle_id: int
    result: Literal["accepted", "rejected", "error"]
    reason: str
    lifecycle: str  # the vehicle's lifecycle state when it answered
    t_s: float

    def __post_init__(self) -> None:
        check_chunk(self.request_id, "request_id")
        check_vehicle_id(self.vehicle_id)
        _one_of("result", self.result, ACK_RESULTS)
        _text("reason", self.reason)
        _one_of("lifecycle", self.lifecycle, LIFECYCLE_STATES)
        _time("t_s", self.t_s)

    @property
    def accepted(self) -> bool:
        return self.result == "accepted"

    def sender(self) -> str:
        return str(self.vehicle_id)


# ---------------------------------------------------------------------------------------------
class EpochReport(_Msg, frozen=True):
    """A node's answer to election/epoch queries: the newest epoch it knows and whom it follows.

    A candidate taking the lead asks everyone first and starts above the maximum, so a term's
    epoch is higher than any epoch a reachable node has seen (the read half of a Paxos round)."""

    KIND: ClassVar[str] = "ep"

    node: str
    max_epoch: int
    leader_id: str  # "" if none
    leader_epoch: int

    def __post_init__(self) -> None:
        check_chunk(self.node, "node")
        _int("max_epoch", self.max_epoch, 0, MAX_EPOCH)
        if self.leader_id:
            check_chunk(self.leader_id, "leader_id")
        _int("leader_epoch", self.leader_epoch, 0, MAX_EPOCH)

    def sender(self) -> str:
        return self.node


MESSAGE_TYPES: tuple[type[_Msg], ...] = (VehicleState, LeaderTrajectory, Obstacle, ObstacleRemoval,
                                         Mission, Command, CommandAck, EpochReport)
