"""Simulated cameras: renders the MAVs' circular patterns (and obstacles) as a calibrated camera sees them.

Interface for the simulator's per-vehicle camera-source hook (all frames: map ENU, camera OpenCV):

    render(camera, cam_pose_map, patterns_world, occluders=(), rng=None, options=None) -> uint8 (H, W)
        camera          swarmpilot.vision.camera.CameraModel (intrinsics + distortion; mounting unused here)
        cam_pose_map    (rot_map_from_cam 3x3, cam_pos_map_m 3), e.g. camera.pose_in_map(body_pos, R_map_body)
        patterns_world  iterable of PatternPlacement or (center_map_m, normal_map_m, pattern_id) tuples;
                        vehicle_patterns(pos_map_m, yaw_rad, vehicle_id) gives a vehicle's four
        occluders       swarmpilot.geometry.ConvexPolytope (anything with normals, offsets, vertices_m)
        rng             numpy Generator for the sensor noise (None: no noise)
        options         RenderOptions (noise, blur, motion blur, exposure, illumination)

    measure(camera, cam_pose_map, patterns_world, occluders=(), rng=None, noise=None) -> list[MeasuredPattern]
        measurement-level mode (no image): the pattern centres the detector would report, in the camera
        frame, with noise drawn from the detector's calibrated uncertainty model
        (swarmpilot.vision.localization.detection_covariance), after visibility, incidence, size and
        line-of-sight tests. Much cheaper than render + detect; for closed-loop SITL runs.

The pattern: black ring (outer 0.122 m, inner/outer 33/70) with a white centre, printed on the white
0.2 m faces of a cube centred on the vehicle. Rendering is per pixel through the inverse distortion
model (perspective-correct), with analytic edge anti-aliasing, a depth buffer for occlusion, then
optics blur, motion blur, exposure gain with saturation, and noise.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from swarmpilot.errors import InputError
from swarmpilot.vision.camera import (
    PATTERN_CUBE_SIZE_M,
    PATTERN_INNER_RATIO,
    PATTERN_OUTER_DIAMETER_M,
    CameraModel,
)

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class PatternPlacement:
    """One pattern in the map: centre, outward unit normal, id; `up_map_m` orients the face square."""

    center_map_m: tuple[float, float, float]
    normal_map_m: tuple[float, float, float]
    pattern_id: int | None = None
    up_map_m: tuple[float, float, float] = (0.0, 0.0, 1.0)
    outer_diameter_m: float = PATTERN_OUTER_DIAMETER_M
    face_size_m: float = PATTERN_CUBE_SIZE_M


@dataclass(frozen=True)
class RenderOptions:
    """Scene radiance in [0, 1] of full scale, then the sensor: gain, blur, noise (gray levels)."""

    paper_white: float = 0.86
    ring_black: float = 0.08
    background: float = 0.45
    background_gradient: float = 0.15  # brighter towards the sky
    obstacle_albedo: float = 0.55
    illumination: float = 1.0  # multiplies pattern radiance (shadow < 1 < spotlight)
    exposure_gain: float = 1.0  # > 1 saturates whites (overexposure)
    blur_sigma_px: float = 0.5  # optics point-spread function, Gaussian sigma
    motion_blur_px: float = 0.0  # length of a linear motion-blur kernel
    motion_blur_angle_rad: float = 0.0
    noise_sigma: float = 2.0  # additive Gaussian read noise, gray levels
    shot_noise: float = 0.0  # extra sigma per sqrt(gray level)

    def __post_init__(self) -> None:
        for name in ("blur_sigma_px", "motion_blur_px", "noise_sigma", "shot_noise", "exposure_gain"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"RenderOptions.{name}: must be a finite number >= 0, got {v!r}")


@dataclass(frozen=True)
class MeasuredPattern:
    """What measure() reports for one visible pattern (camera frame, raw pixels)."""

    u_px: float
    v_px: float
    position_cam_m: tuple[float, float, float]
    pattern_id: int | None
    cov_cam_m2: tuple[tuple[float, float, float], ...]
    true_position_cam_m: tuple[float, float, float]


def vehicle_patterns(pos_map_m: ArrayLike, yaw_rad: float, vehicle_id: int | None = None
                     ) -> list[PatternPlacement]:
    """The four vertical patterns on the faces of the 0.2 m cube centred on a vehicle."""
    p = np.asarray(pos_map_m, float).reshape(3)
    out = []
    for k in range(4):
        a = yaw_rad + k * math.pi / 2
        n = np.array([math.cos(a), math.sin(a), 0.0])
        c = p + n * (PATTERN_CUBE_SIZE_M / 2)
        out.append(PatternPlacement(tuple(c), tuple(n), vehicle_id))
    return out


def cube_occluder(pos_map_m: ArrayLike, yaw_rad: float, size_m: float = PATTERN_CUBE_SIZE_M):
    """A vehicle's pattern cube as a polytope (so vehicles hide each other's far patterns)."""
    from swarmpilot.geometry.shapes import ConvexPolytope

    p = np.asarray(pos_map_m, float).reshape(3)
    h = size_m / 2 * 0.98  # slightly inside the faces so a face never occludes itself
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    corners = [p + np.array([c * x - s * y, s * x + c * y, z])
               for x in (-h, h) for y in (-h, h) for z in (-h, h)]
    return ConvexPolytope.from_vertices(np.array(corners))


def _as_placements(patterns: Iterable[Any]) -> list[PatternPlacement]:
    out = []
    for i, p in enumerate(patterns):
        if isinstance(p, PatternPlacement):
            out.append(p)
            continue
        try:
            c, n, pid = p
            c = tuple(float(x) for x in c)
            n = np.asarray(n, float).reshape(3)
        except (TypeError, ValueError):
            raise InputError(f"patterns_world[{i}]: expected (center_map_m, normal_map_m, id)") from None
        norm = float(np.linalg.norm(n))
        if not (len(c) == 3 and norm > 0 and np.isfinite(c).all() and np.isfinite(n).all()):
            raise InputError(f"patterns_world[{i}]: centre and normal must be finite 3-vectors, "
                             "normal non-zero")
        out.append(PatternPlacement(c, tuple(n / norm), pid))
    return out


def _pose(cam_pose_map: Sequence[ArrayLike]) -> tuple[F64, F64]:
    try:
        r, t = cam_pose_map
        r = np.asarray(r, float).reshape(3, 3)
        t = np.asarray(t, float).reshape(3)
    except (TypeError, ValueError):
        raise InputError("cam_pose_map: expected (rot_map_from_cam 3x3, cam_pos_map_m 3)") from None
    if np.abs(r @ r.T - np.eye(3)).max() > 1e-6 or not np.isfinite(t).all():
        raise InputError("cam_pose_map: rotation must be orthonormal and position finite")
    return r, t


@lru_cache(maxsize=16)
def _pixel_rays(camera: CameraModel) -> F64:
    """Ideal normalized (x, y) of every pixel centre, (H, W, 2); computed once per camera."""
    v, u = np.mgrid[0:camera.height_px, 0:camera.width_px].astype(np.float64)
    xy = camera.pixels_to_normalized(np.stack([u, v], axis=-1))
    xy.setflags(write=False)
    return xy


def _plane_basis(n: F64, up: F64) -> tuple[F64, F64]:
    e1 = np.cross(up, n)
    if np.linalg.norm(e1) < 1e-6:
        e1 = np.cross([1.0, 0.0, 0.0], n)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def _coverage(dist: F64, edge: float, grad: F64) -> F64:
    """Fraction of each pixel inside `dist <= edge`, for a 1-pixel-wide linear ramp across the edge."""
    return np.clip(0.5 + (edge - dist) / np.maximum(grad, 1e-12), 0.0, 1.0)


def _grad_mag(f: F64) -> F64:
    gy, gx = np.gradient(f)
    return np.hypot(gx, gy)


def _bbox(camera: CameraModel, rot: F64, pos: F64, pts_map: F64, margin: int = 3
          ) -> tuple[int, int, int, int] | None:
    """Pixel box (u0, v0, u1, v1) covering the projection of pts_map, or None if out of view."""
    pc = (pts_map - pos) @ rot
    if (pc[:, 2] <= 1e-3).all():
        return None
    if (pc[:, 2] <= 1e-3).any():
        return 0, 0, camera.width_px, camera.height_px
    uv = camera.project(pc)
    if not np.isfinite(uv).all():
        return 0, 0, camera.width_px, camera.height_px
    u0 = max(int(math.floor(uv[:, 0].min())) - margin, 0)
    v0 = max(int(math.floor(uv[:, 1].min())) - margin, 0)
    u1 = min(int(math.ceil(uv[:, 0].max())) + margin + 1, camera.width_px)
    v1 = min(int(math.ceil(uv[:, 1].max())) + margin + 1, camera.height_px)
    if u0 >= u1 or v0 >= v1:
        return None
    return u0, v0, u1, v1


def _ray_polytope_depth(dirs_map: F64, origin: F64, normals: F64, offsets: F64) -> tuple[F64, F64]:
    """Entry depth along each ray (inf where missed) and the index of the entry plane."""
    denom = dirs_map @ normals.T  # (N, P)
    num = offsets - normals @ origin  # (P,)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num / denom
    entering = denom < 0
    exiting = denom > 0
    t_in = np.where(entering, t, -np.inf)
    t_out = np.where(exiting, t, np.inf)
    parallel_out = (denom == 0) & (num < 0)
    enter = t_in.max(axis=1)
    leave = t_out.min(axis=1)
    hit = (enter <= leave) & (leave > 0) & ~parallel_out.any(axis=1)
    depth = np.where(hit, np.maximum(enter, 0.0), np.inf)
    return depth, t_in.argmax(axis=1)


def render(camera: CameraModel, cam_pose_map: Sequence[ArrayLike], patterns_world: Iterable[Any],
           occluders: Iterable[Any] = (), rng: np.random.Generator | None = None,
           options: RenderOptions | None = None) -> NDArray[np.uint8]:
    """Render one grayscale frame (uint8, height x width). See the module docstring."""
    opt = options or RenderOptions()
    rot, pos = _pose(cam_pose_map)
    placements = _as_placements(patterns_world)
    h, w = camera.height_px, camera.width_px
    xy = _pixel_rays(camera)
    dirs_cam = np.concatenate([xy, np.ones((h, w, 1))], axis=-1)  # z = 1: ray parameter = depth
    dirs_map = dirs_cam @ rot.T
    up = dirs_map[..., 2] / np.linalg.norm(dirs_map, axis=-1)
    img = opt.background + opt.background_gradient * up
    # a smooth floor texture (no sharp edges, so it is not clutter by itself)
    with np.errstate(divide="ignore", invalid="ignore"):
        tf = np.where(dirs_map[..., 2] < -1e-6, -pos[2] / dirs_map[..., 2], np.inf)
    floor = np.isfinite(tf) & (tf > 0)
    tf0 = np.where(floor, tf, 0.0)
    fx_m = pos[0] + tf0 * dirs_map[..., 0]
    fy_m = pos[1] + tf0 * dirs_map[..., 1]
    img = np.where(floor, 0.35 + 0.05 * np.exp(-tf0 / 4.0) * np.sin(fx_m * 1.3) * np.cos(fy_m * 0.9), img)
    zbuf = np.full((h, w), np.inf)
    light = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])

    for occ in occluders:
        verts = np.asarray(occ.vertices_m, float)
        box = _bbox(camera, rot, pos, verts, margin=2)
        if box is None:
            continue
        u0, v0, u1, v1 = box
        d = dirs_map[v0:v1, u0:u1].reshape(-1, 3)
        normals = np.asarray(occ.normals, float)
        depth, plane = _ray_polytope_depth(d, pos, normals, np.asarray(occ.offsets, float))
        depth = depth.reshape(v1 - v0, u1 - u0)
        shade = opt.obstacle_albedo * (0.45 + 0.55 * np.abs(normals[plane] @ light)).reshape(depth.shape)
        hitp = pos + d * np.where(np.isfinite(depth.reshape(-1, 1)), depth.reshape(-1, 1), 0.0)
        shade = shade * (1.0 + 0.06 * np.sin(7.0 * hitp[:, 0] + 5.0 * hitp[:, 1] + 3.0 * hitp[:, 2])
                         .reshape(depth.shape))
        sub = zbuf[v0:v1, u0:u1]
        near = depth < sub
        img[v0:v1, u0:u1] = np.where(near, shade, img[v0:v1, u0:u1])
        zbuf[v0:v1, u0:u1] = np.where(near, depth, sub)

    order = sorted(placements, key=lambda p: -float(np.linalg.norm(np.asarray(p.center_map_m) - pos)))
    for pl in order:
        c = np.asarray(pl.center_map_m, float)
        n = np.asarray(pl.normal_map_m, float)
        n = n / np.linalg.norm(n)
        if float(n @ (pos - c)) <= 1e-9:
            continue  # back face
        e1, e2 = _plane_basis(n, np.asarray(pl.up_map_m, float))
        half = pl.face_size_m / 2
        corners = np.array([c + sa * half * e1 + sb * half * e2 for sa in (-1, 1) for sb in (-1, 1)])
        box = _bbox(camera, rot, pos, corners)
        if box is None:
            continue
        u0, v0, u1, v1 = box
        d = dirs_map[v0:v1, u0:u1]
        denom = d @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (n @ (c - pos)) / denom
        t = np.where((denom < 0) & (t > 0), t, np.inf)
        q = pos + d * np.where(np.isfinite(t), t, 0.0)[..., None] - c
        a, b = q @ e1, q @ e2
        r = np.hypot(a, b)
        s = np.maximum(np.abs(a), np.abs(b))
        gr, gs = _grad_mag(r), _grad_mag(s)
        ring_r = pl.outer_diameter_m / 2
        dark = _coverage(r, ring_r, gr) - _coverage(r, ring_r * PATTERN_INNER_RATIO, gr)
        face = _coverage(s, half, gs) * np.isfinite(t)
        val = opt.illumination * (opt.paper_white * (1.0 - dark) + opt.ring_black * dark)
        sub = zbuf[v0:v1, u0:u1]
        vis = face * (t < sub)
        img[v0:v1, u0:u1] = vis * val + (1.0 - vis) * img[v0:v1, u0:u1]
        zbuf[v0:v1, u0:u1] = np.where(vis > 0.5, t, sub)

    return _sensor(img * 255.0, opt, rng)


def _sensor(radiance: F64, opt: RenderOptions, rng: np.random.Generator | None) -> NDArray[np.uint8]:
    img = radiance.astype(np.float32)
    if opt.blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), opt.blur_sigma_px, borderType=cv2.BORDER_REPLICATE)
    if opt.motion_blur_px > 1.0:
        n = int(math.ceil(opt.motion_blur_px)) | 1
        k = np.zeros((n, n), np.float32)
        c = n // 2
        for s in np.linspace(-opt.motion_blur_px / 2, opt.motion_blur_px / 2, 4 * n):
            x = c + s * math.cos(opt.motion_blur_angle_rad)
            y = c + s * math.sin(opt.motion_blur_angle_rad)
            k[int(round(y)), int(round(x))] += 1.0
        img = cv2.filter2D(img, -1, k / k.sum(), borderType=cv2.BORDER_REPLICATE)
    img = img * np.float32(opt.exposure_gain)
    if rng is not None:
        sigma = opt.noise_sigma
        if opt.shot_noise > 0:
            sigma = np.sqrt(sigma**2 + opt.shot_noise**2 * np.maximum(img, 0.0))
        img = img + (rng.standard_normal(img.shape) * sigma).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


# --- measurement-level mode -------------------------------------------------------------------
@dataclass(frozen=True)
class MeasurementNoise:
    """Visibility limits of the detector, and whether to add its calibrated noise."""

    max_incidence_deg: float = 75.0  # angle between the pattern normal and the line of sight
    min_diameter_px: float = 6.0
    max_range_m: float = 8.0
    add_noise: bool = True


def _segment_blocked(a: F64, b: F64, occluders: Iterable[Any]) -> bool:
    d = (b - a).reshape(1, 3)
    for occ in occluders:
        depth, _ = _ray_polytope_depth(d, a, np.asarray(occ.normals, float), np.asarray(occ.offsets, float))
        if depth[0] < 1.0 - 1e-6:
            return True
    return False


def measure(camera: CameraModel, cam_pose_map: Sequence[ArrayLike], patterns_world: Iterable[Any],
            occluders: Iterable[Any] = (), rng: np.random.Generator | None = None,
            noise: MeasurementNoise | None = None) -> list[MeasuredPattern]:
    """The detections the vision pipeline would produce, without an image (see module docstring)."""
    from swarmpilot.vision.localization import detection_covariance

    cfg = noise or MeasurementNoise()
    rot, pos = _pose(cam_pose_map)
    occluders = list(occluders)
    out = []
    for pl in _as_placements(patterns_world):
        c = np.asarray(pl.center_map_m, float)
        n = np.asarray(pl.normal_map_m, float)
        n = n / np.linalg.norm(n)
        los = pos - c
        dist = float(np.linalg.norm(los))
        if dist <= 1e-6 or dist > cfg.max_range_m:
            continue
        if float(n @ los) / dist < math.cos(math.radians(cfg.max_incidence_deg)):
            continue
        p_cam = rot.T @ (c - pos)
        if p_cam[2] <= 0.05:
            continue
        uv = camera.project(p_cam)
        diam_px = camera.fx * pl.outer_diameter_m / dist
        if diam_px < cfg.min_diameter_px or not bool(camera.in_image(uv, margin_px=diam_px / 2)):
            continue
        # line of sight to the centre (a hair in front of the face so its own cube does not block)
        if _segment_blocked(pos, c + n * 1e-3, occluders):
            continue
        cov = detection_covariance(p_cam, camera, pl.outer_diameter_m)
        meas = p_cam.copy()
        if cfg.add_noise and rng is not None:
            meas = meas + rng.multivariate_normal(np.zeros(3), cov)
        uv_m = camera.project(meas)
        out.append(MeasuredPattern(float(uv_m[0]), float(uv_m[1]), tuple(meas.tolist()), pl.pattern_id,
                                   tuple(tuple(row) for row in cov.tolist()), tuple(p_cam.tolist())))
    return out
