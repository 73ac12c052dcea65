"""Global path into the target over a grid of the map inflated by the formation envelope (Dijkstra).

The path seeds the NLP so that corridors and U-shapes do not trap it, and its sharp corners are the
candidate places of turning maneuvers. Cells closer than `hard_m` to an obstacle are blocked; cells
closer than `soft_m` cost more, so the path runs down the middle of corridors and doors.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from swarmpilot.geometry import ConvexPolytope, batch_point_distances


class GridMap:
    """2D clearance field of the obstacles that reach into a height band, at one resolution."""

    def __init__(self, bounds_min_m: np.ndarray, bounds_max_m: np.ndarray, obstacles: Sequence[ConvexPolytope],
                 z_lo_m: float, z_hi_m: float, resolution_m: float = 0.1) -> None:
        self.res = float(resolution_m)
        self.origin = np.asarray(bounds_min_m, float)[:2] + 0.5 * self.res
        span = np.asarray(bounds_max_m, float)[:2] - np.asarray(bounds_min_m, float)[:2]
        self.nx, self.ny = (int(max(1, math.floor(s / self.res))) for s in span)
        xs = self.origin[0] + self.res * np.arange(self.nx)
        ys = self.origin[1] + self.res * np.arange(self.ny)
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        pts = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1)
        bmin, bmax = np.asarray(bounds_min_m, float), np.asarray(bounds_max_m, float)
        dist = np.minimum.reduce([pts[:, 0] - bmin[0], bmax[0] - pts[:, 0], pts[:, 1] - bmin[1],
                                  bmax[1] - pts[:, 1]])
        for ob in obstacles:
            if ob.aabb_max_m[2] < z_lo_m or ob.aabb_min_m[2] > z_hi_m:
                continue  # below or above the formation's height band
            z = float(np.clip(0.5 * (z_lo_m + z_hi_m), ob.aabb_min_m[2], ob.aabb_max_m[2]))
            pts[:, 2] = z
            dist = np.minimum(dist, batch_point_distances(pts, [ob])[:, 0])
        self.clearance = dist.reshape(self.nx, self.ny)

    def cell(self, xy: np.ndarray) -> tuple[int, int]:
        ij = np.floor((np.asarray(xy, float)[:2] - self.origin) / self.res + 0.5).astype(int)
        return int(np.clip(ij[0], 0, self.nx - 1)), int(np.clip(ij[1], 0, self.ny - 1))

    def xy(self, i: int, j: int) -> np.ndarray:
        return self.origin + self.res * np.array([i, j], float)


class CostToGo:
    """Dijkstra cost-to-go field into one goal cell; paths from any start follow its predecessors."""

    def __init__(self, grid: GridMap, goal_xy: np.ndarray, hard_m: float, soft_m: float,
                 soft_weight: float = 4.0) -> None:
        self.grid = grid
        c = grid.clearance
        free = c >= hard_m
        gi, gj = grid.cell(goal_xy)
        free[gi, gj] = True
        cell_cost = 1.0 + soft_weight * np.clip((soft_m - c) / max(soft_m - hard_m, 1e-6), 0.0, 1.0)
        idx = -np.ones(c.shape, dtype=np.int64)
        fi, fj = np.nonzero(free)
        idx[fi, fj] = np.arange(len(fi))
        rows, cols, w = [], [], []
        for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
            i2, j2 = fi + di, fj + dj
            ok = (i2 >= 0) & (i2 < grid.nx) & (j2 >= 0) & (j2 < grid.ny)
            a_i, a_j, b_i, b_j = fi[ok], fj[ok], i2[ok], j2[ok]
            ok2 = free[b_i, b_j]
            a_i, a_j, b_i, b_j = a_i[ok2], a_j[ok2], b_i[ok2], b_j[ok2]
            if di and dj:  # no corner cutting through blocked cells
                ok3 = free[a_i + di, a_j] & free[a_i, a_j + dj]
                a_i, a_j, b_i, b_j = a_i[ok3], a_j[ok3], b_i[ok3], b_j[ok3]
            length = grid.res * math.hypot(di, dj)
            rows.append(idx[a_i, a_j])
            cols.append(idx[b_i, b_j])
            w.append(length * 0.5 * (cell_cost[a_i, a_j] + cell_cost[b_i, b_j]))
        r = np.concatenate(rows)
        cc = np.concatenate(cols)
        ww = np.concatenate(w)
        n = len(fi)
        graph = coo_matrix((np.concatenate([ww, ww]), (np.concatenate([r, cc]), np.concatenate([cc, r]))),
                           shape=(n, n)).tocsr()
        self.idx = idx
        self.cells = np.stack([fi, fj], axis=1)
        self.dist, self.pred = dijkstra(graph, directed=False, indices=int(idx[gi, gj]),
                                        return_predecessors=True)
        self.goal_xy = np.asarray(goal_xy, float)[:2]

    def path(self, start_xy: np.ndarray) -> np.ndarray | None:
        """(K, 2) polyline from start_xy to the goal (grid path, simplified), or None if unreachable."""
        g = self.grid
        si, sj = g.cell(start_xy)
        node = int(self.idx[si, sj])
        if node < 0 or not np.isfinite(self.dist[node]):
            # the start cell is blocked (tight spot): enter the field at the nearest reachable cell
            reach = np.isfinite(self.dist)
            if not np.any(reach):
                return None
            d2 = np.sum((self.cells[reach] - np.array([si, sj])) ** 2, axis=1)
            k = int(np.argmin(d2))
            if d2[k] * g.res ** 2 > 1.0:
                return None
            node = int(np.nonzero(reach)[0][k])
        pts = [np.asarray(start_xy, float)[:2]]
        while node >= 0:
            i, j = self.cells[node]
            pts.append(g.xy(int(i), int(j)))
            node = int(self.pred[node])
        pts.append(self.goal_xy)
        return simplify(np.array(pts), 0.08)


def simplify(poly: np.ndarray, tol_m: float) -> np.ndarray:
    """Douglas-Peucker simplification keeping both ends."""
    if len(poly) <= 2:
        return poly
    keep = np.zeros(len(poly), dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, len(poly) - 1)]
    while stack:
        a, b = stack.pop()
        if b <= a + 1:
            continue
        d = poly[b] - poly[a]
        n = np.hypot(*d)
        seg = poly[a + 1:b] - poly[a]
        if n < 1e-12:
            dist = np.hypot(seg[:, 0], seg[:, 1])
        else:
            dist = np.abs(seg[:, 0] * d[1] - seg[:, 1] * d[0]) / n
        k = int(np.argmax(dist))
        if dist[k] > tol_m:
            m = a + 1 + k
            keep[m] = True
            stack += [(a, m), (m, b)]
    out = poly[keep]
    # drop near-duplicate points
    res = [out[0]]
    for p in out[1:]:
        if np.hypot(*(p - res[-1])) > 1e-6:
            res.append(p)
    return np.array(res)


def corners(poly: np.ndarray, min_angle_rad: float) -> list[int]:
    """Indices of interior vertices where the polyline turns by more than min_angle_rad."""
    out = []
    for k in range(1, len(poly) - 1):
        a = poly[k] - poly[k - 1]
        b = poly[k + 1] - poly[k]
        ang = math.atan2(a[0] * b[1] - a[1] * b[0], a[0] * b[0] + a[1] * b[1])
        if abs(ang) > min_angle_rad:
            out.append(k)
    return out


def merged_corners(poly: np.ndarray, min_angle_rad: float, merge_m: float) -> list[tuple[int, int, np.ndarray, float]]:
    """Sharp corners of a polyline as (first vertex, last vertex, corner point, total turn angle).

    Grid paths cut a right angle into two or three smaller bends; consecutive bends closer than
    merge_m are one corner, placed where the incoming and outgoing lines intersect.
    """
    n = len(poly)
    bends = []
    for k in range(1, n - 1):
        a = poly[k] - poly[k - 1]
        b = poly[k + 1] - poly[k]
        bends.append((k, math.atan2(a[0] * b[1] - a[1] * b[0], a[0] * b[0] + a[1] * b[1])))
    groups: list[list[tuple[int, float]]] = []
    for k, ang in bends:
        if abs(ang) < math.radians(5.0):
            continue
        if groups and np.hypot(*(poly[k] - poly[groups[-1][-1][0]])) < merge_m:
            groups[-1].append((k, ang))
        else:
            groups.append([(k, ang)])
    out = []
    for grp in groups:
        total = sum(a for _, a in grp)
        if abs(total) < min_angle_rad:
            continue
        k1, k2 = grp[0][0], grp[-1][0]
        din = poly[k1] - poly[k1 - 1]
        dout = poly[k2 + 1] - poly[k2]
        din = din / max(np.hypot(*din), 1e-12)
        dout = dout / max(np.hypot(*dout), 1e-12)
        cross = din[0] * dout[1] - din[1] * dout[0]
        if abs(cross) < math.sin(math.radians(20.0)):
            v = poly[k1:k2 + 1].mean(axis=0)
        else:
            # poly[k1-1] + t din = poly[k2+1] - u dout
            rhs = poly[k2 + 1] - poly[k1 - 1]
            mat = np.array([[din[0], dout[0]], [din[1], dout[1]]])
            t, _u = np.linalg.solve(mat, rhs)
            v = poly[k1 - 1] + t * din
        out.append((k1, k2, v, float(total)))
    return out
