"""Frame helpers: ENU/NED, yaw, Euler angles, quaternions and rotation matrices."""

import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from swarmpilot.geometry import (
    GeometryError,
    enu_to_ned,
    euler_from_quat_wxyz,
    ned_to_enu,
    quat_enu_flu_from_ned_frd,
    quat_multiply,
    quat_ned_frd_from_enu_flu,
    quat_wxyz_from_euler,
    quat_wxyz_from_rotation_matrix,
    rotation_matrix_from_quat_wxyz,
    rotation_z,
    wrap_angle_rad,
    yaw_enu_to_ned,
    yaw_ned_to_enu,
)

# GEOMETRY_EXAMPLES_SCALE=10 multiplies every example count (a longer soak run)
SCALE = int(os.environ.get("GEOMETRY_EXAMPLES_SCALE", "1"))

angles = st.floats(-10.0, 10.0)
FRAMES = settings(max_examples=300 * SCALE, deadline=None)


def same_rotation(q1, q2, atol=1e-9):
    return min(np.abs(np.asarray(q1) - q2).max(), np.abs(np.asarray(q1) + q2).max()) <= atol


def test_enu_ned_known_values_and_batches():
    np.testing.assert_array_equal(enu_to_ned([1, 2, 3]), [2, 1, -3])
    np.testing.assert_array_equal(ned_to_enu([2, 1, -3]), [1, 2, 3])
    v = np.arange(24.0).reshape(2, 4, 3)
    out = enu_to_ned(v)
    assert out.shape == (2, 4, 3)
    np.testing.assert_array_equal(ned_to_enu(out), v)
    with pytest.raises(GeometryError, match="shape"):
        enu_to_ned([1, 2])


def test_yaw_known_values():
    # facing east: ENU yaw 0 is NED yaw pi/2; facing north: ENU pi/2 is NED 0
    assert yaw_enu_to_ned(0.0) == pytest.approx(np.pi / 2)
    assert yaw_enu_to_ned(np.pi / 2) == pytest.approx(0.0)
    assert yaw_ned_to_enu(np.pi / 2) == pytest.approx(0.0)
    # facing west: ENU pi, NED -pi/2 (= 3 pi / 2)
    assert yaw_enu_to_ned(np.pi) == pytest.approx(-np.pi / 2)
    np.testing.assert_allclose(yaw_enu_to_ned(np.array([0.0, np.pi / 2])), [np.pi / 2, 0.0], atol=1e-15)


@FRAMES
@given(yaw=angles)
def test_yaw_conversions_round_trip_and_agree_with_the_vector_conversion(yaw):
    back = yaw_ned_to_enu(yaw_enu_to_ned(yaw))
    assert abs(wrap_angle_rad(back - yaw)) <= 1e-12
    # a heading vector converted with enu_to_ned points at the NED yaw (x north, y east)
    h_ned = enu_to_ned([np.cos(yaw), np.sin(yaw), 0.0])
    assert abs(wrap_angle_rad(np.arctan2(h_ned[1], h_ned[0]) - yaw_enu_to_ned(yaw))) <= 1e-12


@FRAMES
@given(a=st.floats(-1e4, 1e4))
def test_wrap_angle_is_in_range_and_preserves_the_angle(a):
    w = wrap_angle_rad(a)
    assert -np.pi <= w < np.pi
    assert np.cos(w) == pytest.approx(np.cos(a), abs=1e-9)
    assert np.sin(w) == pytest.approx(np.sin(a), abs=1e-9)


def test_wrap_angle_known_values():
    assert wrap_angle_rad(np.pi) == pytest.approx(-np.pi)
    assert wrap_angle_rad(3 * np.pi / 2) == pytest.approx(-np.pi / 2)
    assert wrap_angle_rad(-0.1) == pytest.approx(-0.1)


@FRAMES
@given(roll=st.floats(-3.1, 3.1), pitch=st.floats(-1.55, 1.55), yaw=st.floats(-3.1, 3.1))
def test_euler_quaternion_matrix_round_trips_and_match_scipy(roll, pitch, yaw):
    q = quat_wxyz_from_euler(roll, pitch, yaw)
    assert np.linalg.norm(q) == pytest.approx(1.0)
    r, p, y = euler_from_quat_wxyz(q)
    np.testing.assert_allclose([r, p, y], [roll, pitch, yaw], atol=1e-6)
    R = rotation_matrix_from_quat_wxyz(q)
    # independent reference: scipy's intrinsic Z-Y-X
    R_ref = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
    np.testing.assert_allclose(R, R_ref, atol=1e-12)
    assert same_rotation(quat_wxyz_from_rotation_matrix(R), q)


@FRAMES
@given(seed=st.integers(0, 2**32 - 1))
def test_matrix_to_quaternion_handles_all_pivot_branches(seed):
    rng = np.random.default_rng(seed)
    rots = Rotation.random(8, random_state=rng)
    # include half-turns, where the trace pivot fails and another branch must be used
    mats = np.concatenate([rots.as_matrix(), Rotation.from_rotvec(np.pi * np.eye(3)).as_matrix()])
    q = quat_wxyz_from_rotation_matrix(mats)
    assert q.shape == (11, 4)
    np.testing.assert_allclose(rotation_matrix_from_quat_wxyz(q), mats, atol=1e-12)
    assert np.all(q[:, 0] >= 0.0)


def test_rotation_z_and_quaternion_product():
    np.testing.assert_allclose(rotation_z(np.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    assert rotation_z(np.zeros(5)).shape == (5, 3, 3)
    qa = quat_wxyz_from_euler(0.0, 0.0, 0.3)
    qb = quat_wxyz_from_euler(0.0, 0.0, 0.4)
    assert same_rotation(quat_multiply(qa, qb), quat_wxyz_from_euler(0.0, 0.0, 0.7))
    np.testing.assert_allclose(rotation_matrix_from_quat_wxyz(qa), rotation_z(0.3), atol=1e-15)


def test_rotation_inputs_are_validated():
    with pytest.raises(GeometryError, match="zero-norm"):
        rotation_matrix_from_quat_wxyz([0, 0, 0, 0])
    with pytest.raises(GeometryError, match="rotation"):
        quat_wxyz_from_rotation_matrix(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(GeometryError, match="shape"):
        quat_wxyz_from_rotation_matrix(np.eye(2))


def test_attitude_conversion_known_values():
    # level, facing east in ENU/FLU -> level, yaw pi/2 in NED/FRD
    r, p, y = euler_from_quat_wxyz(quat_ned_frd_from_enu_flu(quat_wxyz_from_euler(0.0, 0.0, 0.0)))
    np.testing.assert_allclose([r, p, y], [0.0, 0.0, np.pi / 2], atol=1e-12)
    # roll keeps its sign (right wing down in both), pitch flips (FLU pitch + is nose down)
    r, p, y = euler_from_quat_wxyz(quat_ned_frd_from_enu_flu(quat_wxyz_from_euler(0.1, 0.2, 0.3)))
    np.testing.assert_allclose([r, p, y], [0.1, -0.2, np.pi / 2 - 0.3], atol=1e-12)


@FRAMES
@given(seed=st.integers(0, 2**32 - 1))
def test_attitude_conversion_maps_body_axes_consistently_and_round_trips(seed):
    rng = np.random.default_rng(seed)
    q_enu = Rotation.random(random_state=rng).as_quat(scalar_first=True)
    q_ned = quat_ned_frd_from_enu_flu(q_enu)
    # the nose (FLU x = FRD x) and the left wing (FLU y = -FRD y) point the same way physically
    R_enu, R_ned = rotation_matrix_from_quat_wxyz(q_enu), rotation_matrix_from_quat_wxyz(q_ned)
    np.testing.assert_allclose(enu_to_ned(R_enu @ [1, 0, 0]), R_ned @ [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(enu_to_ned(R_enu @ [0, 1, 0]), R_ned @ [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(enu_to_ned(R_enu @ [0, 0, 1]), R_ned @ [0, 0, -1], atol=1e-12)
    assert same_rotation(quat_enu_flu_from_ned_frd(q_ned), q_enu)
