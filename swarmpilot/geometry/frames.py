"""Frame helpers: ENU <-> NED vectors and yaw, Euler angles, quaternions (w, x, y, z), rotations.

Conventions: map frame ENU (x east, y north, z up), yaw counter-clockwise from east; autopilot
frame NED (x north, y east, z down), yaw clockwise from north. Body frames: FLU on our side, FRD on
the MAVLink side. A quaternion q_wxyz rotates body vectors into the world frame (Hamilton product),
and Euler angles are the aerospace Z-Y-X sequence (yaw, then pitch, then roll). All functions take
(..., 3) / (..., 4) arrays and broadcast.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmpilot.geometry.shapes import GeometryError

F64 = NDArray[np.float64]


def _vec(v: ArrayLike, n: int, name: str) -> F64:
    a = np.asarray(v, dtype=np.float64)
    if a.ndim == 0 or a.shape[-1] != n:
        raise GeometryError(f"{name}: expected shape (..., {n}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise GeometryError(f"{name}: must be finite")
    return a


def enu_to_ned(v: ArrayLike) -> F64:
    """(x_east, y_north, z_up) -> (north, east, down); also valid for velocities."""
    a = _vec(v, 3, "v")
    return np.stack([a[..., 1], a[..., 0], -a[..., 2]], axis=-1)


def ned_to_enu(v: ArrayLike) -> F64:
    """(north, east, down) -> (east, north, up); the same swap, which is its own inverse."""
    a = _vec(v, 3, "v")
    return np.stack([a[..., 1], a[..., 0], -a[..., 2]], axis=-1)


def wrap_angle_rad(a: ArrayLike) -> F64 | float:
    """Angle wrapped into [-pi, pi)."""
    x = np.asarray(a, dtype=np.float64)
    out = np.mod(x + np.pi, 2.0 * np.pi) - np.pi
    return float(out) if out.ndim == 0 else out


def yaw_enu_to_ned(yaw_rad: ArrayLike) -> F64 | float:
    """ENU yaw (CCW from east) -> NED yaw (CW from north), wrapped to [-pi, pi)."""
    return wrap_angle_rad(np.pi / 2.0 - np.asarray(yaw_rad, dtype=np.float64))


def yaw_ned_to_enu(yaw_rad: ArrayLike) -> F64 | float:
    """NED yaw (CW from north) -> ENU yaw (CCW from east), wrapped to [-pi, pi)."""
    return wrap_angle_rad(np.pi / 2.0 - np.asarray(yaw_rad, dtype=np.float64))


def rotation_z(yaw_rad: ArrayLike) -> F64:
    """(..., 3, 3) rotation by yaw_rad about +z."""
    y = np.asarray(yaw_rad, dtype=np.float64)
    c, s = np.cos(y), np.sin(y)
    z, o = np.zeros_like(y), np.ones_like(y)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def quat_normalize(q_wxyz: ArrayLike) -> F64:
    """Unit quaternion with w >= 0 (q and -q are the same rotation)."""
    q = _vec(q_wxyz, 4, "q_wxyz")
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < 1e-12):
        raise GeometryError("q_wxyz: zero-norm quaternion")
    q = q / n
    return np.where(q[..., :1] < 0.0, -q, q)


def quat_multiply(p_wxyz: ArrayLike, q_wxyz: ArrayLike) -> F64:
    """Hamilton product p * q (apply q first, then p)."""
    p = _vec(p_wxyz, 4, "p_wxyz")
    q = _vec(q_wxyz, 4, "q_wxyz")
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def quat_conjugate(q_wxyz: ArrayLike) -> F64:
    q = _vec(q_wxyz, 4, "q_wxyz")
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_wxyz_from_euler(roll_rad: ArrayLike, pitch_rad: ArrayLike, yaw_rad: ArrayLike) -> F64:
    """Unit quaternion of the Z-Y-X Euler angles (yaw about z, then pitch about y, then roll about x)."""
    r = np.asarray(roll_rad, dtype=np.float64) * 0.5
    p = np.asarray(pitch_rad, dtype=np.float64) * 0.5
    y = np.asarray(yaw_rad, dtype=np.float64) * 0.5
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    q = np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )
    return np.where(q[..., :1] < 0.0, -q, q)


def euler_from_quat_wxyz(q_wxyz: ArrayLike) -> tuple[F64, F64, F64]:
    """(roll_rad, pitch_rad, yaw_rad) of a quaternion; pitch in [-pi/2, pi/2]."""
    q = quat_normalize(q_wxyz)
    w, x, y, z = np.moveaxis(q, -1, 0)
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def rotation_matrix_from_quat_wxyz(q_wxyz: ArrayLike) -> F64:
    """(..., 3, 3) rotation matrix R with v_world = R @ v_body."""
    q = quat_normalize(q_wxyz)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def quat_wxyz_from_rotation_matrix(R: ArrayLike) -> F64:
    """Unit quaternion (w >= 0) of a (..., 3, 3) rotation matrix (Shepperd's method, stable)."""
    m = np.asarray(R, dtype=np.float64)
    if m.ndim < 2 or m.shape[-2:] != (3, 3):
        raise GeometryError(f"R: expected shape (..., 3, 3), got {m.shape}")
    if not np.all(np.isfinite(m)):
        raise GeometryError("R: must be finite")
    det = np.linalg.det(m)
    orth = np.abs(np.swapaxes(m, -1, -2) @ m - np.eye(3)).max(axis=(-2, -1))
    if np.any(det <= 0.0) or np.any(orth > 1e-6):
        raise GeometryError("R: not a rotation matrix (must be orthonormal with det +1)")
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    tr = m00 + m11 + m22
    # four candidate formulas; each is well conditioned where its pivot is largest
    cands = np.stack(
        [
            np.stack(
                [
                    1 + tr,
                    m[..., 2, 1] - m[..., 1, 2],
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 1, 0] - m[..., 0, 1],
                ],
                -1,
            ),
            np.stack(
                [
                    m[..., 2, 1] - m[..., 1, 2],
                    1 + m00 - m11 - m22,
                    m[..., 0, 1] + m[..., 1, 0],
                    m[..., 0, 2] + m[..., 2, 0],
                ],
                -1,
            ),
            np.stack(
                [
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 0, 1] + m[..., 1, 0],
                    1 - m00 + m11 - m22,
                    m[..., 1, 2] + m[..., 2, 1],
                ],
                -1,
            ),
            np.stack(
                [
                    m[..., 1, 0] - m[..., 0, 1],
                    m[..., 0, 2] + m[..., 2, 0],
                    m[..., 1, 2] + m[..., 2, 1],
                    1 - m00 - m11 + m22,
                ],
                -1,
            ),
        ],
        -2,
    )
    pivots = np.stack([tr, m00, m11, m22], -1)
    k = np.argmax(pivots, axis=-1)
    q = np.take_along_axis(cands, k[..., None, None], axis=-2)[..., 0, :]
    return quat_normalize(q)


# FLU -> FRD body and ENU -> NED world are both 180 degree rotations
_Q_NED_ENU = np.array([0.0, np.sqrt(0.5), np.sqrt(0.5), 0.0])  # about (x + y)/sqrt(2)
_Q_FLU_FRD = np.array([0.0, 1.0, 0.0, 0.0])  # about body x


def quat_ned_frd_from_enu_flu(q_wxyz: ArrayLike) -> F64:
    """Attitude for MAVLink: q(FLU body -> ENU world) -> q(FRD body -> NED world)."""
    q = quat_normalize(q_wxyz)
    return quat_normalize(quat_multiply(quat_multiply(_Q_NED_ENU, q), _Q_FLU_FRD))


def quat_enu_flu_from_ned_frd(q_wxyz: ArrayLike) -> F64:
    """Inverse of quat_ned_frd_from_enu_flu: q(FRD body -> NED world) -> q(FLU body -> ENU world)."""
    q = quat_normalize(q_wxyz)
    return quat_normalize(
        quat_multiply(quat_multiply(quat_conjugate(_Q_NED_ENU), q), quat_conjugate(_Q_FLU_FRD))
    )
