"""Shape construction and validation: boxes, hulls, spheres, capsules, points."""

import dataclasses

import numpy as np
import pytest

from swarmpilot.errors import InputError
from swarmpilot.geometry import Capsule, ConvexPolytope, GeometryError, Point, Segment, Sphere


def test_geometry_error_is_an_input_error():
    assert issubclass(GeometryError, InputError)
    assert issubclass(GeometryError, ValueError)


def test_box_has_six_unit_outward_faces_and_correct_aabb():
    box = ConvexPolytope.from_box([0, -1, 2], [1, 1, 5])
    assert box.vertices_m.shape == (8, 3)
    assert box.normals.shape == (6, 3) and box.offsets.shape == (6,)
    np.testing.assert_allclose(np.linalg.norm(box.normals, axis=1), 1.0)
    np.testing.assert_array_equal(box.aabb_min_m, [0, -1, 2])
    np.testing.assert_array_equal(box.aabb_max_m, [1, 1, 5])
    np.testing.assert_allclose(box.centroid_m, [0.5, 0.0, 3.5])
    assert box.volume_m3 == pytest.approx(6.0)
    # every vertex satisfies every half-space, with at least 3 tight
    slack = box.vertices_m @ box.normals.T - box.offsets
    assert np.all(slack <= 1e-12)
    assert np.all((np.abs(slack) < 1e-12).sum(axis=1) == 3)


@pytest.mark.parametrize(
    "axis,lo,hi", [("x", [1, 0, 0], [1, 1, 1]), ("y", [0, 2, 0], [1, 1, 1]), ("z", [0, 0, 0], [1, 1, -1])]
)
def test_box_rejects_max_not_greater_than_min_naming_the_axis(axis, lo, hi):
    with pytest.raises(GeometryError, match=f"axis {axis}"):
        ConvexPolytope.from_box(lo, hi)


def test_box_rejects_nan_and_wrong_shape():
    with pytest.raises(GeometryError, match="finite"):
        ConvexPolytope.from_box([0, 0, np.nan], [1, 1, 1])
    with pytest.raises(GeometryError, match="shape"):
        ConvexPolytope.from_box([0, 0], [1, 1])


def test_hull_of_cube_corners_plus_interior_and_duplicate_points_is_the_cube():
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    pts = np.vstack([corners, corners[:3], [[0.5, 0.5, 0.5], [0.5, 0.5, 0.0], [0.2, 0.0, 0.7]]])
    poly = ConvexPolytope.from_vertices(pts)
    assert len(poly.vertices_m) == 8
    assert len(poly.normals) == 6  # coplanar triangles merged into faces
    assert poly.volume_m3 == pytest.approx(1.0)
    np.testing.assert_allclose(poly.centroid_m, [0.5, 0.5, 0.5], atol=1e-12)
    assert poly.contains([0.5, 0.5, 0.5])
    assert not poly.contains([1.5, 0.5, 0.5])
    np.testing.assert_array_equal(poly.contains([[0.5, 0.5, 1.0], [0.5, 0.5, 1.1]]), [True, False])


@pytest.mark.parametrize(
    "pts,msg",
    [
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], "at least 4"),
        ([[0, 0, 0]] * 5 + [[1, 1, 1]] * 3, "distinct"),
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 3, 0]], "coplanar"),
        ([[0, 0, 0], [1, 1, 1], [2, 2, 2], [3, 3, 3]], "collinear"),
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, np.inf]], "finite"),
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, np.nan]], "finite"),
        ([[0, 0], [1, 0], [0, 1], [1, 1]], "shape"),
    ],
)
def test_from_vertices_rejects_degenerate_input_with_one_line_message(pts, msg):
    with pytest.raises(GeometryError, match=msg) as info:
        ConvexPolytope.from_vertices(pts)
    assert "\n" not in str(info.value)


def test_polytope_is_immutable():
    box = ConvexPolytope.from_box([0, 0, 0], [1, 1, 1])
    with pytest.raises(AttributeError):
        box.offsets = np.zeros(6)
    with pytest.raises(ValueError):
        box.vertices_m[0, 0] = 5.0
    with pytest.raises(ValueError):
        box.normals[0, 0] = 5.0


def test_simple_shapes_validate_and_store_float64_vectors():
    p = Point([1, 2, 3])
    assert p.pos_m.dtype == np.float64 and p.pos_m.shape == (3,)
    with pytest.raises(GeometryError, match="radius"):
        Sphere([0, 0, 0], -0.1)
    with pytest.raises(GeometryError, match="finite"):
        Sphere([0, 0, np.nan], 1.0)
    with pytest.raises(GeometryError, match="radius"):
        Capsule([0, 0, 0], [1, 0, 0], float("inf"))
    s = Segment([0, 0, 0], [1, 0, 0])
    assert s.radius_m == 0.0
    assert Point([1, 2, 3]) == Point([1.0, 2.0, 3.0])
    assert hash(Point([1, 2, 3])) == hash(Point([1.0, 2.0, 3.0]))
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.pos_m = np.zeros(3)
    with pytest.raises(ValueError):
        p.pos_m[0] = 7.0


def test_support_functions_return_extreme_points():
    d = np.array([1.0, 2.0, -0.5])
    box = ConvexPolytope.from_box([0, 0, 0], [1, 1, 1])
    np.testing.assert_array_equal(box.support(d), [1, 1, 0])
    sph = Sphere([1, 0, 0], 2.0)
    np.testing.assert_allclose(sph.support(d), [1, 0, 0] + 2.0 * d / np.linalg.norm(d))
    cap = Capsule([0, 0, 0], [0, 5, 0], 1.0)
    np.testing.assert_allclose(cap.support(d), [0, 5, 0] + d / np.linalg.norm(d))
    np.testing.assert_array_equal(Point([4, 5, 6]).support(d), [4, 5, 6])


def test_box_distances_are_zero_inside_and_euclidean_outside_in_two_and_three_dimensions():
    from swarmpilot.geometry import box_distances_m

    lo, hi = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]]), np.array([[1.0, 1.0, 1.0], [3.0, 1.0, 2.0]])
    np.testing.assert_allclose(box_distances_m(lo, hi, [0.5, 0.5, 0.5]), [0.0, 1.5], atol=1e-12)
    np.testing.assert_allclose(box_distances_m(lo, hi, [1.3, 1.4, 3.0]), [np.sqrt(0.09 + 0.16 + 4.0),
                                                                          np.sqrt(0.49 + 0.16 + 1.0)])
    np.testing.assert_allclose(box_distances_m(lo[:, :2], hi[:, :2], [1.5, -0.5]), [np.hypot(0.5, 0.5)] * 2)
    assert box_distances_m(np.zeros((0, 3)), np.zeros((0, 3)), [0.0, 0.0, 0.0]).shape == (0,)
