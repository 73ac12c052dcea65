"""The simulated world: obstacles from a world file, collision checks and per-vehicle obstacle perception."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from swarmpilot.config import World, load_world
from swarmpilot.geometry import batch_point_distances, batch_sphere_clearances, gjk_distance


@dataclass(frozen=True)
class Collision:
    """A collision seen from ground truth (map frame)."""

    t_s: float
    vehicle: int  # instance index
    kind: str  # "obstacle", "vehicle", "floor" or "bounds"
    other: str  # obstacle id, other vehicle's instance number, "floor" or "bounds"
    pos_map_m: tuple[float, float, float]


@dataclass
class SimWorld:
    """Obstacles the simulated vehicles can hit and (if hidden) sense. `world=None`: an empty floor."""

    world: World | None = None
    sensing_range_m: float = 2.0
    floor_crash_speed_m_s: float = 2.5  # hitting the floor faster than this is a crash
    _ids: list[str] = field(default_factory=list, init=False)
    _polys: list = field(default_factory=list, init=False)
    _hidden: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool), init=False)

    def __post_init__(self) -> None:
        if self.world is not None:
            self._ids = [o.id for o in self.world.obstacles]
            self._polys = [o.polytope for o in self.world.obstacles]
            self._hidden = np.array([o.hidden for o in self.world.obstacles], dtype=bool)

    @classmethod
    def from_file(cls, path: str, sensing_range_m: float = 2.0) -> SimWorld:
        return cls(load_world(path), sensing_range_m)

    @property
    def obstacle_ids(self) -> list[str]:
        return list(self._ids)

    @property
    def obstacle_polytopes(self) -> list:
        """All obstacles (hidden ones too) as swarmpilot.geometry polytopes, e.g. camera occluders."""
        return list(self._polys)

    def clearances(self, pos_map_m: np.ndarray, radii_m: np.ndarray) -> np.ndarray:
        """(N,K) signed clearance of each vehicle sphere to each obstacle (negative = overlap)."""
        if not self._polys:
            return np.zeros((len(pos_map_m), 0))
        return batch_sphere_clearances(pos_map_m, radii_m, self._polys)

    def check_collisions(self, t: float, pos_map_m: np.ndarray, radii_m: np.ndarray,
                         alive: np.ndarray) -> list[Collision]:
        """Vehicle-obstacle and vehicle-vehicle contacts among vehicles with alive=True."""
        out: list[Collision] = []
        n = len(pos_map_m)
        if self._polys:
            cl = self.clearances(pos_map_m, radii_m)
            for i, k in zip(*np.nonzero(cl < 0.0), strict=True):
                if alive[i]:
                    out.append(Collision(t, int(i), "obstacle", self._ids[k], tuple(map(float, pos_map_m[i]))))
        if self.world is not None:
            # Leaving the world box sideways or through the ceiling (the floor is handled by the
            # dynamics: landing is allowed, a hard impact is a "floor" crash).
            lo = np.asarray(self.world.bounds.min_m, dtype=float)
            hi = np.asarray(self.world.bounds.max_m, dtype=float)
            r = radii_m[:, None]
            out_lo = (pos_map_m[:, :2] - r < lo[None, :2]).any(axis=1)
            out_hi = (pos_map_m + r > hi[None, :]).any(axis=1)
            for i in np.nonzero((out_lo | out_hi) & alive)[0]:
                out.append(Collision(t, int(i), "bounds", "bounds", tuple(map(float, pos_map_m[i]))))
        if n > 1:
            d = np.linalg.norm(pos_map_m[:, None, :] - pos_map_m[None, :, :], axis=2)
            lim = radii_m[:, None] + radii_m[None, :]
            for i, j in zip(*np.nonzero(np.triu(d < lim, 1)), strict=True):
                if alive[i] or alive[j]:
                    for a, b in ((i, j), (j, i)):
                        out.append(Collision(t, int(a), "vehicle", str(int(b)), tuple(map(float, pos_map_m[a]))))
        return out

    def sense(self, pos_map_m: np.ndarray) -> list[list[int]]:
        """For each vehicle, the hidden obstacles within sensing range and in line of sight."""
        res: list[list[int]] = [[] for _ in range(len(pos_map_m))]
        if not self._hidden.any():
            return res
        hid = np.nonzero(self._hidden)[0]
        d = batch_point_distances(pos_map_m, [self._polys[k] for k in hid])
        for i, j in zip(*np.nonzero(d <= self.sensing_range_m), strict=True):
            k = int(hid[j])
            if self.line_of_sight(pos_map_m[i], k):
                res[i].append(k)
        return res

    def line_of_sight(self, eye_map_m: np.ndarray, k: int) -> bool:
        """True if the closest point of obstacle k is visible from eye (no other obstacle between)."""
        from swarmpilot.geometry import Point

        _, _, target = gjk_distance(Point(np.asarray(eye_map_m, dtype=float)), self._polys[k])
        others = [p for j, p in enumerate(self._polys) if j != k]
        if not others:
            return True
        seg = np.linspace(0.0, 1.0, 24)[1:-1, None]
        pts = eye_map_m[None, :] + seg * (np.asarray(target) - eye_map_m)[None, :]
        return bool((batch_point_distances(pts, others) > 1e-6).all())

    def obstacle_message(self, k: int) -> dict:
        o = self.world.obstacles[k]  # type: ignore[union-attr]
        return {"id": o.id, "vertices_m": np.asarray(o.polytope.vertices_m).tolist()}


def empty_world() -> SimWorld:
    return SimWorld(None)


def as_points(seq: Sequence[Sequence[float]]) -> np.ndarray:
    return np.asarray(seq, dtype=float).reshape(-1, 3)
