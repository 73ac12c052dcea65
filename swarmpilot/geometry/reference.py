"""Slow, independent scipy references for the geometry kernel (used by tests and bench/gjk.py only).

Distances are the QP "closest points of two hulls" over the raw input points (no hull, no GJK),
solved exactly in its dual least-distance form by scipy's Lawson-Hanson NNLS (an active-set method).
The enclosing sphere reference is a brute force over all boundary sets.
"""

from __future__ import annotations

import itertools

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import nnls

F64 = NDArray[np.float64]


def hull_distance(a_points: ArrayLike, b_points: ArrayLike) -> tuple[float, F64, F64]:
    """Distance between conv(a_points) and conv(b_points), with a closest point on each.

    The minimum-norm point x of conv(W), W = {a_i - b_j}, is found through its dual least-distance
    problem min |z| s.t. w.z >= 1 for all w in W (z = x / |x|^2), which Lawson-Hanson solve exactly
    as the NNLS problem min_{u >= 0} |[W^T; 1^T] u - e_4|; a zero residual means the hulls meet.
    """
    a = np.atleast_2d(np.asarray(a_points, dtype=np.float64))
    b = np.atleast_2d(np.asarray(b_points, dtype=np.float64))
    w = (a[:, None, :] - b[None, :, :]).reshape(-1, 3)
    scale = max(float(np.abs(w).max()), 1e-300)
    e = np.vstack([(w / scale).T, np.ones(len(w))])
    f = np.array([0.0, 0.0, 0.0, 1.0])
    u, _ = nnls(e, f, maxiter=50 * len(w))
    r = e @ u - f
    total = float(u.sum())
    lam = (u / total).reshape(len(a), len(b)) if total > 0.0 else np.full((len(a), len(b)), 1.0 / w.size)
    pa = lam.sum(axis=1) @ a
    pb = lam.sum(axis=0) @ b
    # with u = t * lam the residual is t^2 d^2 + (t - 1)^2, minimal at |r|^2 = d^2 / (1 + d^2);
    # reading d off |r| is stable even when the hulls touch (where z = -r[:3] / r[3] is 0/0)
    rn2 = float(r @ r)  # <= 3/4 since |w| <= sqrt(3) after scaling
    return float(scale * np.sqrt(rn2 / (1.0 - rn2))), pa, pb


def inflated_distance(a_points: ArrayLike, ra: float, b_points: ArrayLike, rb: float) -> float:
    """Distance between hulls inflated by radii ra and rb, clamped at 0."""
    d, _, _ = hull_distance(a_points, b_points)
    return max(d - ra - rb, 0.0)


def point_polytope_distance(point: ArrayLike, vertices: ArrayLike) -> float:
    return hull_distance(vertices, np.asarray(point, dtype=np.float64)[None])[0]


def signed_point_polytope_distance(
    point: ArrayLike, normals: ArrayLike, offsets: ArrayLike, vertices: ArrayLike
) -> float:
    """QP distance outside; minus the distance to the nearest face plane inside."""
    p = np.asarray(point, dtype=np.float64)
    slack = np.asarray(normals) @ p - np.asarray(offsets)
    if np.all(slack <= 0.0):
        return float(slack.max())
    return point_polytope_distance(p, vertices)


def _sphere_through(pts: F64) -> tuple[F64, float] | None:
    """Centre equidistant from all pts lying in their affine hull (least squares), None if degenerate."""
    p0 = pts[0]
    if len(pts) == 1:
        return p0, 0.0
    a = 2.0 * (pts[1:] - p0)
    rhs = np.sum(pts[1:] ** 2 - p0**2, axis=1)
    basis = pts[1:] - p0
    if np.linalg.matrix_rank(basis, tol=1e-10 * max(np.abs(basis).max(), 1e-300)) < len(basis):
        return None
    # c = p0 + basis.T @ t, solve a @ c = rhs
    t = np.linalg.solve(a @ basis.T, rhs - a @ p0)
    c = p0 + basis.T @ t
    return c, float(np.linalg.norm(pts[0] - c))


def brute_force_enclosing_sphere(points: ArrayLike) -> tuple[F64, float]:
    """Smallest enclosing sphere by trying every 1-4 point boundary set (small inputs only)."""
    raw = np.unique(np.asarray(points, dtype=np.float64), axis=0)
    origin = raw.mean(axis=0)  # circumcentre formulas cancel catastrophically far from the origin
    pts = raw - origin
    best: tuple[F64, float] | None = None
    for k in range(1, min(4, len(pts)) + 1):
        for sub in itertools.combinations(range(len(pts)), k):
            s = _sphere_through(pts[list(sub)])
            if s is None:
                continue
            c, r = s
            if best is not None and r >= best[1]:
                continue
            if np.all(np.linalg.norm(pts - c, axis=1) <= r + 1e-9 * max(1.0, r)):
                best = (c, r)
    if best is None:
        raise ValueError("no enclosing sphere found")
    return best[0] + origin, best[1]


POLYTOPE_KINDS = ("gaussian", "cube_faces", "thin_box", "sphere", "tetra", "duplicates", "flat_ish")


def random_polytope_points(rng: np.random.Generator, kind: str, far: bool = False) -> F64:
    """Random hull input of a given kind, including nasty ones (coplanar, duplicated, thin, far away).

    Always spans 3-D with a thickness >= 1e-3 m, so ConvexPolytope.from_vertices accepts it.
    """
    from scipy.spatial.transform import Rotation

    if kind == "gaussian":
        pts = rng.normal(size=(int(rng.integers(4, 40)), 3))
    elif kind == "cube_faces":
        # corners plus points exactly on faces and edges (coplanar / collinear with hull features)
        corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
        k = int(rng.integers(1, 12))
        on = rng.uniform(-1, 1, size=(k, 3))
        axis = rng.integers(0, 3, size=k)
        on[np.arange(k), axis] = rng.choice([-1.0, 1.0], size=k)
        pts = np.vstack([corners, on, corners[rng.integers(0, 8, size=3)]])
        pts = pts * rng.uniform(0.2, 2.0, size=3)
    elif kind == "thin_box":
        half = rng.uniform(0.1, 2.0, size=3)
        half[rng.integers(0, 3)] = 0.5e-3
        pts = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float) * half
    elif kind == "sphere":
        p = rng.normal(size=(int(rng.integers(8, 60)), 3))
        pts = p / np.linalg.norm(p, axis=1, keepdims=True)
    elif kind == "tetra":
        while True:
            pts = rng.normal(size=(4, 3))
            if abs(np.linalg.det(pts[1:] - pts[0])) > 1e-2:
                break
    elif kind == "duplicates":
        base = rng.normal(size=(int(rng.integers(4, 12)), 3))
        pts = np.vstack([base, base[rng.integers(0, len(base), size=int(rng.integers(1, 20)))]])
    elif kind == "flat_ish":
        pts = rng.normal(size=(int(rng.integers(5, 30)), 3)) * np.array([1.0, 1.0, 0.0])
        pts[:, 2] = rng.choice([-0.5e-3, 0.5e-3], size=len(pts))
        pts[:2, 2] = [-0.5e-3, 0.5e-3]
    else:
        raise ValueError(f"unknown polytope kind {kind!r}")
    pts = pts @ Rotation.random(random_state=rng).as_matrix().T
    pts = pts * 10.0 ** rng.uniform(-1.0, 1.0)
    offset = rng.uniform(-1e4, 1e4, size=3) if far else rng.uniform(-3.0, 3.0, size=3)
    return pts + offset
