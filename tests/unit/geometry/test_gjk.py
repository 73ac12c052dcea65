"""GJK distance and intersection against independent references (QP over the raw points, closed forms)."""

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarmpilot.geometry import (
    Capsule,
    ConvexPolytope,
    GeometryError,
    Point,
    Segment,
    Sphere,
    gjk_distance,
    intersects,
)
from swarmpilot.geometry.reference import POLYTOPE_KINDS, hull_distance, random_polytope_points

# GEOMETRY_EXAMPLES_SCALE=10 multiplies every example count (a longer soak run)
SCALE = int(os.environ.get("GEOMETRY_EXAMPLES_SCALE", "1"))

TOL_M = 1e-6
# the "thousands of cases" runs: cheap closed-form comparisons get many examples, QP ones fewer
MANY = settings(max_examples=1500 * SCALE, deadline=None, suppress_health_check=[HealthCheck.too_slow])
QP = settings(max_examples=500 * SCALE, deadline=None, suppress_health_check=[HealthCheck.too_slow])

seeds = st.integers(0, 2**32 - 1)
kinds = st.sampled_from(POLYTOPE_KINDS)


def core_points(shape):
    """Raw points whose hull is the shape's core, and the radius (for the QP reference)."""
    if isinstance(shape, ConvexPolytope):
        return shape.vertices_m, 0.0
    if isinstance(shape, Point):
        return shape.pos_m[None], 0.0
    if isinstance(shape, Sphere):
        return shape.center_m[None], shape.radius_m
    return np.vstack([shape.a_m, shape.b_m]), shape.radius_m


def reference_distance(a, b, a_points=None, b_points=None):
    pa, ra = core_points(a)
    pb, rb = core_points(b)
    d, _, _ = hull_distance(pa if a_points is None else a_points, pb if b_points is None else b_points)
    return max(d - ra - rb, 0.0)


def lies_on(shape, p, tol):
    if isinstance(shape, ConvexPolytope):
        return bool(shape.contains(p, tol_m=tol))
    if isinstance(shape, Point):
        return float(np.linalg.norm(p - shape.pos_m)) <= tol
    if isinstance(shape, Sphere):
        return float(np.linalg.norm(p - shape.center_m)) <= shape.radius_m + tol
    ab = shape.b_m - shape.a_m
    t = 0.0 if not ab.any() else np.clip((p - shape.a_m) @ ab / (ab @ ab), 0.0, 1.0)
    return float(np.linalg.norm(p - (shape.a_m + t * ab))) <= shape.radius_m + tol


def check_result(a, b, ref):
    d, pa, pb = gjk_distance(a, b)
    scale = 1.0 + max(float(np.abs(core_points(s)[0]).max()) for s in (a, b))
    assert d >= 0.0
    assert abs(d - ref) <= TOL_M, (d, ref)
    # witnesses lie on their shapes and realise the reported distance
    assert lies_on(a, pa, 1e-9 * scale)
    assert lies_on(b, pb, 1e-9 * scale)
    assert abs(float(np.linalg.norm(pa - pb)) - d) <= 1e-9 * scale
    # intersects() is exactly "distance is zero"
    assert intersects(a, b) == (d == 0.0)
    # symmetry
    assert abs(gjk_distance(b, a)[0] - d) <= 1e-9 * scale
    return d


def polytope_near(rng, kind, anchor, gap_m):
    """A random polytope of `kind` whose centroid sits gap_m from anchor in a random direction."""
    pts = random_polytope_points(rng, kind)
    pts = pts - pts.mean(axis=0)
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    pts = pts + anchor + gap_m * u
    return ConvexPolytope.from_vertices(pts), pts


@QP
@given(seed=seeds, kind_a=kinds, kind_b=kinds, gap=st.floats(0.0, 25.0), far=st.booleans())
def test_gjk_distance_between_random_polytopes_matches_qp_reference(seed, kind_a, kind_b, gap, far):
    rng = np.random.default_rng(seed)
    pts_a = random_polytope_points(rng, kind_a, far=far)
    a = ConvexPolytope.from_vertices(pts_a)
    b, pts_b = polytope_near(rng, kind_b, pts_a.mean(axis=0), gap)
    # the reference sees the raw input points (duplicates, coplanar points and all), not our hull
    check_result(a, b, reference_distance(a, b, pts_a, pts_b))


@QP
@given(
    seed=seeds,
    kind=kinds,
    where=st.sampled_from(["vertex", "edge", "face", "near", "random", "inside"]),
    far=st.booleans(),
)
def test_gjk_point_polytope_distance_matches_qp_reference_including_points_on_features(
    seed, kind, where, far
):
    rng = np.random.default_rng(seed)
    pts = random_polytope_points(rng, kind, far=far)
    poly = ConvexPolytope.from_vertices(pts)
    v, tri = poly.vertices_m, poly.triangles[rng.integers(len(poly.triangles))]
    ext = float(np.ptp(v, axis=0).max())
    if where == "vertex":
        p = v[tri[0]]
    elif where == "edge":
        t = rng.uniform()
        p = (1 - t) * v[tri[0]] + t * v[tri[1]]
    elif where == "face":
        w = rng.dirichlet([1, 1, 1])
        p = w @ v[tri]
    elif where == "near":
        n = np.cross(v[tri[1]] - v[tri[0]], v[tri[2]] - v[tri[0]])
        p = rng.dirichlet([1, 1, 1]) @ v[tri] + rng.choice([-1e-7, 1e-7, 1e-4]) * n / np.linalg.norm(n)
    elif where == "inside":
        p = rng.dirichlet(np.ones(len(v))) @ v
    else:
        p = poly.centroid_m + rng.normal(size=3) * ext * rng.uniform(0.0, 3.0)
    d = check_result(Point(p), poly, reference_distance(Point(p), poly, b_points=pts))
    if where in ("vertex", "edge", "face", "inside"):
        assert d <= TOL_M


@QP
@given(
    seed=seeds,
    kind=kinds,
    which=st.sampled_from(["sphere", "capsule", "segment"]),
    gap=st.floats(0.0, 10.0),
    radius=st.floats(0.0, 3.0),
)
def test_gjk_sphere_and_capsule_to_polytope_matches_qp_reference(seed, kind, which, gap, radius):
    rng = np.random.default_rng(seed)
    pts = random_polytope_points(rng, kind)
    poly = ConvexPolytope.from_vertices(pts)
    c = pts.mean(axis=0) + rng.normal(size=3) * gap
    if which == "sphere":
        shape = Sphere(c, radius)
    elif which == "capsule":
        shape = Capsule(c, c + rng.normal(size=3) * rng.uniform(0, 3), radius)
    else:
        shape = Segment(c, c + rng.normal(size=3) * rng.uniform(0, 3))
    check_result(shape, poly, reference_distance(shape, poly, b_points=pts))


def box_distance_closed_form(p, lo, hi):
    return float(np.linalg.norm(np.maximum(np.maximum(lo - p, 0.0), p - hi)))


box_dims = st.floats(1e-3, 20.0)
coords = st.floats(-30.0, 30.0)


@MANY
@given(
    lo=st.tuples(coords, coords, coords),
    size=st.tuples(box_dims, box_dims, box_dims),
    p=st.tuples(st.floats(-60, 60), st.floats(-60, 60), st.floats(-60, 60)),
    snap=st.tuples(*[st.sampled_from(["free", "lo", "hi"])] * 3),
    offset=st.sampled_from([0.0, 1e3, -1e4]),
    radius=st.floats(0.0, 2.0),
)
def test_gjk_point_and_sphere_to_box_match_closed_form(lo, size, p, snap, offset, radius):
    lo = np.array(lo) + offset
    hi = lo + np.array(size)
    p = np.array(p) + offset
    # snapping coordinates to the box planes puts points exactly on faces, edges and vertices
    for i, s in enumerate(snap):
        p[i] = lo[i] if s == "lo" else hi[i] if s == "hi" else p[i]
    box = ConvexPolytope.from_box(lo, hi)
    ref = box_distance_closed_form(p, lo, hi)
    check_result(Point(p), box, ref)
    check_result(Sphere(p, radius), box, max(ref - radius, 0.0))


@MANY
@given(
    c1=st.tuples(coords, coords, coords),
    c2=st.tuples(coords, coords, coords),
    r1=st.floats(0.0, 10.0),
    r2=st.floats(0.0, 10.0),
)
def test_gjk_sphere_sphere_matches_closed_form(c1, c2, r1, r2):
    a, b = Sphere(c1, r1), Sphere(c2, r2)
    ref = max(float(np.linalg.norm(np.subtract(c1, c2))) - r1 - r2, 0.0)
    check_result(a, b, ref)


def segment_segment_distance(p1, q1, p2, q2):
    """Ericson's closest points of two segments (Real-Time Collision Detection, 5.1.9)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = d1 @ d1, d2 @ d2, d2 @ r
    if a <= 1e-300 and e <= 1e-300:
        return float(np.linalg.norm(r))
    if a <= 1e-300:
        s, t = 0.0, np.clip(f / e, 0, 1)
    else:
        c = d1 @ r
        if e <= 1e-300:
            s, t = np.clip(-c / a, 0, 1), 0.0
        else:
            b = d1 @ d2
            den = a * e - b * b
            s = np.clip((b * f - c * e) / den, 0, 1) if den > 1e-14 * a * e else 0.0
            t = (b * s + f) / e
            if t < 0:
                t, s = 0.0, np.clip(-c / a, 0, 1)
            elif t > 1:
                t, s = 1.0, np.clip((b - c) / a, 0, 1)
    return float(np.linalg.norm(p1 + d1 * s - (p2 + d2 * t)))


@MANY
@given(seed=seeds, parallel=st.booleans(), r1=st.floats(0.0, 1.0), r2=st.floats(0.0, 1.0))
def test_gjk_capsule_capsule_matches_closed_form_segment_distance(seed, parallel, r1, r2):
    rng = np.random.default_rng(seed)
    p1, q1, p2 = rng.normal(size=(3, 3)) * 3
    q2 = p2 + (q1 - p1) * rng.uniform(-2, 2) if parallel else rng.normal(size=3) * 3
    ref = segment_segment_distance(p1, q1, p2, q2)
    check_result(Capsule(p1, q1, r1), Capsule(p2, q2, r2), max(ref - r1 - r2, 0.0))
    check_result(Segment(p1, q1), Segment(p2, q2), ref)


@settings(max_examples=200 * SCALE, deadline=None)
@given(seed=seeds, kind=kinds, shrink=st.floats(0.05, 0.95))
def test_gjk_distance_is_zero_when_one_polytope_is_deep_inside_another(seed, kind, shrink):
    rng = np.random.default_rng(seed)
    pts = random_polytope_points(rng, kind)
    outer = ConvexPolytope.from_vertices(pts)
    inner = ConvexPolytope.from_vertices(outer.centroid_m + shrink * (outer.vertices_m - outer.centroid_m))
    d, pa, pb = gjk_distance(outer, inner)
    assert d == 0.0 and intersects(outer, inner) and intersects(inner, outer)
    np.testing.assert_allclose(pa, pb, atol=1e-9)
    assert outer.contains(pa, tol_m=1e-9) and inner.contains(pa, tol_m=1e-9)


def test_gjk_distance_is_zero_when_boxes_share_a_face_edge_or_vertex():
    a = ConvexPolytope.from_box([0, 0, 0], [1, 1, 1])
    for lo in ([1, 0, 0], [1, 1, 0], [1, 1, 1], [1, 0.3, -0.2]):
        b = ConvexPolytope.from_box(lo, np.add(lo, 1.0))
        d, pa, pb = gjk_distance(a, b)
        assert d == pytest.approx(0.0, abs=1e-12)
        assert intersects(a, b) == (d == 0.0)
    b = ConvexPolytope.from_box([1 + 1e-7, 0, 0], [2, 1, 1])
    assert gjk_distance(a, b)[0] == pytest.approx(1e-7, abs=1e-12)
    assert not intersects(a, b)


def test_gjk_known_values():
    box = ConvexPolytope.from_box([0, 0, 0], [1, 2, 3])
    d, pa, pb = gjk_distance(Point([2, 3, 4]), box)
    assert d == pytest.approx(np.sqrt(3.0), abs=1e-12)
    np.testing.assert_allclose(pb, [1, 2, 3], atol=1e-12)
    d, pa, pb = gjk_distance(Sphere([3, 1, 1], 0.5), box)
    assert d == pytest.approx(1.5, abs=1e-12)
    np.testing.assert_allclose(pa, [2.5, 1, 1], atol=1e-12)
    np.testing.assert_allclose(pb, [1, 1, 1], atol=1e-12)
    # a thin (1 mm) box seen edge-on
    thin = ConvexPolytope.from_box([0, 0, 0], [1e-3, 5, 5])
    assert gjk_distance(Point([-1, 2, 2]), thin)[0] == pytest.approx(1.0, abs=1e-12)
    assert gjk_distance(Point([1e-3 + 2, 2, 2]), thin)[0] == pytest.approx(2.0, abs=1e-12)
    assert intersects(Point([0.5e-3, 2, 2]), thin)


def test_gjk_rejects_unsupported_shapes():
    with pytest.raises(GeometryError, match="unsupported"):
        gjk_distance(Point([0, 0, 0]), np.zeros(3))


@settings(max_examples=100 * SCALE, deadline=None)
@given(seed=seeds, kind=st.sampled_from(["sphere", "gaussian", "cube_faces"]))
def test_gjk_internal_support_maximises_the_direction_like_a_full_scan(seed, kind):
    from swarmpilot.geometry.gjk import _core

    rng = np.random.default_rng(seed)
    poly = ConvexPolytope.from_vertices(random_polytope_points(rng, kind))
    support = _core(poly)[0]
    for d in rng.normal(size=(30, 3)):
        best = float((poly.vertices_m @ d).max())
        got = np.array(support(tuple(d)))
        assert got @ d == pytest.approx(best, abs=1e-12 * (1 + abs(best)))
        assert float(poly.support(d) @ d) == pytest.approx(best, abs=1e-12 * (1 + abs(best)))
