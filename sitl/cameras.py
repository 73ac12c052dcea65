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


def _measure_reference(camera: CameraModel, cam_pose_map: Sequence[ArrayLike], patterns_world: Iterable[Any],
                       occluders: Iterable[Any] = (), rng: np.random.Generator | None = None,
                       noise: MeasurementNoise | None = None) -> list[MeasuredPattern]:
    """The original per-pattern measure(), kept as the reference the batched path is tested against
    (tests/unit/sitl/test_cameras_measure.py) and as the bench's baseline."""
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


def _reference_ring_measure(cameras: Sequence[CameraModel], snap: Any, i: int,
                            rng: np.random.Generator | None, neighbour_range_m: float = 8.0,
                            noise: MeasurementNoise | None = None) -> list[list[MeasuredPattern]]:
    """What the bench's original per-vehicle ring adapter produced for vehicle i (per camera): the
    neighbours within neighbour_range_m, the patterns in front of each camera, occluders = obstacles +
    the neighbours' cubes, one _measure_reference() call per camera. The reference of MeasurementFleet."""
    from swarmpilot.geometry.frames import rotation_matrix_from_quat_wxyz

    n = len(snap.pos_map_m)
    pats = [vehicle_patterns(snap.pos_map_m[j], float(snap.yaw_rad[j]), j) for j in range(n)]
    me = snap.pos_map_m[i]
    near = [j for j in range(n) if j != i and np.linalg.norm(snap.pos_map_m[j] - me) <= neighbour_range_m]
    occ = list(snap.world.obstacle_polytopes) + [cube_occluder(snap.pos_map_m[j], float(snap.yaw_rad[j]))
                                                 for j in near]
    rmb = rotation_matrix_from_quat_wxyz(snap.q_wxyz[i])
    out = []
    for cam in cameras:
        rot, pos = cam.pose_in_map(me, rmb)
        cand = [pats[j][k] for j in near for k in range(4)
                if float((np.asarray(pats[j][k].center_map_m) - pos) @ rot[:, 2]) > 0.05]
        out.append(_measure_reference(cam, (rot, pos), cand, occ, rng, noise) if cand else [])
    return out


# --- batched measurement-level mode ---------------------------------------------------------------
# The same tests as _measure_reference, as numpy operations over (vehicles, cameras, patterns) at once:
# range, incidence, in front, apparent size, field of view, then line of sight as one batch of
# segment / half-space tests against every occluder whose bounding box the segment's box touches.

_NEUTRAL_OFFSET = 1.0  # padding half-space 0 @ x <= 1: never entered, never left, never excludes


def occluder_planes(occluders: Iterable[Any]) -> tuple[F64, F64, F64, F64]:
    """Stack convex occluders (anything with normals, offsets, vertices_m) for the batched tests:
    normals (K, M, 3) and offsets (K, M), padded to M planes with neutral half-spaces, and the
    bounding boxes (K, 3) min and max."""
    occ = list(occluders)
    k = len(occ)
    if k == 0:
        return np.zeros((0, 1, 3)), np.zeros((0, 1)), np.zeros((0, 3)), np.zeros((0, 3))
    ns = [np.asarray(o.normals, float).reshape(-1, 3) for o in occ]
    m = max(len(x) for x in ns)
    normals = np.zeros((k, m, 3))
    offsets = np.full((k, m), _NEUTRAL_OFFSET)
    lo = np.empty((k, 3))
    hi = np.empty((k, 3))
    for j, (o, nj) in enumerate(zip(occ, ns, strict=True)):
        normals[j, :len(nj)] = nj
        offsets[j, :len(nj)] = np.asarray(o.offsets, float).reshape(-1)
        v = np.asarray(o.vertices_m, float).reshape(-1, 3)
        lo[j], hi[j] = v.min(axis=0), v.max(axis=0)
    return normals, offsets, lo, hi


def _cube_planes(pos_map_m: F64, yaw_rad: F64, size_m: float = PATTERN_CUBE_SIZE_M
                 ) -> tuple[F64, F64, F64, F64]:
    """cube_occluder() of N vehicles in closed form (same half-spaces, no hull): as occluder_planes()."""
    h = size_m / 2 * 0.98
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    z = np.zeros_like(c)
    o = np.ones_like(c)
    ax = np.stack([np.stack([c, s, z], -1), np.stack([-s, c, z], -1), np.stack([z, z, o], -1)], 1)  # (N,3,3)
    normals = np.concatenate([ax, -ax], axis=1)  # (N, 6, 3)
    offsets = np.einsum("nmj,nj->nm", normals, pos_map_m) + h
    ext = h * (np.abs(c) + np.abs(s))
    half = np.stack([ext, ext, np.full_like(c, h)], -1)
    return normals, offsets, pos_map_m - half, pos_map_m + half


def _segments_blocked(a: F64, b: F64, planes: tuple[F64, F64, F64, F64], pair_ok: NDArray[np.bool_] | None
                      ) -> NDArray[np.bool_]:
    """For S segments a->b: does any occluder (allowed by pair_ok (S, K)) cut it before b (1e-6 of its
    length)? The batched _segment_blocked; pairs whose bounding boxes are apart are skipped."""
    normals, offsets, lo, hi = planes
    s, k = len(a), len(normals)
    blocked = np.zeros(s, dtype=bool)
    if s == 0 or k == 0:
        return blocked
    eps = 1e-9
    smin, smax = np.minimum(a, b), np.maximum(a, b)
    touch = ((smin[:, None, :] <= hi[None] + eps) & (smax[:, None, :] >= lo[None] - eps)).all(-1)
    if pair_ok is not None:
        touch &= pair_ok
    si, ki = np.nonzero(touch)
    if len(si) == 0:
        return blocked
    nrm = normals[ki]  # (Q, M, 3)
    d = (b - a)[si]
    denom = np.einsum("qmj,qj->qm", nrm, d)
    num = offsets[ki] - np.einsum("qmj,qj->qm", nrm, a[si])
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num / denom
    enter = np.where(denom < 0, t, -np.inf).max(axis=1)
    leave = np.where(denom > 0, t, np.inf).min(axis=1)
    parallel_out = ((denom == 0) & (num < 0)).any(axis=1)
    hit = (enter <= leave) & (leave > 0) & ~parallel_out & (np.maximum(enter, 0.0) < 1.0 - 1e-6)
    blocked[si[hit]] = True
    return blocked


def _intrinsics_key(cam: CameraModel) -> tuple:
    return (cam.width_px, cam.height_px, cam.fx, cam.fy, cam.cx, cam.cy, cam.dist)


def _project_rows(cams: Sequence[CameraModel], cam_idx: NDArray[np.intp], pts: F64) -> F64:
    """Project each row of pts (camera frame) with the camera cams[cam_idx[row]], one call per
    distinct set of intrinsics (a ring shares one)."""
    out = np.empty((len(pts), 2))
    groups: dict[tuple, list[int]] = {}
    for c, cam in enumerate(cams):
        groups.setdefault(_intrinsics_key(cam), []).append(c)
    for members in groups.values():
        rows = np.isin(cam_idx, members) if len(groups) > 1 else slice(None)
        out[rows] = cams[members[0]].project(pts[rows])
    return out


@dataclass(frozen=True)
class _Visible:
    """Visible (vehicle, camera, pattern) triples of one batch, in (v, c, p) order, and their geometry."""

    v: NDArray[np.intp]
    c: NDArray[np.intp]
    p: NDArray[np.intp]
    p_cam: F64  # (k, 3) true pattern centre, camera frame
    cov: F64  # (k, 3, 3) detection_covariance
    factor: F64  # (k, 3, 3) rows sig_r u, sig_perp e1, sig_perp e2: z @ factor ~ N(0, cov)


def _visible(cams: Sequence[CameraModel], rot: F64, pos: F64, centres: F64, normals: F64, diam_m: F64,
             candidate: NDArray[np.bool_] | None, planes: tuple[F64, F64, F64, F64],
             occ_ok: NDArray[np.bool_] | None, cfg: MeasurementNoise) -> _Visible:
    """rot (V, C, 3, 3) map-from-camera, pos (V, C, 3); patterns (P, 3), (P, 3) unit normals, (P,);
    candidate (V, C, P) patterns each camera may consider; occ_ok (V, K) occluders each vehicle's
    cameras are tested against (None: all)."""
    from swarmpilot.vision.localization import BEARING_SIGMA_PX, DIAMETER_SIGMA_PX, RANGE_SIGMA_REL_FLOOR

    d = centres[None, None] - pos[:, :, None]  # (V, C, P, 3) camera -> pattern
    dist = np.sqrt(np.einsum("vcpj,vcpj->vcp", d, d))
    ok = (dist > 1e-6) & (dist <= cfg.max_range_m)
    if candidate is not None:
        ok &= candidate
    with np.errstate(divide="ignore", invalid="ignore"):
        ok &= -np.einsum("pj,vcpj->vcp", normals, d) / dist >= math.cos(math.radians(cfg.max_incidence_deg))
    p_all = np.einsum("vcji,vcpj->vcpi", rot, d)  # rot.T @ d
    ok &= p_all[..., 2] > 0.05
    v, c, p = np.nonzero(ok)
    if len(v) == 0:
        e3, e33 = np.zeros((0, 3)), np.zeros((0, 3, 3))
        return _Visible(v, c, p, e3, e33, e33)
    p_cam = p_all[v, c, p]
    dist_k = dist[v, c, p]
    fx = np.array([cam.fx for cam in cams])[c]
    uv = _project_rows(cams, c, p_cam)
    diam_px = fx * diam_m[p] / dist_k
    wid = np.array([cam.width_px for cam in cams], float)[c]
    hei = np.array([cam.height_px for cam in cams], float)[c]
    half = diam_px / 2
    keep = ((diam_px >= cfg.min_diameter_px)
            & (uv[:, 0] >= -0.5 + half) & (uv[:, 0] <= wid - 0.5 - half)
            & (uv[:, 1] >= -0.5 + half) & (uv[:, 1] <= hei - 0.5 - half))
    v, c, p, p_cam = v[keep], c[keep], p[keep], p_cam[keep]
    # line of sight to the centre, a hair in front of the face (as _measure_reference)
    blocked = _segments_blocked(pos[v, c], centres[p] + normals[p] * 1e-3, planes,
                                None if occ_ok is None else occ_ok[v])
    keep = ~blocked
    v, c, p, p_cam = v[keep], c[keep], p[keep], p_cam[keep]
    # detection_covariance, batched: range noise along the line of sight, bearing noise across it
    f = np.array([0.5 * (cam.fx + cam.fy) for cam in cams])[c]
    r = np.sqrt(np.einsum("kj,kj->k", p_cam, p_cam))
    u = p_cam / r[:, None]
    sig_perp = r * BEARING_SIGMA_PX / f
    sig_r = np.hypot(r * r * DIAMETER_SIGMA_PX / (f * diam_m[p]), RANGE_SIGMA_REL_FLOOR * r)
    uu = u[:, :, None] * u[:, None, :]
    cov = (sig_r**2)[:, None, None] * uu + (sig_perp**2)[:, None, None] * (np.eye(3) - uu)
    # an orthonormal basis across the line of sight (helper axis: the one least aligned with u)
    helper = np.eye(3)[np.argmin(np.abs(u), axis=1)]
    e1 = np.cross(u, helper)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(u, e1)
    factor = np.stack([sig_r[:, None] * u, sig_perp[:, None] * e1, sig_perp[:, None] * e2], axis=1)
    return _Visible(v, c, p, p_cam, cov, factor)


def _detections(cams: Sequence[CameraModel], vis: _Visible, n_obs: int, ids: Sequence[int | None],
                rngs: Sequence[np.random.Generator | None], cfg: MeasurementNoise
                ) -> list[list[list[MeasuredPattern]]]:
    """MeasuredPattern lists [observer][camera], observer v's noise drawn from rngs[v]: 3 standard
    normals per detection in (camera, pattern) order, as _measure_reference draws them
    (rng.multivariate_normal maps them by sqrt(S) V^T of an SVD; here by `factor`: same distribution)."""
    meas = vis.p_cam
    bounds = np.searchsorted(vis.v, np.arange(n_obs + 1)).tolist()
    if cfg.add_noise and len(meas):
        z = np.zeros_like(meas)
        for v, rng in enumerate(rngs):
            lo, hi = bounds[v], bounds[v + 1]
            if rng is not None and hi > lo:
                z[lo:hi] = rng.standard_normal((hi - lo, 3))
        meas = meas + np.einsum("ki,kij->kj", z, vis.factor)
    uv = _project_rows(cams, vis.c, meas)
    out: list[list[list[MeasuredPattern]]] = [[[] for _ in cams] for _ in range(n_obs)]
    for v, ci, (u_px, v_px), m, pi, cv, t in zip(vis.v.tolist(), vis.c.tolist(), uv.tolist(), meas.tolist(),
                                                 vis.p.tolist(), vis.cov.tolist(), vis.p_cam.tolist(),
                                                 strict=True):
        out[v][ci].append(MeasuredPattern(u_px, v_px, tuple(m), ids[pi], tuple(map(tuple, cv)), tuple(t)))
    return out


def measure(camera: CameraModel, cam_pose_map: Sequence[ArrayLike], patterns_world: Iterable[Any],
            occluders: Iterable[Any] = (), rng: np.random.Generator | None = None,
            noise: MeasurementNoise | None = None) -> list[MeasuredPattern]:
    """The detections the vision pipeline would produce, without an image (see module docstring).

    Batched over the patterns; same detections, positions and covariances as _measure_reference, and
    noise of the same distribution from the same random draws. Many vehicles: MeasurementFleet."""
    cfg = noise or MeasurementNoise()
    rot, pos = _pose(cam_pose_map)
    pls = _as_placements(patterns_world)
    if not pls:
        return []
    centres = np.array([pl.center_map_m for pl in pls], float)
    normals = np.array([pl.normal_map_m for pl in pls], float)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    diam = np.array([pl.outer_diameter_m for pl in pls], float)
    vis = _visible((camera,), rot[None, None], pos[None, None], centres, normals, diam, None,
                   occluder_planes(occluders), None, cfg)
    return _detections((camera,), vis, 1, [pl.pattern_id for pl in pls], [rng], cfg)[0][0]


class MeasurementFleet:
    """Measurement-level four-camera rings for a whole fleet (DESIGN 6), one batch per snapshot.

    Each vehicle sees the four patterns of every other vehicle within neighbour_range_m (its pattern
    ids are the vehicle indices), occluded by the world's obstacles and the other vehicles' pattern
    cubes. The whole frame is computed once per snapshot, by the first source that updates: geometry
    for all vehicles in one batch, each vehicle's noise from its own generator (seed + index; one
    frame's draws per snapshot). Same results as _reference_ring_measure per vehicle
    (tests/unit/sitl/test_cameras_measure.py). The simulator updates all sources of one rate together.

        fleet = MeasurementFleet(rate_hz=15.0)
        Simulator(..., camera_factory=fleet.source)   # fleet.source(i).last: detections per camera
    """

    def __init__(self, cameras: Sequence[CameraModel] | None = None, rate_hz: float = 15.0,
                 noise: MeasurementNoise | None = None, seed: int = 0,
                 neighbour_range_m: float | None = None) -> None:
        from swarmpilot.vision.camera import ring_cameras

        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise InputError(f"MeasurementFleet.rate_hz: must be > 0 Hz, got {rate_hz!r}")
        self.cameras = tuple(cameras) if cameras is not None else ring_cameras()
        if not self.cameras:
            raise InputError("MeasurementFleet.cameras: need at least one camera")
        self.rate_hz = float(rate_hz)
        self.noise = noise or MeasurementNoise()
        self.seed = int(seed)
        self.neighbour_range_m = (self.noise.max_range_m if neighbour_range_m is None
                                  else float(neighbour_range_m))
        self._rot_bc = np.stack([c.rot_body_from_cam for c in self.cameras])  # (C, 3, 3)
        self._t_bc = np.stack([c.t_body_from_cam_m for c in self.cameras])  # (C, 3)
        self._snap_key: tuple | None = None
        self._frame: list[list[list[MeasuredPattern]]] = []
        self._rngs: dict[int, np.random.Generator] = {}
        self._world: Any = None
        self._world_planes: tuple[F64, F64, F64, F64] | None = None

    def rng(self, vehicle_index: int) -> np.random.Generator:
        """Vehicle i's noise generator (seed + i), shared with its source."""
        i = int(vehicle_index)
        if i not in self._rngs:
            self._rngs[i] = np.random.default_rng(self.seed + i)
        return self._rngs[i]

    def source(self, vehicle_index: int) -> MeasurementCameraSource:
        """The CameraSource of one vehicle (a sitl.camera_hook.CameraSourceFactory)."""
        return MeasurementCameraSource(self, vehicle_index)

    def _obstacles(self, world: Any) -> tuple[F64, F64, F64, F64]:
        if self._world_planes is None or world is not self._world:
            self._world = world
            self._world_planes = occluder_planes(world.obstacle_polytopes if world is not None else ())
        return self._world_planes

    def detections(self, snap: Any) -> list[list[list[MeasuredPattern]]]:
        """What every vehicle's cameras report at this snapshot, [vehicle][camera] (cached per snapshot:
        the first source to update computes the frame, drawing each vehicle's noise from its own rng)."""
        key = (id(snap), snap.t_s)
        if key == self._snap_key:
            return self._frame
        n = len(snap.pos_map_m)
        vis = self._visible(snap)
        ids = np.repeat(np.arange(n), 4).tolist()  # pattern index -> vehicle index
        self._frame = _detections(self.cameras, vis, n, ids, [self.rng(i) for i in range(n)], self.noise)
        self._snap_key = key
        return self._frame

    def _visible(self, snap: Any) -> _Visible:
        from swarmpilot.geometry.frames import rotation_matrix_from_quat_wxyz

        pos_v = np.asarray(snap.pos_map_m, float).reshape(-1, 3)
        yaw = np.asarray(snap.yaw_rad, float).reshape(-1)
        n = len(pos_v)
        rmb = rotation_matrix_from_quat_wxyz(np.asarray(snap.q_wxyz, float).reshape(n, 4))  # (N, 3, 3)
        rot = np.einsum("nij,cjk->ncik", rmb, self._rot_bc)
        pos = pos_v[:, None] + np.einsum("nij,cj->nci", rmb, self._t_bc)
        # vehicle_patterns(): faces at yaw + k 90 degrees, 0.1 m out from the centre
        a = yaw[:, None] + np.arange(4)[None] * (math.pi / 2)
        nrm = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], -1)  # (N, 4, 3)
        centres = (pos_v[:, None] + nrm * (PATTERN_CUBE_SIZE_M / 2)).reshape(-1, 3)
        owner = np.repeat(np.arange(n), 4)
        gap = pos_v[:, None] - pos_v[None]
        near = np.sqrt(np.einsum("ijk,ijk->ij", gap, gap)) <= self.neighbour_range_m
        np.fill_diagonal(near, False)
        cand = np.broadcast_to(near[:, None, owner], (n, len(self.cameras), 4 * n))
        obs = self._obstacles(snap.world)
        planes = _concat_planes(obs, _cube_planes(pos_v, yaw))  # occluders: obstacles, then vehicle cubes
        occ_ok = np.concatenate([np.ones((n, len(obs[0])), dtype=bool), near], axis=1)
        diam = np.full(4 * n, PATTERN_OUTER_DIAMETER_M)
        return _visible(self.cameras, rot, pos, centres, nrm.reshape(-1, 3), diam, cand, planes, occ_ok,
                        self.noise)


def _concat_planes(a: tuple[F64, F64, F64, F64], b: tuple[F64, F64, F64, F64]) -> tuple[F64, F64, F64, F64]:
    """Two occluder_planes() stacks as one, the shorter padded with neutral half-spaces."""
    m = max(a[0].shape[1], b[0].shape[1])

    def pad(x: F64, value: float) -> F64:
        extra = m - x.shape[1]
        return x if extra == 0 else np.pad(x, [(0, 0), (0, extra)] + [(0, 0)] * (x.ndim - 2),
                                           constant_values=value)

    return (np.concatenate([pad(a[0], 0.0), pad(b[0], 0.0)]),
            np.concatenate([pad(a[1], _NEUTRAL_OFFSET), pad(b[1], _NEUTRAL_OFFSET)]),
            np.concatenate([a[2], b[2]]), np.concatenate([a[3], b[3]]))


class MeasurementCameraSource:
    """One vehicle's measurement-level camera ring (sitl.camera_hook.CameraSource) of a MeasurementFleet.

    After update(): `last` holds the detections per camera (fleet.cameras order), `last_t_s` the
    snapshot time, `count` the detections so far."""

    def __init__(self, fleet: MeasurementFleet, vehicle_index: int) -> None:
        self.fleet = fleet
        self.vehicle_index = int(vehicle_index)
        self.rate_hz = fleet.rate_hz
        self.rng = fleet.rng(vehicle_index)
        self.last: list[list[MeasuredPattern]] = [[] for _ in fleet.cameras]
        self.last_t_s = float("nan")
        self.count = 0

    def update(self, vehicle_index: int, snapshot: Any) -> None:
        self.last = self.fleet.detections(snapshot)[vehicle_index]
        self.last_t_s = float(snapshot.t_s)
        self.count += sum(len(x) for x in self.last)

    def message(self, instance: int) -> dict | None:
        """The last frame as a perception-channel datagram (docs/sitl.md): what a camera process would
        send after detection and localization, per camera in the camera frame. No pattern ids: the
        patterns are not encoded, so identity is the daemon's job (gating against broadcast states).
        None when nothing was seen."""
        cams = [{"camera": c.name, "detections": [
            {"u_px": round(d.u_px, 2), "v_px": round(d.v_px, 2),
             "position_cam_m": [round(x, 5) for x in d.position_cam_m],
             "cov_cam_m2": [[float(f"{x:.4g}") for x in row] for row in d.cov_cam_m2]} for d in dets]}
            for c, dets in zip(self.fleet.cameras, self.last, strict=True) if dets]
        if not cams:
            return None
        return {"schema": 1, "type": "pattern_detections", "instance": int(instance),
                "t_s": round(self.last_t_s, 4), "cameras": cams}

    def close(self) -> None:
        pass
