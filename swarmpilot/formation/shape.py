"""Formation shape in curvilinear coordinates (p, q, h) and the limits it implies (DESIGN 4)."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np

from swarmpilot.errors import InputError


class FormationError(InputError):
    """A formation shape, leader trajectory or leader path is invalid or singular."""


def _finite(value: object, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise FormationError(f"{what}: must be a number (got {value!r})")
    f = float(value)
    if not math.isfinite(f):
        raise FormationError(f"{what}: must be finite (got {f})")
    return f


@dataclass(frozen=True)
class FollowerSlot:
    """One follower's place: p_m > 0 arc length behind the leader, q_m lateral (left +), h_m height offset."""

    id: int
    p_m: float
    q_m: float
    h_m: float

    def __post_init__(self) -> None:
        if isinstance(self.id, bool) or not isinstance(self.id, (int, np.integer)):
            raise FormationError(f"follower id must be an integer (got {self.id!r})")
        object.__setattr__(self, "id", int(self.id))
        for name in ("p_m", "q_m", "h_m"):
            object.__setattr__(self, name, _finite(getattr(self, name), f"follower {self.id}: {name}"))
        if self.p_m <= 0.0:
            raise FormationError(f"follower {self.id}: p_m must be > 0 (behind the leader), got {self.p_m:g}")


@dataclass(frozen=True)
class FormationShape:
    """A validated formation: followers' (p, q, h) slots and the vehicle size.

    ``min_separation_m`` (default 2 * vehicle_radius_m) bounds the 3D distance between any two slots in
    the straight configuration. Leader frame used by ``envelope``: x forward, y left, z up.
    """

    name: str
    vehicle_radius_m: float
    followers: tuple[FollowerSlot, ...]
    min_separation_m: float | None = None
    _p: np.ndarray = field(init=False, repr=False, compare=False)
    _q: np.ndarray = field(init=False, repr=False, compare=False)
    _h: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str):
            raise FormationError(f"formation name must be a string (got {self.name!r})")
        r = _finite(self.vehicle_radius_m, f"formation {self.name}: vehicle_radius_m")
        if r <= 0.0:
            raise FormationError(f"formation {self.name}: vehicle_radius_m must be > 0, got {r:g}")
        object.__setattr__(self, "vehicle_radius_m", r)
        followers = tuple(self.followers)
        for f in followers:
            if not isinstance(f, FollowerSlot):
                raise FormationError(f"formation {self.name}: followers must be FollowerSlot, got {f!r}")
        if not followers:
            raise FormationError(f"formation {self.name}: needs at least one follower")
        object.__setattr__(self, "followers", followers)
        seen: set[int] = set()
        for f in followers:
            if f.id in seen:
                raise FormationError(f"formation {self.name}: duplicate follower id {f.id}")
            seen.add(f.id)
        if self.min_separation_m is None:
            sep = 2.0 * r
        else:
            sep = _finite(self.min_separation_m, f"formation {self.name}: min_separation_m")
            if sep < 0.0:
                raise FormationError(f"formation {self.name}: min_separation_m must be >= 0, got {sep:g}")
        object.__setattr__(self, "min_separation_m", sep)
        p = np.array([f.p_m for f in followers])
        q = np.array([f.q_m for f in followers])
        h = np.array([f.h_m for f in followers])
        for a in (p, q, h):
            a.flags.writeable = False
        object.__setattr__(self, "_p", p)
        object.__setattr__(self, "_q", q)
        object.__setattr__(self, "_h", h)
        if len(followers) > 1:
            pts = self.slots_leader_frame_m()
            d = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=-1)
            iu = np.triu_indices(len(followers), 1)
            k = int(np.argmin(d[iu]))
            i, j = iu[0][k], iu[1][k]
            if d[i, j] < sep:
                raise FormationError(
                    f"formation {self.name}: followers {followers[i].id} and {followers[j].id} are "
                    f"{d[i, j]:.3f} m apart, below the minimum separation {sep:.3f} m"
                )

    @classmethod
    def from_slots(
        cls,
        name: str,
        vehicle_radius_m: float,
        slots: Iterable[tuple[int, float, float, float]],
        min_separation_m: float | None = None,
    ) -> FormationShape:
        """Build from (id, p_m, q_m, h_m) tuples."""
        return cls(name, vehicle_radius_m, tuple(FollowerSlot(*s) for s in slots), min_separation_m)

    @property
    def n(self) -> int:
        return len(self.followers)

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(f.id for f in self.followers)

    @property
    def p_m(self) -> np.ndarray:
        return self._p

    @property
    def q_m(self) -> np.ndarray:
        return self._q

    @property
    def h_m(self) -> np.ndarray:
        return self._h

    def index_of(self, follower_id: int) -> int:
        """Row of follower ``follower_id`` in the arrays and outputs."""
        for k, f in enumerate(self.followers):
            if f.id == follower_id:
                return k
        raise FormationError(f"formation {self.name}: no follower with id {follower_id}")

    def slots_leader_frame_m(self) -> np.ndarray:
        """(n, 3) slots in the leader frame (x forward, y left, z up) in the straight configuration."""
        return np.stack([-self._p, self._q, self._h], axis=1)

    def scaled_lateral(self, lam: float) -> FormationShape:
        """The deformed shape with every q scaled by ``lam`` (DESIGN 5 Fig. 6); separation is re-validated."""
        lam = _finite(lam, f"formation {self.name}: lateral scale")
        if lam < 0.0:
            raise FormationError(f"formation {self.name}: lateral scale must be >= 0, got {lam:g}")
        slots = tuple(FollowerSlot(f.id, f.p_m, f.q_m * lam, f.h_m) for f in self.followers)
        return FormationShape(self.name, self.vehicle_radius_m, slots, self.min_separation_m)

    def envelope(self) -> tuple[np.ndarray, float]:
        """(center_m in the leader frame, radius_m): circumscribed sphere of the slot centres (straight).

        The radius is of the vehicle centres; add vehicle_radius_m for the bodies.
        """
        cached = self.__dict__.get("_envelope")
        if cached is None:
            from swarmpilot.geometry import min_enclosing_sphere

            c, r = min_enclosing_sphere(self.slots_leader_frame_m())
            cached = (np.asarray(c, dtype=float).reshape(3), float(r))
            object.__setattr__(self, "_envelope", cached)
        return cached[0].copy(), cached[1]


def straight_slots_map_m(shape: FormationShape, leader_pos_map_m, yaw_rad: float) -> np.ndarray:
    """(n, 3) follower slots in the map frame for a leader whose history is the straight line behind it."""
    lp = np.asarray(leader_pos_map_m, dtype=float).reshape(3)
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    out = np.empty((shape.n, 3))
    out[:, 0] = lp[0] - shape.p_m * c - shape.q_m * s
    out[:, 1] = lp[1] - shape.p_m * s + shape.q_m * c
    out[:, 2] = lp[2] + shape.h_m
    return out


def r_min_m(shape: FormationShape, rho_max: float = 1.4) -> float:
    """Minimum leader turning radius: max|q_i| / (rho_max - 1) (outer follower at most rho_max * v_h)."""
    rho = _finite(rho_max, "rho_max")
    if rho <= 1.0:
        raise FormationError(f"rho_max must be > 1, got {rho:g}")
    return float(np.max(np.abs(shape.q_m))) / (rho - 1.0)


def follower_speed_factors(shape: FormationShape, kappa_1_m) -> np.ndarray:
    """v_i / v_h = 1 - q_i * kappa; kappa scalar or array (...,) gives (..., n)."""
    k = np.asarray(kappa_1_m, dtype=float)
    return 1.0 - shape.q_m * k[..., None]


def check_singularity(shape: FormationShape, kappa_1_m) -> bool:
    """True when the curvilinear map is regular: 1 - q_i * kappa > 0 for every follower and every kappa."""
    return bool(np.all(follower_speed_factors(shape, kappa_1_m) > 0.0))


def spread_apart_xy(points_xy, spacing_m: float | np.ndarray, heading_rad: float = 0.0, max_passes: int = 100,
                    clearance_fn: Callable[[np.ndarray], float] | None = None,
                    min_clearance_m: float = 0.0) -> np.ndarray:
    """(n, 2) points moved apart until every pair is >= spacing_m apart horizontally: each close pair
    moves apart by half its deficit, repeated (at most max_passes). Coincident points (stacked slots)
    separate along the heading, the lower index forward. Deterministic, so every vehicle computes the
    same result from the same slots (landing spots, spawn points). spacing_m is one distance or an
    (n, n) symmetric matrix of them, one per pair.

    clearance_fn (a point's distance to the nearest obstacle, m) keeps points off walls: a move that
    leaves a point nearer than min(its starting clearance, min_clearance_m) is not made, and its
    partner takes the whole deficit instead (or, blocked too, the pair stays close). Spacing is the
    wish; the wall is the limit (a landing spot pushed 0.16 m towards a corridor wall, /tmp/srC6)."""
    p = np.array(points_xy, dtype=float).reshape(-1, 2)
    if np.ndim(spacing_m) == 0:
        sp_ij = np.full((len(p), len(p)), _finite(spacing_m, "spacing_m"))
    else:
        sp_ij = np.asarray(spacing_m, dtype=float)
        if sp_ij.shape != (len(p), len(p)) or not np.all(np.isfinite(sp_ij)):
            raise FormationError(f"spacing_m: must be a number or a finite ({len(p)}, {len(p)}) matrix")
    u = np.array([math.cos(heading_rad), math.sin(heading_rad)])
    floor = None
    if clearance_fn is not None:
        floor = [min(float(clearance_fn(q)), float(min_clearance_m)) - 1e-9 for q in p]

    def ok(k: int, q: np.ndarray) -> bool:
        return floor is None or float(clearance_fn(q)) >= floor[k]

    for _ in range(max_passes):
        moved = False
        for i in range(len(p)):
            for j in range(i + 1, len(p)):
                d = p[i] - p[j]
                n = float(np.hypot(d[0], d[1]))
                sp = float(sp_ij[i, j])
                if n >= sp - 1e-9:
                    continue
                e = d / n if n > 1e-6 else u
                push = 0.5 * (sp - n) * e
                free_i, free_j = ok(i, p[i] + push), ok(j, p[j] - push)
                if free_i and free_j:
                    p[i] += push
                    p[j] -= push
                elif free_i and ok(i, p[i] + 2.0 * push):
                    p[i] += 2.0 * push
                elif free_j and ok(j, p[j] - 2.0 * push):
                    p[j] -= 2.0 * push
                else:
                    continue
                moved = True
        if not moved:
            break
    return p


def stack_layers(points_xyz, heading_rad: float, gap_m: float) -> np.ndarray:
    """(n, 2) horizontal spots for points of which some share x, y at different heights (stacked
    slots): the lowest member of each stack stays, each one above it moves a whole formation length +
    gap_m along the heading per layer, so every layer stands as the shape's own horizontal grid and
    reaches its spot over the layers below at its own height. Spawn points and landing spots of
    paper-10 (spread pairwise instead, ten spots formed a 0.4 m grid on which vehicles drifted together,
    /tmp/srT4, srT5)."""
    p = np.array(points_xyz, dtype=float).reshape(-1, 3)
    fwd = np.array([math.cos(heading_rad), math.sin(heading_rad)])
    along = p[:, :2] @ fwd
    shift = float(along.max() - along.min()) + _finite(gap_m, "gap_m") if len(p) else 0.0
    order = np.argsort(p[:, 2], kind="stable")
    layer = np.zeros(len(p), dtype=int)
    for i in order:
        for j in order:
            if j == i:
                break
            if np.linalg.norm(p[i, :2] - p[j, :2]) < 1e-6:
                layer[i] = max(layer[i], layer[j] + 1)
    return p[:, :2] + layer[:, None] * shift * fwd
