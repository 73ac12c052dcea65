"""Pure geometry: convex shapes, GJK distance, enclosing spheres, frames and rotations."""

from swarmpilot.geometry.batch import (
    batch_point_distances,
    batch_signed_point_distances,
    batch_sphere_clearances,
)
from swarmpilot.geometry.enclosing import min_enclosing_sphere
from swarmpilot.geometry.frames import (
    enu_to_ned,
    euler_from_quat_wxyz,
    ned_to_enu,
    quat_conjugate,
    quat_enu_flu_from_ned_frd,
    quat_multiply,
    quat_ned_frd_from_enu_flu,
    quat_normalize,
    quat_wxyz_from_euler,
    quat_wxyz_from_rotation_matrix,
    rotation_matrix_from_quat_wxyz,
    rotation_z,
    wrap_angle_rad,
    yaw_enu_to_ned,
    yaw_ned_to_enu,
)
from swarmpilot.geometry.gjk import Shape, gjk_distance, intersects
from swarmpilot.geometry.shapes import (
    Capsule,
    ConvexPolytope,
    GeometryError,
    Point,
    Segment,
    Sphere,
    box_distances_m,
)

__all__ = [
    "box_distances_m",
    "GeometryError",
    "Point",
    "Sphere",
    "Capsule",
    "Segment",
    "ConvexPolytope",
    "Shape",
    "gjk_distance",
    "intersects",
    "batch_point_distances",
    "batch_signed_point_distances",
    "batch_sphere_clearances",
    "min_enclosing_sphere",
    "enu_to_ned",
    "ned_to_enu",
    "yaw_enu_to_ned",
    "yaw_ned_to_enu",
    "wrap_angle_rad",
    "quat_wxyz_from_euler",
    "euler_from_quat_wxyz",
    "rotation_matrix_from_quat_wxyz",
    "quat_wxyz_from_rotation_matrix",
    "rotation_z",
    "quat_multiply",
    "quat_conjugate",
    "quat_normalize",
    "quat_ned_frd_from_enu_flu",
    "quat_enu_flu_from_ned_frd",
]
