"""The daemon's onboard estimator: bridge telemetry -> swarmpilot.estimation's filter -> map estimate.

Threads: the bridge's receive thread only queues samples (telemetry callbacks); the daemon's main loop
calls process() every tick, which converts them and runs the filter, so the filter has one owner.
Time line: the autopilot's own stamps (time since boot), which do not jitter with the loaded receive
thread; wall-clock inputs (neighbour broadcasts, fixes) are mapped onto it with the measured offset.
The filter runs in a floor frame (floor at z = 0, as its range model assumes): map minus (0, 0, floor_z).
"""

from __future__ import annotations

import math
import threading
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarmpilot.estimation import (
    FilterParams,
    FlowSample,
    GlobalFix,
    ImuSample,
    NeighbourEstimate,
    NeighbourObservation,
    RangeSample,
    VehicleFilter,
)

DOWNWARD = 25  # MAV_SENSOR_ROTATION_PITCH_270
MAX_ATTITUDE_AGE_S = 0.1  # an IMU sample needs an attitude this fresh (ATTITUDE streams at 50-100 Hz)
OFFSET_WINDOW = 50  # IMU samples over which the smallest wall-minus-boot offset is the clock offset

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class KfEstimate:
    """The filter's state in the map frame. t_s: daemon (wall) time of the estimate; t_boot_s: the same
    instant on the autopilot's clock (the filter's time line)."""

    t_s: float
    t_boot_s: float
    pos_map_m: Vec3
    vel_map_m_s: Vec3
    pos_cov_m2: tuple[Vec3, Vec3, Vec3]
    vel_var_m2_s2: Vec3
    accel_bias_flu_m_s2: Vec3
    flow_scale_error: float

    def as_dict(self) -> dict[str, Any]:
        return {"pos_map_m": self.pos_map_m, "vel_map_m_s": self.vel_map_m_s, "pos_cov_m2": self.pos_cov_m2,
                "vel_var_m2_s2": self.vel_var_m2_s2, "accel_bias_flu_m_s2": self.accel_bias_flu_m_s2,
                "flow_scale_error": self.flow_scale_error, "t_boot_s": self.t_boot_s}


def q_map_flu_from_ned_euler(roll_rad: float, pitch_rad: float, yaw_ned_rad: float,
                             local_yaw_in_map_rad: float = 0.0) -> tuple[float, float, float, float]:
    """The autopilot's NED/FRD Euler attitude as q(body FLU -> map), scalar math (50 Hz in the loop; the
    array helpers of geometry.frames cost several times more). NED/FRD -> ENU/FLU keeps the roll, negates
    the pitch and turns the yaw into pi/2 - yaw (= geometry.frames.quat_enu_flu_from_ned_frd, tested)."""
    r, p = 0.5 * roll_rad, -0.5 * pitch_rad
    y = 0.5 * (math.pi / 2 - yaw_ned_rad + local_yaw_in_map_rad)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def _t3(v: Any) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


def _finite(*vals: Any) -> bool:
    try:
        return bool(np.isfinite(np.asarray(vals, dtype=float)).all())
    except (TypeError, ValueError):
        return False


class OnboardEstimator:
    """swarmpilot.estimation.VehicleFilter fed from a firmware_bridge TelemetryStore. Constructing does no
    I/O; attach(telemetry) subscribes, process(on_ground) runs the filter (main loop), estimate() reads.

    frame: the bridge's MapLocalFrame (local yaw in the map rotates the attitude); clock: the daemon's
    clock (wall); rest_pos_map_m: where the vehicle stands before the first flight (its spawn point)."""

    def __init__(self, frame: Any, *, clock: Callable[[], float], rest_pos_map_m: Any = None,
                 params: FilterParams | None = None, max_queue: int = 2048, max_per_call: int = 60,
                 init_sigma_m: float = 0.05) -> None:
        self.frame = frame
        self.clock = clock
        self.params = params or FilterParams()
        self.filter = VehicleFilter(self.params)
        rest = frame.origin_map_m if rest_pos_map_m is None else rest_pos_map_m
        self.floor_z_m = float(rest[2])
        self._rest_xy = (float(rest[0]), float(rest[1]))
        self._init_sigma_m = init_sigma_m
        self._local_yaw = float(frame.local_yaw_in_map_rad)
        self._q: deque[tuple[str, Any, Any]] = deque()
        self._max_queue = max_queue
        self._max_per_call = max_per_call  # samples per process(): ~0.7 s of telemetry
        self._lock = threading.Lock()
        self._offsets: deque[float] = deque(maxlen=OFFSET_WINDOW)
        self._latest_boot_s = -math.inf
        self._tel: Any = None
        self._unsubs: list[Callable[[], None]] = []
        self.counters: Counter[str] = Counter()
        self._last: KfEstimate | None = None

    # receive thread: queue only -------------------------------------------------------------------
    def attach(self, telemetry: Any) -> None:
        from firmware_bridge.telemetry import Imu, OpticalFlow, Rangefinder

        self._tel = telemetry
        self._unsubs = [telemetry.subscribe(Imu, self.on_imu), telemetry.subscribe(OpticalFlow, self.on_flow),
                        telemetry.subscribe(Rangefinder, self.on_range)]

    def detach(self) -> None:
        for u in self._unsubs:
            u()
        self._unsubs = []

    def _push(self, kind: str, sample: Any, extra: Any = None) -> None:
        with self._lock:
            if len(self._q) >= self._max_queue:
                self._q.popleft()  # the oldest is the least useful (and past the filter's window anyway)
                self.counters["kf_queue_overflow"] += 1
            self._q.append((kind, sample, extra))

    def on_imu(self, imu: Any) -> None:
        from firmware_bridge.telemetry import Attitude

        att = self._tel.latest(Attitude) if self._tel is not None else None
        self._push("imu", imu, (att, self.clock()))

    def on_flow(self, fl: Any) -> None:
        self._push("flow", fl)

    def on_range(self, r: Any) -> None:
        self._push("range", r)

    # clock ------------------------------------------------------------------------------------------
    @property
    def boot_offset_s(self) -> float | None:
        """wall - autopilot boot time (the smallest of the recent IMU samples: least receive delay)."""
        return min(self._offsets) if self._offsets else None

    def wall_to_boot(self, t_wall_s: float) -> float | None:
        off = self.boot_offset_s
        return None if off is None else t_wall_s - off

    # main loop --------------------------------------------------------------------------------------
    def process(self, on_ground: bool) -> KfEstimate | None:
        """Run every queued sample through the filter. On the ground the filter is held at the rest
        position (re-initialized each call: flow and range do not work below their minimum height, and an
        IMU-only filter would drift while the vehicle stands)."""
        with self._lock:  # bounded work per call: a backlog (a stalled loop) never makes one tick long
            n = min(len(self._q), self._max_per_call)
            items = [self._q.popleft() for _ in range(n)]
            if self._q:
                self.counters["kf_deferred"] += len(self._q)
        for kind, sample, extra in items:
            try:
                self._feed(kind, sample, extra, on_ground)
            except Exception:  # a bug guard: one bad sample must never stop the daemon's loop
                self.counters["kf_error"] += 1
        if on_ground and math.isfinite(self._latest_boot_s):
            self._hold_at_rest(self._latest_boot_s)
        self._last = self._read()
        return self._last

    def start_from(self, pos_map_m: Any, sigma_m: float = 0.3) -> bool:
        """Initialize an uninitialized filter in flight (a daemon restarted while airborne) from another
        estimate (the autopilot's). False until the first IMU sample gave the time line."""
        if self.filter.initialized or not math.isfinite(self._latest_boot_s) or not _finite(*pos_map_m):
            return False
        p = _t3(pos_map_m)
        self.filter.initialize(self._latest_boot_s, (p[0], p[1], p[2] - self.floor_z_m), pos_sigma_m=sigma_m,
                               vel_sigma_m_s=0.5)
        self.counters["kf_started_in_flight"] += 1
        return True

    def _hold_at_rest(self, t_boot_s: float) -> None:
        if self.filter.initialized and math.isfinite(self.filter.t_s):
            x = self.filter.x
            if _finite(x[0], x[1]):
                self._rest_xy = (float(x[0]), float(x[1]))  # landed where the filter says it is
        self.filter.initialize(t_boot_s, (self._rest_xy[0], self._rest_xy[1], 0.0),
                               pos_sigma_m=self._init_sigma_m)

    def _feed(self, kind: str, s: Any, extra: Any, on_ground: bool) -> None:
        if kind == "imu":
            att, t_rx = extra
            if not _finite(s.time_boot_s):
                self.counters["kf_bad_imu"] += 1
                return
            if att is None or not _finite(att.roll_rad, att.pitch_rad, att.yaw_ned_rad, att.time_boot_s) \
                    or abs(att.time_boot_s - s.time_boot_s) > MAX_ATTITUDE_AGE_S:
                self.counters["kf_imu_without_attitude"] += 1
                return
            if _finite(t_rx):
                self._offsets.append(float(t_rx) - float(s.time_boot_s))
            if s.time_boot_s > self._latest_boot_s:
                self._latest_boot_s = float(s.time_boot_s)
            if on_ground:
                return
            q_map = q_map_flu_from_ned_euler(att.roll_rad, att.pitch_rad, att.yaw_ned_rad, self._local_yaw)
            self._add(ImuSample.from_frd(s.time_boot_s, s.accel_frd_m_s2, q_map), "imu")
        elif on_ground:
            return
        elif kind == "flow":
            self._add(FlowSample.from_frd(s.time_boot_s, s.integration_time_s, s.flow_xy_rad, s.gyro_xyz_rad,
                                          s.distance_m, int(s.quality)), "flow")
        elif kind == "range":
            if s.orientation != DOWNWARD:
                self.counters["kf_range_not_downward"] += 1
                return
            self._add(RangeSample(s.time_boot_s, s.distance_m, s.min_distance_m, s.max_distance_m), "range")

    def _add(self, sample: Any, kind: str, neighbour: NeighbourEstimate | None = None) -> bool:
        if not self.filter.initialized:
            self.counters[f"kf_{kind}_before_init"] += 1
            return False
        ok = self.filter.add(sample, neighbour)
        if ok and not _finite(*self.filter.x):
            # cannot happen with finite inputs (the filter gates them); never let it reach a setpoint
            self.counters["kf_diverged"] += 1
            last = self._last
            xy = last.pos_map_m[:2] if last is not None else self._rest_xy
            z = last.pos_map_m[2] - self.floor_z_m if last is not None else 0.0
            self.filter.initialize(sample.t_s, (xy[0], xy[1], z), pos_sigma_m=0.5)
            return False
        return ok

    # other inputs (main loop) -------------------------------------------------------------------------
    def add_global_fix(self, t_wall_s: float, pos_map_m: Any, sigma_m: float) -> bool:
        """An occasional absolute position (the mission's global fix), daemon clock."""
        t = self.wall_to_boot(t_wall_s)
        if t is None:
            self.counters["kf_fix_before_clock"] += 1
            return False
        try:
            p = _t3(pos_map_m)
            return self._add(GlobalFix(t, (p[0], p[1], p[2] - self.floor_z_m), float(sigma_m)), "fix")
        except (TypeError, ValueError, IndexError):
            self.counters["kf_bad_fix"] += 1
            return False

    def add_neighbour_observation(self, t_wall_s: float, neighbour: Any, rel_pos_map_m: Any,
                                  rel_cov_map_m2: Any) -> bool:
        """A relative detection of a neighbour (its centre minus ours, map axes) with the neighbour's
        broadcast comms VehicleState; fused by the filter's covariance intersection. Daemon clock."""
        t = self.wall_to_boot(t_wall_s)
        t_nb = self.wall_to_boot(float(neighbour.t_s))
        if t is None or t_nb is None:
            self.counters["kf_neighbour_before_clock"] += 1
            return False
        try:
            p = _t3(neighbour.pos_map_m)
            nb = NeighbourEstimate(int(neighbour.id), t_nb, (p[0], p[1], p[2] - self.floor_z_m),
                                   _t3(neighbour.vel_map_m_s), np.asarray(neighbour.pos_cov_m2, dtype=float),
                                   float(neighbour.yaw_rad))
            obs = NeighbourObservation(t, int(neighbour.id), _t3(rel_pos_map_m), rel_cov_map_m2)
        except (TypeError, ValueError, IndexError, AttributeError):
            self.counters["kf_bad_neighbour"] += 1
            return False
        return self._add(obs, "neighbour", nb)

    # output -----------------------------------------------------------------------------------------
    def _read(self) -> KfEstimate | None:
        f = self.filter
        if not f.initialized:
            return None
        e = f.estimate()
        off = self.boot_offset_s
        P = np.asarray(f.P)
        pos = (e.pos_map_m[0], e.pos_map_m[1], e.pos_map_m[2] + self.floor_z_m)
        if not _finite(*pos, *e.vel_map_m_s) or not np.isfinite(P).all():
            return self._last
        pc = np.asarray(e.pos_cov_m2)
        return KfEstimate(t_s=e.t_s + off if off is not None else self.clock(), t_boot_s=e.t_s,
                          pos_map_m=_t3(pos), vel_map_m_s=_t3(e.vel_map_m_s),
                          pos_cov_m2=(_t3(pc[0]), _t3(pc[1]), _t3(pc[2])),
                          vel_var_m2_s2=_t3(np.diag(P)[3:6]), accel_bias_flu_m_s2=_t3(e.accel_bias_flu_m_s2),
                          flow_scale_error=float(e.flow_scale_error))

    def estimate(self) -> KfEstimate | None:
        """The estimate after the last process() (None before the first IMU sample)."""
        return self._last

    def all_counters(self) -> dict[str, int]:
        """Own counters plus the filter's accepted/rejected counts (kf_rejected_<kind>_<reason>)."""
        c: dict[str, int] = {k: v for k, v in self.counters.items() if v}
        st = self.filter.stats
        for kind, n in st.accepted.items():
            c[f"kf_accepted_{kind}"] = n
        for (kind, reason), n in st.rejected.items():
            c[f"kf_rejected_{kind}_{reason.replace('/', '_')}"] = n
        c["kf_replays"] = st.replays
        return c
