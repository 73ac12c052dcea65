"""Batched PX4-like multicopter cascade: position P -> velocity PID -> thrust/attitude -> rates -> mixer.

Follows PX4's PositionControl (NaN setpoint semantics, tilt limit, vertical thrust priority, tracking
anti-windup), AttitudeControl (reduced attitude with yaw weight) and RateControl (PID with K).
"""

from __future__ import annotations

import numpy as np

from sitl.dynamics import G_M_S2, PITCH_SIGNS, ROLL_SIGNS, YAW_SIGNS
from sitl.params import ParamTable



def _clip(x, lo, hi):
    """np.clip without its dispatch overhead (this runs ~20 times per physics step)."""
    return np.minimum(np.maximum(x, lo), hi)

class ControlGains:
    """Per-vehicle gain arrays refreshed from the parameter tables."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.pos_p = np.zeros((n, 3))
        self.vel_p = np.zeros((n, 3))
        self.vel_i = np.zeros((n, 3))
        self.vel_d = np.zeros((n, 3))
        self.vel_max_xy = np.zeros(n)
        self.vel_max_up = np.zeros(n)
        self.vel_max_dn = np.zeros(n)
        self.tilt_max = np.zeros(n)
        self.thr_min = np.zeros(n)
        self.thr_max = np.zeros(n)
        self.thr_xy_marg = np.zeros(n)
        self.att_p = np.zeros((n, 3))
        self.yaw_w = np.zeros(n)
        self.rate_max = np.zeros((n, 3))
        self.rate_p = np.zeros((n, 3))
        self.rate_i = np.zeros((n, 3))
        self.rate_d = np.zeros((n, 3))

    def load(self, i: int, p: ParamTable) -> None:
        self.pos_p[i] = (p["MPC_XY_P"], p["MPC_XY_P"], p["MPC_Z_P"])
        self.vel_p[i] = (p["MPC_XY_VEL_P_ACC"], p["MPC_XY_VEL_P_ACC"], p["MPC_Z_VEL_P_ACC"])
        self.vel_i[i] = (p["MPC_XY_VEL_I_ACC"], p["MPC_XY_VEL_I_ACC"], p["MPC_Z_VEL_I_ACC"])
        self.vel_d[i] = (p["MPC_XY_VEL_D_ACC"], p["MPC_XY_VEL_D_ACC"], p["MPC_Z_VEL_D_ACC"])
        self.vel_max_xy[i] = p["MPC_XY_VEL_MAX"]
        self.vel_max_up[i] = p["MPC_Z_VEL_MAX_UP"]
        self.vel_max_dn[i] = p["MPC_Z_VEL_MAX_DN"]
        self.tilt_max[i] = np.radians(p["MPC_TILTMAX_AIR"])
        self.thr_min[i] = p["MPC_THR_MIN"]
        self.thr_max[i] = p["MPC_THR_MAX"]
        self.thr_xy_marg[i] = p["MPC_THR_XY_MARG"]
        yaw_w = min(max(p["MC_YAW_WEIGHT"], 0.0), 1.0)
        self.yaw_w[i] = yaw_w
        self.att_p[i] = (p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"] / max(yaw_w, 1e-4))
        self.rate_max[i] = np.radians((p["MC_ROLLRATE_MAX"], p["MC_PITCHRATE_MAX"], p["MC_YAWRATE_MAX"]))
        self.rate_p[i] = (p["MC_ROLLRATE_P"], p["MC_PITCHRATE_P"], p["MC_YAWRATE_P"])
        self.rate_i[i] = (p["MC_ROLLRATE_I"], p["MC_PITCHRATE_I"], p["MC_YAWRATE_I"])
        self.rate_d[i] = (p["MC_ROLLRATE_D"], p["MC_PITCHRATE_D"], p["MC_YAWRATE_D"])


def _add_if_not_nan(sp: np.ndarray, add: np.ndarray) -> np.ndarray:
    """PX4's addIfNotNanVector3f: sum where both finite, the addition where sp is NaN."""
    out = np.where(np.isfinite(sp) & np.isfinite(add), sp + add, sp)
    return np.where(~np.isfinite(sp), add, out)


class FleetController:
    """The cascade for N vehicles. Setpoint arrays use NaN for 'not controlled', as PX4 does."""

    # PX4's control allocation (ControlAllocationPseudoInverse with normalize_rpy) scales the roll and
    # pitch columns of a quad X mix to +-1/sqrt(2) per unit torque command and yaw to +-1.
    MIX_SCALE_RP = 0.5**0.5
    MIX_SCALE_YAW = 1.0

    def __init__(self, n: int, hover_thrust: np.ndarray) -> None:
        self.n = n
        self.gains = ControlGains(n)
        self.hover = np.asarray(hover_thrust, dtype=float).copy()
        nan3 = np.full((n, 3), np.nan)
        self.pos_sp = nan3.copy()
        self.vel_sp = nan3.copy()
        self.acc_sp = nan3.copy()
        self.yaw_sp = np.zeros(n)
        self.yawrate_sp = np.zeros(n)
        self.active = np.zeros(n, dtype=bool)  # run the cascade (armed and flying or taking off)
        self.armed = np.zeros(n, dtype=bool)  # motors may spin (idle when not active)
        self.idle_thrust = 0.05
        self.vel_int = np.zeros((n, 3))
        self.rate_int = np.zeros((n, 3))
        self.prev_rate = np.zeros((n, 3))
        self.thr_sp = np.zeros((n, 3))
        self.q_sp = np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (n, 1))
        self.rate_sp = np.zeros((n, 3))
        self.vel_sp_out = np.zeros((n, 3))
        self.u_cmd = np.zeros((n, 4))
        self.thr_norm = np.zeros(n)

    def reset(self, i: int) -> None:
        self.vel_int[i] = 0.0
        self.rate_int[i] = 0.0

    def step(self, dt: float, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray, q: np.ndarray,
             rate: np.ndarray) -> np.ndarray:
        """Both loops at one rate (tests of the cascade itself)."""
        self.outer(dt, pos, vel, acc)
        return self.inner(dt, q, rate)

    def outer(self, dt: float, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray) -> None:
        """Position and velocity control -> thrust vector and attitude setpoint (PX4 mc_pos_control,
        which runs on each estimator update; the simulator calls it at 50 Hz)."""
        g = self.gains
        act = self.active
        # --- position P (PX4 _positionControl) ---
        vel_sp_pos = (self.pos_sp - pos) * g.pos_p
        vel_sp = _add_if_not_nan(self.vel_sp.copy(), vel_sp_pos)
        vpp = np.nan_to_num(vel_sp_pos)
        ff_xy = np.nan_to_num(vel_sp[:, :2] - vpp[:, :2])
        vel_sp[:, :2] = _constrain_xy(vpp[:, :2], ff_xy, g.vel_max_xy, np.isfinite(vel_sp[:, :2]))
        vel_sp[:, 2] = _clip(vel_sp[:, 2], -g.vel_max_up, g.vel_max_dn)
        # --- velocity PID (PX4 _velocityControl) ---
        vel_err = vel_sp - vel
        acc_sp_vel = vel_err * g.vel_p + self.vel_int - acc * g.vel_d
        acc_sp = _add_if_not_nan(self.acc_sp.copy(), acc_sp_vel)
        acc_sp = np.nan_to_num(acc_sp)
        # --- acceleration -> thrust (PX4 _accelerationControl, decoupled) ---
        body_z = np.column_stack((-acc_sp[:, 0], -acc_sp[:, 1], np.full(self.n, G_M_S2)))
        body_z /= np.linalg.norm(body_z, axis=1, keepdims=True)
        body_z = _limit_tilt(body_z, g.tilt_max)
        thrust_ned_z = acc_sp[:, 2] * (self.hover / G_M_S2) - self.hover
        coll = np.minimum(thrust_ned_z / body_z[:, 2], -g.thr_min)
        thr = body_z * coll[:, None]
        # Vertical anti-windup.
        ve = np.nan_to_num(vel_err)
        stop_z = ((thr[:, 2] >= -g.thr_min) & (ve[:, 2] >= 0)) | ((thr[:, 2] <= -g.thr_max) & (ve[:, 2] <= 0))
        ve[stop_z, 2] = 0.0
        # Vertical priority with horizontal margin.
        thr_xy_norm = np.linalg.norm(thr[:, :2], axis=1)
        alloc_h = np.minimum(thr_xy_norm, g.thr_xy_marg)
        thr[:, 2] = np.maximum(thr[:, 2], -np.sqrt(np.maximum(g.thr_max**2 - alloc_h**2, 0.0)))
        thr_max_xy = np.sqrt(np.maximum(g.thr_max**2 - thr[:, 2] ** 2, 0.0))
        sat = thr_xy_norm > thr_max_xy
        if sat.any():
            thr[sat, :2] *= (thr_max_xy[sat] / thr_xy_norm[sat])[:, None]
        # Horizontal tracking anti-windup.
        acc_prod = thr[:, :2] * (G_M_S2 / self.hover)[:, None]
        acc_xy = acc_sp[:, :2]
        over = (acc_xy**2).sum(axis=1) > (acc_prod**2).sum(axis=1)
        acc_lim = np.where(over[:, None], acc_prod, acc_xy)
        ve[:, :2] -= (2.0 / g.vel_p[:, :2]) * (acc_xy - acc_lim)
        self.vel_int += np.where(act[:, None], ve * g.vel_i * dt, 0.0)
        self.vel_int[:, 2] = _clip(self.vel_int[:, 2], -G_M_S2, G_M_S2)
        self.thr_sp = thr
        self.vel_sp_out = np.nan_to_num(vel_sp)
        # --- thrust + yaw -> attitude setpoint (ControlMath::thrustToAttitude) ---
        self.q_sp = _thrust_to_attitude(thr, self.yaw_sp)
        self.thr_norm = np.linalg.norm(thr, axis=1)
        # Landed or disarmed vehicles do not integrate.
        self.vel_int[~act] = 0.0

    def inner(self, dt: float, q: np.ndarray, rate: np.ndarray) -> np.ndarray:
        """Attitude P, rate PID and mixer at the physics rate (PX4 mc_att_control + mc_rate_control)."""
        g = self.gains
        act = self.active
        # --- attitude P (AttitudeControl::update) ---
        rate_sp = _attitude_control(q, self.q_sp, g.att_p, g.yaw_w)
        # Yaw-rate feed-forward in body frame.
        if self.yawrate_sp.any():
            rate_sp += _body_z_of_ned_z(q) * self.yawrate_sp[:, None]
        rate_sp = _clip(rate_sp, -g.rate_max, g.rate_max)
        self.rate_sp = rate_sp
        # --- rate PID (RateControl) ---
        rate_err = rate_sp - rate
        ang_acc = (rate - self.prev_rate) / dt
        self.prev_rate = rate.copy()
        torque = g.rate_p * rate_err + self.rate_int - g.rate_d * ang_acc
        self.rate_int = _clip(self.rate_int + np.where(act[:, None], g.rate_i * rate_err * dt, 0.0), -0.3, 0.3)
        torque = _clip(torque, -1.0, 1.0)
        # --- mixer with roll/pitch priority ---
        t = self.thr_norm
        rp = self.MIX_SCALE_RP * (torque[:, 0:1] * ROLL_SIGNS + torque[:, 1:2] * PITCH_SIGNS)
        yw = self.MIX_SCALE_YAW * torque[:, 2:3] * YAW_SIGNS
        u = t[:, None] + rp
        # Shift collective to fit roll/pitch, then give yaw what is left.
        hi = u.max(axis=1) - 1.0
        lo = -u.min(axis=1)
        shift = np.where(hi > 0, -hi, np.where(lo > 0, lo, 0.0))
        u += shift[:, None]
        room = np.minimum(1.0 - u.max(axis=1), u.min(axis=1))
        ymag = np.abs(yw).max(axis=1)
        yscale = np.where(ymag > np.maximum(room, 0.0), np.maximum(room, 0.0) / np.maximum(ymag, 1e-9), 1.0)
        u += yw * yscale[:, None]
        u = _clip(u, 0.0, 1.0)
        idle = self.armed & ~act
        u[idle] = self.idle_thrust
        u[~self.armed] = 0.0
        self.rate_int[~act] = 0.0
        self.u_cmd = u
        return u


def _constrain_xy(v0: np.ndarray, v1: np.ndarray, vmax: np.ndarray, finite: np.ndarray) -> np.ndarray:
    """PX4 ControlMath::constrainXY: keep v0 (position part) first, fill with v1 up to vmax."""
    total = v0 + v1
    tn = np.linalg.norm(total, axis=1)
    out = total.copy()
    over = tn > vmax
    if over.any():
        a0 = v0[over]
        a1 = v1[over]
        m = vmax[over]
        n0 = np.linalg.norm(a0, axis=1)
        res = np.empty_like(a0)
        only0 = n0 >= m
        res[only0] = a0[only0] / np.maximum(n0[only0], 1e-9)[:, None] * m[only0, None]
        rest = ~only0
        if rest.any():
            b0, b1, mm = a0[rest], a1[rest], m[rest]
            # Scale v1 by s >= 0 so that |b0 + s b1| = mm.
            aa = (b1 * b1).sum(axis=1)
            bb = 2 * (b0 * b1).sum(axis=1)
            cc = (b0 * b0).sum(axis=1) - mm * mm
            disc = np.sqrt(np.maximum(bb * bb - 4 * aa * cc, 0.0))
            s = np.where(aa > 1e-12, (-bb + disc) / (2 * np.maximum(aa, 1e-12)), 0.0)
            res[rest] = b0 + s[:, None] * b1
        out[over] = res
    return np.where(finite, out, np.nan)


def _limit_tilt(body_z: np.ndarray, tilt_max: np.ndarray) -> np.ndarray:
    """PX4 ControlMath::limitTilt against world up (0,0,1)."""
    cos_t = _clip(body_z[:, 2], -1.0, 1.0)
    ang = np.arccos(cos_t)
    over = ang > tilt_max
    if not over.any():
        return body_z
    bz = body_z.copy()
    xy = bz[over, :2]
    nxy = np.linalg.norm(xy, axis=1, keepdims=True)
    dirn = xy / np.maximum(nxy, 1e-9)
    tm = tilt_max[over]
    bz[over, 0:2] = dirn * np.sin(tm)[:, None]
    bz[over, 2] = np.cos(tm)
    return bz


def _thrust_to_attitude(thr: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Body z opposite the thrust, heading yaw -> wxyz quaternion (PX4 bodyzToAttitude)."""
    n = thr.shape[0]
    bz = -thr
    nz = np.linalg.norm(bz, axis=1, keepdims=True)
    bz = np.where(nz > 1e-6, bz / np.maximum(nz, 1e-9), np.array([0.0, 0.0, 1.0]))
    y_c = np.column_stack((-np.sin(yaw), np.cos(yaw), np.zeros(n)))
    bx = np.cross(y_c, bz)
    flip = bz[:, 2] < 0
    bx[flip] = -bx[flip]
    bx /= np.maximum(np.linalg.norm(bx, axis=1, keepdims=True), 1e-9)
    by = np.cross(bz, bx)
    r = np.stack((bx, by, bz), axis=2)  # columns
    return _rot_to_quat(r)


def _rot_to_quat(r: np.ndarray) -> np.ndarray:
    tr = r[:, 0, 0] + r[:, 1, 1] + r[:, 2, 2]
    q = np.empty((r.shape[0], 4))
    w = np.sqrt(np.maximum(1.0 + tr, 0.0)) / 2.0
    good = w > 1e-3
    q[good, 0] = w[good]
    q[good, 1] = (r[good, 2, 1] - r[good, 1, 2]) / (4 * w[good])
    q[good, 2] = (r[good, 0, 2] - r[good, 2, 0]) / (4 * w[good])
    q[good, 3] = (r[good, 1, 0] - r[good, 0, 1]) / (4 * w[good])
    for k in np.nonzero(~good)[0]:  # rare: rotations near 180 degrees
        m = r[k]
        i = int(np.argmax(np.diag(m)))
        j, l = (i + 1) % 3, (i + 2) % 3
        s = np.sqrt(max(1.0 + m[i, i] - m[j, j] - m[l, l], 1e-12)) * 2
        v = np.empty(4)
        v[0] = (m[l, j] - m[j, l]) / s
        v[1 + i] = 0.25 * s
        v[1 + j] = (m[j, i] + m[i, j]) / s
        v[1 + l] = (m[l, i] + m[i, l]) / s
        q[k] = v
    return q


def _body_z_of_ned_z(q: np.ndarray) -> np.ndarray:
    """World z axis (NED down) expressed in body frame: third row of R(q)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    return np.column_stack((2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))


def _qmul(a: tuple, b: tuple) -> tuple:
    """Hamilton product of quaternions given as (w, x, y, z) component arrays (no stacking: fast)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def _attitude_control(q: np.ndarray, qd: np.ndarray, gain: np.ndarray, yaw_w: np.ndarray) -> np.ndarray:
    """PX4 AttitudeControl::update: tilt first, yaw mixed in with weight yaw_w (component-wise)."""
    w, x, y, z = q.T
    dw, dx, dy, dz = qd.T
    # Body z axes (third columns of R) of the estimate and the setpoint, world frame.
    ex, ey, ez = 2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)
    fx, fy, fz = 2 * (dx * dz + dw * dy), 2 * (dy * dz - dw * dx), 1 - 2 * (dx * dx + dy * dy)
    # Shortest rotation from e_z to e_z_d applied to q -> reduced (tilt-only) setpoint.
    rw = 1.0 + _clip(ex * fx + ey * fy + ez * fz, -1.0, 1.0)
    rx, ry, rz = ey * fz - ez * fy, ez * fx - ex * fz, ex * fy - ey * fx
    nrm = np.sqrt(rw * rw + rx * rx + ry * ry + rz * rz)
    red = _qmul((rw / nrm, rx / nrm, ry / nrm, rz / nrm), (w, x, y, z))
    bad = rw < 1e-6  # opposite axes: use the full setpoint
    if bad.any():
        red = tuple(np.where(bad, d, r) for r, d in zip(red, (dw, dx, dy, dz), strict=True))
    mw, _, _, mz = _qmul((red[0], -red[1], -red[2], -red[3]), (dw, dx, dy, dz))
    sgn = np.where(mw >= 0, 1.0, -1.0)
    mw = _clip(mw * sgn, -1.0, 1.0)
    mz = _clip(mz * sgn, -1.0, 1.0)
    zero = np.zeros_like(mw)
    fin = _qmul(red, (np.cos(yaw_w * np.arccos(mw)), zero, zero, np.sin(yaw_w * np.arcsin(mz))))
    ew, ex_, ey_, ez_ = _qmul((w, -x, -y, -z), fin)
    k = 2.0 * np.where(ew >= 0, 1.0, -1.0)
    out = np.empty((len(w), 3))
    out[:, 0] = ex_ * k
    out[:, 1] = ey_ * k
    out[:, 2] = ez_ * k
    return out * gain
