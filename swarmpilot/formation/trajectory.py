"""The virtual leader's numeric kinematic model (DESIGN 5): piecewise-constant inputs on exact arcs."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from swarmpilot.formation.mathutil import sinc_unnormalised, wrap_angle, wrap_angles
from swarmpilot.formation.shape import FormationError, _finite

#: |v_h| at or below this counts as stopped for a turn (solvers return ~1e-12 instead of 0).
STOPPED_V_H_M_S = 1e-9


@dataclass(frozen=True)
class LeaderSegment:
    """One transition: first the turn alpha (only when v_h == 0), then constant inputs for duration_s."""

    duration_s: float
    v_h_m_s: float
    v_v_m_s: float
    omega_rad_s: float
    alpha_rad: float = 0.0

    def __post_init__(self) -> None:
        for name in ("duration_s", "v_h_m_s", "v_v_m_s", "omega_rad_s", "alpha_rad"):
            object.__setattr__(self, name, _finite(getattr(self, name), f"leader segment {name}"))
        if self.duration_s < 0.0:
            raise FormationError(f"leader segment duration_s must be >= 0, got {self.duration_s:g}")
        if self.v_h_m_s < -STOPPED_V_H_M_S:
            raise FormationError(f"leader segment v_h_m_s must be >= 0, got {self.v_h_m_s:g}")
        if self.alpha_rad != 0.0 and abs(self.v_h_m_s) > STOPPED_V_H_M_S:
            raise FormationError(
                f"leader segment: a turn alpha_rad={self.alpha_rad:g} needs v_h_m_s == 0, "
                f"got {self.v_h_m_s:g}"
            )


class LeaderState(NamedTuple):
    """The leader at one time; heading wrapped to [-pi, pi); arc_length_m is s since t0."""

    pos_map_m: np.ndarray
    heading_rad: float
    v_h_m_s: float
    v_v_m_s: float
    omega_rad_s: float
    arc_length_m: float


class LeaderSamples(NamedTuple):
    """The leader at many times: pos (T, 3), the rest (T,)."""

    pos_map_m: np.ndarray
    heading_rad: np.ndarray
    v_h_m_s: np.ndarray
    v_v_m_s: np.ndarray
    omega_rad_s: np.ndarray
    arc_length_m: np.ndarray


@dataclass(frozen=True)
class LeaderTrajectory:
    """Leader motion from absolute time t0_s: segments applied in order; holds (zero speed) after the end.

    Within a segment of duration tau the heading turns by omega*tau, z rises by v_v*tau and the
    horizontal position moves by the chord v_h*tau*sinc(omega*tau/2) at heading phi + omega*tau/2.
    A turn alpha also moves the leader when ``migration_radius_m`` r > 0: it pivots about the point r
    behind it (the envelope centre C when it sits at C + r*dir(phi), r = R_f + eps; DESIGN 4). Before
    t0 the leader holds at the start.
    """

    t0_s: float
    start_pos_map_m: tuple[float, float, float]
    start_heading_rad: float
    segments: tuple[LeaderSegment, ...]
    migration_radius_m: float = 0.0
    _kt: np.ndarray = field(init=False, repr=False, compare=False)
    _kpos: np.ndarray = field(init=False, repr=False, compare=False)
    _kphi: np.ndarray = field(init=False, repr=False, compare=False)
    _ks: np.ndarray = field(init=False, repr=False, compare=False)
    _ppos: np.ndarray = field(init=False, repr=False, compare=False)
    _pphi: np.ndarray = field(init=False, repr=False, compare=False)
    _u: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "t0_s", _finite(self.t0_s, "leader trajectory t0_s"))
        pos = np.asarray(self.start_pos_map_m, dtype=float)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise FormationError(
                f"leader trajectory start_pos_map_m must be 3 finite numbers, got {self.start_pos_map_m!r}"
            )
        object.__setattr__(self, "start_pos_map_m", tuple(float(v) for v in pos))
        phi0 = _finite(self.start_heading_rad, "leader trajectory start_heading_rad")
        object.__setattr__(self, "start_heading_rad", phi0)
        r = _finite(self.migration_radius_m, "leader trajectory migration_radius_m")
        if r < 0.0:
            raise FormationError(f"leader trajectory migration_radius_m must be >= 0, got {r:g}")
        object.__setattr__(self, "migration_radius_m", r)
        segs = tuple(self.segments)
        for s in segs:
            if not isinstance(s, LeaderSegment):
                raise FormationError(f"leader trajectory segments must be LeaderSegment, got {s!r}")
        object.__setattr__(self, "segments", segs)

        k = len(segs)
        kt = np.empty(k + 1)
        kpos = np.empty((k + 1, 3))
        kphi = np.empty(k + 1)
        ks = np.empty(k + 1)
        ppos = np.empty((k, 3))
        pphi = np.empty(k)
        u = np.array([[s.duration_s, s.v_h_m_s, s.v_v_m_s, s.omega_rad_s] for s in segs]).reshape(k, 4)
        kt[0], kpos[0], kphi[0], ks[0] = self.t0_s, pos, phi0, 0.0
        for j, sg in enumerate(segs):
            phi, p = kphi[j], kpos[j].copy()
            if sg.alpha_rad != 0.0:
                psi = phi + sg.alpha_rad
                p[0] += r * (math.cos(psi) - math.cos(phi))
                p[1] += r * (math.sin(psi) - math.sin(phi))
                phi = psi
            ppos[j], pphi[j] = p, phi
            tau, vh = sg.duration_s, max(sg.v_h_m_s, 0.0)
            half = 0.5 * sg.omega_rad_s * tau
            chord = vh * tau * sinc_unnormalised(half)
            kpos[j + 1, 0] = p[0] + chord * math.cos(phi + half)
            kpos[j + 1, 1] = p[1] + chord * math.sin(phi + half)
            kpos[j + 1, 2] = p[2] + sg.v_v_m_s * tau
            kphi[j + 1] = phi + sg.omega_rad_s * tau
            ks[j + 1] = ks[j] + vh * tau
            kt[j + 1] = kt[j] + tau
        for a in (kt, kpos, kphi, ks, ppos, pphi, u):
            a.flags.writeable = False
        for name, a in (
            ("_kt", kt),
            ("_kpos", kpos),
            ("_kphi", kphi),
            ("_ks", ks),
            ("_ppos", ppos),
            ("_pphi", pphi),
            ("_u", u),
        ):
            object.__setattr__(self, name, a)

    # --- summary -------------------------------------------------------------------------------
    @property
    def end_time_s(self) -> float:
        return float(self._kt[-1])

    @property
    def knot_times_s(self) -> np.ndarray:
        """(K+1,) absolute times of the transitions (start, each segment end)."""
        return self._kt

    @property
    def knots(self) -> np.ndarray:
        """(K+1, 3) positions at the transitions, before any turn at that transition."""
        return self._kpos

    @property
    def knot_headings_rad(self) -> np.ndarray:
        """(K+1,) unwrapped headings at the transitions, before any turn at that transition."""
        return self._kphi

    @property
    def knots_after_turn(self) -> np.ndarray:
        """(K, 3) start position of each segment after its turn (differs only for migrations)."""
        return self._ppos

    @property
    def headings_after_turn_rad(self) -> np.ndarray:
        """(K,) unwrapped heading of each segment after its turn."""
        return self._pphi

    @property
    def migrations(self) -> tuple[tuple[float, float], ...]:
        """((t_s, alpha_rad), ...) of the turning maneuvers."""
        return tuple(
            (float(self._kt[j]), s.alpha_rad) for j, s in enumerate(self.segments) if s.alpha_rad != 0.0
        )

    @property
    def total_arc_length_m(self) -> float:
        return float(self._ks[-1])

    # --- evaluation ----------------------------------------------------------------------------
    def state_at(self, t_s: float) -> LeaderState:
        """The leader at absolute time t_s (scalar fast path)."""
        t = float(t_s)
        kt = self._kt
        nseg = len(self.segments)
        if t < kt[0] or nseg == 0:
            return LeaderState(
                np.array(self.start_pos_map_m), wrap_angle(self.start_heading_rad), 0.0, 0.0, 0.0, 0.0
            )
        j = int(np.searchsorted(kt, t, side="right")) - 1
        if j >= nseg:
            return LeaderState(
                self._kpos[-1].copy(), wrap_angle(float(self._kphi[-1])), 0.0, 0.0, 0.0, float(self._ks[-1])
            )
        _, vh, vv, om = self._u[j]
        vh = max(vh, 0.0)
        tau = t - kt[j]
        phi = self._pphi[j]
        half = 0.5 * om * tau
        chord = vh * tau * sinc_unnormalised(half)
        p0 = self._ppos[j]
        pos = np.array(
            [p0[0] + chord * math.cos(phi + half), p0[1] + chord * math.sin(phi + half), p0[2] + vv * tau]
        )
        return LeaderState(
            pos,
            wrap_angle(float(phi + om * tau)),
            float(vh),
            float(vv),
            float(om),
            float(self._ks[j] + vh * tau),
        )

    def sample(self, t_s) -> LeaderSamples:
        """The leader at each time of ``t_s`` (any 1D array), vectorised."""
        t = np.asarray(t_s, dtype=float).reshape(-1)
        nseg = len(self.segments)
        m = t.shape[0]
        if nseg == 0:
            pos = np.broadcast_to(np.array(self.start_pos_map_m), (m, 3)).copy()
            z = np.zeros(m)
            return LeaderSamples(
                pos, np.full(m, wrap_angle(self.start_heading_rad)), z, z.copy(), z.copy(), z.copy()
            )
        j = np.searchsorted(self._kt, t, side="right") - 1
        before = j < 0
        after = j >= nseg
        jc = np.clip(j, 0, nseg - 1)
        u = self._u[jc]
        dur, vh, vv, om = u[:, 0], np.maximum(u[:, 1], 0.0), u[:, 2], u[:, 3]
        moving = ~(before | after)
        vh = np.where(moving, vh, 0.0)
        vv = np.where(moving, vv, 0.0)
        om = np.where(moving, om, 0.0)
        tau = np.clip(t - self._kt[jc], 0.0, dur)
        phi0 = self._pphi[jc]
        half = 0.5 * om * tau
        chord = vh * tau * sinc_unnormalised(half)
        a = phi0 + half
        p0 = self._ppos[jc]
        pos = np.empty((m, 3))
        pos[:, 0] = p0[:, 0] + chord * np.cos(a)
        pos[:, 1] = p0[:, 1] + chord * np.sin(a)
        pos[:, 2] = p0[:, 2] + vv * tau
        heading = phi0 + om * tau
        arc = self._ks[jc] + vh * tau
        if np.any(after):
            pos[after] = self._kpos[-1]
            heading[after] = self._kphi[-1]
            arc[after] = self._ks[-1]
        if np.any(before):
            pos[before] = self.start_pos_map_m
            heading[before] = self.start_heading_rad
            arc[before] = 0.0
        return LeaderSamples(pos, wrap_angles(heading), vh, vv, om, arc)


def brake_to_rest(segments, a_max_m_s2: float, step_s: float) -> tuple[LeaderSegment, ...]:
    """The same path, its last stretch re-timed to end at rest: constant deceleration a_max_m_s2 in
    pieces of at most step_s (each a speed change <= a_max_m_s2 * step_s), with every piece keeping the
    curvature and climb ratio of the segment it lies on. The path, and so every follower's slot
    geometry and clearance, is unchanged; only the timing of its end is. A plan ends where it enters
    the target sphere, at speed: flown as planned, the leader stopped dead from 0.5-0.7 m/s and the
    followers overshot their slots by their braking distance (two met at 0.299 m, /tmp/s38t_1).
    Left as it is: no motion, an end already slower than one step's change, or a turn (or a stop)
    within the braking distance."""
    segs = list(segments)
    a = float(a_max_m_s2)
    if not segs or not (a > 0.0 and step_s > 0.0):
        return tuple(segs)
    last = segs[-1]
    if last.alpha_rad != 0.0 or last.v_h_m_s <= a * step_s:
        return tuple(segs)
    tail: list[tuple[float, float, float]] = []  # (arc m, curvature 1/m, climb per arc) from the cut on
    acc_arc = 0.0
    cut = None
    for j in range(len(segs) - 1, -1, -1):
        sg = segs[j]
        if sg.alpha_rad != 0.0 or sg.v_h_m_s <= STOPPED_V_H_M_S:
            return tuple(segs)
        arc = sg.v_h_m_s * sg.duration_s
        need = sg.v_h_m_s ** 2 / (2.0 * a)
        k, r = sg.omega_rad_s / sg.v_h_m_s, sg.v_v_m_s / sg.v_h_m_s
        if acc_arc + arc >= need:
            part = need - acc_arc
            tail.insert(0, (part, k, r))
            cut = (j, (arc - part) / sg.v_h_m_s, sg.v_h_m_s, need)
            break
        tail.insert(0, (arc, k, r))
        acc_arc += arc
    if cut is None:  # shorter than the braking distance from its first speed: brake over all of it
        j, v0, length = 0, segs[0].v_h_m_s, acc_arc
        a = v0 * v0 / (2.0 * length)
        head: list[LeaderSegment] = []
    else:
        j, head_s, v0, length = cut
        head = segs[:j] + ([replace(segs[j], duration_s=head_s)] if head_s > 1e-9 else [])
    total_s = v0 / a
    n = max(1, math.ceil(total_s / step_s - 1e-9))
    dt = total_s / n
    out = list(head)
    i_tail, left = 0, tail[0][0]  # the tail piece being laid and the arc left on it
    for i in range(n):
        ds = v0 * dt - a * dt * dt * (i + 0.5)  # exact distance of piece i under constant deceleration
        v = ds / dt
        while ds > 1e-12 and i_tail < len(tail):
            take = min(ds, left)
            _arc, k, r = tail[i_tail]
            if take > 1e-12:
                out.append(LeaderSegment(take / v, v, r * v, k * v))
            ds -= take
            left -= take
            if left <= 1e-12:
                i_tail += 1
                left = tail[i_tail][0] if i_tail < len(tail) else 0.0
    return tuple(out)
