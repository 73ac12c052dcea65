"""Batched rigid-body quadrotor dynamics as PX4 SIH integrates them (forward Euler, fake floor)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sitl.vehicle_config import SimVehicleConfig

G_M_S2 = 9.80665

# SIH motor layout (quad X): rows roll, pitch, yaw signs per motor.
ROLL_SIGNS = np.array([-1.0, 1.0, 1.0, -1.0])
PITCH_SIGNS = np.array([1.0, -1.0, 1.0, -1.0])
YAW_SIGNS = np.array([1.0, 1.0, -1.0, -1.0])


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (N,4) wxyz quaternions."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack((
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ), axis=-1)


def quat_conj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """(N,4) wxyz -> (N,3,3) rotation matrices (body -> NED)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r = np.empty(q.shape[:-1] + (3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - w * z)
    r[..., 0, 2] = 2 * (x * z + w * y)
    r[..., 1, 0] = 2 * (x * y + w * z)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - w * x)
    r[..., 2, 0] = 2 * (x * z - w * y)
    r[..., 2, 1] = 2 * (y * z + w * x)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def quat_from_euler(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """ZYX Euler (rad) -> wxyz quaternion, broadcasting."""
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.stack((cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy), axis=-1)


def quat_to_euler(q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """wxyz -> (roll, pitch, yaw) ZYX, radians."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def quat_exp_rotvec(rv: np.ndarray) -> np.ndarray:
    """Quaternion of a rotation vector (N,3)."""
    ang = np.linalg.norm(rv, axis=-1)
    half = 0.5 * ang
    s = np.where(ang > 1e-12, np.sin(half) / np.maximum(ang, 1e-12), 0.5)
    return np.concatenate((np.cos(half)[..., None], rv * s[..., None]), axis=-1)


class FleetDynamics:
    """State of N vehicles in one shared world NED frame (x north, y east, z down; floor z = 0)."""

    def __init__(self, configs: Sequence[SimVehicleConfig], pos_ned_m: np.ndarray, yaw_ned_rad: np.ndarray):
        n = len(configs)
        self.n = n
        self.mass = np.array([c.mass_kg for c in configs])
        self.inertia = np.array([c.inertia_kg_m2 for c in configs])
        self.t_max = np.array([c.motor_max_thrust_n for c in configs])
        self.q_max = np.array([c.motor_max_torque_nm for c in configs])
        self.tau = np.array([c.motor_tau_s for c in configs])
        self.arm = np.array([c.arm_length_m for c in configs])
        self.kdv = np.array([c.drag_n_per_m_s for c in configs])
        self.kdw = np.array([c.angular_drag_nm_per_rad_s for c in configs])
        self.pos = np.array(pos_ned_m, dtype=float).reshape(n, 3)
        self.vel = np.zeros((n, 3))
        self.q = quat_from_euler(np.zeros(n), np.zeros(n), np.asarray(yaw_ned_rad, dtype=float))
        self.w = np.zeros((n, 3))
        self.u = np.zeros((n, 4))  # motor states, 0..1
        self.acc = np.zeros((n, 3))  # kinematic acceleration of the last step (NED)
        self.specific_force_b = np.tile(np.array([0.0, 0.0, -G_M_S2]), (n, 1))
        self.grounded = np.ones(n, dtype=bool)
        self.floor_z = np.zeros(n)  # floor height (NED z) under each vehicle

    def step(self, dt: float, u_cmd: np.ndarray, wind_ned_m_s: np.ndarray) -> None:
        """Advance all vehicles by dt with normalized motor commands u_cmd (N,4) in [0,1]."""
        self.u += (dt / self.tau)[:, None] * (np.clip(u_cmd, 0.0, 1.0) - self.u)
        u = self.u
        rot = quat_to_rot(self.q)
        thrust = self.t_max * u.sum(axis=1)
        f_ned = -rot[:, :, 2] * thrust[:, None] - self.kdv[:, None] * (self.vel - wind_ned_m_s)
        acc = f_ned / self.mass[:, None]
        acc[:, 2] += G_M_S2
        lt = self.arm * self.t_max
        torque = np.stack((lt * (u @ ROLL_SIGNS), lt * (u @ PITCH_SIGNS), self.q_max * (u @ YAW_SIGNS)), axis=1)
        iw = self.inertia * self.w
        wdot = (torque - self.kdw[:, None] * self.w - np.cross(self.w, iw)) / self.inertia

        ground = (self.pos[:, 2] >= self.floor_z) & ((acc[:, 2] > 0.0) | (self.vel[:, 2] > 0.0))
        air = ~ground
        if ground.any():
            just = ground & ~self.grounded
            acc[ground] = 0.0
            acc[just] = -self.vel[just] / dt
            self.vel[ground] = 0.0
            self.w[ground] = 0.0
            self.pos[ground, 2] = self.floor_z[ground]
            # Level out on the floor (SIH keeps the attitude; a tilted landed vehicle would not stand).
            _, _, yaw = quat_to_euler(self.q[ground])
            self.q[ground] = quat_from_euler(np.zeros_like(yaw), np.zeros_like(yaw), yaw)
        if air.any():
            self.pos[air] += self.vel[air] * dt
            self.vel[air] += acc[air] * dt
            dq = quat_exp_rotvec(self.w[air] * dt)
            qn = quat_mul(self.q[air], dq)
            self.q[air] = qn / np.linalg.norm(qn, axis=1, keepdims=True)
            self.w[air] = np.clip(self.w[air] + wdot[air] * dt, -6 * np.pi, 6 * np.pi)
        self.grounded = ground
        self.acc = acc
        rot = quat_to_rot(self.q)
        sf = acc - np.array([0.0, 0.0, G_M_S2])
        self.specific_force_b = np.einsum("nji,nj->ni", rot, sf)
