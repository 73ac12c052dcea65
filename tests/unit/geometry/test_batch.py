"""Vectorised batch distances against gjk_distance, the QP reference and the box closed form."""

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarmpilot.geometry import (
    ConvexPolytope,
    GeometryError,
    Point,
    batch_point_distances,
    batch_signed_point_distances,
    batch_sphere_clearances,
    gjk_distance,
)
from swarmpilot.geometry.reference import (
    POLYTOPE_KINDS,
    point_polytope_distance,
    random_polytope_points,
    signed_point_polytope_distance,
)

# GEOMETRY_EXAMPLES_SCALE=10 multiplies every example count (a longer soak run)
SCALE = int(os.environ.get("GEOMETRY_EXAMPLES_SCALE", "1"))

TOL_M = 1e-6
BATCH = settings(max_examples=300 * SCALE, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def scene(rng, far):
    """A few random polytopes of mixed kinds (boxes too) and query points on/near/around them."""
    polys, raw = [], []
    for _ in range(int(rng.integers(1, 5))):
        if rng.uniform() < 0.3:
            lo = rng.uniform(-3, 3, size=3) + (5e3 if far else 0.0)
            size = rng.uniform(1e-3, 3, size=3)
            p = ConvexPolytope.from_box(lo, lo + size)
            raw.append(p.vertices_m)
        else:
            pts = random_polytope_points(rng, str(rng.choice(POLYTOPE_KINDS)))
            if far:
                pts = pts + 5e3
            p = ConvexPolytope.from_vertices(pts)
            raw.append(pts)
        polys.append(p)
    queries = []
    for p in polys:
        v, t = p.vertices_m, p.triangles
        tri = t[rng.integers(len(t), size=4)]
        queries += [v[tri[0, 0]], 0.5 * (v[tri[1, 0]] + v[tri[1, 1]]), rng.dirichlet([1, 1, 1]) @ v[tri[2]]]
        n = np.cross(v[tri[3, 1]] - v[tri[3, 0]], v[tri[3, 2]] - v[tri[3, 0]])
        queries.append(v[tri[3]].mean(axis=0) + 1e-7 * n / np.linalg.norm(n))
        queries.append(p.centroid_m)
        ext = float(np.ptp(v, axis=0).max())
        queries += list(p.centroid_m + rng.normal(size=(5, 3)) * ext)
    return polys, raw, np.array(queries)


@BATCH
@given(seed=st.integers(0, 2**32 - 1), far=st.booleans())
def test_batch_point_distances_agree_with_gjk_distance(seed, far):
    rng = np.random.default_rng(seed)
    polys, _, x = scene(rng, far)
    got = batch_point_distances(x, polys)
    assert got.shape == (len(x), len(polys))
    want = np.array([[gjk_distance(Point(p), q)[0] for q in polys] for p in x])
    np.testing.assert_allclose(got, want, rtol=0, atol=TOL_M)
    assert np.all(got >= 0.0)


@settings(max_examples=60 * SCALE, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), far=st.booleans())
def test_batch_point_and_signed_distances_agree_with_qp_reference(seed, far):
    rng = np.random.default_rng(seed)
    polys, raw, x = scene(rng, far)
    x = x[rng.choice(len(x), size=min(len(x), 12), replace=False)]
    got = batch_point_distances(x, polys)
    got_signed = batch_signed_point_distances(x, polys)
    for i, p in enumerate(x):
        for k, q in enumerate(polys):
            assert got[i, k] == pytest.approx(point_polytope_distance(p, raw[k]), abs=TOL_M)
            ref = signed_point_polytope_distance(p, q.normals, q.offsets, raw[k])
            assert got_signed[i, k] == pytest.approx(ref, abs=TOL_M)


@BATCH
@given(seed=st.integers(0, 2**32 - 1))
def test_signed_distance_inside_is_minus_the_smallest_face_slack(seed):
    rng = np.random.default_rng(seed)
    polys, _, _ = scene(rng, far=False)
    for q in polys:
        # interior points: random convex combinations of the vertices
        x = rng.dirichlet(np.ones(len(q.vertices_m)), size=20) @ q.vertices_m
        s = batch_signed_point_distances(x, [q])[:, 0]
        ref = (x @ q.normals.T - q.offsets).max(axis=1)
        np.testing.assert_allclose(s, np.minimum(ref, 0.0), atol=1e-12)
        assert np.all(batch_point_distances(x, [q])[:, 0] == 0.0)


box_dims = st.floats(1e-3, 20.0)
coords = st.floats(-30.0, 30.0)


@settings(max_examples=500 * SCALE, deadline=None)
@given(
    lo=st.tuples(coords, coords, coords),
    size=st.tuples(box_dims, box_dims, box_dims),
    p=st.tuples(st.floats(-60, 60), st.floats(-60, 60), st.floats(-60, 60)),
    snap=st.tuples(*[st.sampled_from(["free", "lo", "hi"])] * 3),
    offset=st.sampled_from([0.0, 1e3, -1e4]),
)
def test_batch_box_distances_match_closed_form_and_the_general_polytope_path(lo, size, p, snap, offset):
    lo = np.array(lo) + offset
    hi = lo + np.array(size)
    p = np.array(p) + offset
    for i, s in enumerate(snap):
        p[i] = lo[i] if s == "lo" else hi[i] if s == "hi" else p[i]
    box = ConvexPolytope.from_box(lo, hi)
    hull = ConvexPolytope.from_vertices(box.vertices_m)  # same box through the general path
    q = np.maximum(lo - p, p - hi)
    outside = float(np.linalg.norm(np.maximum(q, 0.0)))
    signed = outside if outside > 0 else float(q.max())
    got = batch_signed_point_distances(p[None], [box, hull])[0]
    np.testing.assert_allclose(got, [signed, signed], atol=TOL_M)
    assert batch_point_distances(p, [box])[0, 0] == pytest.approx(outside, abs=1e-12)


def test_sphere_clearance_is_signed_distance_minus_radius():
    box = ConvexPolytope.from_box([0, 0, 0], [1, 1, 1])
    c = np.array([[3.0, 0.5, 0.5], [0.5, 0.5, 0.5], [1.2, 0.5, 0.5]])
    r = np.array([0.5, 0.1, 0.3])
    np.testing.assert_allclose(batch_sphere_clearances(c, r, [box])[:, 0], [1.5, -0.6, -0.1], atol=1e-12)
    np.testing.assert_allclose(batch_sphere_clearances(c, 0.5, [box])[:, 0], [1.5, -1.0, -0.3], atol=1e-12)


def test_batch_handles_empty_inputs_and_rejects_bad_ones():
    box = ConvexPolytope.from_box([0, 0, 0], [1, 1, 1])
    assert batch_point_distances(np.zeros((0, 3)), [box]).shape == (0, 1)
    assert batch_point_distances(np.zeros((4, 3)), []).shape == (4, 0)
    with pytest.raises(GeometryError, match="points_m"):
        batch_point_distances(np.zeros((4, 2)), [box])
    with pytest.raises(GeometryError, match="finite"):
        batch_point_distances([[0, 0, np.nan]], [box])
    with pytest.raises(GeometryError, match="radii_m"):
        batch_sphere_clearances(np.zeros((2, 3)), [1.0], [box])
    with pytest.raises(GeometryError, match="radii_m"):
        batch_sphere_clearances(np.zeros((2, 3)), [1.0, -1.0], [box])
    with pytest.raises(GeometryError, match="polytopes"):
        batch_point_distances(np.zeros((2, 3)), [box, "box"])


def test_batch_splits_large_inputs_into_blocks_consistently():
    rng = np.random.default_rng(7)
    polys = [ConvexPolytope.from_vertices(random_polytope_points(rng, "sphere")) for _ in range(6)]
    x = rng.normal(size=(5000, 3)) * 5
    full = batch_point_distances(x, polys)
    np.testing.assert_allclose(full[::97], batch_point_distances(x[::97], polys), atol=0)
