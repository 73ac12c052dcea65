"""Calibrated camera model (pinhole + OpenCV k1,k2,p1,p2,k3 distortion, body mounting) and its files.

Pure numpy so the simulator's renderer and tests share exactly the model the detector inverts.
Frames: camera x right, y down, z forward (OpenCV); body FLU; `rotation_matrix` maps camera-frame
vectors into the body frame (DESIGN 10).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray
from pydantic import Field, ValidationError, field_validator

from swarmpilot.errors import ConfigError, InputError
from swarmpilot.schema import Float, Int, Str, StrictModel, Vec3, first_error_line

# The pattern every MAV carries (DESIGN 6 and 10).
PATTERN_OUTER_DIAMETER_M = 0.122
PATTERN_INNER_RATIO = 33.0 / 70.0  # inner / outer diameter
PATTERN_CUBE_SIZE_M = 0.2  # patterns sit on the faces of this cube centred on the vehicle


@dataclass(frozen=True, eq=False)
class CameraModel:
    """One calibrated camera. Arrays are read-only; equality and hash go by value."""

    width_px: int
    height_px: int
    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, float, float, float, float]  # k1, k2, p1, p2, k3
    rot_body_from_cam: NDArray[np.float64] = field(repr=False)  # 3x3
    t_body_from_cam_m: NDArray[np.float64] = field(repr=False)  # 3
    name: str = "camera"

    def __post_init__(self) -> None:
        for attr in ("rot_body_from_cam", "t_body_from_cam_m"):
            arr = np.array(getattr(self, attr), dtype=np.float64)
            arr.setflags(write=False)
            object.__setattr__(self, attr, arr)

    def _key(self) -> tuple:
        return (self.width_px, self.height_px, self.fx, self.fy, self.cx, self.cy, self.dist,
                self.rot_body_from_cam.tobytes(), self.t_body_from_cam_m.tobytes(), self.name)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, CameraModel) and self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    @property
    def camera_matrix(self) -> NDArray[np.float64]:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    # --- distortion in normalized coordinates -------------------------------------------------
    def distort_normalized(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Ideal normalized (x/z, y/z) -> distorted normalized, OpenCV's model."""
        xy = np.asarray(xy, dtype=np.float64)
        k1, k2, p1, p2, k3 = self.dist
        x, y = xy[..., 0], xy[..., 1]
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return np.stack([xd, yd], axis=-1)

    def undistort_normalized(self, xyd: ArrayLike, iterations: int = 20) -> NDArray[np.float64]:
        """Distorted normalized -> ideal normalized by fixed-point iteration (as cv2.undistortPoints)."""
        xyd = np.asarray(xyd, dtype=np.float64)
        k1, k2, p1, p2, k3 = self.dist
        x, y = xyd[..., 0].copy(), xyd[..., 1].copy()
        x0, y0 = xyd[..., 0], xyd[..., 1]
        for _ in range(iterations):
            r2 = x * x + y * y
            icdist = 1.0 / (1.0 + r2 * (k1 + r2 * (k2 + r2 * k3)))
            dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
            dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
            x = (x0 - dx) * icdist
            y = (y0 - dy) * icdist
        return np.stack([x, y], axis=-1)

    def pixels_to_normalized(self, uv: ArrayLike) -> NDArray[np.float64]:
        """Raw (distorted) pixels -> ideal normalized image coordinates."""
        uv = np.asarray(uv, dtype=np.float64)
        xyd = np.stack([(uv[..., 0] - self.cx) / self.fx, (uv[..., 1] - self.cy) / self.fy], axis=-1)
        return self.undistort_normalized(xyd)

    def normalized_to_pixels(self, xy: ArrayLike) -> NDArray[np.float64]:
        xyd = self.distort_normalized(xy)
        return np.stack([xyd[..., 0] * self.fx + self.cx, xyd[..., 1] * self.fy + self.cy], axis=-1)

    def project(self, points_cam_m: ArrayLike) -> NDArray[np.float64]:
        """Camera-frame points (..., 3) -> raw pixels (..., 2); points behind the camera give NaN."""
        p = np.asarray(points_cam_m, dtype=np.float64)
        z = p[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = np.stack([p[..., 0] / z, p[..., 1] / z], axis=-1)
        xy[z <= 1e-9] = np.nan
        return self.normalized_to_pixels(xy)

    def rays_cam(self, uv: ArrayLike) -> NDArray[np.float64]:
        """Unit viewing rays (camera frame) through raw pixels."""
        xy = self.pixels_to_normalized(uv)
        rays = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)
        return rays / np.linalg.norm(rays, axis=-1, keepdims=True)

    def undistort_jacobian(self, uv: ArrayLike, step_px: float = 0.5) -> NDArray[np.float64]:
        """d(normalized)/d(pixel) at one raw pixel (2x2), central differences."""
        u, v = float(np.asarray(uv)[0]), float(np.asarray(uv)[1])
        pts = np.array([[u + step_px, v], [u - step_px, v], [u, v + step_px], [u, v - step_px]])
        n = self.pixels_to_normalized(pts)
        return np.stack([(n[0] - n[1]) / (2 * step_px), (n[2] - n[3]) / (2 * step_px)], axis=1)

    def in_image(self, uv: ArrayLike, margin_px: float = 0.0) -> NDArray[np.bool_]:
        uv = np.asarray(uv, dtype=np.float64)
        u, v = uv[..., 0], uv[..., 1]
        return ((u >= -0.5 + margin_px) & (u <= self.width_px - 0.5 - margin_px)
                & (v >= -0.5 + margin_px) & (v <= self.height_px - 0.5 - margin_px))

    # --- mounting -----------------------------------------------------------------------------
    def cam_to_body(self, points_cam_m: ArrayLike) -> NDArray[np.float64]:
        return np.asarray(points_cam_m, float) @ self.rot_body_from_cam.T + self.t_body_from_cam_m

    def cov_cam_to_body(self, cov_cam: ArrayLike) -> NDArray[np.float64]:
        r = self.rot_body_from_cam
        return r @ np.asarray(cov_cam, float) @ r.T

    def pose_in_map(self, body_pos_map_m: ArrayLike, rot_map_from_body: ArrayLike
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(rot_map_from_cam, cam_pos_map_m) of this camera on a body at the given pose."""
        rmb = np.asarray(rot_map_from_body, float)
        return rmb @ self.rot_body_from_cam, np.asarray(body_pos_map_m, float) + rmb @ self.t_body_from_cam_m

    def with_mounting(self, rot_body_from_cam: ArrayLike, t_body_from_cam_m: ArrayLike,
                      name: str | None = None) -> CameraModel:
        return CameraModel(self.width_px, self.height_px, self.fx, self.fy, self.cx, self.cy, self.dist,
                           np.asarray(rot_body_from_cam, float), np.asarray(t_body_from_cam_m, float),
                           self.name if name is None else name)


def rot_z(yaw_rad: float) -> NDArray[np.float64]:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# Camera looking along body +x (forward), image x right = body -y, image y down = body -z.
FORWARD_CAMERA_ROTATION = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


# --- files ------------------------------------------------------------------------------------
class _Mounting(StrictModel):
    translation_m: Vec3 = Field(description="camera centre in the body frame (FLU), m")
    rotation_matrix: tuple[Vec3, Vec3, Vec3] = Field(description="maps camera-frame vectors into body FLU")

    @field_validator("rotation_matrix")
    @classmethod
    def _orthonormal(cls, v: tuple) -> tuple:
        r = np.array(v, dtype=float)
        if np.abs(r @ r.T - np.eye(3)).max() > 1e-6:
            raise ValueError("must be orthonormal (R @ R.T = I within 1e-6)")
        if np.linalg.det(r) < 0:
            raise ValueError("must be a proper rotation (determinant +1, not a reflection)")
        return v


class _CameraSpec(StrictModel):
    name: Str = Field("camera", description="label used in logs")
    width_px: Int = Field(gt=0, le=100000, description="image width, px")
    height_px: Int = Field(gt=0, le=100000, description="image height, px")
    camera_matrix: tuple[Vec3, Vec3, Vec3] = Field(description="[[fx,0,cx],[0,fy,cy],[0,0,1]], px")
    dist_coeffs: tuple[Float, Float, Float, Float, Float] = Field(description="OpenCV k1, k2, p1, p2, k3")
    body_from_camera: _Mounting

    @field_validator("camera_matrix")
    @classmethod
    def _intrinsics(cls, v: tuple) -> tuple:
        k = np.array(v, dtype=float)
        if not (k[0, 0] > 0 and k[1, 1] > 0):
            raise ValueError("fx and fy must be > 0")
        if k[0, 1] != 0 or k[1, 0] != 0 or k[2, 0] != 0 or k[2, 1] != 0 or k[2, 2] != 1:
            raise ValueError("must have the form [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]")
        return v

    def build(self) -> CameraModel:
        k = self.camera_matrix
        cam = CameraModel(self.width_px, self.height_px, k[0][0], k[1][1], k[0][2], k[1][2],
                          tuple(self.dist_coeffs),  # type: ignore[arg-type]
                          np.array(self.body_from_camera.rotation_matrix),
                          np.array(self.body_from_camera.translation_m), self.name)
        _check_monotonic(cam)
        return cam


class _CameraFile(_CameraSpec):
    version: Int


class _RingFile(StrictModel):
    version: Int
    cameras: list[_CameraSpec] = Field(min_length=1, max_length=8)


def _check_monotonic(cam: CameraModel) -> None:
    """Radial distortion must be invertible over the image, or undistortion is meaningless."""
    corners = np.array([[-0.5, -0.5], [cam.width_px - 0.5, -0.5], [-0.5, cam.height_px - 0.5],
                        [cam.width_px - 0.5, cam.height_px - 0.5]])
    xyd = np.stack([(corners[:, 0] - cam.cx) / cam.fx, (corners[:, 1] - cam.cy) / cam.fy], axis=-1)
    rmax = float(np.linalg.norm(xyd, axis=1).max()) * 1.5
    k1, k2, _, _, k3 = cam.dist
    r = np.linspace(0.0, rmax, 400)
    r2 = r * r
    rd = r * (1 + r2 * (k1 + r2 * (k2 + r2 * k3)))
    # the ideal radius reaching the image corner must lie where rd is still increasing
    rd_corner = rmax / 1.5
    inc = np.diff(rd) > 0
    reach = np.nonzero(rd[1:] >= rd_corner)[0]
    if len(reach) == 0 or not inc[: reach[0] + 1].all():
        raise ValueError("dist_coeffs: radial distortion is not monotonic over the image")


def _load_yaml(path: Path) -> Any:
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(f"{path}: not valid YAML{where}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: must be a mapping at the top level")
    return data


def _check_version(path: Path, data: dict) -> None:
    if "version" not in data:
        raise ConfigError(f"{path}: version: required key is missing")
    if data["version"] != 1 or isinstance(data["version"], bool):
        raise ConfigError(f"{path}: version: unsupported version {data['version']!r} (expected 1)")


def camera_from_dict(data: dict, source: str = "camera") -> CameraModel:
    """Build a camera from a mapping shaped like one camera file (version key optional)."""
    data = {k: v for k, v in data.items() if k != "version"}
    try:
        spec = _CameraSpec.model_validate(data)
        return spec.build()
    except ValidationError as exc:
        raise ConfigError(f"{source}: {first_error_line(exc)}") from None
    except ValueError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def load_camera(path: str | Path) -> CameraModel:
    """Load and validate one camera file (DESIGN 10); ConfigError names the file and the field."""
    path = Path(path)
    data = _load_yaml(path)
    _check_version(path, data)
    if "cameras" in data:
        raise ConfigError(f"{path}: cameras: this is a ring file; give one camera file")
    return camera_from_dict(data, str(path))


def load_ring(path: str | Path) -> tuple[CameraModel, ...]:
    """Load a ring file: `cameras:` lists camera entries (each like a camera file without version)."""
    path = Path(path)
    data = _load_yaml(path)
    _check_version(path, data)
    try:
        ring = _RingFile.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{path}: {first_error_line(exc)}") from None
    cams = []
    for i, spec in enumerate(ring.cameras):
        try:
            cams.append(spec.build())
        except ValueError as exc:
            raise ConfigError(f"{path}: cameras[{i}].{exc}") from None
    names = [c.name for c in cams]
    if len(set(names)) != len(names):
        raise ConfigError(f"{path}: cameras: names must be unique, got {names}")
    return tuple(cams)


def default_camera() -> CameraModel:
    """The shipped 752x480 forward camera (config/cameras/front.yaml), built in code for tests."""
    return CameraModel(752, 480, 315.0, 315.0, 375.5, 239.5, (-0.18, 0.03, 0.0003, -0.0002, 0.0),
                       FORWARD_CAMERA_ROTATION, np.array([0.05, 0.0, 0.0]), "front")


def ring_cameras(base: CameraModel | None = None, offset_m: float = 0.05) -> tuple[CameraModel, ...]:
    """Four copies of `base` looking front, left, back, right (90 degrees apart)."""
    base = base or default_camera()
    out = []
    for name, yaw in (("front", 0.0), ("left", math.pi / 2), ("back", math.pi), ("right", -math.pi / 2)):
        r = rot_z(yaw)
        out.append(base.with_mounting(r @ FORWARD_CAMERA_ROTATION, r @ np.array([offset_m, 0, 0]), name))
    return tuple(out)


def as_camera(value: CameraModel | str | Path) -> CameraModel:
    if isinstance(value, CameraModel):
        return value
    if isinstance(value, str | Path):
        return load_camera(value)
    raise InputError(f"camera: expected a CameraModel or a camera file path, got {type(value).__name__}")
