"""The autopilot estimate's drift against the map: a 7-state Kalman filter fed by fixes and neighbours.

With `estimation.source: autopilot_fix` the daemon flies the autopilot's own (flow-based, drifting) position
estimate and corrects it by drift = autopilot position - map position = d - L v, v the autopilot's
velocity. State x = [d (3), r (3), L]: d the slow drift, r = dd/dt (the autopilot's velocity error: flow
scale, bias), L the lag of its position estimate (EKF2 fuses flow late; the simulated estimate trails by
0.18 s, which rotates with the velocity in every corner); constant-rate model with white noise on all.
A global fix measures the drift directly (Kalman update, gated); a camera detection of a neighbour
measures it through the neighbour's broadcast map position (covariance intersection on the drift, since
that estimate may already contain ours; the states follow their regression on it). O(1) per measurement,
no replays: measurements come in time order on the daemon's clock, and one older than the filter by at most
`max_backstep_s` is applied at the filter's time (cameras and fixes arrive within one loop period).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import chi2

from swarmpilot.errors import InputError

F64 = NDArray[np.float64]
D_, R_, L_ = slice(0, 3), slice(3, 6), 6
NX = 7
I3, I7 = np.eye(3), np.eye(NX)


@dataclass(frozen=True)
class DriftParams:
    """Noise model and gates of the drift filter (units in the names)."""

    drift_walk_m2_s: float = 1.0e-4  # white noise on d itself, m^2/s
    rate_walk_m2_s3: float = 1.0e-3  # white noise on r (the drift's acceleration), m^2/s^3
    vertical_walk_scale: float = 1.0  # both walks times this on z (a rangefinder height hardly drifts)
    init_rate_sigma_m_s: float = 0.1  # 1-sigma of r at the first fix, m/s
    init_lag_s: float = 0.0  # L at the first fix, s
    init_lag_sigma_s: float = 0.15  # its 1-sigma, s
    lag_walk_s2_s: float = 1.0e-5  # white noise on L, s^2/s
    max_lag_s: float = 0.5  # |L| is kept below this, s
    gate_probability: float = 0.9999  # chi-square gate of fixes and detections
    restart_after: int = 3  # this many gated fixes in a row restart the filter at the latest one
    max_rate_m_s: float = 0.5  # a larger rate is clamped (flow gone wrong, not drift)
    max_backstep_s: float = 0.1  # a measurement at most this much older than the filter is taken as now
    ci_weights: int = 24  # grid of the covariance-intersection weight

    def __post_init__(self) -> None:
        for name in ("drift_walk_m2_s", "rate_walk_m2_s3", "vertical_walk_scale", "init_rate_sigma_m_s",
                     "max_rate_m_s",
                     "max_backstep_s", "init_lag_sigma_s", "lag_walk_s2_s", "max_lag_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"DriftParams.{name}: must be a finite number >= 0, got {v!r}")
        if not 0.5 < self.gate_probability < 1:
            raise InputError(f"DriftParams.gate_probability: must be in (0.5, 1), "
                             f"got {self.gate_probability!r}")
        if self.restart_after < 1 or self.ci_weights < 2:
            raise InputError("DriftParams: restart_after >= 1 and ci_weights >= 2 needed")


@dataclass
class DriftStats:
    accepted: Counter = field(default_factory=Counter)  # kind -> n
    rejected: Counter = field(default_factory=Counter)  # (kind, reason) -> n
    restarts: int = 0


def ci_weight(Pa: F64, Pb: F64, n: int = 24) -> float:
    """Covariance-intersection weight w minimizing trace((w Pa^-1 + (1-w) Pb^-1)^-1), on a grid."""
    ws = np.linspace(0.02, 0.98, n)
    ia, ib = np.linalg.inv(Pa), np.linalg.inv(Pb)
    fused = np.linalg.inv(ws[:, None, None] * ia + (1 - ws)[:, None, None] * ib)
    return float(ws[int(np.argmin(np.trace(fused, axis1=1, axis2=2)))])


def ci_marginal_update(x: F64, P: F64, sl: slice, z: F64, R: F64, n_weights: int = 24,
                       pinned: tuple[int, ...] = ()) -> tuple[F64, F64]:
    """ci_linear_update of the marginal x[sl]."""
    H = np.eye(len(x))[sl]
    return ci_linear_update(x, P, H, z, R, n_weights, pinned)


def ci_linear_update(x: F64, P: F64, H: F64, z: F64, R: F64, n_weights: int = 24,
                     pinned: tuple[int, ...] = ()) -> tuple[F64, F64]:
    """Covariance intersection of h = H x with an estimate z of it (covariance R) of unknown correlation;
    the state follows its regression on h (P - G (Phh - Pf) G^T stays PSD; inflating the whole state by
    1/w instead would blow up the unobserved parts at the camera rate). `pinned` states (consider
    states) keep their value and their rows of P. Returns (x, P)."""
    Phh = H @ P @ H.T
    w = ci_weight(Phh, R, n_weights)
    ia, ib = np.linalg.inv(Phh), np.linalg.inv(R)
    Pf = np.linalg.inv(w * ia + (1 - w) * ib)
    h = H @ x
    hf = Pf @ (w * ia @ h + (1 - w) * ib @ z)
    G = P @ H.T @ ia
    G[list(pinned)] = 0.0
    P_new = P - G @ (Phh - Pf) @ G.T
    return x + G @ (hf - h), 0.5 * (P_new + P_new.T)


class DriftFilter:
    """Drift d, its rate r and the lag L of the autopilot's estimate (module docstring). Times are the
    daemon's clock, s."""

    def __init__(self, params: DriftParams | None = None) -> None:
        self.params = params or DriftParams()
        self.x = np.zeros(NX)
        self.P = np.eye(NX)
        self.t_s = -math.inf
        self.initialized = False
        self.stats = DriftStats()
        self._misses = 0
        self._gate = {3: float(chi2.ppf(self.params.gate_probability, 3))}

    # --- outputs ---------------------------------------------------------------------------------
    def drift_m(self, vel_m_s: ArrayLike = (0.0, 0.0, 0.0)) -> F64:
        """Autopilot position minus map position while the autopilot's velocity is vel_m_s."""
        return self.x[D_] - self.lag_s * np.asarray(vel_m_s, float).reshape(3)

    @property
    def lag_s(self) -> float:
        lim = self.params.max_lag_s
        return float(min(max(self.x[L_], -lim), lim))

    @property
    def rate_m_s(self) -> F64:
        """The drift's rate, clamped to max_rate_m_s."""
        r = self.x[R_]
        n = float(np.linalg.norm(r))
        lim = self.params.max_rate_m_s
        return r * (lim / n) if n > lim else r.copy()

    def drift_cov_m2(self, vel_m_s: ArrayLike = (0.0, 0.0, 0.0)) -> F64:
        H = self._h(vel_m_s)
        return H @ self.P @ H.T

    @staticmethod
    def _h(vel_m_s: ArrayLike) -> F64:
        H = np.zeros((3, NX))
        H[:, D_] = I3
        H[:, L_] = -np.asarray(vel_m_s, float).reshape(3)
        return H

    # --- time ------------------------------------------------------------------------------------
    def predict(self, t_s: float) -> bool:
        """Propagate to t_s (later than the filter, or within max_backstep_s before it: no-op)."""
        if not self.initialized:
            return False
        dt = float(t_s) - self.t_s
        if not math.isfinite(dt) or dt < -self.params.max_backstep_s:
            return False
        if dt <= 0.0:
            return True
        dt = min(dt, 30.0)
        F = I7.copy()
        F[D_, R_] = I3 * dt
        qd, qr = self.params.drift_walk_m2_s, self.params.rate_walk_m2_s3
        Q = np.zeros((NX, NX))
        Q[L_, L_] = self.params.lag_walk_s2_s * dt
        axes = np.diag([1.0, 1.0, self.params.vertical_walk_scale])
        Q[D_, D_] = axes * (qd * dt + qr * dt**3 / 3.0)
        Q[D_, R_] = Q[R_, D_] = axes * (qr * dt**2 / 2.0)
        Q[R_, R_] = axes * (qr * dt)
        self.x = F @ self.x
        self.P = F @ self.P @ F.T + Q
        self.P = 0.5 * (self.P + self.P.T)
        self.t_s = float(t_s)
        return True

    def reset(self, t_s: float, drift_m: ArrayLike, sigma_m: float,
              vel_m_s: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        p = self.params
        self.x = np.zeros(NX)
        self.x[L_] = p.init_lag_s
        self.x[D_] = np.asarray(drift_m, float).reshape(3) + p.init_lag_s * np.asarray(vel_m_s, float)
        self.P = np.zeros((NX, NX))
        self.P[D_, D_] = I3 * float(sigma_m) ** 2
        self.P[R_, R_] = I3 * p.init_rate_sigma_m_s**2
        self.P[L_, L_] = p.init_lag_sigma_s**2
        self.t_s = float(t_s)
        self.initialized = True
        self._misses = 0

    # --- updates ---------------------------------------------------------------------------------
    def _valid(self, kind: str, t_s: float, z: F64, R: F64, v: F64) -> bool:
        """Finite inputs and a positive-definite R; else counted (kind, reason) and False."""
        if not (math.isfinite(t_s) and np.isfinite(z).all() and np.isfinite(R).all()
                and np.isfinite(v).all()):
            self.stats.rejected[(kind, "nan")] += 1
            return False
        if np.linalg.eigvalsh(R).min() <= 0.0:
            self.stats.rejected[(kind, "singular")] += 1
            return False
        return True

    def _innovation(self, z: F64, R: F64, v: F64) -> tuple[F64, F64, F64, bool]:
        """(H, y, S, inside the gate) of a drift measurement z taken at autopilot velocity v."""
        H = self._h(v)
        y = z - H @ self.x
        S = H @ self.P @ H.T + R
        return H, y, S, float(y @ np.linalg.solve(S, y)) <= self._gate[3]

    def update_fix(self, t_s: float, drift_meas_m: ArrayLike, sigma_m: float,
                   vel_m_s: ArrayLike = (0.0, 0.0, 0.0)) -> bool:
        """A global fix as a drift measurement (autopilot position - fix position), 1-sigma sigma_m, taken
        while the autopilot's velocity was vel_m_s."""
        z = np.asarray(drift_meas_m, float).reshape(3)
        v = np.asarray(vel_m_s, float).reshape(3)
        sg = float(sigma_m)
        R = I3 * sg**2 if math.isfinite(sg) else np.full((3, 3), np.nan)
        if not self._valid("fix", float(t_s), z, R, v):
            return False
        if not self.initialized:
            self.reset(t_s, z, sg, v)
            self.stats.accepted["fix"] += 1
            return True
        if not self.predict(t_s):
            self.stats.rejected[("fix", "out_of_order")] += 1
            return False
        H, y, S, inside = self._innovation(z, R, v)
        if not inside:
            self._misses += 1
            self.stats.rejected[("fix", "gate")] += 1
            if self._misses >= self.params.restart_after:  # the fixes agree with each other, not with us
                self.reset(t_s, z, sg, v)
                self.stats.restarts += 1
            return False
        self._misses = 0
        K = self.P @ H.T @ np.linalg.inv(S)
        A = I7 - K @ H
        self.x = self.x + K @ y
        self.P = A @ self.P @ A.T + K @ R @ K.T  # Joseph form
        self.P = 0.5 * (self.P + self.P.T)
        self.stats.accepted["fix"] += 1
        return True

    def update_relative(self, t_s: float, drift_meas_m: ArrayLike, cov_m2: ArrayLike,
                        vel_m_s: ArrayLike = (0.0, 0.0, 0.0)) -> bool:
        """A drift measurement through a neighbour (autopilot position - (neighbour's map position -
        measured offset)), covariance cov_m2 (the neighbour's plus the detection's), fused by covariance
        intersection. Needs the filter started by a fix: a neighbour's frame is no map origin."""
        z = np.asarray(drift_meas_m, float).reshape(3)
        R = np.asarray(cov_m2, float).reshape(3, 3)
        R = 0.5 * (R + R.T)
        v = np.asarray(vel_m_s, float).reshape(3)
        if not self._valid("neighbour", float(t_s), z, R, v):
            return False
        if not self.initialized:
            self.stats.rejected[("neighbour", "not_initialized")] += 1
            return False
        if not self.predict(t_s):
            self.stats.rejected[("neighbour", "out_of_order")] += 1
            return False
        H, _y, _S, inside = self._innovation(z, R, v)
        if not inside:
            self.stats.rejected[("neighbour", "gate")] += 1
            return False
        self.x, self.P = ci_linear_update(self.x, self.P, H, z, R, self.params.ci_weights)
        self.stats.accepted["neighbour"] += 1
        return True
