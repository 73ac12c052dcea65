"""Distance GJK (Gilbert-Johnson-Keerthi) with the signed-volume sub-algorithm, plus witness points.

Every shape is reduced to a polytope "core" (a point, a segment or a ConvexPolytope) and a radius
(sphere = point + r, capsule = segment + r). GJK runs on the cores, whose Minkowski difference is a
polytope, so it terminates exactly in finitely many steps; radii are subtracted afterwards.
The sub-algorithm is the signed-volume method of Montanari, Petrinic and Barbieri (2017), which
finds the closest point of a 1-3 simplex to the origin without the degeneracy failures of the
original Johnson sub-algorithm. Vectors are plain float tuples: for 3-vectors this is several
times faster than numpy.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from swarmpilot.geometry.shapes import Capsule, ConvexPolytope, GeometryError, Point, Sphere, Vec3

Shape = Point | Sphere | Capsule | ConvexPolytope
T3 = tuple[float, float, float]
SupportFn = Callable[[T3], T3]

_MAX_ITER = 256
# stop when the duality gap |v|^2 - v.w is below this fraction of |v|^2 (relative distance ~5e-13)
_REL_GAP = 1e-12


# ---------------------------------------------------------------- cores and support functions


def _point_support(p: T3) -> SupportFn:
    return lambda d: p


def _segment_support(a: T3, b: T3) -> SupportFn:
    ex, ey, ez = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    return lambda d: b if d[0] * ex + d[1] * ey + d[2] * ez > 0.0 else a


def _box_support(lo: T3, hi: T3) -> SupportFn:
    lx, ly, lz = lo
    hx, hy, hz = hi
    return lambda d: (hx if d[0] > 0.0 else lx, hy if d[1] > 0.0 else ly, hz if d[2] > 0.0 else lz)


def _poly_support(verts: np.ndarray, tris: np.ndarray) -> SupportFn:
    rows: list[T3] = [(float(x), float(y), float(z)) for x, y, z in verts]
    if len(rows) <= 12:  # a plain scan beats numpy dispatch on small vertex sets

        def small(d: T3) -> T3:
            dx, dy, dz = d
            best = rows[0]
            bv = dx * best[0] + dy * best[1] + dz * best[2]
            for r in rows:
                val = dx * r[0] + dy * r[1] + dz * r[2]
                if val > bv:
                    bv, best = val, r
            return best

        return small

    # hill climbing on the hull's edge graph: on a convex polytope a vertex no neighbour improves
    # is the global maximiser; starting from the previous answer it takes a step or two
    nbrs: list[set[int]] = [set() for _ in rows]
    for i, j, k in tris.tolist():
        nbrs[i] |= {j, k}
        nbrs[j] |= {i, k}
        nbrs[k] |= {i, j}
    adj = [tuple(n) for n in nbrs]
    start = [0]

    def climb(d: T3) -> T3:
        dx, dy, dz = d
        cur = start[0]
        r = rows[cur]
        bv = dx * r[0] + dy * r[1] + dz * r[2]
        moved = True
        while moved:
            moved = False
            for j in adj[cur]:
                r = rows[j]
                val = dx * r[0] + dy * r[1] + dz * r[2]
                if val > bv:
                    bv, cur, moved = val, j, True
        start[0] = cur  # a warm start only: any start gives the same maximum
        return rows[cur]

    return climb


def _core(shape: Shape) -> tuple[SupportFn, T3, float]:
    """(support function of the core, a point of the core, radius) for any supported shape."""
    if isinstance(shape, ConvexPolytope):
        core = shape._gjk_core
        if core is None:
            v0 = tuple(map(float, shape.vertices_m[0]))
            if shape.is_box:
                lo = tuple(map(float, shape.aabb_min_m))
                hi = tuple(map(float, shape.aabb_max_m))
                core = (_box_support(lo, hi), v0, 0.0)  # type: ignore[arg-type]
            else:
                core = (_poly_support(shape.vertices_m, shape.triangles), v0, 0.0)
            object.__setattr__(shape, "_gjk_core", core)  # immutable shape, so caching is safe
        return core  # type: ignore[return-value]
    if isinstance(shape, Point):
        p = tuple(map(float, shape.pos_m))
        return _point_support(p), p, 0.0  # type: ignore[arg-type,return-value]
    if isinstance(shape, Sphere):
        p = tuple(map(float, shape.center_m))
        return _point_support(p), p, shape.radius_m  # type: ignore[arg-type,return-value]
    if isinstance(shape, Capsule):
        a = tuple(map(float, shape.a_m))
        b = tuple(map(float, shape.b_m))
        return _segment_support(a, b), a, shape.radius_m  # type: ignore[arg-type,return-value]
    raise GeometryError(f"unsupported shape type for GJK: {type(shape).__name__}")


# ---------------------------------------------------------------- signed-volume sub-algorithm


def _dot(a: T3, b: T3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _sub(a: T3, b: T3) -> T3:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _cross(a: T3, b: T3) -> T3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _same_sign(a: float, b: float) -> bool:
    return (a > 0.0 and b > 0.0) or (a < 0.0 and b < 0.0)


def _combine(ws: list[T3], idx: list[int], lam: list[float]) -> T3:
    x = y = z = 0.0
    for i, l in zip(idx, lam, strict=True):
        w = ws[i]
        x += l * w[0]
        y += l * w[1]
        z += l * w[2]
    return (x, y, z)


def _s1d(ws: list[T3], i: int, j: int) -> tuple[list[int], list[float]]:
    """Closest point of segment ws[i]-ws[j] to the origin (indices, barycentric weights)."""
    a, b = ws[i], ws[j]
    t = _sub(b, a)
    tt = _dot(t, t)
    if tt <= 0.0:
        return [i], [1.0]
    s = -_dot(a, t) / tt
    if s <= 0.0:
        return [i], [1.0]
    if s >= 1.0:
        return [j], [1.0]
    return [i, j], [1.0 - s, s]


def _best(ws: list[T3], cands: list[tuple[list[int], list[float]]]) -> tuple[list[int], list[float]]:
    best = cands[0]
    bd = math.inf
    for c in cands:
        v = _combine(ws, c[0], c[1])
        d = _dot(v, v)
        if d < bd:
            bd, best = d, c
    return best


def _s2d(ws: list[T3], i: int, j: int, k: int) -> tuple[list[int], list[float]]:
    """Closest point of triangle (ws[i], ws[j], ws[k]) to the origin."""
    s1, s2, s3 = ws[i], ws[j], ws[k]
    n = _cross(_sub(s2, s1), _sub(s3, s1))
    nn = _dot(n, n)
    if nn > 0.0:
        f = _dot(s1, n) / nn
        p0 = (n[0] * f, n[1] * f, n[2] * f)  # origin projected onto the triangle's plane
        # signed areas in the coordinate plane where the triangle's projection is largest
        ax = 0
        if abs(n[1]) > abs(n[ax]):
            ax = 1
        if abs(n[2]) > abs(n[ax]):
            ax = 2
        u, v = (ax + 1) % 3, (ax + 2) % 3

        def area(a: T3, b: T3, c: T3) -> float:
            return (b[u] - a[u]) * (c[v] - a[v]) - (c[u] - a[u]) * (b[v] - a[v])

        c1 = area(p0, s2, s3)
        c2 = area(s1, p0, s3)
        c3 = area(s1, s2, p0)
        mu = c1 + c2 + c3
        if _same_sign(mu, c1) and _same_sign(mu, c2) and _same_sign(mu, c3):
            return [i, j, k], [c1 / mu, c2 / mu, c3 / mu]
        cands = []
        if not _same_sign(mu, c1):
            cands.append(_s1d(ws, j, k))
        if not _same_sign(mu, c2):
            cands.append(_s1d(ws, i, k))
        if not _same_sign(mu, c3):
            cands.append(_s1d(ws, i, j))
        return _best(ws, cands)
    return _best(ws, [_s1d(ws, i, j), _s1d(ws, j, k), _s1d(ws, i, k)])


def _det3(a: T3, b: T3, c: T3) -> float:
    return _dot(a, _cross(b, c))


def _s3d(ws: list[T3]) -> tuple[list[int], list[float]]:
    """Closest point of tetrahedron ws[0..3] to the origin."""
    s1, s2, s3, s4 = ws
    # barycentric numerators: volume with vertex m replaced by the origin
    c1 = _det3(s2, s3, s4)
    c2 = -_det3(s1, s3, s4)
    c3 = _det3(s1, s2, s4)
    c4 = -_det3(s1, s2, s3)
    det = c1 + c2 + c3 + c4
    if _same_sign(det, c1) and _same_sign(det, c2) and _same_sign(det, c3) and _same_sign(det, c4):
        return [0, 1, 2, 3], [c1 / det, c2 / det, c3 / det, c4 / det]
    cands = []
    if not _same_sign(det, c1):
        cands.append(_s2d(ws, 1, 2, 3))
    if not _same_sign(det, c2):
        cands.append(_s2d(ws, 0, 2, 3))
    if not _same_sign(det, c3):
        cands.append(_s2d(ws, 0, 1, 3))
    if not _same_sign(det, c4):
        cands.append(_s2d(ws, 0, 1, 2))
    return _best(ws, cands)


def _sub_algorithm(ws: list[T3]) -> tuple[list[int], list[float]]:
    n = len(ws)
    if n == 1:
        return [0], [1.0]
    if n == 2:
        return _s1d(ws, 0, 1)
    if n == 3:
        return _s2d(ws, 0, 1, 2)
    return _s3d(ws)


# ---------------------------------------------------------------- the GJK loop


def _gjk_cores(
    sa: SupportFn, a0: T3, sb: SupportFn, b0: T3, early_out_m: float | None = None
) -> tuple[float, T3, T3, bool]:
    """Closest points of two polytope cores: (distance, point on A, point on B, early_out).

    With early_out_m, stops as soon as the GJK lower bound proves distance > early_out_m.
    The hot loop is written out in scalars on purpose.
    """
    pa: list[T3] = [a0]
    pb: list[T3] = [b0]
    vx, vy, vz = a0[0] - b0[0], a0[1] - b0[1], a0[2] - b0[2]
    ws: list[T3] = [(vx, vy, vz)]
    lam: list[float] = [1.0]
    vv = vx * vx + vy * vy + vz * vz
    # "numerically zero" is relative to the size of the coordinates
    zero2 = 1e-28 * max(_dot(a0, a0), _dot(b0, b0), 1.0)
    eo2 = -1.0 if early_out_m is None else early_out_m * early_out_m
    for _ in range(_MAX_ITER):
        if vv <= zero2:
            break
        a = sa((-vx, -vy, -vz))
        b = sb((vx, vy, vz))
        w = (a[0] - b[0], a[1] - b[1], a[2] - b[2])
        vw = vx * w[0] + vy * w[1] + vz * w[2]
        # v.w / |v| is a lower bound on the distance (separating plane)
        if vw > 0.0 and vw * vw > vv * eo2 >= 0.0:
            return math.sqrt(vv), a, b, True
        if vv - vw <= _REL_GAP * vv:
            break  # duality gap closed
        if any(qa == a and qb == b for qa, qb in zip(pa, pb, strict=True)):
            break  # support point already in the simplex: no further progress possible
        cand_ws = ws + [w]
        idx, new_lam = _sub_algorithm(cand_ws)
        nx = ny = nz = 0.0
        for i, li in zip(idx, new_lam, strict=True):
            wi = cand_ws[i]
            nx += li * wi[0]
            ny += li * wi[1]
            nz += li * wi[2]
        new_vv = nx * nx + ny * ny + nz * nz
        if len(idx) == 4:
            pa.append(a)
            pb.append(b)
            lam = new_lam
            vv = 0.0  # origin inside the tetrahedron: the cores overlap
            break
        if new_vv >= vv:
            break  # rounding floor reached; keep the previous simplex
        cand_pa = pa + [a]
        cand_pb = pb + [b]
        pa = [cand_pa[i] for i in idx]
        pb = [cand_pb[i] for i in idx]
        ws = [cand_ws[i] for i in idx]
        lam = new_lam
        vx, vy, vz, vv = nx, ny, nz, new_vv
    ax = ay = az = bx = by = bz = 0.0
    for qa, qb, li in zip(pa, pb, lam, strict=True):
        ax += li * qa[0]
        ay += li * qa[1]
        az += li * qa[2]
        bx += li * qb[0]
        by += li * qb[1]
        bz += li * qb[2]
    if vv <= zero2:
        return 0.0, (ax, ay, az), (ax, ay, az), False
    dx, dy, dz = bx - ax, by - ay, bz - az
    return math.sqrt(dx * dx + dy * dy + dz * dz), (ax, ay, az), (bx, by, bz), False


def _solve(a: Shape, b: Shape, early_out: bool) -> tuple[float, Vec3, Vec3, bool]:
    sa, a0, ra = _core(a)
    sb, b0, rb = _core(b)
    rsum = ra + rb
    dcore, wa, wb, out = _gjk_cores(sa, a0, sb, b0, rsum * (1 + 1e-9) + 1e-9 if early_out else None)
    if out:
        return dcore - rsum, np.array(wa), np.array(wb), True
    if dcore <= 0.0:
        return 0.0, np.array(wa), np.array(wa), False
    f = 1.0 / dcore
    nx, ny, nz = (wb[0] - wa[0]) * f, (wb[1] - wa[1]) * f, (wb[2] - wa[2]) * f
    if dcore > rsum:
        pa = np.array((wa[0] + ra * nx, wa[1] + ra * ny, wa[2] + ra * nz))
        pb = np.array((wb[0] - rb * nx, wb[1] - rb * ny, wb[2] - rb * nz))
        return dcore - rsum, pa, pb, False
    # inflated shapes touch or overlap: report a common point on the segment between the cores
    t = dcore * ra / rsum
    common = (wa[0] + t * nx, wa[1] + t * ny, wa[2] + t * nz)
    return 0.0, np.array(common), np.array(common), False


def gjk_distance(a: Shape, b: Shape) -> tuple[float, Vec3, Vec3]:
    """Euclidean distance between two convex shapes and a closest point on each (metres).

    Returns (0, p, p) with a common point p when the shapes touch or overlap.
    """
    d, pa, pb, _ = _solve(a, b, early_out=False)
    return d, pa, pb


def intersects(a: Shape, b: Shape) -> bool:
    """True when the shapes touch or overlap, i.e. exactly when gjk_distance(a, b)[0] == 0."""
    d, _, _, out = _solve(a, b, early_out=True)
    return (not out) and d == 0.0
