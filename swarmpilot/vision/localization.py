"""Relative 3-D position of a detected pattern: camera frame from the ellipse (calibrated model), then
body frame (mounting) and map-frame orientation (attitude), with an uncertainty model for the filter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmpilot.errors import InputError
from swarmpilot.vision.camera import PATTERN_OUTER_DIAMETER_M, CameraModel
from swarmpilot.vision.detector import PatternDetection

F64 = NDArray[np.float64]

# Uncertainty model, calibrated on rendered images (bench/vision.py prints the measured curve).
BEARING_SIGMA_PX = 0.25  # centre noise, px
DIAMETER_SIGMA_PX = 0.12  # apparent outer-diameter noise, px
RANGE_SIGMA_REL_FLOOR = 0.006  # relative range error that remains at short range (model, blur)


@dataclass(frozen=True)
class RelativePosition:
    """A pattern centre relative to the observer: in the camera frame, the body frame (FLU) and
    rotated into the map frame (ENU axes, origin at the observing vehicle's centre)."""

    camera: str
    u_px: float
    v_px: float
    pos_cam_m: tuple[float, float, float]
    cov_cam_m2: F64
    pos_body_m: tuple[float, float, float]
    cov_body_m2: F64
    rel_pos_map_m: tuple[float, float, float] | None = None
    rel_cov_map_m2: F64 | None = None
    from_inner: bool = False
    pattern_id: int | None = None

    @property
    def range_m(self) -> float:
        return float(np.linalg.norm(self.pos_cam_m))


def _circle_from_conic(q: F64, radius_m: float) -> tuple[float, F64, F64]:
    """Range and the two candidate unit directions of a circle's centre from its image conic
    (normalized coordinates, camera frame): eigen-decomposition of the viewing cone."""
    lam, vec = np.linalg.eigh(q)
    if (lam > 0).sum() == 1:  # make two eigenvalues positive, one negative
        lam, vec = -lam[::-1], vec[:, ::-1]
    order = np.argsort(-lam)
    lam, vec = lam[order], vec[:, order]
    l1, l2, l3 = (float(x) for x in lam)
    if not (l1 >= l2 > 0 > l3):
        raise InputError("ellipse: conic is not a real ellipse")
    c = math.sqrt((l2 - l3) / (l1 - l3))
    s = math.sqrt(max((l1 - l2) / (l1 - l3), 0.0))
    d0 = radius_m * l2 / math.sqrt(-l1 * l3)
    dirs = []
    for sign in (1.0, -1.0):
        p = vec @ np.array([sign * s * l3, 0.0, c * l1]) * (d0 / l2)
        if p[2] < 0:
            p = -p
        dirs.append(p)
    rng = float(np.linalg.norm(dirs[0]))
    return rng, dirs[0] / rng, dirs[1] / rng


def position_in_camera(det: PatternDetection, camera: CameraModel,
                       diameter_m: float = PATTERN_OUTER_DIAMETER_M) -> F64:
    """Pattern centre in the camera frame (m) from the outer ellipse and the corrected centre."""
    if not (math.isfinite(diameter_m) and diameter_m > 0):
        raise InputError(f"pattern diameter: must be a positive number of metres, got {diameter_m!r}")
    c_px = np.array(det.outer_center_px)
    s_px = np.array(det.outer_shape_px2)
    jac = camera.undistort_jacobian(c_px)
    c_n = camera.pixels_to_normalized(c_px)
    s_n = jac @ s_px @ jac.T
    a_inv = np.linalg.inv(s_n)
    q = np.empty((3, 3))
    q[:2, :2] = a_inv
    q[:2, 2] = q[2, :2] = -a_inv @ c_n
    q[2, 2] = c_n @ a_inv @ c_n - 1.0
    rng, d1, d2 = _circle_from_conic(q, diameter_m / 2)

    ray = camera.rays_cam(np.array([det.u_px, det.v_px]))
    if det.from_inner:
        d = d1 + d2
        d /= np.linalg.norm(d)
    else:
        d = d1 if float(d1 @ ray) >= float(d2 @ ray) else d2
    return rng * d


def detection_covariance(pos_cam_m: ArrayLike, camera: CameraModel,
                         diameter_m: float = PATTERN_OUTER_DIAMETER_M) -> F64:
    """Covariance (camera frame, m^2) of a pattern position: bearing noise ~ px / f across the line of
    sight, range noise ~ range^2 along it (the apparent size shrinks as 1 / range)."""
    p = np.asarray(pos_cam_m, float).reshape(3)
    r = float(np.linalg.norm(p))
    if not (r > 0 and math.isfinite(r)):
        raise InputError("pos_cam_m: must be a finite non-zero vector")
    f = 0.5 * (camera.fx + camera.fy)
    u = p / r
    sig_perp = r * BEARING_SIGMA_PX / f
    sig_r = math.hypot(r * r * DIAMETER_SIGMA_PX / (f * diameter_m), RANGE_SIGMA_REL_FLOOR * r)
    perp = np.eye(3) - np.outer(u, u)
    return sig_r**2 * np.outer(u, u) + sig_perp**2 * perp


def relative_position(det: PatternDetection, camera: CameraModel,
                      rot_map_from_body: ArrayLike | None = None,
                      diameter_m: float = PATTERN_OUTER_DIAMETER_M) -> RelativePosition:
    """Camera -> body (mounting) -> map orientation (attitude) for one detection."""
    p_cam = position_in_camera(det, camera, diameter_m)
    cov_cam = detection_covariance(p_cam, camera, diameter_m)
    if det.from_inner or det.border_cut:
        cov_cam = cov_cam * 4.0
    return relative_from_camera(camera, det.u_px, det.v_px, p_cam, cov_cam, rot_map_from_body,
                                det.from_inner, det.pattern_id)


def relative_from_camera(camera: CameraModel, u_px: float, v_px: float, pos_cam_m: ArrayLike,
                         cov_cam_m2: ArrayLike, rot_map_from_body: ArrayLike | None = None,
                         from_inner: bool = False, pattern_id: int | None = None) -> RelativePosition:
    """A pattern position already in the camera frame (a camera process's output) -> body -> map axes."""
    p_cam = np.asarray(pos_cam_m, float).reshape(3)
    cov_cam = np.asarray(cov_cam_m2, float).reshape(3, 3)
    p_body = camera.cam_to_body(p_cam)
    cov_body = camera.cov_cam_to_body(cov_cam)
    rel, rel_cov = None, None
    if rot_map_from_body is not None:
        r = np.asarray(rot_map_from_body, float).reshape(3, 3)
        rel = tuple((r @ p_body).tolist())
        rel_cov = r @ cov_body @ r.T
    return RelativePosition(camera.name, float(u_px), float(v_px), tuple(p_cam.tolist()), cov_cam,
                            tuple(p_body.tolist()), cov_body, rel, rel_cov, from_inner, pattern_id)

