"""Vision benchmark: detector speed (tracking, full search) against a plain OpenCV baseline in the same
run, and localization accuracy on rendered images versus distance (used by bench/vision.py and
`swarmpilot vision bench`)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from swarmpilot.vision.camera import CameraModel, default_camera
from swarmpilot.vision.detector import PatternDetector
from swarmpilot.vision.localization import position_in_camera


def bench_scene(camera: CameraModel | None = None, seed: int = 1) -> NDArray[np.uint8]:
    """The 752x480 speed frame: three MAVs at about 1.3, 2.6 and 4.2 m, one pattern facing each."""
    from sitl.cameras import render, vehicle_patterns

    cam = camera or default_camera()
    pose = cam.pose_in_map([0.0, 0.0, 1.0], np.eye(3))
    pats = []
    for vid, (x, y, z) in enumerate([(1.2, 0.5, 1.0), (2.5, -1.0, 1.1), (3.9, 0.2, 0.95)], start=1):
        yaw = math.atan2(-y, -x) + math.radians(10.0 * vid)  # a face turned towards the camera
        pats += vehicle_patterns([x, y, z], yaw, vid)
    return render(cam, pose, pats, [], np.random.default_rng(seed))


def opencv_baseline(gray: NDArray[np.uint8]) -> list[tuple]:
    """Plain OpenCV: Otsu threshold + connectedComponentsWithStats + contour + fitEllipse per blob."""
    _, dark = cv2.threshold(gray, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(dark, connectivity=8)
    out = []
    for i in range(1, n):
        x, y, w, h, a = stats[i]
        if a < 20 or w < 5 or h < 5:
            continue
        roi = (labels[y:y + h, x:x + w] == i).astype(np.uint8)
        cs, _ = cv2.findContours(roi, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        if cs and len(cs[0]) >= 5:
            out.append(cv2.fitEllipse(cs[0]))
    return out


def _interleaved_median_ms(fns: list[Callable[[], object]], frames: int
                           ) -> tuple[list[float], list[float]]:
    """Median wall-clock and CPU (this thread) ms per call of each function, called in turn frame by
    frame, so that the load of a shared machine (which varies over seconds) weighs on all of them alike
    and their ratios hold. CPU time leaves out the time the process waits for the core."""
    wall: list[list[float]] = [[] for _ in fns]
    cpu: list[list[float]] = [[] for _ in fns]
    for _ in range(frames):
        for fn, tw, tc in zip(fns, wall, cpu, strict=True):
            c0, t0 = time.thread_time(), time.perf_counter()
            fn()
            tw.append(time.perf_counter() - t0)
            tc.append(time.thread_time() - c0)
    return [float(np.median(t)) * 1e3 for t in wall], [float(np.median(t)) * 1e3 for t in cpu]


@dataclass(frozen=True)
class SpeedResult:
    tracking_ms: float
    full_search_ms: float
    baseline_ms: float
    patterns_found: int
    tracked_fraction: float
    tracking_cpu_ms: float = math.nan
    full_search_cpu_ms: float = math.nan
    baseline_cpu_ms: float = math.nan


def speed(frames: int = 300, seed: int = 1) -> SpeedResult:
    """Median per-frame times on one core (cv2 threads = 1), the three pipelines interleaved."""
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        img = bench_scene(seed=seed)
        full_det, track_det = PatternDetector(), PatternDetector()
        found = len(full_det.detect(img, track=False))
        track_det.detect(img)
        before = track_det.stats.tracked_frames
        (track, full, base), cpu = _interleaved_median_ms(
            [lambda: track_det.detect(img), lambda: full_det.detect(img, track=False),
             lambda: opencv_baseline(img)], frames)
        tracked = (track_det.stats.tracked_frames - before) / frames
    finally:
        cv2.setNumThreads(threads)
    return SpeedResult(track, full, base, found, tracked, *cpu)


@dataclass(frozen=True)
class AccuracyRow:
    distance_m: float
    samples: int
    detected: int
    pos_err_pct_median: float
    pos_err_pct_p90: float
    bearing_err_deg_median: float
    bearing_err_deg_p90: float


def accuracy(distances_m: tuple[float, ...] = (0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 5.0), samples: int = 16,
             max_tilt_deg: float = 60.0, seed: int = 0) -> list[AccuracyRow]:
    """Render one pattern at random positions in the image and tilts up to max_tilt_deg off-axis; compare
    the localized centre with the truth."""
    from sitl.cameras import PatternPlacement, render

    cam = default_camera()
    rng = np.random.default_rng(seed)
    rot, o = cam.pose_in_map([0.0, 0.0, 1.0], np.eye(3))
    rows = []
    for d in distances_m:
        perr, berr, hits = [], [], 0
        for _ in range(samples):
            for _try in range(200):
                az, el = rng.uniform(-0.75, 0.75), rng.uniform(-0.5, 0.5)
                dir_cam = np.array([math.tan(az), math.tan(el), 1.0])
                p_cam = dir_cam / np.linalg.norm(dir_cam) * d
                if cam.in_image(cam.project(p_cam), margin_px=cam.fx * 0.1 / d + 2):
                    break
            c = o + rot @ p_cam
            los = (o - c) / d
            a = np.cross(los, [0.0, 0.0, 1.0])
            a /= np.linalg.norm(a)
            b = np.cross(los, a)
            phi = rng.uniform(0, 2 * math.pi)
            axis = math.cos(phi) * a + math.sin(phi) * b
            tilt = math.radians(max_tilt_deg) * math.sqrt(rng.uniform(0, 1))
            n = los * math.cos(tilt) + np.cross(axis, los) * math.sin(tilt)
            img = render(cam, (rot, o), [PatternPlacement(tuple(c), tuple(n), 1)], [], rng)
            dets = PatternDetector().detect(img, track=False)
            if len(dets) != 1:
                continue
            hits += 1
            p = position_in_camera(dets[0], cam)
            perr.append(float(np.linalg.norm(p - p_cam)) / d * 100)
            cosang = float(p @ p_cam) / (float(np.linalg.norm(p)) * d)
            berr.append(math.degrees(math.acos(min(1.0, cosang))))
        if perr:
            rows.append(AccuracyRow(d, samples, hits, float(np.median(perr)), float(np.percentile(perr, 90)),
                                    float(np.median(berr)), float(np.percentile(berr, 90))))
        else:
            rows.append(AccuracyRow(d, samples, 0, math.nan, math.nan, math.nan, math.nan))
    return rows


def report(frames: int = 300, samples: int = 16, print_fn: Callable[[str], None] = print) -> bool:
    """Print both tables; True when the issue's targets are met."""
    s = speed(frames)
    print_fn("speed, 752x480, 3 patterns, one core (medians)")
    print_fn(f"  {'pipeline':<40}{'ms/frame':>9}{'frames/s':>9}{'x base':>8}{'cpu ms':>8}{'cpu f/s':>8}"
             f"{'x base':>8}")
    for name, ms, cms in (("swarmpilot tracking", s.tracking_ms, s.tracking_cpu_ms),
                          ("swarmpilot full search", s.full_search_ms, s.full_search_cpu_ms),
                          ("OpenCV baseline (Otsu+CCWS+fitEllipse)", s.baseline_ms, s.baseline_cpu_ms)):
        print_fn(f"  {name:<40}{ms:>9.3f}{1e3 / ms:>9.0f}{ms / s.baseline_ms:>8.2f}"
                 f"{cms:>8.3f}{1e3 / cms:>8.0f}{cms / s.baseline_cpu_ms:>8.2f}")
    print_fn(f"  patterns found {s.patterns_found}, frames served by tracking {s.tracked_fraction:.0%}")
    rows = accuracy(samples=samples)
    print_fn("accuracy on rendered images (tilt up to 60 deg, noise 2, blur 0.5 px)")
    print_fn(f"  {'dist m':>6}{'found':>8}{'pos err % med':>15}{'p90':>7}{'bearing deg med':>17}{'p90':>7}")
    for r in rows:
        print_fn(f"  {r.distance_m:>6.1f}{r.detected:>4}/{r.samples:<3}{r.pos_err_pct_median:>15.2f}"
                 f"{r.pos_err_pct_p90:>7.2f}{r.bearing_err_deg_median:>17.3f}{r.bearing_err_deg_p90:>7.3f}")
    ok_speed = 1e3 / s.tracking_ms >= 1000 and 1e3 / s.full_search_ms >= 200 and s.patterns_found >= 3
    ok_cpu = 1e3 / s.tracking_cpu_ms >= 1000 and 1e3 / s.full_search_cpu_ms >= 200
    all_p = [r.pos_err_pct_median for r in rows]
    ok_acc = all(r.bearing_err_deg_median <= 0.5 for r in rows) and max(all_p) <= 2.0
    worst = rows[int(np.argmax(all_p))]
    print_fn(f"targets: tracking >= 1000/s and full search >= 200/s: {'met' if ok_speed else 'NOT met'} "
             f"(wall clock; CPU time: {'met' if ok_cpu else 'NOT met'}); "
             f"median error <= 2 % and <= 0.5 deg at every distance: {'met' if ok_acc else 'NOT met'} "
             f"(worst median {worst.pos_err_pct_median:.2f} % at {worst.distance_m:g} m)")
    return ok_speed and ok_acc
