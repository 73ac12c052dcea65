"""Synthetic truth and sensor data for the filter's tests and bench/estimation.py: a formation of MAVs on an
analytic trajectory (hover or corridor), with IMU, PX4Flow, rangefinder, camera relative positions (delayed)
and an optional global fix, then the closed estimation loop with broadcasts between the vehicles' filters.

Pure numpy; the sensor models follow sitl/sensors.py (noise levels of sitl.vehicle_config defaults) and the
camera noise follows swarmpilot.vision.localization.detection_covariance.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from swarmpilot.estimation.filter import FilterParams, VehicleFilter
from swarmpilot.estimation.types import (
    FlowSample,
    GlobalFix,
    ImuSample,
    NeighbourEstimate,
    NeighbourObservation,
    RangeSample,
)
from swarmpilot.geometry.frames import quat_wxyz_from_rotation_matrix

F64 = NDArray[np.float64]
G = 9.80665

# The 4-MAV formation (slots around the virtual leader, m): a diamond 1.2 m across.
FORMATION_4_M = np.array([[0.8, 0.0, 0.0], [0.0, 0.7, 0.1], [-0.8, 0.0, 0.0], [0.0, -0.7, -0.1]])


@dataclass(frozen=True)
class SensorConfig:
    imu_rate_hz: float = 50.0  # HIGHRES_IMU as the SITL streams it
    accel_noise_m_s2: float = 0.05  # per sample
    accel_bias_m_s2: float = 0.02  # 1-sigma per axis, fixed per vehicle
    attitude_bias_deg: float = 0.3  # fixed tilt error of the reported attitude
    flow_rate_hz: float = 15.0
    flow_noise_rad_s: float = 0.02  # integrated flow noise grows as sqrt(T)
    gyro_noise_rad_s: float = 0.003
    flow_scale_error: float = 0.02  # per vehicle, fixed (lens / distance calibration)
    range_rate_hz: float = 20.0
    range_noise_m: float = 0.01
    camera_rate_hz: float = 15.0
    camera_latency_s: float = 0.04
    camera_max_range_m: float = 5.0
    bearing_sigma_px: float = 0.25
    diameter_sigma_px: float = 0.12
    focal_px: float = 315.0
    pattern_diameter_m: float = 0.122
    centre_offset_sigma_m: float = 0.005  # pattern-to-centre offset (yaw error of the neighbour)
    broadcast_rate_hz: float = 20.0
    broadcast_latency_s: float = 0.02
    fix_rate_hz: float = 1.0
    fix_sigma_m: float = 0.05


def camera_covariance(rel_m: F64, cfg: SensorConfig) -> F64:
    """Range-dependent covariance of a relative position (as the vision uncertainty model)."""
    r = float(np.linalg.norm(rel_m))
    u = rel_m / r
    sp = r * cfg.bearing_sigma_px / cfg.focal_px
    sr = math.hypot(r * r * cfg.diameter_sigma_px / (cfg.focal_px * cfg.pattern_diameter_m), 0.006 * r)
    uu = np.outer(u, u)
    return sr**2 * uu + sp**2 * (np.eye(3) - uu) + np.eye(3) * cfg.centre_offset_sigma_m**2


class Trajectory:
    """Leader path with smooth start: 'hover' (small wobble) or 'corridor' (0.6 m/s with an S-bend)."""

    def __init__(self, kind: str, slots_m: F64 = FORMATION_4_M, height_m: float = 1.2, seed: int = 0):
        if kind not in ("hover", "corridor"):
            raise ValueError(f"trajectory kind: 'hover' or 'corridor', got {kind!r}")
        self.kind = kind
        self.slots = np.asarray(slots_m, float)
        self.height = height_m
        rng = np.random.default_rng(seed + 1000)
        self.wobble = rng.uniform(0.2, 0.6, size=(len(self.slots), 3, 2))  # freq Hz, phase

    def pos_vel_acc(self, i: int, t: float) -> tuple[F64, F64, F64]:
        p, v, a = np.zeros(3), np.zeros(3), np.zeros(3)
        if self.kind == "corridor":
            speed, ramp = 0.6, 4.0
            if t < ramp:  # smooth start: s = speed * t^2 / (2 ramp)
                p[0], v[0], a[0] = speed * t * t / (2 * ramp), speed * t / ramp, speed / ramp
            else:
                p[0], v[0] = speed * (t - ramp / 2), speed
            w = 2 * math.pi / 20.0
            amp = 1.0 * min(t / 8.0, 1.0)
            p[1] = amp * math.sin(w * t)
            v[1] = amp * w * math.cos(w * t) + (math.sin(w * t) / 8.0 if t < 8 else 0.0)
            a[1] = -amp * w * w * math.sin(w * t) + (w / 4.0 * math.cos(w * t) if t < 8 else 0.0)
        for k in range(3):  # every vehicle wobbles a little about its slot (5 cm, 2 cm vertical)
            f, ph = self.wobble[i, k]
            amp = 0.05 if k < 2 else 0.02
            om = 2 * math.pi * f * 0.5
            p[k] += amp * math.sin(om * t + 6 * ph)
            v[k] += amp * om * math.cos(om * t + 6 * ph)
            a[k] += -amp * om * om * math.sin(om * t + 6 * ph)
        p += self.slots[i] + np.array([0.0, 0.0, self.height])
        return p, v, a


def attitude_from_acc(a_map: F64, yaw_rad: float = 0.0) -> F64:
    """Rotation map<-body of a quadrotor producing a_map (thrust along body z), with the given yaw."""
    zb = a_map - np.array([0.0, 0.0, -G])
    zb /= np.linalg.norm(zb)
    xc = np.array([math.cos(yaw_rad), math.sin(yaw_rad), 0.0])
    yb = _cross(zb, xc)
    yb /= math.sqrt(float(yb @ yb))
    xb = _cross(yb, zb)
    return np.column_stack([xb, yb, zb])


def _cross(a: F64, b: F64) -> F64:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def quat_from_rot(r: F64) -> tuple[float, float, float, float]:
    return tuple(float(v) for v in quat_wxyz_from_rotation_matrix(r))  # type: ignore[return-value]


def _rotvec(axis_angle: F64) -> F64:
    th = float(np.linalg.norm(axis_angle))
    if th < 1e-12:
        return np.eye(3)
    k = axis_angle / th
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * kx + (1 - math.cos(th)) * kx @ kx


@dataclass
class RunResult:
    """Per-vehicle time series at the broadcast rate."""

    t_s: F64
    truth_m: F64  # (T, N, 3)
    est_m: F64  # (T, N, 3)
    cov_m2: F64  # (T, N, 3, 3)
    stats: list = field(default_factory=list)

    def abs_error_m(self) -> F64:
        return np.linalg.norm(self.est_m - self.truth_m, axis=-1)

    def horizontal_drift_m(self) -> F64:
        """Horizontal position error per vehicle at each time (T, N)."""
        return np.linalg.norm((self.est_m - self.truth_m)[..., :2], axis=-1)

    def relative_rms_m(self, t_from_s: float = 0.0) -> float:
        """RMS over time and ordered pairs of the error of (p_j - p_i) estimated vs true."""
        m = self.t_s >= t_from_s
        e = self.est_m[m] - self.truth_m[m]
        n = e.shape[1]
        errs = [np.sum((e[:, j] - e[:, i]) ** 2, axis=-1) for i in range(n) for j in range(n) if i != j]
        return float(np.sqrt(np.mean(errs)))

    def nees(self, t_from_s: float = 0.0) -> float:
        """Mean normalized estimation error squared of the 3-D position (3 for a consistent filter)."""
        m = self.t_s >= t_from_s
        e = self.est_m[m] - self.truth_m[m]
        inv = np.linalg.inv(self.cov_m2[m])
        return float(np.mean(np.einsum("tni,tnij,tnj->tn", e, inv, e)))


def run_formation(kind: str = "hover", duration_s: float = 60.0, seed: int = 0, neighbours: bool = True,
                  global_fix: bool = False, n_vehicles: int = 4, cfg: SensorConfig | None = None,
                  params: FilterParams | None = None, nis_log: int = 0) -> RunResult:
    """Simulate the sensors of a formation and run one filter per vehicle, with broadcasts."""
    cfg = cfg or SensorConfig()
    rng = np.random.default_rng(seed)
    traj = Trajectory(kind, FORMATION_4_M[:n_vehicles], seed=seed)
    n = n_vehicles
    acc_bias = rng.normal(size=(n, 3)) * cfg.accel_bias_m_s2
    tilt_sigma = math.radians(cfg.attitude_bias_deg)
    tilt_err = [_rotvec(np.r_[rng.normal(size=2) * tilt_sigma, 0.0]) for _ in range(n)]
    scale = 1.0 + rng.normal(size=n) * cfg.flow_scale_error
    filters = []
    for i in range(n):
        f = VehicleFilter(params, nis_log=nis_log)
        p0, v0, _ = traj.pos_vel_acc(i, 0.0)
        f.initialize(0.0, p0 + rng.normal(size=3) * 0.02, 0.03, v0, 0.05)
        filters.append(f)

    dt_imu = 1.0 / cfg.imu_rate_hz
    steps = int(round(duration_s / dt_imu))
    flow_acc = np.zeros((n, 4))  # flow x, y, gyro x, y (FLU)
    flow_t = np.zeros(n)
    r_prev: list[F64 | None] = [None] * n
    # events delivered later (camera latency): heap of (deliver_t, seq, vehicle, sample, neighbour_id)
    pending: list = []
    seq = 0
    latest_bc: list[dict[int, NeighbourEstimate]] = [dict() for _ in range(n)]
    bc_queue: list = []
    next_flow = np.full(n, 1.0 / cfg.flow_rate_hz)
    ts, truth, est, covs = [], [], [], []
    bc_period = 1.0 / cfg.broadcast_rate_hz
    cam_period = 1.0 / cfg.camera_rate_hz
    range_period = 1.0 / cfg.range_rate_hz
    fix_period = 1.0 / cfg.fix_rate_hz
    def every(period_s: float) -> int:
        return max(int(round(period_s / dt_imu)), 1)

    m_range, m_fix, m_cam, m_bc = every(range_period), every(fix_period), every(cam_period), every(bc_period)
    for k in range(1, steps + 1):
        t = k * dt_imu
        states = [traj.pos_vel_acc(i, t) for i in range(n)]
        for i in range(n):
            p, v, a = states[i]
            r_true = attitude_from_acc(a)
            omega = np.zeros(3)
            prev = r_prev[i]
            if prev is not None:
                dr = prev.T @ r_true
                omega = np.array([dr[2, 1] - dr[1, 2], dr[0, 2] - dr[2, 0], dr[1, 0] - dr[0, 1]])
                omega /= 2 * dt_imu
            r_prev[i] = r_true
            f_b = (r_true.T @ (a + np.array([0.0, 0.0, G])) + acc_bias[i]
                   + rng.normal(size=3) * cfg.accel_noise_m_s2)
            r_rep = r_true @ tilt_err[i]
            filters[i].add(ImuSample(t, tuple(f_b), quat_from_rot(r_rep)))
            # flow integration (body FLU): flow_x = w_x + v_y / d, flow_y = w_y - v_x / d
            v_b = r_true.T @ v
            d = p[2] / max(r_true[2, 2], 0.2)
            flow_acc[i, 0] += (omega[0] + scale[i] * v_b[1] / d) * dt_imu
            flow_acc[i, 1] += (omega[1] - scale[i] * v_b[0] / d) * dt_imu
            flow_acc[i, 2:4] += omega[:2] * dt_imu
            flow_t[i] += dt_imu
            if t >= next_flow[i] - 1e-9:
                T = flow_t[i]
                nz = rng.normal(size=2) * cfg.flow_noise_rad_s * math.sqrt(T)
                gz = rng.normal(size=2) * cfg.gyro_noise_rad_s * T
                filters[i].add(FlowSample(t, T, tuple(flow_acc[i, :2] + nz), tuple(flow_acc[i, 2:4] + gz),
                                          d + rng.normal() * cfg.range_noise_m, 200))
                flow_acc[i] = 0.0
                flow_t[i] = 0.0
                next_flow[i] += 1.0 / cfg.flow_rate_hz
            if k % m_range == i % m_range:
                filters[i].add(RangeSample(t, d + rng.normal() * cfg.range_noise_m, 0.05, 8.0))
            if global_fix and k % m_fix == (17 * i) % m_fix:
                filters[i].add(GlobalFix(t, tuple(p + rng.normal(size=3) * cfg.fix_sigma_m), cfg.fix_sigma_m))
            if neighbours and k % m_cam == i % m_cam:
                for j in range(n):
                    if j == i:
                        continue
                    rel = states[j][0] - p
                    if np.linalg.norm(rel) > cfg.camera_max_range_m:
                        continue
                    c = camera_covariance(rel, cfg)
                    z = rel + rng.multivariate_normal(np.zeros(3), c)
                    obs = NeighbourObservation(t, j, tuple(z), c)
                    heapq.heappush(pending, (t + cfg.camera_latency_s, seq, i, obs))
                    seq += 1
        # broadcasts
        if k % m_bc == 0:
            for i in range(n):
                e = filters[i].estimate()
                msg = NeighbourEstimate(i, t, e.pos_map_m, e.vel_map_m_s, e.pos_cov_m2)
                heapq.heappush(bc_queue, (t + cfg.broadcast_latency_s, seq, msg))
                seq += 1
            ts.append(t)
            truth.append([s[0] for s in states])
            est.append([f.x[:3].copy() for f in filters])
            covs.append([f.P[:3, :3].copy() for f in filters])
        while bc_queue and bc_queue[0][0] <= t + 1e-12:
            _, _, msg = heapq.heappop(bc_queue)
            for i in range(n):
                if i != msg.id:
                    latest_bc[i][msg.id] = msg
        while pending and pending[0][0] <= t + 1e-12:
            _, _, i, obs = heapq.heappop(pending)
            nb = latest_bc[i].get(obs.neighbour_id)
            filters[i].add(obs, nb)
    return RunResult(np.array(ts), np.array(truth), np.array(est), np.array(covs), [f.stats for f in filters])
