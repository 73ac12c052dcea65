"""Benchmark: GJK and batch distance queries per second against scipy references, in one run.

Run: .venv/bin/python bench/gjk.py [--repeats N] [--quick]
Prints a table of queries/s (median over repeats) for swarmpilot.geometry and for two scipy
references: the NNLS least-distance QP used by the tests (swarmpilot.geometry.reference) and a plain
SLSQP QP over convex combinations (scipy.optimize.minimize), plus the worst disagreement in metres.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np
from scipy.optimize import minimize

from swarmpilot.geometry import (
    ConvexPolytope,
    Point,
    Sphere,
    batch_point_distances,
    batch_sphere_clearances,
    gjk_distance,
)
from swarmpilot.geometry.reference import hull_distance


def slsqp_distance(a_pts: np.ndarray, b_pts: np.ndarray) -> float:
    """min |A^T lam - B^T mu| over the two simplices with SLSQP (the textbook scipy QP)."""
    na, nb = len(a_pts), len(b_pts)
    m = np.vstack([a_pts, -b_pts])
    cons = [
        {"type": "eq", "fun": lambda z: z[:na].sum() - 1.0},
        {"type": "eq", "fun": lambda z: z[na:].sum() - 1.0},
    ]
    res = minimize(
        lambda z: float((m.T @ z) @ (m.T @ z)),
        np.r_[np.full(na, 1 / na), np.full(nb, 1 / nb)],
        jac=lambda z: 2.0 * (m @ (m.T @ z)),
        bounds=[(0, 1)] * (na + nb),
        constraints=cons,
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 500},
    )
    return float(np.sqrt(max(res.fun, 0.0)))


def sphere_points(rng: np.random.Generator, n: int, radius: float, center: np.ndarray) -> np.ndarray:
    p = rng.normal(size=(n, 3))
    return center + radius * p / np.linalg.norm(p, axis=1, keepdims=True)


def rate(fn: Callable[[], int], repeats: int) -> float:
    """Median queries/s over repeats; fn runs a block of queries and returns how many."""
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        n = fn()
        rates.append(n / (time.perf_counter() - t0))
    return statistics.median(rates)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="fewer queries per repeat")
    args = ap.parse_args()
    rng = np.random.default_rng(1)
    nq = 200 if args.quick else 1000
    nref = 20 if args.quick else 60

    box = ConvexPolytope.from_box([-1.0, -2.0, -0.5], [1.0, 2.0, 0.5])
    p8_pts = sphere_points(rng, 8, 1.5, np.zeros(3))
    p50_pts = sphere_points(rng, 50, 1.5, np.zeros(3))
    p8 = ConvexPolytope.from_vertices(p8_pts)
    p50 = ConvexPolytope.from_vertices(p50_pts)
    assert len(p8.vertices_m) == 8 and len(p50.vertices_m) == 50
    queries = rng.normal(size=(nq, 3)) * 3.0
    radii = rng.uniform(0.1, 0.5, size=nq)

    cases = [
        ("point-box", box, box.vertices_m, False),
        ("point-polytope (8 v)", p8, p8_pts, False),
        ("point-polytope (50 v)", p50, p50_pts, False),
        ("sphere-polytope (8 v)", p8, p8_pts, True),
        ("sphere-polytope (50 v)", p50, p50_pts, True),
    ]
    rows = []
    for name, poly, pts, sphere in cases:
        shapes = [Sphere(q, r) if sphere else Point(q) for q, r in zip(queries, radii, strict=True)]

        def ours(shapes=shapes, poly=poly) -> int:
            for s in shapes:
                gjk_distance(s, poly)
            return len(shapes)

        def nnls_ref(pts=pts) -> int:
            for q in queries[:nref]:
                hull_distance(pts, q[None])
            return nref

        def slsqp_ref(pts=pts) -> int:
            for q in queries[:nref]:
                slsqp_distance(pts, q[None])
            return nref

        ours_d = np.array([gjk_distance(s, poly)[0] for s in shapes[:nref]])
        ref_d = np.array(
            [
                max(hull_distance(pts, q[None])[0] - (r if sphere else 0.0), 0.0)
                for q, r in zip(queries[:nref], radii[:nref], strict=True)
            ]
        )
        err = float(np.abs(ours_d - ref_d).max())
        rows.append(
            (
                name,
                rate(ours, args.repeats),
                rate(nnls_ref, args.repeats),
                rate(slsqp_ref, max(1, args.repeats // 2)),
                err,
            )
        )

    # batch form: P points x K polytopes in one call, reported per point-polytope pair
    for name, polys, sphere in [
        (f"batch point-box ({nq}x20)", [box] * 20, False),
        (f"batch point-polytope 8 v ({nq}x20)", [p8] * 20, False),
        (f"batch point-polytope 50 v ({nq}x20)", [p50] * 20, False),
        (f"batch sphere-polytope 50 v ({nq}x20)", [p50] * 20, True),
    ]:
        # distinct polytope objects so nothing can be shared between columns
        polys = [
            ConvexPolytope.from_vertices(p.vertices_m + 0.01 * k)
            if not p.is_box
            else ConvexPolytope.from_box(p.aabb_min_m + 0.01 * k, p.aabb_max_m + 0.01 * k)
            for k, p in enumerate(polys)
        ]

        def batch(polys=polys, sphere=sphere) -> int:
            if sphere:
                batch_sphere_clearances(queries, radii, polys)
            else:
                batch_point_distances(queries, polys)
            return len(queries) * len(polys)

        def nnls_pairs(polys=polys) -> int:
            for q in queries[: nref // 4]:
                for p in polys[:4]:
                    hull_distance(p.vertices_m, q[None])
            return (nref // 4) * 4

        sub = queries[:nref]
        if sphere:
            got = batch_sphere_clearances(sub, radii[:nref], polys[:3])
            want = np.array(
                [
                    [gjk_distance(Point(q), p)[0] - r for p in polys[:3]]
                    for q, r in zip(sub, radii[:nref], strict=True)
                ]
            )
            mask = want > 0  # signed inside values differ by definition from the clamped GJK distance
            err = float(np.abs(got - want)[mask].max())
        else:
            got = batch_point_distances(sub, polys[:3])
            want = np.array([[hull_distance(p.vertices_m, q[None])[0] for p in polys[:3]] for q in sub])
            err = float(np.abs(got - want).max())
        rows.append((name, rate(batch, args.repeats), rate(nnls_pairs, args.repeats), float("nan"), err))

    head = (
        f"{'query':<38} {'swarmpilot q/s':>15} {'scipy NNLS q/s':>15} {'scipy SLSQP q/s':>16} "
        f"{'x NNLS':>8} {'max |diff| m':>13}"
    )
    print(head)
    print("-" * len(head))
    for name, ours_r, nnls_r, slsqp_r, err in rows:
        slsqp_s = f"{slsqp_r:16.0f}" if slsqp_r == slsqp_r else f"{'-':>16}"
        print(f"{name:<38} {ours_r:15.0f} {nnls_r:15.0f} {slsqp_s} {ours_r / nnls_r:8.1f} {err:13.1e}")
    print(
        f"(median of {args.repeats} repeats; {nq} queries per repeat for swarmpilot, "
        f"{nref} for the references; batch rows count point-polytope pairs)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
