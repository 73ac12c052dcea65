"""Vectorised point/sphere-to-polytope distances for the planner's hot path (many x many at once).

Boxes use the closed-form box distance. General polytopes use an exact projection: outside, the
distance to a convex polytope is the distance to its boundary, i.e. the minimum over its boundary
triangles (face interiors) and edges (which include the vertices); inside, it is 0 (unsigned) or
minus the smallest face slack (signed). All of it is numpy over (points x triangles) blocks.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmpilot.geometry.shapes import ConvexPolytope, GeometryError, as_points

F64 = NDArray[np.float64]

# points x primitives per numpy block: large enough to amortise dispatch, small enough for cache
_BLOCK = 1 << 16


class _Packed:
    """Boundary primitives of the non-box polytopes, concatenated for one vectorised pass."""

    def __init__(self, polys: Sequence[ConvexPolytope]) -> None:
        tri_a, tri_e0, tri_e1, tri_n, tri_owner = [], [], [], [], []
        seg_a, seg_d, seg_owner = [], [], []
        for k, p in enumerate(polys):
            v = p.vertices_m
            t = p.triangles
            a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
            tri_a.append(a)
            tri_e0.append(b - a)
            tri_e1.append(c - a)
            n = np.cross(b - a, c - a)
            tri_n.append(n)
            tri_owner.append(np.full(len(t), k))
            edges = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
            edges = np.unique(edges, axis=0)
            seg_a.append(v[edges[:, 0]])
            seg_d.append(v[edges[:, 1]] - v[edges[:, 0]])
            seg_owner.append(np.full(len(edges), k))
        self.k = len(polys)
        self.tri_a = np.concatenate(tri_a)
        e0 = np.concatenate(tri_e0)
        e1 = np.concatenate(tri_e1)
        n = np.concatenate(tri_n)
        nlen = np.linalg.norm(n, axis=1)
        d00 = np.einsum("ij,ij->i", e0, e0)
        d01 = np.einsum("ij,ij->i", e0, e1)
        d11 = np.einsum("ij,ij->i", e1, e1)
        den = d00 * d11 - d01 * d01
        # sliver triangles (qhull may emit them on coplanar input) are covered by their edges
        valid = (nlen > 1e-14 * np.maximum(d00, d11)) & (den > 0.0)
        inv = np.where(valid, 1.0 / np.where(valid, den, 1.0), 0.0)
        self.tri_n = n / np.where(nlen > 0.0, nlen, 1.0)[:, None]
        self.tri_valid = valid
        # barycentric coordinates (v, w) as linear functions of the point: rows solve the 2x2 system
        self.tri_gv = (d11[:, None] * e0 - d01[:, None] * e1) * inv[:, None]
        self.tri_gw = (d00[:, None] * e1 - d01[:, None] * e0) * inv[:, None]
        self.tri_owner = np.concatenate(tri_owner)
        self.seg_a = np.concatenate(seg_a)
        self.seg_d = np.concatenate(seg_d)
        dd = np.einsum("ij,ij->i", self.seg_d, self.seg_d)
        self.seg_inv = np.where(dd > 0.0, 1.0 / np.where(dd > 0.0, dd, 1.0), 0.0)
        self.seg_owner = np.concatenate(seg_owner)
        # primitives are grouped by owner, so reduceat over the first index of each owner works
        self.tri_starts = np.searchsorted(self.tri_owner, np.arange(self.k))
        self.seg_starts = np.searchsorted(self.seg_owner, np.arange(self.k))

        # per-component contiguous columns: 2-D (points x primitives) arithmetic is ~3x faster
        # than (points x primitives x 3) einsum blocks
        self.tri_cols = [
            np.ascontiguousarray(m[:, i])
            for m in (self.tri_a, self.tri_gv, self.tri_gw, self.tri_n)
            for i in range(3)
        ]
        self.seg_cols = [np.ascontiguousarray(m[:, i]) for m in (self.seg_a, self.seg_d) for i in range(3)]

    def outside_sq(self, x: F64) -> F64:
        """(P,k) squared distance from each point to each polytope's boundary."""
        out = np.empty((len(x), self.k))
        ax, ay, az, gvx, gvy, gvz, gwx, gwy, gwz, nx, ny, nz = self.tri_cols
        sx, sy, sz, dx, dy, dz = self.seg_cols
        step = max(1, _BLOCK // max(len(ax), len(sx), 1))
        for s in range(0, len(x), step):
            xs = x[s : s + step]
            px, py, pz = xs[:, 0:1], xs[:, 1:2], xs[:, 2:3]
            # face interiors: barycentric (v, w) of the projection, and the plane distance h
            wx, wy, wz = px - ax, py - ay, pz - az
            bv = wx * gvx
            bv += wy * gvy
            bv += wz * gvz
            bw = wx * gwx
            bw += wy * gwy
            bw += wz * gwz
            h = wx * nx
            h += wy * ny
            h += wz * nz
            h *= h
            inside = (bv >= 0.0) & (bw >= 0.0) & ((bv + bw) <= 1.0) & self.tri_valid
            fmin = np.minimum.reduceat(np.where(inside, h, np.inf), self.tri_starts, axis=1)
            # edges, clamped to their ends (so vertices are included)
            wx, wy, wz = px - sx, py - sy, pz - sz
            t = wx * dx
            t += wy * dy
            t += wz * dz
            t *= self.seg_inv
            np.clip(t, 0.0, 1.0, out=t)
            wx -= t * dx
            wy -= t * dy
            wz -= t * dz
            e = wx * wx
            e += wy * wy
            e += wz * wz
            emin = np.minimum.reduceat(e, self.seg_starts, axis=1)
            np.minimum(fmin, emin, out=out[s : s + step])
        return out


class _Prepared:
    """Split of a polytope list into boxes (closed form) and general polytopes (projection)."""

    def __init__(self, polytopes: Sequence[ConvexPolytope]) -> None:
        polys = list(polytopes)
        for i, p in enumerate(polys):
            if not isinstance(p, ConvexPolytope):
                raise GeometryError(f"polytopes[{i}]: expected ConvexPolytope, got {type(p).__name__}")
        self.k = len(polys)
        self.box_idx = np.array([i for i, p in enumerate(polys) if p.is_box], dtype=np.intp)
        self.gen_idx = np.array([i for i, p in enumerate(polys) if not p.is_box], dtype=np.intp)
        self.box_lo = np.array([polys[i].aabb_min_m for i in self.box_idx]).reshape(-1, 3)
        self.box_hi = np.array([polys[i].aabb_max_m for i in self.box_idx]).reshape(-1, 3)
        gen = [polys[i] for i in self.gen_idx]
        self.packed = _Packed(gen) if gen else None
        if gen:
            self.gen_normals = np.concatenate([p.normals for p in gen])
            self.gen_offsets = np.concatenate([p.offsets for p in gen])
            counts = [len(p.normals) for p in gen]
            self.gen_face_starts = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.intp)

    def signed(self, x: F64, signed: bool) -> F64:
        out = np.empty((len(x), self.k))
        if len(self.box_idx):
            q = np.maximum(self.box_lo[None] - x[:, None, :], x[:, None, :] - self.box_hi[None])
            outside = np.sqrt(np.einsum("pkj,pkj->pk", np.maximum(q, 0.0), np.maximum(q, 0.0)))
            if signed:
                outside = np.where(outside > 0.0, outside, np.minimum(q.max(axis=2), 0.0))
            out[:, self.box_idx] = outside
        if self.packed is not None:
            slack = x @ self.gen_normals.T - self.gen_offsets  # > 0 outside that face's plane
            worst = np.maximum.reduceat(slack, self.gen_face_starts, axis=1)
            dist = np.sqrt(self.packed.outside_sq(x))
            inside = worst <= 0.0
            out[:, self.gen_idx] = np.where(inside, worst if signed else 0.0, dist)
        return out


_CACHE: dict[tuple[ConvexPolytope, ...], _Prepared] = {}
_CACHE_SIZE = 16


def _prepared(polytopes: Sequence[ConvexPolytope]) -> _Prepared:
    """Prepared primitives, reused while the planner queries the same obstacle list again."""
    try:
        key = tuple(polytopes)
        hit = _CACHE.get(key)
    except TypeError:
        return _Prepared(polytopes)
    if hit is None:
        hit = _Prepared(key)
        if len(_CACHE) >= _CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = hit
    return hit


def _check_points(points_m: ArrayLike, name: str) -> F64:
    x = np.asarray(points_m, dtype=np.float64)
    if x.ndim == 1 and x.shape == (3,):
        x = x[None]
    return as_points(x, name)


def batch_point_distances(points_m: ArrayLike, polytopes: Sequence[ConvexPolytope]) -> F64:
    """(P,K) Euclidean distance from each point to each polytope; 0 inside or on the boundary."""
    x = _check_points(points_m, "points_m")
    return _prepared(polytopes).signed(x, signed=False)


def batch_signed_point_distances(points_m: ArrayLike, polytopes: Sequence[ConvexPolytope]) -> F64:
    """(P,K) signed distance: positive outside, minus the penetration depth (-min face slack) inside."""
    x = _check_points(points_m, "points_m")
    return _prepared(polytopes).signed(x, signed=True)


def batch_sphere_clearances(
    centers_m: ArrayLike, radii_m: ArrayLike, polytopes: Sequence[ConvexPolytope]
) -> F64:
    """(P,K) signed point distance of each centre minus its radius (negative = overlap)."""
    x = _check_points(centers_m, "centers_m")
    r = np.asarray(radii_m, dtype=np.float64)
    if r.ndim == 0:
        r = np.full(len(x), float(r))
    if r.shape != (len(x),):
        raise GeometryError(f"radii_m: expected shape ({len(x)},), got {r.shape}")
    if not np.all(np.isfinite(r)) or np.any(r < 0.0):
        raise GeometryError("radii_m: every radius must be finite and >= 0")
    return _prepared(polytopes).signed(x, signed=True) - r[:, None]
