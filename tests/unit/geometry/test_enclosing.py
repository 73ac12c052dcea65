"""Smallest enclosing sphere: containment, minimality against a brute force, degenerate inputs."""

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarmpilot.geometry import GeometryError, min_enclosing_sphere
from swarmpilot.geometry.reference import brute_force_enclosing_sphere

# GEOMETRY_EXAMPLES_SCALE=10 multiplies every example count (a longer soak run)
SCALE = int(os.environ.get("GEOMETRY_EXAMPLES_SCALE", "1"))

CASES = settings(max_examples=400 * SCALE, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def point_set(rng, kind, n):
    if kind == "gaussian":
        p = rng.normal(size=(n, 3))
    elif kind == "collinear":
        p = np.outer(rng.uniform(-2, 2, size=n), rng.normal(size=3))
    elif kind == "coplanar":
        basis = rng.normal(size=(2, 3))
        p = rng.normal(size=(n, 2)) @ basis
    elif kind == "cocircular":
        a = rng.uniform(0, 2 * np.pi, size=n)
        p = np.c_[np.cos(a), np.sin(a), np.zeros(n)] @ np.linalg.qr(rng.normal(size=(3, 3)))[0]
    elif kind == "on_sphere":
        p = rng.normal(size=(n, 3))
        p /= np.linalg.norm(p, axis=1, keepdims=True)
    else:  # duplicates
        base = rng.normal(size=(max(1, n // 3), 3))
        p = base[rng.integers(0, len(base), size=n)]
    return p * 10.0 ** rng.uniform(-2, 2) + rng.uniform(-1e3, 1e3, size=3) * rng.integers(0, 2)


kinds = st.sampled_from(["gaussian", "collinear", "coplanar", "cocircular", "on_sphere", "duplicates"])


@CASES
@given(seed=st.integers(0, 2**32 - 1), kind=kinds, n=st.integers(1, 8))
def test_min_enclosing_sphere_contains_all_points_and_matches_brute_force(seed, kind, n):
    rng = np.random.default_rng(seed)
    pts = point_set(rng, kind, n)
    c, r = min_enclosing_sphere(pts)
    assert c.shape == (3,)
    scale = 1.0 + float(np.abs(pts).max())
    assert np.all(np.linalg.norm(pts - c, axis=1) <= r + 1e-9 * scale)
    c_ref, r_ref = brute_force_enclosing_sphere(pts)
    assert r == pytest.approx(r_ref, abs=1e-9 * scale, rel=1e-9)
    np.testing.assert_allclose(c, c_ref, atol=1e-6 * scale)


@settings(max_examples=60 * SCALE, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), kind=kinds, n=st.integers(9, 400))
def test_min_enclosing_sphere_of_many_points_is_optimal(seed, kind, n):
    rng = np.random.default_rng(seed)
    pts = point_set(rng, kind, n)
    c, r = min_enclosing_sphere(pts)
    scale = 1.0 + float(np.abs(pts).max())
    d = np.linalg.norm(pts - c, axis=1)
    assert np.all(d <= r + 1e-9 * scale)
    # optimality certificate: the centre lies in the convex hull of the points on the sphere
    # (otherwise moving towards that hull would shrink the ball)
    on = pts[d >= r - 1e-7 * max(r, 1e-12)]
    from swarmpilot.geometry.reference import hull_distance

    assert hull_distance(on, c[None])[0] <= 1e-6 * max(r, 1e-9)


def test_min_enclosing_sphere_known_values():
    c, r = min_enclosing_sphere([[1.0, 2.0, 3.0]])
    np.testing.assert_array_equal(c, [1, 2, 3])
    assert r == 0.0
    c, r = min_enclosing_sphere([[0, 0, 0], [2, 0, 0]])
    np.testing.assert_allclose(c, [1, 0, 0])
    assert r == pytest.approx(1.0)
    # the midpoint of collinear points does not matter
    c, r = min_enclosing_sphere([[0, 0, 0], [2, 0, 0], [1, 0, 0], [0.5, 0, 0]])
    np.testing.assert_allclose(c, [1, 0, 0])
    assert r == pytest.approx(1.0)
    # equilateral triangle: circumcircle
    tri = np.array([[1, 0, 0], [-0.5, np.sqrt(3) / 2, 0], [-0.5, -np.sqrt(3) / 2, 0]])
    c, r = min_enclosing_sphere(tri)
    np.testing.assert_allclose(c, 0, atol=1e-12)
    assert r == pytest.approx(1.0)
    # obtuse triangle: the longest side's midpoint
    c, r = min_enclosing_sphere([[0, 0, 0], [4, 0, 0], [2, 0.5, 0]])
    np.testing.assert_allclose(c, [2, 0, 0], atol=1e-12)
    assert r == pytest.approx(2.0)
    # regular tetrahedron and cube corners with duplicates
    cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    c, r = min_enclosing_sphere(np.vstack([cube, cube, [[0.5, 0.5, 0.5]]]))
    np.testing.assert_allclose(c, [0.5, 0.5, 0.5], atol=1e-12)
    assert r == pytest.approx(np.sqrt(3) / 2)
    # a (3,) input is one point
    assert min_enclosing_sphere(np.array([4.0, 5.0, 6.0]))[1] == 0.0


def test_min_enclosing_sphere_rejects_bad_input():
    with pytest.raises(GeometryError, match="at least one"):
        min_enclosing_sphere(np.zeros((0, 3)))
    with pytest.raises(GeometryError, match="finite"):
        min_enclosing_sphere([[0, 0, 0], [np.nan, 0, 0]])
    with pytest.raises(GeometryError, match="shape"):
        min_enclosing_sphere([[0, 0], [1, 1]])
