"""The virtual leader's path history indexed by horizontal arc length s (DESIGN 4)."""

from __future__ import annotations

import math

import numpy as np

from swarmpilot.formation.mathutil import sinc_unnormalised, wrap_angle, wrap_angles
from swarmpilot.formation.shape import FormationError, _finite
from swarmpilot.formation.trajectory import LeaderTrajectory

_MIN_CHORD_M = 1e-7  # closer samples are the same place (only t and z are updated)
_MAX_SPIN_RAD = 1e-4  # heading change tolerated without horizontal motion (solver noise)
_MAX_PIECE_TURN_RAD = math.pi / 4  # append_trajectory subdivides arcs so each piece turns less


class LeaderPath:
    """Leader history as samples (t, x, y, z, heading, s); between samples it is the constant-curvature arc.

    Arc length s grows by the arc between consecutive samples (exact for the leader model of DESIGN 5).
    Before the earliest sample the path is the straight line behind it along its heading (the virtual
    history at the start and right after ``reset``); past the latest sample it extends straight ahead.
    ``keep_m`` (>= the largest p of any shape used) lets old samples be dropped; None keeps all.
    """

    def __init__(
        self,
        t_s: float | None = None,
        pos_map_m=None,
        heading_rad: float | None = None,
        *,
        keep_m: float | None = None,
        capacity: int = 256,
    ) -> None:
        if keep_m is not None:
            keep_m = _finite(keep_m, "leader path keep_m")
            if keep_m <= 0.0:
                raise FormationError(f"leader path keep_m must be > 0, got {keep_m:g}")
        self._keep_m = keep_m
        cap = max(int(capacity), 4)
        self._d = np.zeros((9, cap))  # rows: t x y z phi s kappa corr_x corr_y  (segment k -> k+1 in col k)
        self._i0 = 0
        self._n = 0
        self._s_end = 0.0
        if t_s is not None or pos_map_m is not None or heading_rad is not None:
            if t_s is None or pos_map_m is None or heading_rad is None:
                raise FormationError("leader path: give all of t_s, pos_map_m, heading_rad or none")
            self.reset(pos_map_m, heading_rad, t_s)

    # --- state ---------------------------------------------------------------------------------
    def __len__(self) -> int:
        return self._n - self._i0

    def _need(self) -> None:
        if self._n == self._i0:
            raise FormationError("leader path is empty: construct it with a start pose or reset() it first")

    @property
    def end_t_s(self) -> float:
        self._need()
        return float(self._d[0, self._n - 1])

    @property
    def end_arc_m(self) -> float:
        """s of the latest sample: the leader's arc length now, if it was appended now."""
        self._need()
        return float(self._d[5, self._n - 1])

    @property
    def start_arc_m(self) -> float:
        self._need()
        return float(self._d[5, self._i0])

    @property
    def end_pos_map_m(self) -> np.ndarray:
        self._need()
        return self._d[1:4, self._n - 1].copy()

    @property
    def end_heading_rad(self) -> float:
        self._need()
        return wrap_angle(float(self._d[4, self._n - 1]))

    def samples(self) -> dict[str, np.ndarray]:
        """Copies of the stored samples: t_s, pos_map_m (m, 3), heading_rad (unwrapped), arc_m."""
        d = self._d[:, self._i0 : self._n]
        return {
            "t_s": d[0].copy(),
            "pos_map_m": d[1:4].T.copy(),
            "heading_rad": d[4].copy(),
            "arc_m": d[5].copy(),
        }

    def copy(self) -> LeaderPath:
        other = LeaderPath.__new__(LeaderPath)
        other._keep_m = self._keep_m
        other._d = self._d[:, self._i0 :].copy()
        other._i0, other._n = 0, self._n - self._i0
        other._s_end = self._s_end
        return other

    # --- building ------------------------------------------------------------------------------
    @staticmethod
    def _pose(pos_map_m, heading_rad) -> tuple[np.ndarray, float]:
        p = np.asarray(pos_map_m, dtype=float).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise FormationError(f"leader path: pos_map_m must be 3 finite numbers, got {pos_map_m!r}")
        return p, _finite(heading_rad, "leader path heading_rad")

    def reset(self, pos_map_m, heading_rad: float, t_s: float | None = None) -> None:
        """Forget the history: the leader now stands at pos with a straight virtual history behind it.

        Used at the start and right after a migration. s continues from the previous end (0 if empty).
        """
        p, phi = self._pose(pos_map_m, heading_rad)
        if t_s is None:
            self._need()
            t = self.end_t_s
        else:
            t = _finite(t_s, "leader path t_s")
        s = self._s_end if self._n > self._i0 else 0.0
        self._i0, self._n = 0, 1
        self._d[:, 0] = (t, p[0], p[1], p[2], phi, s, 0.0, 0.0, 0.0)
        self._s_end = s

    def append(self, t_s: float, pos_map_m, heading_rad: float) -> None:
        """Add the leader's pose at time t_s (not before the latest sample)."""
        p, heading = self._pose(pos_map_m, heading_rad)
        t = _finite(t_s, "leader path t_s")
        if self._n == self._i0:
            self.reset(p, heading, t)
            return
        k = self._n - 1
        d = self._d
        if t < d[0, k]:
            raise FormationError(f"leader path: time {t:.6f} s is before the latest sample {d[0, k]:.6f} s")
        dx, dy = p[0] - d[1, k], p[1] - d[2, k]
        c = math.hypot(dx, dy)
        dphi = wrap_angle(heading - d[4, k])
        if c < _MIN_CHORD_M:
            if abs(dphi) > _MAX_SPIN_RAD:
                raise FormationError(
                    f"leader path: heading changed by {dphi:.3g} rad without horizontal motion "
                    "(a turn in place is a migration: reset() the path)"
                )
            d[0, k], d[3, k] = t, p[2]
            return
        mid = d[4, k] + 0.5 * dphi
        cm, sm = math.cos(mid), math.sin(mid)
        if dx * cm + dy * sm <= 0.0:
            raise FormationError(
                f"leader path: the leader moved backwards between t={d[0, k]:.6f} s and t={t:.6f} s"
            )
        length = c / sinc_unnormalised(0.5 * dphi)
        if self._n == d.shape[1]:
            self._grow()
            d = self._d
            k = self._n - 1
        d[6, k] = dphi / length
        d[7, k] = dx - c * cm
        d[8, k] = dy - c * sm
        j = k + 1
        d[:, j] = (t, p[0], p[1], p[2], d[4, k] + dphi, d[5, k] + length, 0.0, 0.0, 0.0)
        self._n = j + 1
        self._s_end = float(d[5, j])
        if self._keep_m is not None:
            self._prune(self._s_end - self._keep_m)

    def _grow(self) -> None:
        m = self._n - self._i0
        cap = self._d.shape[1]
        if self._i0 > 0 and m < cap // 2:
            self._d[:, :m] = self._d[:, self._i0 : self._n]
        else:
            new = np.zeros((9, 2 * cap))
            new[:, :m] = self._d[:, self._i0 : self._n]
            self._d = new
        self._i0, self._n = 0, m

    def _prune(self, cutoff_arc_m: float) -> None:
        s = self._d[5, self._i0 : self._n]
        j = int(np.searchsorted(s, cutoff_arc_m, side="right")) - 1
        if j > 0:
            self._i0 += j

    def append_trajectory(self, traj: LeaderTrajectory, t_until_s: float) -> float | None:
        """Append the leader's motion along ``traj`` from the latest sample up to t_until_s, exactly.

        Samples go at every transition (arcs split so no piece turns more than 45 degrees), so the
        stored path and ``arc_at_time``/``z_at_time`` are exact for the model. When a migration
        (a turn alpha) not yet applied lies in the interval, it stops right before the turn and returns
        its time t_m: the caller then updates the shape (``reframe_shape`` or ``migrate``), calls
        ``reset(*traj.state_at(t_m)[:2], t_m)`` and calls again. Returns None when t_until_s is reached.
        A turn dated before the latest sample but not yet applied (a late trajectory) is reported at the
        latest sample's time. An empty path starts at the trajectory's start.
        """
        t_until = _finite(t_until_s, "leader path t_until_s")
        if self._n == self._i0:
            self.reset(traj.start_pos_map_m, traj.start_heading_rad, traj.t0_s)
        t_from = self.end_t_s
        if t_until <= t_from:
            return None
        kt = traj.knot_times_s
        late = [j for j, sg in enumerate(traj.segments) if sg.alpha_rad != 0.0 and kt[j] < t_from]
        if late and abs(wrap_angle(self.end_heading_rad - traj.state_at(t_from).heading_rad)) > 1e-6:
            return t_from  # a turn received after its time (latency): apply it now, where the path ends
        t_stop, stop_seg = t_until, -1
        for j, sg in enumerate(traj.segments):
            tm = float(kt[j])
            if sg.alpha_rad == 0.0 or tm < t_from or tm > t_until:
                continue
            if (
                tm == t_from
                and abs(wrap_angle(self.end_heading_rad - traj.headings_after_turn_rad[j])) < 1e-9
            ):
                continue  # already applied (the caller reset the path at t_m)
            t_stop, stop_seg = tm, j
            break
        inner = kt[(kt > t_from) & (kt < t_stop)]
        times = np.concatenate([[t_from], inner, [t_stop]])
        # subdivide long arcs: the turn over each interval is |omega| * dt of the segment inside it
        mid = traj.sample(0.5 * (times[:-1] + times[1:]))
        turns = np.abs(mid.omega_rad_s) * np.diff(times)
        pieces = np.maximum(1, np.ceil(turns / _MAX_PIECE_TURN_RAD)).astype(int)
        if np.any(pieces > 1):
            parts = [
                np.linspace(a, b, n + 1)[1:] for a, b, n in zip(times[:-1], times[1:], pieces, strict=True)
            ]
            ts = np.concatenate(parts)
        else:
            ts = times[1:]
        if stop_seg >= 0:
            ts = ts[:-1]
        if ts.size:
            st = traj.sample(ts)
            for i in range(ts.size):
                self.append(float(ts[i]), st.pos_map_m[i], float(st.heading_rad[i]))
        if stop_seg >= 0:
            self.append(t_stop, traj.knots[stop_seg], float(traj.knot_headings_rad[stop_seg]))
            return t_stop
        return None

    # --- queries -------------------------------------------------------------------------------
    def _eval(self, s):
        """Unwrapped heading and the arc pieces at arc length(s) s: x, y, phi, kappa (arrays of s's shape)."""
        self._need()
        d = self._d[:, self._i0 : self._n]
        s = np.asarray(s, dtype=float)
        S = d[5]
        m = S.shape[0]
        idx = np.searchsorted(S, s, side="right") - 1
        b = np.clip(idx, 0, m - 1)
        inside = (idx >= 0) & (idx < m - 1)
        u = s - S[b]
        kap = np.where(inside, d[6, b], 0.0)
        if m > 1:
            seg_len = np.diff(S)[np.minimum(b, m - 2)]
            frac = np.where(inside, u / seg_len, 0.0)
        else:
            frac = np.zeros_like(u)
        half = 0.5 * kap * u
        chord = u * sinc_unnormalised(half)
        a = d[4, b] + half
        x = d[1, b] + chord * np.cos(a) + frac * d[7, b]
        y = d[2, b] + chord * np.sin(a) + frac * d[8, b]
        return x, y, d[4, b] + kap * u, kap

    def pose_at_arc(self, s_m):
        """(xy (..., 2), heading_rad (...) wrapped, curvature_1_m (...)) at arc length(s) s_m."""
        x, y, phi, kap = self._eval(s_m)
        return np.stack([x, y], axis=-1), wrap_angles(phi), kap

    def arc_at_time(self, t_s):
        """s at time(s) t_s, linear between samples (exact for samples from append_trajectory); clamped."""
        self._need()
        d = self._d[:, self._i0 : self._n]
        return np.interp(t_s, d[0], d[5])

    def z_at_time(self, t_s):
        """Leader height at time(s) t_s, linear between samples; clamped."""
        self._need()
        d = self._d[:, self._i0 : self._n]
        return np.interp(t_s, d[0], d[3])
