"""Smallest enclosing sphere of a point set (Welzl's algorithm, move-to-front variant)."""

from __future__ import annotations

import itertools

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmpilot.geometry.shapes import GeometryError, Vec3, as_points

F64 = NDArray[np.float64]


def _circumball(pts: F64) -> tuple[F64, float] | None:
    """Ball with all of pts (1-4 affinely independent points) on its surface; None if degenerate."""
    p0 = pts[0]
    if len(pts) == 1:
        return p0.copy(), 0.0
    a = pts[1:] - p0
    g = a @ a.T
    rhs = 0.5 * np.diag(g)
    # affinely dependent (collinear / coplanar) boundary sets have no circumball
    sv = np.linalg.svd(a, compute_uv=False)
    if sv[-1] <= 1e-12 * max(sv[0], 1e-300):
        return None
    lam = np.linalg.solve(g, rhs)
    c = p0 + lam @ a
    return c, float(np.sqrt(np.max(np.sum((pts - c) ** 2, axis=1))))


def _ball_of(pts: F64) -> tuple[F64, float]:
    """Smallest ball containing the few (<= 4) points pts, by trying their subsets."""
    best: tuple[F64, float] | None = None
    n = len(pts)
    for size in range(1, n + 1):
        for sub in itertools.combinations(range(n), size):
            cb = _circumball(pts[list(sub)])
            if cb is None:
                continue
            c, r = cb
            if best is not None and r >= best[1]:
                continue
            if np.all(np.sum((pts - c) ** 2, axis=1) <= (r * (1 + 1e-12) + 1e-15) ** 2):
                best = (c, r)
    if best is None:  # cannot happen for distinct points (their farthest pair works); stay safe
        c = pts.mean(axis=0)
        return c, float(np.sqrt(np.max(np.sum((pts - c) ** 2, axis=1))))
    return best


def _mtf(pts: F64, order: list[int], n: int, boundary: list[int]) -> tuple[F64, float]:
    """Welzl move-to-front: smallest ball of pts[order[:n]] with pts[boundary] on its surface."""
    if boundary:
        c, r = _ball_of(pts[boundary])
    else:
        c, r = np.zeros(3), -1.0
    if len(boundary) == 4:
        return c, r
    i = 0
    while i < n:
        # vectorised scan for the next point outside the current ball
        idx = np.asarray(order[i:n])
        d2 = np.sum((pts[idx] - c) ** 2, axis=1)
        lim = (r * (1.0 + 1e-10) + 1e-12) ** 2 if r >= 0.0 else -1.0
        outside = np.nonzero(d2 > lim)[0]
        if len(outside) == 0:
            break
        i += int(outside[0])
        p = order[i]
        c, r = _mtf(pts, order, i, boundary + [p])
        # move to front: points that forced a boundary are tried first next time
        order.pop(i)
        order.insert(0, p)
        i += 1
    return c, r


def min_enclosing_sphere(points_m: ArrayLike) -> tuple[Vec3, float]:
    """Exact smallest sphere (centre (3,), radius) enclosing all points; works for 1+ points."""
    pts = np.asarray(points_m, dtype=np.float64)
    if pts.ndim == 1 and pts.shape == (3,):
        pts = pts[None]
    pts = as_points(pts, "points_m")
    if len(pts) == 0:
        raise GeometryError("points_m: need at least one point")
    # exact duplicates change nothing; a fixed shuffle gives Welzl its expected linear time
    uniq = np.unique(pts, axis=0)
    origin = uniq.mean(axis=0)
    local = uniq - origin
    order = list(np.random.default_rng(0x5EED).permutation(len(local)))
    c, _ = _mtf(local, order, len(local), [])
    center = c + origin
    # radius from the final centre so that containment holds exactly for these points
    radius = float(np.sqrt(np.max(np.sum((pts - center) ** 2, axis=1))))
    return center, radius
