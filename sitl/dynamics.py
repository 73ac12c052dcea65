"""Batched rigid-body quadrotor dynamics as PX4 SIH integrates them (forward Euler, fake floor)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sitl.vehicle_config import SimVehicleConfig


def _clip(x, lo, hi):
    """np.clip without its dispatch overhead (this runs ~20 times per physics step)."""
    return np.minimum(np.maximum(x, lo), hi)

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
    pitch = np.arcsin(_clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def rotate_to_body(q: np.ndarray, v_ned: np.ndarray) -> tuple[float, float, float]:
    """R(q)^T v for one wxyz quaternion and vector, in plain floats (cheaper than numpy for one)."""
    w, x, y, z = q.tolist()
    a, b, c = v_ned.tolist()
    return ((1 - 2 * (y * y + z * z)) * a + 2 * (x * y + w * z) * b + 2 * (x * z - w * y) * c,
            2 * (x * y - w * z) * a + (1 - 2 * (x * x + z * z)) * b + 2 * (y * z + w * x) * c,
            2 * (x * z + w * y) * a + 2 * (y * z - w * x) * b + (1 - 2 * (x * x + y * y)) * c)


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
        self.touchdowns: list[tuple[int, float]] = []  # (vehicle, impact speed m/s) since last read
        self.grounded = np.ones(n, dtype=bool)
        self.floor_z = np.zeros(n)  # floor height (NED z) under each vehicle

    def step(self, dt: float, u_cmd: np.ndarray, wind_ned_m_s: np.ndarray) -> None:
        """Advance all vehicles by dt with normalized motor commands u_cmd (N,4) in [0,1].

        Written component-wise (no stacking or cross products): numpy's per-call overhead dominates at
        fleet sizes of 1-20, and this runs at 250 Hz.
        """
        self.u += (dt / self.tau)[:, None] * (_clip(u_cmd, 0.0, 1.0) - self.u)
        u = self.u
        qw, qx, qy, qz = self.q.T
        thrust = self.t_max * u.sum(axis=1) / self.mass
        # Thrust along -body z (third column of R), drag against the air-relative velocity.
        kd = (self.kdv / self.mass)[:, None]
        acc = -kd * (self.vel - wind_ned_m_s)
        acc[:, 0] -= 2 * (qx * qz + qw * qy) * thrust
        acc[:, 1] -= 2 * (qy * qz - qw * qx) * thrust
        acc[:, 2] -= (1 - 2 * (qx * qx + qy * qy)) * thrust
        acc[:, 2] += G_M_S2
        lt = self.arm * self.t_max
        w = self.w
        wx, wy, wz = w.T
        ix, iy, iz = self.inertia.T
        kdw = self.kdw
        wdot = np.empty_like(w)
        # Euler's equations: I wdot = torque - kdw w - w x (I w).
        wdot[:, 0] = (lt * (u @ ROLL_SIGNS) - kdw * wx - (iz - iy) * wy * wz) / ix
        wdot[:, 1] = (lt * (u @ PITCH_SIGNS) - kdw * wy - (ix - iz) * wz * wx) / iy
        wdot[:, 2] = (self.q_max * (u @ YAW_SIGNS) - kdw * wz - (iy - ix) * wx * wy) / iz

        ground = (self.pos[:, 2] >= self.floor_z) & ((acc[:, 2] > 0.0) | (self.vel[:, 2] > 0.0))
        if ground.all():
            just = ~self.grounded
            acc[:] = 0.0
            if just.any():
                self._touch_down(just, acc, dt)
            self.vel[:] = 0.0
            self.w[:] = 0.0
            self.pos[:, 2] = self.floor_z
        else:
            air: np.ndarray | slice = ~ground
            if not ground.any():
                air = slice(None)  # all airborne: views instead of boolean gathers
            else:
                just = ground & ~self.grounded
                if just.any():
                    self._touch_down(just, acc, dt)
                acc[ground & ~just] = 0.0
                self.vel[ground] = 0.0
                self.w[ground] = 0.0
                self.pos[ground, 2] = self.floor_z[ground]
            # Forward Euler as SIH: position with the old velocity, attitude with the old rates.
            vel_air = self.vel[air]
            self.pos[air] += vel_air * dt
            self.vel[air] = vel_air + acc[air] * dt
            h = 0.5 * dt
            ax_, ay_, az_ = wx[air] * h, wy[air] * h, wz[air] * h  # small-angle half rotation
            aw_ = 1.0 - 0.5 * (ax_ * ax_ + ay_ * ay_ + az_ * az_)
            pw, px, py, pz = qw[air], qx[air], qy[air], qz[air]
            nw = pw * aw_ - px * ax_ - py * ay_ - pz * az_
            nx = pw * ax_ + px * aw_ + py * az_ - pz * ay_
            ny = pw * ay_ - px * az_ + py * aw_ + pz * ax_
            nz = pw * az_ + px * ay_ - py * ax_ + pz * aw_
            inv = 1.0 / np.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
            qn = np.empty((len(nw), 4))
            qn[:, 0] = nw * inv
            qn[:, 1] = nx * inv
            qn[:, 2] = ny * inv
            qn[:, 3] = nz * inv
            self.q[air] = qn
            self.w[air] = _clip(w[air] + wdot[air] * dt, -6 * np.pi, 6 * np.pi)
        self.grounded = ground
        self.acc = acc

    def _touch_down(self, just: np.ndarray, acc: np.ndarray, dt: float) -> None:
        """First contact with the floor: the impact deceleration, then stand level (SIH keeps the
        attitude; a tilted landed vehicle would not stand). Grounded vehicles are not rotated further."""
        acc[just] = -self.vel[just] / dt
        for i in np.nonzero(just)[0]:
            self.touchdowns.append((int(i), float(np.linalg.norm(self.vel[i]))))
        _, _, yaw = quat_to_euler(self.q[just])
        self.q[just] = quat_from_euler(np.zeros_like(yaw), np.zeros_like(yaw), yaw)

    @property
    def specific_force_b(self) -> np.ndarray:
        """(N,3) what an accelerometer measures, body frame (computed on demand: IMU messages only)."""
        sf = self.acc - np.array([0.0, 0.0, G_M_S2])
        return np.einsum("nji,nj->ni", quat_to_rot(self.q), sf)
