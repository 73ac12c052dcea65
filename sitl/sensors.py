"""Simulated IMU, PX4Flow, rangefinder and the emulated onboard (flow + range) estimate, batched."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sitl.dynamics import G_M_S2, FleetDynamics, quat_exp_rotvec, quat_to_euler, rotate_to_body
from sitl.vehicle_config import SimVehicleConfig


class FleetSensors:
    """Per-vehicle sensor errors and the GPS-denied estimate in each vehicle's LOCAL_NED frame.

    The estimate integrates flow velocity (scale error + bias random walk) while airborne, takes height
    from the rangefinder and has a fixed attitude (tilt) error, so it drifts from the truth the way a
    flow-based EKF does. It is what the flight stack controls on and what LOCAL_POSITION_NED reports.
    """

    def __init__(self, configs: Sequence[SimVehicleConfig], origin_ned_m: np.ndarray, seed: int = 0):
        n = len(configs)
        self.n = n
        self.cfg = list(configs)
        self.rng = np.random.default_rng(seed)
        rng = self.rng
        self.origin = np.array(origin_ned_m, dtype=float).reshape(n, 3)
        c = self.cfg
        self.accel_noise = np.array([x.accel_noise_m_s2 for x in c])
        self.gyro_noise = np.array([x.gyro_noise_rad_s for x in c])
        self.accel_bias = rng.normal(size=(n, 3)) * np.array([x.accel_bias_m_s2 for x in c])[:, None]
        self.gyro_bias = rng.normal(size=(n, 3)) * np.array([x.gyro_bias_rad_s for x in c])[:, None]
        self.flow_noise = np.array([x.flow_noise_rad_s for x in c])
        self.range_noise = np.array([x.range_noise_m for x in c])
        self.range_min = np.array([x.range_min_m for x in c])
        self.range_max = np.array([x.range_max_m for x in c])
        self.flow_period = 1.0 / np.array([x.flow_rate_hz for x in c])
        self.bias_walk = np.array([x.est_vel_bias_walk_m_s_sqrt_s for x in c])
        self.scale_err = rng.normal(size=n) * np.array([x.est_flow_scale_error for x in c])
        tilt = np.radians([x.est_attitude_bias_deg for x in c])
        ang = rng.uniform(0, 2 * np.pi, size=n)
        self.q_bias = quat_exp_rotvec(np.column_stack((tilt * np.cos(ang), tilt * np.sin(ang), np.zeros(n))))
        self.z_noise = np.array([x.est_z_noise_m for x in c])
        b0, b1, b2, b3 = self.q_bias.T
        self._bias_mat = np.stack((np.stack((b0, -b1, -b2, -b3), -1), np.stack((b1, b0, b3, -b2), -1),
                                   np.stack((b2, -b3, b0, b1), -1), np.stack((b3, b2, -b1, b0), -1)), 1)
        self.vel_bias = np.zeros((n, 2))
        self.pos_est = np.zeros((n, 3))
        self.vel_est = np.zeros((n, 3))
        self.acc_est = np.zeros((n, 3))
        self.q_est = np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (n, 1))
        self.rate_est = np.zeros((n, 3))
        self._euler: np.ndarray | None = None
        self._dist = np.full(n, 0.01)
        self.z_err = np.zeros(n)
        self.lag_s = np.array([x.est_lag_s for x in c])
        self.lag_z_s = np.array([x.est_z_lag_s for x in c])
        self.raw_pos = np.zeros((n, 3))
        self.raw_vel = np.zeros((n, 3))
        # PX4Flow integration accumulators (body frame): flow x/y, gyro x/y/z, time.
        self.flow_acc = np.zeros((n, 5))
        self.flow_t = np.zeros(n)
        self.flow_last: list[dict[str, float] | None] = [None] * n
        self.flow_seq = np.zeros(n, dtype=int)

    def lag_gain(self, dt: float) -> np.ndarray:
        return np.where(self.lag_s > 0, np.minimum(dt / np.maximum(self.lag_s, 1e-9), 1.0), 1.0)

    def reset_estimate(self, i: int, dyn: FleetDynamics) -> None:
        self.pos_est[i] = dyn.pos[i] - self.origin[i]
        self.vel_bias[i] = 0.0

    def step(self, dt: float, dyn: FleetDynamics) -> None:
        """Both rates at once (tests)."""
        self.step_fast(dyn)
        self.step_slow(dt, dyn)

    def step_fast(self, dyn: FleetDynamics) -> None:
        """Attitude and rates at the physics rate (what the attitude and rate loops use)."""
        # q_est = q (x) q_bias, as one batched matrix product with q_bias's right-multiplication matrix.
        self.q_est = np.matmul(self._bias_mat, dyn.q[:, :, None])[:, :, 0]
        self.rate_est = dyn.w + self.gyro_bias
        self._euler = None

    def euler_est(self) -> np.ndarray:
        """(N,3) roll, pitch, yaw of the attitude estimate (NED/FRD), computed once per physics step."""
        if self._euler is None:
            r, p, y = quat_to_euler(self.q_est)
            self._euler = np.column_stack((r, p, y))
        return self._euler

    def step_slow(self, dt: float, dyn: FleetDynamics) -> None:
        """Position/velocity estimate and flow integration at the estimator rate (50 Hz)."""
        n = self.n
        air = ~dyn.grounded
        walk = self.rng.normal(size=(n, 2)) * (self.bias_walk * np.sqrt(dt))[:, None]
        self.vel_bias += np.where(air[:, None], walk, 0.0)
        v = dyn.vel
        vel_xy = v[:, :2] * (1.0 + self.scale_err)[:, None] + self.vel_bias
        vel_xy = np.where(air[:, None], vel_xy, 0.0)
        self.vel_est_raw_xy = vel_xy
        self.raw_pos[:, :2] += vel_xy * dt
        # Height from the range finder (low-pass filtered noise).
        a = min(dt / 0.2, 1.0)
        self.z_err += a * (self.rng.normal(size=n) * self.z_noise * 3.0 - self.z_err)
        self.raw_pos[:, 2] = dyn.pos[:, 2] - self.origin[:, 2] + self.z_err
        self.raw_vel[:, :2] = vel_xy
        self.raw_vel[:, 2] = v[:, 2]
        # The position (integrated flow; rangefinder height) is fused late and trails by a first-order
        # lag; the velocity (flow) is current.
        b = self.lag_gain(dt)
        self.pos_est[:, :2] += b[:, None] * (self.raw_pos[:, :2] - self.pos_est[:, :2])
        bz = np.where(self.lag_z_s > 0, np.minimum(dt / np.maximum(self.lag_z_s, 1e-9), 1.0), 1.0)
        self.pos_est[:, 2] += bz * (self.raw_pos[:, 2] - self.pos_est[:, 2])
        self.vel_est[:] = self.raw_vel
        self.acc_est += min(dt / 0.02, 1.0) * (dyn.acc - self.acc_est)
        # Flow integration: body-frame velocity over height, plus the body rates.
        w = dyn.w
        rot_t = _rot_t(dyn.q)
        v_b = np.einsum("nij,nj->ni", rot_t, v)
        h = np.maximum(-(dyn.pos[:, 2] - dyn.floor_z), 0.01)
        cos_t = np.maximum(1 - 2 * (dyn.q[:, 1] ** 2 + dyn.q[:, 2] ** 2), 0.2)
        dist = h / cos_t
        self.flow_acc[:, 0] += (w[:, 0] - v_b[:, 1] / dist) * dt
        self.flow_acc[:, 1] += (w[:, 1] + v_b[:, 0] / dist) * dt
        self.flow_acc[:, 2:5] += w * dt
        self.flow_t += dt
        due = self.flow_t >= self.flow_period
        for i in np.nonzero(due)[0]:
            T = self.flow_t[i]
            nz = self.rng.normal(size=2) * self.flow_noise[i] * np.sqrt(T)
            gz = self.rng.normal(size=3) * self.gyro_noise[i] * T
            d = float(dist[i])
            valid = self.range_min[i] <= d <= self.range_max[i]
            self.flow_last[i] = {
                "integration_time_us": int(T * 1e6),
                "integrated_x": float(self.flow_acc[i, 0] + nz[0]),
                "integrated_y": float(self.flow_acc[i, 1] + nz[1]),
                "integrated_xgyro": float(self.flow_acc[i, 2] + gz[0] + self.gyro_bias[i, 0] * T),
                "integrated_ygyro": float(self.flow_acc[i, 3] + gz[1] + self.gyro_bias[i, 1] * T),
                "integrated_zgyro": float(self.flow_acc[i, 4] + gz[2] + self.gyro_bias[i, 2] * T),
                "quality": 200 if valid else 0,
                "distance": d if valid else -1.0,
            }
            self.flow_seq[i] += 1
            self.flow_acc[i] = 0.0
            self.flow_t[i] = 0.0
        self._dist = dist

    def imu(self, i: int, dyn: FleetDynamics) -> tuple[np.ndarray, np.ndarray]:
        """Noisy (accel m/s^2, gyro rad/s) in the body frame (FRD)."""
        sf = rotate_to_body(dyn.q[i], dyn.acc[i] - np.array([0.0, 0.0, G_M_S2]))
        acc = np.asarray(sf) + self.accel_bias[i] + self.rng.normal(size=3) * self.accel_noise[i]
        gyr = dyn.w[i] + self.gyro_bias[i] + self.rng.normal(size=3) * self.gyro_noise[i]
        return acc, gyr

    def range_m(self, i: int, dyn: FleetDynamics) -> float:
        """Downward rangefinder distance (along body z), noisy; > max reported as max + 1."""
        return float(self._dist[i]) + float(self.rng.normal()) * self.range_noise[i]


def _rot_t(q: np.ndarray) -> np.ndarray:
    from sitl.dynamics import quat_to_rot

    return np.transpose(quat_to_rot(q), (0, 2, 1))
