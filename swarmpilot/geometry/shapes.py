"""Convex shapes (point, sphere, segment, capsule, polytope) with validated, immutable arrays."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmpilot.errors import InputError

Vec3 = NDArray[np.float64]

_AXES = "xyz"


class GeometryError(InputError):
    """Degenerate or invalid geometric input (NaN, wrong shape, flat hull, negative radius...)."""


def box_distances_m(box_min_m: ArrayLike, box_max_m: ArrayLike, point_m: ArrayLike) -> NDArray[np.float64]:
    """(k,) distances from a point to k axis-aligned boxes (k, d) in d dimensions (0 inside a box)."""
    lo, hi = np.asarray(box_min_m, dtype=np.float64), np.asarray(box_max_m, dtype=np.float64)
    p = np.asarray(point_m, dtype=np.float64)
    return np.linalg.norm(np.maximum(np.maximum(lo - p, 0.0), p - hi), axis=-1)


def as_vec3(value: ArrayLike, name: str) -> Vec3:
    """A read-only float64 (3,) copy of `value`, or GeometryError naming `name`."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise GeometryError(f"{name}: not a numeric 3-vector ({exc})") from None
    if arr.shape != (3,):
        raise GeometryError(f"{name}: expected shape (3,), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise GeometryError(f"{name}: must be finite, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def as_points(value: ArrayLike, name: str) -> NDArray[np.float64]:
    """A float64 (n,3) array of finite points, or GeometryError naming `name`."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise GeometryError(f"{name}: not a numeric (n,3) array ({exc})") from None
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise GeometryError(f"{name}: expected shape (n,3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = int(np.argwhere(~np.all(np.isfinite(arr), axis=1))[0, 0])
        raise GeometryError(f"{name}[{bad}]: must be finite, got {arr[bad].tolist()}")
    return arr


def as_radius(value: Any, name: str) -> float:
    try:
        r = float(value)
    except (TypeError, ValueError):
        raise GeometryError(f"{name}: not a number: {value!r}") from None
    if not np.isfinite(r) or r < 0.0:
        raise GeometryError(f"{name}: must be finite and >= 0, got {r}")
    return r


def _unit(direction: ArrayLike) -> tuple[Vec3, float]:
    d = np.asarray(direction, dtype=np.float64).reshape(3)
    n = float(np.sqrt(d @ d))
    return (d / n if n > 0.0 else np.zeros(3)), n


class _ArrayEq:
    """Value equality/hash for frozen dataclasses holding numpy arrays."""

    def _key(self) -> tuple:
        return tuple((v.tobytes() if isinstance(v, np.ndarray) else v) for v in self.__dict__.values())

    def __eq__(self, other: object) -> bool:
        return type(self) is type(other) and self._key() == other._key()  # type: ignore[attr-defined]

    def __hash__(self) -> int:
        return hash((type(self).__name__, self._key()))


@dataclass(frozen=True, eq=False)
class Point(_ArrayEq):
    """A point in the map frame (metres)."""

    pos_m: Vec3

    def __post_init__(self) -> None:
        object.__setattr__(self, "pos_m", as_vec3(self.pos_m, "Point.pos_m"))

    def support(self, direction: ArrayLike) -> Vec3:
        return self.pos_m.copy()


@dataclass(frozen=True, eq=False)
class Sphere(_ArrayEq):
    """A ball of radius_m >= 0 around center_m."""

    center_m: Vec3
    radius_m: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "center_m", as_vec3(self.center_m, "Sphere.center_m"))
        object.__setattr__(self, "radius_m", as_radius(self.radius_m, "Sphere.radius_m"))

    def support(self, direction: ArrayLike) -> Vec3:
        u, _ = _unit(direction)
        return self.center_m + self.radius_m * u


@dataclass(frozen=True, eq=False)
class Capsule(_ArrayEq):
    """All points within radius_m of the segment a_m-b_m (a == b gives a sphere)."""

    a_m: Vec3
    b_m: Vec3
    radius_m: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "a_m", as_vec3(self.a_m, f"{type(self).__name__}.a_m"))
        object.__setattr__(self, "b_m", as_vec3(self.b_m, f"{type(self).__name__}.b_m"))
        object.__setattr__(self, "radius_m", as_radius(self.radius_m, f"{type(self).__name__}.radius_m"))

    def support(self, direction: ArrayLike) -> Vec3:
        u, _ = _unit(direction)
        end = self.b_m if float((self.b_m - self.a_m) @ u) > 0.0 else self.a_m
        return end + self.radius_m * u


@dataclass(frozen=True, eq=False, init=False)
class Segment(Capsule):
    """The straight segment a_m-b_m (a zero-radius capsule)."""

    def __init__(self, a_m: ArrayLike, b_m: ArrayLike) -> None:
        object.__setattr__(self, "a_m", a_m)
        object.__setattr__(self, "b_m", b_m)
        object.__setattr__(self, "radius_m", 0.0)
        self.__post_init__()

    def __repr__(self) -> str:
        return f"Segment(a_m={self.a_m!r}, b_m={self.b_m!r})"


def _readonly(arr: NDArray[Any]) -> NDArray[Any]:
    arr = np.ascontiguousarray(arr)
    arr.setflags(write=False)
    return arr


class ConvexPolytope:
    """A bounded convex polyhedron, both as hull vertices and as half-spaces normals @ x <= offsets.

    Build it with from_box or from_vertices. Instances are immutable (read-only arrays).
    """

    __slots__ = (
        "vertices_m",
        "normals",
        "offsets",
        "triangles",
        "aabb_min_m",
        "aabb_max_m",
        "centroid_m",
        "volume_m3",
        "is_box",
        "_gjk_core",
        "_frozen",
    )

    vertices_m: NDArray[np.float64]
    normals: NDArray[np.float64]
    offsets: NDArray[np.float64]
    triangles: NDArray[np.intp]  # (t,3) vertex indices of outward (CCW) boundary triangles
    aabb_min_m: Vec3
    aabb_max_m: Vec3
    centroid_m: Vec3
    volume_m3: float
    is_box: bool
    _gjk_core: Any

    def __init__(
        self,
        vertices_m: NDArray[np.float64],
        normals: NDArray[np.float64],
        offsets: NDArray[np.float64],
        triangles: NDArray[np.intp],
        is_box: bool = False,
    ) -> None:
        """Internal: use from_box / from_vertices, which validate."""
        s = object.__setattr__
        s(self, "vertices_m", _readonly(np.asarray(vertices_m, dtype=np.float64)))
        s(self, "normals", _readonly(np.asarray(normals, dtype=np.float64)))
        s(self, "offsets", _readonly(np.asarray(offsets, dtype=np.float64)))
        s(self, "triangles", _readonly(np.asarray(triangles, dtype=np.intp)))
        s(self, "aabb_min_m", _readonly(self.vertices_m.min(axis=0)))
        s(self, "aabb_max_m", _readonly(self.vertices_m.max(axis=0)))
        s(self, "is_box", bool(is_box))
        centroid, volume = _volume_centroid(self.vertices_m, self.triangles)
        s(self, "centroid_m", _readonly(centroid))
        s(self, "volume_m3", volume)
        s(self, "_gjk_core", None)  # support function cache, filled by geometry.gjk on first use
        s(self, "_frozen", True)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("ConvexPolytope is immutable")

    def __delattr__(self, name: str) -> None:
        raise AttributeError("ConvexPolytope is immutable")

    def __repr__(self) -> str:
        kind = "box" if self.is_box else f"{len(self.vertices_m)} vertices"
        return (
            f"ConvexPolytope({kind}, aabb_min_m={self.aabb_min_m.tolist()}, "
            f"aabb_max_m={self.aabb_max_m.tolist()})"
        )

    @classmethod
    def from_box(cls, min_m: ArrayLike, max_m: ArrayLike) -> ConvexPolytope:
        """The axis-aligned box [min_m, max_m]; every axis must have max > min."""
        lo = as_vec3(min_m, "box.min_m")
        hi = as_vec3(max_m, "box.max_m")
        for i in range(3):
            if not hi[i] > lo[i]:
                raise GeometryError(
                    f"box.max_m: must be greater than min_m on axis {_AXES[i]} (min {lo[i]!r}, max {hi[i]!r})"
                )
        # vertex k has bit i set when it takes hi on axis i
        verts = np.array([[hi[i] if (k >> i) & 1 else lo[i] for i in range(3)] for k in range(8)])
        normals = np.array([[-1, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0], [0, 0, -1], [0, 0, 1]], float)
        offsets = np.array([-lo[0], hi[0], -lo[1], hi[1], -lo[2], hi[2]])
        # two outward triangles per face (quads given counter-clockwise seen from outside)
        quads = [(0, 4, 6, 2), (1, 3, 7, 5), (0, 1, 5, 4), (2, 6, 7, 3), (0, 2, 3, 1), (4, 5, 7, 6)]
        tris = []
        for a, b, c, d in quads:
            tris += [(a, b, c), (a, c, d)]
        return cls(verts, normals, offsets, np.array(tris), is_box=True)

    @classmethod
    def from_vertices(cls, vertices_m: ArrayLike) -> ConvexPolytope:
        """The convex hull of the given points (at least 4, spanning 3-D)."""
        pts = as_points(vertices_m, "vertices_m")
        if len(pts) < 4:
            raise GeometryError(f"vertices_m: a polytope needs at least 4 points, got {len(pts)}")
        uniq = np.unique(pts, axis=0)
        if len(uniq) < 4:
            raise GeometryError(
                f"vertices_m: only {len(uniq)} distinct point(s) among {len(pts)}; need 4 spanning 3-D"
            )
        origin = uniq.mean(axis=0)
        local = uniq - origin
        scale = float(np.abs(local).max())
        sv = np.linalg.svd(local, compute_uv=False)
        if sv[2] <= 1e-9 * max(scale, 1e-300) * np.sqrt(len(uniq)):
            what = "collinear" if sv[1] <= 1e-9 * scale * np.sqrt(len(uniq)) else "coplanar"
            raise GeometryError(f"vertices_m: the points are {what} (no 3-D volume)")
        from scipy.spatial import ConvexHull, QhullError

        try:
            hull = ConvexHull(local)
        except QhullError as exc:
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else "qhull failed"
            raise GeometryError(f"vertices_m: convex hull failed: {first}") from None
        vidx = np.asarray(hull.vertices)
        remap = -np.ones(len(local), dtype=np.intp)
        remap[vidx] = np.arange(len(vidx))
        verts_local = local[vidx]
        tris = remap[np.asarray(hull.simplices)]
        # orient each triangle outward using its qhull plane normal
        eq = np.asarray(hull.equations)
        a, b, c = verts_local[tris[:, 0]], verts_local[tris[:, 1]], verts_local[tris[:, 2]]
        flip = np.einsum("ij,ij->i", np.cross(b - a, c - a), eq[:, :3]) < 0.0
        tris[flip] = tris[flip][:, [0, 2, 1]]
        normals, offsets_local = _merge_planes(eq[:, :3], -eq[:, 3], scale)
        verts = verts_local + origin
        offsets = offsets_local + normals @ origin
        return cls(verts, normals, offsets, tris)

    def support(self, direction: ArrayLike) -> Vec3:
        """A hull vertex maximising direction @ x."""
        d = np.asarray(direction, dtype=np.float64).reshape(3)
        return self.vertices_m[int(np.argmax(self.vertices_m @ d))].copy()

    def contains(self, points_m: ArrayLike, tol_m: float = 1e-9) -> bool | NDArray[np.bool_]:
        """True where normals @ x <= offsets + tol_m; a (3,) point gives a bool, (P,3) gives (P,)."""
        p = np.asarray(points_m, dtype=np.float64)
        if p.shape == (3,):
            return bool(np.all(self.normals @ p <= self.offsets + tol_m))
        if p.ndim != 2 or p.shape[1] != 3:
            raise GeometryError(f"points_m: expected shape (3,) or (P,3), got {p.shape}")
        return np.all(p @ self.normals.T <= self.offsets + tol_m, axis=1)


def _merge_planes(
    normals: NDArray[np.float64], offsets: NDArray[np.float64], scale: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Unit outward planes with (near-)duplicates from triangulated coplanar facets merged."""
    n = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    keep_n: list[NDArray[np.float64]] = []
    keep_b: list[float] = []
    tol_b = 1e-9 * max(scale, 1.0)
    for ni, bi in zip(n, offsets, strict=True):
        dup = False
        for kn, kb in zip(keep_n, keep_b, strict=True):
            if float(ni @ kn) > 1.0 - 1e-12 and abs(bi - kb) <= tol_b:
                dup = True
                break
        if not dup:
            keep_n.append(ni)
            keep_b.append(float(bi))
    return np.array(keep_n), np.array(keep_b)


def _volume_centroid(verts: NDArray[np.float64], tris: NDArray[np.intp]) -> tuple[Vec3, float]:
    ref = verts.mean(axis=0)
    a = verts[tris[:, 0]] - ref
    b = verts[tris[:, 1]] - ref
    c = verts[tris[:, 2]] - ref
    vol6 = np.einsum("ij,ij->i", a, np.cross(b, c))
    total6 = float(vol6.sum())
    if total6 <= 0.0:
        return ref, 0.0
    centroid = ref + (vol6[:, None] * (a + b + c)).sum(axis=0) / (4.0 * total6)
    return centroid, total6 / 6.0
