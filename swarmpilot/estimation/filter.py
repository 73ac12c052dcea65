"""Per-vehicle Kalman filter: position and velocity in the map frame plus the accelerometer bias and the flow
scale error, predicted with the IMU, updated with optical flow, rangefinder, neighbours (covariance
intersection) and global fixes.

State x = [p_map (3), v_map (3), b_acc_flu (3), s_flow (1)]; the flow measures (1 + s_flow) times the body
velocity (lens and distance calibration), the bias that makes flow-only flight drift along its path.
Prediction: a_map = R (f_flu - b) + g, with zero-order hold of the last IMU sample between samples.
Updates use the Joseph form and keep P symmetric. Every input is an event on one time line: a measurement
older than the newest event (a delayed camera or flow sample) rolls the filter back to the snapshot before
it and replays the later events, within `max_delay_s`. Bad inputs (NaN, zero distance, quality 0,
out-of-order, too old, gated outliers) are rejected and counted in `stats`, never propagated or raised.
"""

from __future__ import annotations

import bisect
import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from swarmpilot.errors import InputError
from swarmpilot.estimation.drift import ci_marginal_update, ci_weight  # noqa: F401 (ci_weight: API)
from swarmpilot.estimation.types import (
    Estimate,
    FlowSample,
    GlobalFix,
    ImuSample,
    NeighbourEstimate,
    NeighbourObservation,
    RangeSample,
)
from swarmpilot.geometry.frames import rotation_matrix_from_quat_wxyz

F64 = NDArray[np.float64]
G_MAP_M_S2 = np.array([0.0, 0.0, -9.80665])
NX = 10
P_, V_, B_ = slice(0, 3), slice(3, 6), slice(6, 9)
S_ = 9
I3, I9 = np.eye(3), np.eye(NX)


@dataclass(frozen=True)
class FilterParams:
    """Noise model and gates. Densities are continuous-time (per sqrt(Hz))."""

    accel_noise_m_s2_sqrt_hz: float = 0.05  # accelerometer white noise plus unmodelled attitude error
    accel_bias_walk_m_s3_sqrt_hz: float = 0.003
    accel_bias_sigma0_m_s2: float = 0.1  # initial bias uncertainty
    flow_scale_sigma0: float = 0.03  # initial uncertainty of the flow scale error (relative)
    flow_scale_walk_per_sqrt_s: float = 0.0003
    # False: in Kalman updates the scale is a consider state (Schmidt): its uncertainty enters the covariance
    # but its mean is not updated. Flow-only flight observes it weakly, through IMU-vs-flow speed changes
    # that accel bias and attitude errors also explain, and learning it there made the drift worse.
    # The same holds in neighbour (CI) updates.
    flow_scale_learn: bool = False
    flow_rate_sigma_rad_s: float = 0.075  # compensated flow rate noise per sample (sensor + gyro)
    flow_distance_rel_sigma: float = 0.03  # relative error of the ground distance that scales the flow
    flow_min_quality: int = 50
    flow_max_tilt_rad: float = 0.7
    flow_min_integration_s: float = 0.005
    flow_max_integration_s: float = 0.5
    range_sigma_m: float = 0.01
    neighbour_vel_sigma_m_s: float = 0.3  # uncertainty of a neighbour's broadcast velocity (extrapolation)
    max_neighbour_age_s: float = 0.5
    gate_probability: float = 0.999  # chi-square gate on the innovation (Mahalanobis)
    max_delay_s: float = 0.5  # older measurements are rejected; newer ones are replayed in order
    ci_weights: int = 24  # grid size of the covariance-intersection weight search

    def __post_init__(self) -> None:
        for k in ("accel_noise_m_s2_sqrt_hz", "accel_bias_walk_m_s3_sqrt_hz", "accel_bias_sigma0_m_s2",
                  "flow_scale_sigma0", "flow_scale_walk_per_sqrt_s",
                  "flow_rate_sigma_rad_s", "flow_distance_rel_sigma", "range_sigma_m",
                  "neighbour_vel_sigma_m_s", "max_neighbour_age_s", "max_delay_s"):
            v = getattr(self, k)
            if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                raise InputError(f"FilterParams.{k}: must be a finite number >= 0, got {v!r}")
        if not 0.5 < self.gate_probability < 1:
            raise InputError("FilterParams.gate_probability: must be in (0.5, 1), "
                             f"got {self.gate_probability!r}")
        if self.ci_weights < 3:
            raise InputError("FilterParams.ci_weights: must be >= 3")


def _finite(*vals: Any) -> bool:
    for v in vals:
        if isinstance(v, float | int):
            if not math.isfinite(v):
                return False
        elif not np.isfinite(np.asarray(v, dtype=float)).all():
            return False
    return True


@dataclass
class FilterStats:
    """Accepted and rejected counts per input kind; `rejected[(kind, reason)]`."""

    accepted: Counter = field(default_factory=Counter)
    rejected: Counter = field(default_factory=Counter)
    replays: int = 0
    nis: dict[str, list[float]] = field(default_factory=dict)  # last NIS values per kind (for consistency)

    def reject(self, kind: str, reason: str) -> None:
        self.rejected[(kind, reason)] += 1

    def total_rejected(self, reason: str | None = None) -> int:
        return sum(v for (k, r), v in self.rejected.items() if reason is None or r == reason)


@dataclass
class _Event:
    t_s: float
    kind: str
    data: Any
    before: tuple | None = None  # filter state before this event (for replay)


class VehicleFilter:
    """One vehicle's filter. Call initialize(), then add() every sample in any order within max_delay_s."""

    def __init__(self, params: FilterParams | None = None, nis_log: int = 0) -> None:
        self.params = params or FilterParams()
        self.stats = FilterStats()
        self._nis_log = nis_log
        self.x = np.zeros(NX)
        self.P = np.eye(NX)
        self.t_s = math.nan
        self._imu: ImuSample | None = None
        self._rot = np.eye(3)
        self._events: list[_Event] = []
        self._last_t: dict[str, float] = {}
        self._counting = True
        self._gates = {k: float(chi2.ppf(self.params.gate_probability, k)) for k in (1, 2, 3)}
        self._handlers: dict[str, Callable[[Any], bool]] = {
            "imu": self._on_imu, "flow": self._update_flow, "range": self._update_range,
            "fix": self._update_fix,
        }

    # --- lifecycle ----------------------------------------------------------------------------------
    def initialize(self, t_s: float, pos_map_m: Any, pos_sigma_m: float = 0.05,
                   vel_map_m_s: Any = (0.0, 0.0, 0.0), vel_sigma_m_s: float = 0.05) -> None:
        if not (_finite(t_s, pos_map_m, vel_map_m_s, pos_sigma_m, vel_sigma_m_s)
                and pos_sigma_m > 0 and vel_sigma_m_s > 0):
            raise InputError("initialize: time, position, velocity and sigmas must be finite, sigmas > 0")
        self.x = np.zeros(NX)
        self.x[P_] = np.asarray(pos_map_m, float).reshape(3)
        self.x[V_] = np.asarray(vel_map_m_s, float).reshape(3)
        self.P = np.diag([pos_sigma_m**2] * 3 + [vel_sigma_m_s**2] * 3
                         + [self.params.accel_bias_sigma0_m_s2**2] * 3 + [self.params.flow_scale_sigma0**2])
        self.t_s = float(t_s)
        self._events = []
        self._last_t = {}

    @property
    def initialized(self) -> bool:
        return math.isfinite(self.t_s)

    def estimate(self) -> Estimate:
        return Estimate(self.t_s, tuple(self.x[P_]), tuple(self.x[V_]), tuple(self.x[B_]),  # type: ignore[arg-type]
                        float(self.x[S_]), self.P[P_, P_].copy(), self.P.copy())

    # --- input ---------------------------------------------------------------------------------------
    def add(self, sample: Any, neighbour: NeighbourEstimate | None = None) -> bool:
        """Feed one ImuSample, FlowSample, RangeSample, GlobalFix or NeighbourObservation (with the
        neighbour's broadcast estimate). True if it was used; otherwise the reason is counted in stats."""
        kind = {ImuSample: "imu", FlowSample: "flow", RangeSample: "range", GlobalFix: "fix",
                NeighbourObservation: "neighbour"}.get(type(sample))
        if kind is None:
            self.stats.reject("unknown", "type")
            return False
        if not self.initialized:
            self.stats.reject(kind, "not_initialized")
            return False
        t = sample.t_s
        if kind == "flow" and _finite(t, sample.integration_time_s):
            t = t - 0.5 * sample.integration_time_s  # the flow is the mean velocity over the interval
        if not _finite(t):
            self.stats.reject(kind, "nan")
            return False
        stream = kind if kind != "neighbour" else f"neighbour/{sample.neighbour_id}"
        if t <= self._last_t.get(stream, -math.inf):
            self.stats.reject(kind, "out_of_order")
            return False
        newest = self._events[-1].t_s if self._events else self.t_s
        if t < newest - self.params.max_delay_s or t < self.t_s - self.params.max_delay_s:
            self.stats.reject(kind, "too_old")
            return False
        if self._events and t < self._events[0].t_s:
            self.stats.reject(kind, "too_old")  # before the oldest snapshot we can return to
            return False
        if not self._events and t < self.t_s:
            self.stats.reject(kind, "too_old")
            return False
        self._last_t[stream] = t
        ev = _Event(t, kind, (sample, neighbour))
        if self._events and t < self._events[-1].t_s:
            i = bisect.bisect_right([e.t_s for e in self._events], t)
            before = self._events[i].before
            assert before is not None  # every event that ran has its snapshot
            self._restore(before)
            self._events.insert(i, ev)
            self.stats.replays += 1
            ok = self._run(ev)
            self._counting = False  # replayed events were counted when they first ran
            try:
                for j in range(i + 1, len(self._events)):
                    self._run(self._events[j])
            finally:
                self._counting = True
        else:
            self._events.append(ev)
            ok = self._run(ev)
        self._trim()
        return ok

    def _run(self, ev: _Event) -> bool:
        ev.before = self._snapshot()
        self._predict_to(ev.t_s)
        sample, nb = ev.data
        if ev.kind == "neighbour":
            return self._update_neighbour(sample, nb)
        return self._handlers[ev.kind](sample)

    def _reject(self, kind: str, reason: str) -> None:
        if self._counting:
            self.stats.reject(kind, reason)

    def _accept(self, kind: str) -> None:
        if self._counting:
            self.stats.accepted[kind] += 1

    def _snapshot(self) -> tuple:
        return (self.x.copy(), self.P.copy(), self.t_s, self._imu, self._rot.copy())

    def _restore(self, snap: tuple) -> None:
        self.x, self.P, self.t_s, self._imu, self._rot = snap[0].copy(), snap[1].copy(), snap[2], snap[3], \
            snap[4].copy()

    def _trim(self) -> None:
        newest = self._events[-1].t_s
        k = 0
        while k < len(self._events) - 1 and self._events[k].t_s < newest - self.params.max_delay_s:
            k += 1
        if k:
            del self._events[:k]

    # --- prediction ----------------------------------------------------------------------------------
    def _predict_to(self, t_s: float) -> None:
        dt = t_s - self.t_s
        if dt <= 0:
            return
        if self._imu is None:
            acc = np.zeros(3)  # no IMU yet: constant velocity
            rb = np.zeros((3, 3))
        else:
            f = np.asarray(self._imu.accel_flu_m_s2)
            acc = self._rot @ (f - self.x[B_]) + G_MAP_M_S2
            rb = self._rot
        self._propagate(dt, acc, rb)
        self.t_s = t_s

    def _propagate(self, dt: float, acc: F64, rb: F64) -> None:
        p = self.params
        x = self.x
        x[P_] += x[V_] * dt + 0.5 * acc * dt * dt
        x[V_] += acc * dt
        F = I9.copy()
        F[P_, V_] = I3 * dt
        F[P_, B_] = -0.5 * dt * dt * rb
        F[V_, B_] = -dt * rb
        qa = p.accel_noise_m_s2_sqrt_hz**2
        qb = p.accel_bias_walk_m_s3_sqrt_hz**2
        P = F @ self.P @ F.T
        d = np.arange(3)
        P[d, d] += qa * dt**3 / 3
        P[d, d + 3] += qa * dt**2 / 2
        P[d + 3, d] += qa * dt**2 / 2
        P[d + 3, d + 3] += qa * dt
        P[d + 6, d + 6] += qb * dt
        P[S_, S_] += p.flow_scale_walk_per_sqrt_s**2 * dt
        self.P = 0.5 * (P + P.T)

    def _on_imu(self, s: ImuSample) -> bool:
        q = s.q_map_from_body_wxyz
        if not _finite(s.accel_flu_m_s2, q) or np.linalg.norm(q) < 0.5:
            self._reject("imu", "nan")
            return False
        if np.linalg.norm(s.accel_flu_m_s2) > 200.0:
            self._reject("imu", "implausible")
            return False
        self._imu = s
        self._rot = rotation_matrix_from_quat_wxyz(s.q_map_from_body_wxyz)
        self._accept("imu")
        return True

    # --- updates -------------------------------------------------------------------------------------
    def _kalman(self, kind: str, y: F64, H: F64, R: F64, P: F64 | None = None,
                gate: bool = True) -> bool:
        """Gated Joseph-form update with innovation y = z - h(x). P overrides the prior covariance (CI)."""
        P0 = self.P if P is None else P
        S = H @ P0 @ H.T + R
        try:
            S_inv = np.linalg.inv(S)
        except np.linalg.LinAlgError:
            self._reject(kind, "singular")
            return False
        d2 = float(y @ S_inv @ y)
        if gate and not d2 <= self._gates[len(y)]:
            self._reject(kind, "gate")
            return False
        K = P0 @ H.T @ S_inv
        if not self.params.flow_scale_learn:
            K[S_] = 0.0  # consider state: Joseph form below stays exact for this suboptimal gain
        self.x = self.x + K @ y
        A = I9 - K @ H
        self.P = A @ P0 @ A.T + K @ R @ K.T
        self.P = 0.5 * (self.P + self.P.T)
        self._accept(kind)
        if self._nis_log and self._counting:
            log = self.stats.nis.setdefault(kind, [])
            log.append(d2)
            if len(log) > self._nis_log:
                del log[: len(log) - self._nis_log]
        return True

    def _update_flow(self, s: FlowSample) -> bool:
        p = self.params
        if not _finite(s.flow_xy_flu_rad, s.gyro_xy_flu_rad, s.integration_time_s, s.quality):
            self._reject("flow", "nan")
            return False
        if s.quality <= 0:
            self._reject("flow", "quality_zero")
            return False
        if s.quality < p.flow_min_quality:
            self._reject("flow", "low_quality")
            return False
        T = s.integration_time_s
        if not p.flow_min_integration_s <= T <= p.flow_max_integration_s:
            self._reject("flow", "integration_time")
            return False
        R_mb = self._rot
        cos_tilt = float(R_mb[2, 2])
        if cos_tilt < math.cos(p.flow_max_tilt_rad):
            self._reject("flow", "tilt")
            return False
        d = s.distance_m
        if math.isnan(d):
            d = self.x[2] / cos_tilt  # own height over the flat floor, scaled by the tilt
        elif not math.isfinite(d) or d <= 0:
            self._reject("flow", "zero_distance" if d == 0 else "bad_distance")
            return False
        if d < 0.05:
            self._reject("flow", "zero_distance")
            return False
        wx = (s.flow_xy_flu_rad[0] - s.gyro_xy_flu_rad[0]) / T
        wy = (s.flow_xy_flu_rad[1] - s.gyro_xy_flu_rad[1]) / T
        z = np.array([-wy * d, wx * d])  # body-frame horizontal velocity, times (1 + s_flow)
        k = 1.0 + self.x[S_]
        rt = R_mb.T[:2, :]
        vb = rt @ self.x[V_]
        H = np.zeros((2, NX))
        H[:, V_] = k * rt
        H[:, S_] = vb
        y = z - k * vb
        sig2 = (d * p.flow_rate_sigma_rad_s) ** 2 + (p.flow_distance_rel_sigma**2) * float(z @ z) / 2
        return self._kalman("flow", y, H, np.eye(2) * sig2)

    def _update_range(self, s: RangeSample) -> bool:
        p = self.params
        d = s.distance_m
        if not _finite(d):
            self._reject("range", "nan")
            return False
        if d <= 0:
            self._reject("range", "zero_distance")
            return False
        if not (s.min_distance_m <= d <= s.max_distance_m):
            self._reject("range", "out_of_range")
            return False
        cos_tilt = float(self._rot[2, 2])
        if cos_tilt < math.cos(p.flow_max_tilt_rad):
            self._reject("range", "tilt")
            return False
        H = np.zeros((1, NX))
        H[0, 2] = 1.0
        y = np.array([d * cos_tilt - self.x[2]])
        return self._kalman("range", y, H, np.array([[(p.range_sigma_m * cos_tilt) ** 2]]))

    def _update_fix(self, s: GlobalFix) -> bool:
        if not _finite(s.pos_map_m, s.sigma_m) or s.sigma_m <= 0:
            self._reject("fix", "nan")
            return False
        H = np.zeros((3, NX))
        H[:, P_] = np.eye(3)
        return self._kalman("fix", np.asarray(s.pos_map_m) - self.x[P_], H, np.eye(3) * s.sigma_m**2)

    def _update_neighbour(self, obs: NeighbourObservation, nb: NeighbourEstimate | None) -> bool:
        """Own position from a neighbour's broadcast minus the measured offset, fused by covariance
        intersection: the neighbour's estimate may already contain ours, so their correlation is unknown."""
        p = self.params
        if nb is None or nb.id != obs.neighbour_id:
            self._reject("neighbour", "no_estimate")
            return False
        if not _finite(obs.rel_pos_map_m, obs.rel_cov_map_m2, nb.pos_map_m, nb.vel_map_m_s, nb.pos_cov_m2,
                       nb.t_s):
            self._reject("neighbour", "nan")
            return False
        if abs(obs.t_s - nb.t_s) > p.max_neighbour_age_s:
            self._reject("neighbour", "stale_estimate")
            return False
        if float(np.linalg.norm(obs.rel_pos_map_m)) < 1e-3:
            self._reject("neighbour", "zero_distance")
            return False
        p_nb, c_nb = nb.predicted(obs.t_s, p.neighbour_vel_sigma_m_s)
        z = p_nb - np.asarray(obs.rel_pos_map_m)
        R = c_nb + np.asarray(obs.rel_cov_map_m2)
        R = 0.5 * (R + R.T)
        if np.linalg.eigvalsh(R).min() <= 0:
            self._reject("neighbour", "singular")
            return False
        y = z - self.x[P_]
        Ppp = self.P[P_, P_]
        try:
            d2 = float(y @ np.linalg.solve(Ppp + R, y))
        except np.linalg.LinAlgError:
            self._reject("neighbour", "singular")
            return False
        if not d2 <= self._gates[3]:
            self._reject("neighbour", "gate")
            return False
        # Relative positions carry no scale information: the flow scale is a consider state here (moving it
        # through its correlation with position made the whole formation drift).
        pinned = () if self.params.flow_scale_learn else (S_,)
        self.x, self.P = ci_marginal_update(self.x, self.P, P_, z, R, p.ci_weights, pinned)
        self._accept("neighbour")
        if self._nis_log and self._counting:
            log = self.stats.nis.setdefault("neighbour", [])
            log.append(d2)
            del log[: max(len(log) - self._nis_log, 0)]
        return True
