"""Pattern detector: detection, edge cases, clutter, tracking, localization accuracy."""

import math

import cv2
import numpy as np
import pytest

from swarmpilot.errors import InputError
from swarmpilot.geometry.shapes import ConvexPolytope
from swarmpilot.vision.detector import DetectorParams, PatternDetector
from swarmpilot.vision.localization import position_in_camera


def _rel_err(scene, det, placement):
    truth = scene.truth_cam(placement)
    return float(np.linalg.norm(position_in_camera(det, scene.cam) - truth) / np.linalg.norm(truth))


def test_empty_and_noise_images_give_no_detection(scene):
    det = PatternDetector()
    assert det.detect(np.full((480, 752), 128, np.uint8)) == []
    noise = np.random.default_rng(0).integers(0, 256, (480, 752), dtype=np.uint8)
    assert det.detect(noise) == []
    assert det.detect(scene.render([])) == []


@pytest.mark.parametrize("dist_m, tilt_deg", [(0.5, 0), (1.0, 45), (2.0, 0), (3.0, 60), (4.5, 30)])
def test_single_pattern_is_localized_within_two_percent(scene, dist_m, tilt_deg):
    pl = scene.pattern_at_cam([0.3 * dist_m, -0.1 * dist_m, dist_m], tilt_deg)
    dets = PatternDetector().detect(scene.render([pl], seed=int(dist_m * 10)))
    assert len(dets) == 1
    assert _rel_err(scene, dets[0], pl) < 0.02


def test_bearing_is_within_half_a_degree_near_the_image_corner(scene):
    pl = scene.pattern_at_cam([-1.6, -0.95, 1.5], 30)
    (d,) = PatternDetector().detect(scene.render([pl]))
    p, t = position_in_camera(d, scene.cam), scene.truth_cam(pl)
    ang = math.degrees(math.acos(p @ t / np.linalg.norm(p) / np.linalg.norm(t)))
    assert ang < 0.5


def test_three_patterns_in_one_image_are_all_found(scene):
    where = [[-1.0, 0, 2], [0.5, 0.2, 3], [1.2, -0.3, 1.5]]
    pls = [scene.pattern_at_cam(p, 20, i) for i, p in enumerate(where)]
    dets = PatternDetector().detect(scene.render(pls))
    assert len(dets) == 3
    for pl in pls:
        assert min(_rel_err(scene, d, pl) for d in dets) < 0.02


def _clutter(seed=0):
    rng = np.random.default_rng(seed)
    img = np.full((480, 752), 170, np.uint8)
    for i in range(8):  # chequerboard
        for j in range(8):
            if (i + j) % 2:
                img[20 + 18 * i:38 + 18 * i, 20 + 18 * j:38 + 18 * j] = 25
    for k, scale in enumerate([0.6, 1.0, 1.6, 2.4]):  # text, with many o, e, a, 0, 8 and 6
        cv2.putText(img, "o0 Oops 8e6a9 dog boo", (200, 60 + 60 * k), cv2.FONT_HERSHEY_SIMPLEX, scale, 20,
                    max(1, int(scale * 2)))
    for _ in range(40):  # filled blobs and hollow squares and thin circles
        c = (int(rng.integers(20, 730)), int(rng.integers(300, 460)))
        r = int(rng.integers(3, 20))
        cv2.circle(img, c, r, int(rng.integers(0, 60)), -1)
    for k in range(6):
        cv2.rectangle(img, (40 + 110 * k, 380), (90 + 110 * k, 430), 30, 8)
        cv2.circle(img, (70 + 110 * k, 300), 12 + 3 * k, 20, 2)
    img = cv2.GaussianBlur(img, (0, 0), 0.7)
    return np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8)


def test_clutter_of_chequerboards_text_and_blobs_gives_zero_false_positives():
    det = PatternDetector()
    for seed in range(3):
        assert det.detect(_clutter(seed), track=False) == []


@pytest.mark.xfail(strict=True, reason="known limitation: on a darker background, letters of 10 px text "
                   "(rings of 5 px radius) pass every ring test; identity gating removes them downstream")
def test_pattern_amid_clutter_is_the_only_detection(scene):
    pl = scene.pattern_at_cam([0.0, 0.1, 1.5])
    img = np.minimum(scene.render([pl]), _clutter(1))  # clutter drawn over the scene, pattern kept
    img[180:300, 300:450] = scene.render([pl])[180:300, 300:450]
    dets = PatternDetector().detect(img)
    assert len(dets) == 1 and _rel_err(scene, dets[0], pl) < 0.02


def test_pattern_cut_by_the_image_border_is_found_from_its_inner_disc(scene):
    # centre 8 px inside the left border: the outer ring is cut, the hole is whole
    cam = scene.cam
    z = 0.8
    xn = cam.pixels_to_normalized(np.array([20.0, 240.0]))
    pl = scene.pattern_at_cam([xn[0] * z, xn[1] * z, z])
    dets = PatternDetector().detect(scene.render([pl]))
    assert len(dets) == 1 and dets[0].border_cut
    assert _rel_err(scene, dets[0], pl) < 0.05


def test_partly_occluded_pattern_is_found_or_dropped_but_never_misplaced(scene):
    pl = scene.pattern_at_cam([0.0, 0.0, 1.2])
    c = np.asarray(pl.center_map_m)
    # a pole in front of the pattern covering part of the outer ring
    pole = ConvexPolytope.from_box(c + [-0.4, 0.035, -0.5], c + [-0.3, 0.08, 0.5])
    dets = PatternDetector().detect(scene.render([pl], [pole]))
    assert len(dets) <= 1
    for d in dets:
        assert _rel_err(scene, d, pl) < 0.05


@pytest.mark.parametrize("opts", [
    {"motion_blur_px": 6.0, "motion_blur_angle_rad": 0.4},
    {"blur_sigma_px": 1.2},
    {"paper_white": 0.52, "ring_black": 0.36, "background": 0.45, "background_gradient": 0.02},
    {"exposure_gain": 2.6},
    {"illumination": 0.35, "noise_sigma": 3.0},  # a face in shadow, darker than the floor it touches
    {"illumination": 0.6, "noise_sigma": 3.0},
])
def test_blur_low_contrast_and_exposure_still_detect(scene, opts):
    pl = scene.pattern_at_cam([0.3, 0.1, 1.8], 25)
    dets = PatternDetector().detect(scene.render([pl], **opts))
    assert len(dets) == 1
    assert _rel_err(scene, dets[0], pl) < 0.06


def test_tracking_reuses_last_detections_and_matches_a_full_search(scene):
    pls = [scene.pattern_at_cam(p, 10, i) for i, p in enumerate([[-0.6, 0, 1.5], [0.7, 0.1, 2.5]])]
    img = scene.render(pls)
    det = PatternDetector()
    first = det.detect(img)
    second = det.detect(img)
    assert det.stats.full_searches == 1 and det.stats.tracked_frames == 1
    assert all(d.tracked for d in second)
    for a, b in zip(first, second, strict=True):
        assert math.hypot(a.u_px - b.u_px, a.v_px - b.v_px) < 0.05
    # the patterns move a little: still tracked
    moved = [scene.pattern_at_cam(p, 10, i) for i, p in enumerate([[-0.58, 0.01, 1.5], [0.72, 0.1, 2.48]])]
    third = det.detect(scene.render(moved, seed=2))
    assert len(third) == 2 and det.stats.tracked_frames == 2
    # they leave: the lost tracks trigger a full search, which finds nothing
    assert det.detect(scene.render([], seed=3)) == [] and det.stats.full_searches == 2


def test_detector_rejects_non_images():
    det = PatternDetector()
    for bad in [np.zeros((0, 0), np.uint8), np.zeros((10, 10), np.float64), "image.png"]:
        with pytest.raises(InputError):
            det.detect(bad)


def test_colour_and_grayscale_inputs_give_the_same_result(scene):
    pl = scene.pattern_at_cam([0.2, 0.0, 1.3])
    img = scene.render([pl])
    g = PatternDetector().detect(img)
    c = PatternDetector().detect(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    assert len(g) == len(c) == 1 and abs(g[0].u_px - c[0].u_px) < 1e-6


def test_small_patterns_at_five_metres_are_found_and_ranged_within_two_percent(scene):
    # 5 m: a 7.7 px ring, its hole under 2 px across when tilted; the target is the median
    rng = np.random.default_rng(7)
    errs = []
    for k in range(8):
        pl = scene.pattern_at_cam([rng.uniform(-1.5, 1.5), rng.uniform(-0.8, 0.8), 5.0], 6.0 * k)
        dets = PatternDetector().detect(scene.render([pl], seed=100 + k), track=False)
        assert len(dets) <= 1
        if dets:
            errs.append(_rel_err(scene, dets[0], pl))
    assert len(errs) >= 7
    assert float(np.median(errs)) < 0.02


def test_a_small_pattern_is_tracked_by_the_refinement_and_agrees_with_the_full_search(scene):
    pl = scene.pattern_at_cam([0.4, 0.1, 4.5], 30)
    img = scene.render([pl])
    det = PatternDetector()
    (full,) = det.detect(img)
    (tracked,) = det.detect(img)
    assert tracked.tracked and det.stats.tracked_frames == 1
    assert math.hypot(full.u_px - tracked.u_px, full.v_px - tracked.v_px) < 0.05
    assert abs(full.semi_axes_px[0] - tracked.semi_axes_px[0]) < 0.05
    assert _rel_err(scene, tracked, pl) < 0.02


def _drawn_ring(outer_px, inner_axes_px):
    """A dark ring drawn on gray paper: an outer circle and the given inner ellipse (radii in px)."""
    img = np.full((120, 160), 170, np.uint8)
    for axes, level in (((outer_px, outer_px), 20), (inner_axes_px, 170)):
        cv2.ellipse(img, (80 * 16, 60 * 16), (round(axes[0] * 16), round(axes[1] * 16)), 0, 0, 360, level, -1,
                    cv2.LINE_AA, 4)
    img = cv2.GaussianBlur(img, (0, 0), 0.7)
    return np.clip(img + np.random.default_rng(0).normal(0, 2, img.shape), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("outer_px, odd_inner_px", [(20.0, (11.0, 8.8)), (9.0, (5.3, 3.9))])
def test_a_ring_whose_hole_has_another_shape_is_rejected_by_the_shape_test(outer_px, odd_inner_px):
    # a bold letter 'o': its hole wider than 33/70 of the ring across, narrower along the other axis. The
    # ratio and residual tests pass it (without the shape test it is reported); a true ring drawn the same
    # way is found
    odd = _drawn_ring(outer_px, odd_inner_px)
    assert PatternDetector().detect(odd, track=False) == []
    loose = PatternDetector(DetectorParams(similarity_tolerance=1e9))
    assert len(loose.detect(odd, track=False)) == 1
    true_ring = _drawn_ring(outer_px, (outer_px * 33 / 70, outer_px * 33 / 70))
    assert len(PatternDetector().detect(true_ring, track=False)) == 1
