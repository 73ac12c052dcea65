"""WhyCon-like detector of black-ring / white-centre patterns: segmentation, consistency tests, ellipse
from gray-level moments with a sub-pixel centre, and tracking around the last detections.

Full search: a local-mean threshold (the mean taken on the frame shrunk 8x), connected components, a
vectorized statistics filter and pre-tests (a hole at the box centre, the component on both sides of it,
contrast), then the verification of each candidate in a small window (its own hole, area ratio, levels,
moments on the segmentation's masks, ring tests, model residual, inner/outer shape). Small rings get
their levels fitted together with the ring's scale, and end with one pass of the refinement below, so
that tracking starts from what it measures itself.

Tracking (the refinement): each last detection is measured again with masks drawn (cv2.ellipse) from its
ellipse instead of a new segmentation: lookup-table weights, two moment images, the ring and shape tests
on the result; a track that fails falls back to a thresholded window around it, then to a full search.
A tracked frame of a still scene costs one pass per pattern.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.special import erf

from swarmpilot.errors import InputError
from swarmpilot.vision.camera import PATTERN_INNER_RATIO

RHO = PATTERN_INNER_RATIO
RHO2 = RHO * RHO
SMALL_RING_PX = 5.5  # outer semi-minor axis below which the gray levels are refitted to the ring model
# outer semi-minor axis above which the segmentation's moments are as good as the refinement's (0.1-0.4 %
# range error at 0.5-3 m): a full search does not refine such rings, tracking converges from them
LARGE_RING_PX = 7.0


@dataclass(frozen=True)
class DetectorParams:
    """Tunables of the detector; sizes in pixels, gray levels in 0..255."""

    min_outer_diameter_px: float = 5.5  # smaller rings are not reported
    max_outer_diameter_frac: float = 0.95  # of the image height
    adaptive_block_frac: float = 0.2  # local-mean window, fraction of image height
    threshold_offset: float = 6.0  # a pixel is dark below local mean minus this
    min_contrast: float = 12.0  # white minus black level of an accepted pattern
    area_ratio_range: tuple[float, float] = (0.09, 0.42)  # binary hole / (ring + hole); ideal 0.222
    ratio_tolerance: float = 0.12  # relative tolerance of inner/outer axes (+ ratio_tolerance_px / b_inner)
    ratio_tolerance_px: float = 0.8
    ratio_tolerance_thick: float = 0.05  # the same when the hole is smaller than 33/70 (a thicker ring)
    ratio_tolerance_thick_px: float = 0.4
    residual_tolerance: float = 0.17  # RMS misfit to the ideal ring / contrast (+ residual_tolerance_px / b)
    residual_tolerance_px: float = 0.6
    annulus_dark_min: float = 0.6  # ring cut by the border: dark fraction of the annulus round the hole
    concentricity_tolerance: float = 0.12  # centre offset / outer semi-major (plus 0.6 px)
    roundness_tolerance: float = 0.18  # |mass / (pi a b) - 1|
    similarity_tolerance: float = 0.15  # |a_in / a_out - b_in / b_out| / (33/70), plus this px / b_in:
    similarity_tolerance_px: float = 0.5  # (measured by the refinement) the hole has the ring's shape
    max_aspect: float = 4.5  # major / minor axis
    psf_sigma_px: float = 0.5  # calibrated blur of the optics (Gaussian sigma), removed from moments
    track_window_scale: float = 1.8  # tracking window half-size / outer semi-major, plus 6 px
    full_search_every: int = 0  # also search the whole frame every N frames (0: only when a track is lost)
    max_candidates: int = 64
    max_patterns: int = 16

    def __post_init__(self) -> None:
        if not (0 < self.adaptive_block_frac <= 1):
            raise InputError("DetectorParams.adaptive_block_frac: must be in (0, 1]")
        if self.psf_sigma_px < 0 or self.min_outer_diameter_px <= 0:
            raise InputError("DetectorParams: psf_sigma_px must be >= 0 and min_outer_diameter_px > 0")


@dataclass(frozen=True)
class PatternDetection:
    """One pattern in raw (distorted) pixels. `u_px, v_px` is the estimated image of the pattern centre
    (the outer ellipse centre corrected for the perspective shift, using the inner ellipse)."""

    u_px: float
    v_px: float
    outer_center_px: tuple[float, float]
    outer_shape_px2: tuple[tuple[float, float], tuple[float, float]]  # S: (x-c)^T S^-1 (x-c) = 1
    inner_center_px: tuple[float, float]
    semi_axes_px: tuple[float, float]  # outer, major then minor
    angle_rad: float  # of the major axis, from image x towards image y
    black_level: float
    white_level: float
    from_inner: bool = False  # outer ring cut (border, occlusion): size and centre from the inner disc
    border_cut: bool = False
    tracked: bool = False
    pattern_id: int | None = None

    @property
    def outer_diameter_px(self) -> float:
        return 2.0 * self.semi_axes_px[0]


@dataclass
class DetectorStats:
    frames: int = 0
    full_searches: int = 0
    tracked_frames: int = 0
    candidates: int = 0
    rejected: dict[str, int] = field(default_factory=dict)

    def reject(self, why: str) -> None:
        self.rejected[why] = self.rejected.get(why, 0) + 1


_K3 = np.ones((3, 3), np.uint8)
CROP_MARGIN_PX = 12


def _to_gray(image: NDArray) -> NDArray[np.uint8]:
    if not isinstance(image, np.ndarray) or image.ndim not in (2, 3) or image.size == 0:
        raise InputError("image: expected a non-empty 2-D grayscale or 3-channel colour array")
    if image.ndim == 3:
        if image.shape[2] == 1:
            image = image[:, :, 0]
        elif image.shape[2] in (3, 4):
            image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY if image.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
        else:
            raise InputError(f"image: unsupported channel count {image.shape[2]}")
    if image.dtype != np.uint8:
        if image.dtype == np.uint16:
            image = np.right_shift(image, 8).astype(np.uint8)
        else:
            raise InputError(f"image: expected 8-bit pixels, got {image.dtype}")
    return np.ascontiguousarray(image)


def _pct(values: NDArray, q: float) -> float:
    """The q-th percentile (nearest rank), faster than np.percentile on small arrays."""
    k = int(round(q / 100.0 * (len(values) - 1)))
    return float(np.partition(values, k)[k])


# a covariance as plain floats (xx, xy, yy): the 2x2 arithmetic on them in Python costs less than
# numpy calls on 2x2 arrays
Cov = tuple[float, float, float]


def _moments(weight: NDArray[np.float32], x0: int, y0: int) -> tuple[float, float, float, Cov] | None:
    """Mass, centroid (image coords) and covariance of a weight image whose origin is (x0, y0)."""
    m = cv2.moments(weight, binaryImage=False)
    m00 = m["m00"]
    if m00 <= 1e-6:
        return None
    return (m00, m["m10"] / m00 + x0, m["m01"] / m00 + y0,
            (m["mu20"] / m00, m["mu11"] / m00, m["mu02"] / m00))


# the outer and inner edges' scales of _fit_levels's ring models, as a column: scale 1 -+ 0.05, and 1
_EDGES_3 = np.array([1.0 - 0.05, 1.0, 1.0 + 0.05, (1.0 - 0.05) * RHO, RHO, (1.0 + 0.05) * RHO])[:, None]
_EDGES_1 = np.array([1.0, RHO])[:, None]


def _fit_levels(roi: NDArray[np.uint8], sel: NDArray[np.bool_], cu: float, cv: float,
                cov: Cov, sigma_px: float, fit_scale: bool = False
                ) -> tuple[float, float] | None:
    """Least-squares white and black levels for the ring model with this geometry (window coords).

    fit_scale: also fit the ring's scale (the same centre and shape, both edges scaled together). The
    moments of a ring whose band is no wider than the blur set its size by the levels, and levels fitted
    to a slightly small ellipse come out too dark, which keeps the ellipse small; fitted together with
    the scale, the levels are those of the best-fitting ring (the scale itself is left to the moments)."""
    pts = cv2.findNonZero(sel.view(np.uint8))  # (x, y) rows, row-major like np.flatnonzero
    if pts is None:
        return None
    xs, ys = pts[:, 0], pts[:, 1]
    e = _ellipse_coords(cu, cv, cov, xs, ys)
    if e is None:
        return None
    r, dist_out, inv_grad = e  # dist_out: px outside the outer edge
    k = 1.0 / (sigma_px * math.sqrt(2.0))
    near = dist_out < 1.2  # the face margin can be thinner than the mask: leave the background out
    rn, igk = r[near], inv_grad[near] * k
    img = roi[ys[near], xs[near]].astype(np.float64)
    if len(img) < 6:
        return None

    n_px, s_img, s_img2 = float(len(img)), float(img.sum()), float(img @ img)

    def solve(edges: NDArray[np.float64]) -> tuple[list[float], list[float], list[float]] | None:
        n = len(edges) // 2
        ef = erf((rn - edges) * igk)
        d = ef[n:]
        d -= ef[:n]
        d *= 0.5  # ring coverage of each pixel
        # least squares of I = w (1 - d) + b d: the 2x2 normal equations, one per scale, from the sums
        # of d, d^2 and d I (u = 1 - d); the few scalars in Python, cheaper than numpy calls on them
        ws, bs, sse = [], [], []
        for sd1, sdd, sd in zip(d.sum(1).tolist(), np.einsum("ij,ij->i", d, d).tolist(), (d @ img).tolist(),
                                strict=True):
            suu, sud, su = n_px - 2.0 * sd1 + sdd, sd1 - sdd, s_img - sd
            det = suu * sdd - sud * sud
            if not det > 1e-9:
                return None
            w, b = (sdd * su - sud * sd) / det, (suu * sd - sud * su) / det
            ws.append(w)
            bs.append(b)
            sse.append(s_img2 - w * su - b * sd)
        return ws, bs, sse

    if fit_scale:
        sol = solve(_EDGES_3)
        if sol is None:
            return None
        ws, bs, sse = sol
        curv = sse[0] - 2 * sse[1] + sse[2]
        t = 0.0  # the best scale, in steps from 1, from the parabola through the three misfits
        if all(map(math.isfinite, sse)) and curv > 0:
            t = min(max(0.5 * (sse[0] - sse[2]) / curv, -2.0), 2.0)
        # the levels there, from the parabolas through the three solutions (smooth in the scale)
        c = (0.5 * t * (t - 1.0), 1.0 - t * t, 0.5 * t * (t + 1.0))
        w = c[0] * ws[0] + c[1] * ws[1] + c[2] * ws[2]
        b = c[0] * bs[0] + c[1] * bs[1] + c[2] * bs[2]
    else:
        sol = solve(_EDGES_1)
        if sol is None:
            return None
        w, b = sol[0][0], sol[1][0]
    if not (math.isfinite(w) and math.isfinite(b)) or w - b < 5.0:
        return None
    return w, b


def _ellipse_coords(cu: float, cv: float, cov: Cov, xs: NDArray, ys: NDArray
                    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None:
    """Normalized radius r (1 on the edge of the uniform ellipse with this covariance) of pixels, and their
    signed distance outside the edge in pixels (first order), and the pixels per unit of r there."""
    sxx, sxy, syy = cov
    det = 16.0 * (sxx * syy - sxy * sxy)
    if not det > 1e-12:
        return None
    ia, ib, ic = 4.0 * syy / det, -4.0 * sxy / det, 4.0 * sxx / det  # (4 cov)^-1
    dx, dy = xs - cu, ys - cv
    gx, gy = ia * dx + ib * dy, ib * dx + ic * dy
    r = np.sqrt(np.maximum(dx * gx + dy * gy, 1e-12))
    inv_grad = r / np.maximum(np.hypot(gx, gy), 1e-9)  # px per unit of r
    return r, (r - 1.0) * inv_grad, inv_grad


# window, mask, outer and inner ellipse (centre u, v, covariance), white, black
_ResidualJob = tuple[NDArray[np.uint8], NDArray, tuple[float, float, Cov], tuple[float, float, Cov], float,
                     float]


def _erf_approx(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """erf to within 5e-4 (Abramowitz and Stegun 7.1.27), about 3 times faster than scipy's on the model
    residual's few thousand values: the residual is a test statistic (tolerances 0.17 and up), so this
    error is immaterial; the level fit, whose result is a measurement, keeps the exact erf."""
    a = np.abs(x)
    p = a * 0.078108
    p += 0.000972
    p *= a
    p += 0.230389
    p *= a
    p += 0.278393
    p *= a
    p += 1.0
    p *= p
    p *= p
    np.reciprocal(p, out=p)
    np.subtract(1.0, p, out=p)
    return np.copysign(p, x, out=p)


def _model_residuals(jobs: list[_ResidualJob], sigma_px: float, max_px: int = 600) -> NDArray[np.float64]:
    """Per job: RMS difference between the window and the ideal blurred ring (measured outer and inner
    ellipses, measured levels) over the mask, relative to the contrast. Letters and squares that pass the
    moment tests (a bold 'o' has the right axis ratio) leave residuals at their flat sides and corners that
    a ring does not. Large masks are subsampled to about max_px pixels (a regular stride keeps the mix of
    edge and flat pixels). All jobs and both ellipses are evaluated in one stacked pass: the cost is in
    the number of numpy calls, not in the pixels."""
    n_jobs = len(jobs)
    pts_l, vals_l, coef = [], [], np.empty((n_jobs, 12))
    bad = np.zeros(n_jobs, bool)
    for j, (roi, sel, outer, inner, white, black) in enumerate(jobs):
        pts = cv2.findNonZero(sel)  # (x, y) rows, row-major
        if pts is None:
            pts = np.zeros((0, 2), np.int32)
        elif len(pts) > max_px:
            pts = pts[:: len(pts) // max_px + 1]
        pts_l.append(pts)
        vals_l.append(roi[pts[:, 1], pts[:, 0]])
        row = [white, black]
        for cu, cv, cov in (outer, inner):  # per ellipse: centre and (4 cov)^-1, as plain floats
            sxx, sxy, syy = cov
            det = 16.0 * (sxx * syy - sxy * sxy)
            if not det > 1e-12:
                bad[j], det = True, 1.0
            row += [cu, cv, 4.0 * syy / det, -4.0 * sxy / det, 4.0 * sxx / det]
        coef[j] = row
    counts = [len(v) for v in pts_l]
    jid = np.repeat(np.arange(n_jobs), counts)
    pts = np.concatenate(pts_l).astype(np.float64)
    vals = np.concatenate(vals_l).astype(np.float64)
    c = coef[jid].T  # (12, N): white, black, then per ellipse u, v, ia, ib, ic
    cu_, cv_, ia, ib, ic = c[2:].reshape(2, 5, -1).transpose(1, 0, 2)  # each (2 ellipses, N)
    dx, dy = pts[:, 0] - cu_, pts[:, 1] - cv_
    gx, gy = ia * dx + ib * dy, ib * dx + ic * dy
    r = np.sqrt(np.maximum(dx * gx + dy * gy, 1e-12))
    dist = (r - 1.0) * r / np.maximum(np.hypot(gx, gy), 1e-9)  # px outside each edge
    near = dist[0] < 1.2  # leave the background beyond the face out
    k = 1.0 / (max(sigma_px, 0.3) * math.sqrt(2.0))
    e = _erf_approx(dist[:, near] * -k)
    white, black = c[0, near], c[1, near]
    res = (vals[near] - (white - (white - black) * 0.5 * (e[0] - e[1]))) / np.maximum(white - black, 1e-6)
    jn = jid[near]
    n_near = np.bincount(jn, minlength=n_jobs)
    ss = np.bincount(jn, weights=res * res, minlength=n_jobs)
    out = np.sqrt(ss / np.maximum(n_near, 1))
    out[bad | (n_near < 8)] = math.inf
    return out


_SHIFT = 4  # cv2 drawing: sub-pixel bits
_ONE = 1 << _SHIFT
_AR256 = np.arange(256, dtype=np.float32)
_Luts = tuple[NDArray[np.float32], NDArray[np.float32]]


def _weight_luts(white: float, black: float, cache: dict[tuple[float, float], _Luts]) -> _Luts:
    """Lookup tables of the 256 gray levels: normalized darkness (white - I) / (white - black), clipped to
    -0.3..1.3, and whiteness 1 - darkness, at least 0. `cache` holds the frame's tables: a small ring
    keeps its levels from the segmentation's second moment pass through its refinement, and through the
    passes of tracking."""
    key = (white, black)
    luts = cache.get(key)
    if luts is None:
        lut = (np.float32(white) - _AR256) * np.float32(1.0 / max(white - black, 1e-6))
        np.maximum(lut, -0.3, out=lut)
        np.minimum(lut, 1.3, out=lut)
        wlut = np.float32(1.0) - lut
        np.maximum(wlut, 0.0, out=wlut)
        luts = cache[key] = (lut, wlut)
    return luts


def _axes3(sxx: float, sxy: float, syy: float) -> tuple[float, float, float] | None:
    """_axes for a covariance given as three floats."""
    disc = math.sqrt(max(0.25 * (sxx - syy) ** 2 + sxy * sxy, 0.0))
    l1, l2 = 0.5 * (sxx + syy) + disc, 0.5 * (sxx + syy) - disc
    if l2 <= 0:
        return None
    return 2 * math.sqrt(l1), 2 * math.sqrt(l2), 0.5 * math.atan2(2 * sxy, sxx - syy)

class PatternDetector:
    """Stateful detector: call detect(frame) per frame; it tracks between calls. Not thread-safe."""

    def __init__(self, params: DetectorParams | None = None,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        self.params = params or DetectorParams()
        # moments of a blurred, pixel-sampled disc exceed the disc's by this covariance
        self._var_c = 1.0 / 12.0 + self.params.psf_sigma_px**2
        self.stats = DetectorStats()
        self._tracks: list[PatternDetection] = []
        self._luts: dict[tuple[float, float], _Luts] = {}  # of the current frame (_weight_luts)
        self._clock = clock

    def reset(self) -> None:
        self._tracks = []

    # --- public -------------------------------------------------------------------------------
    def detect(self, image: NDArray, track: bool = True) -> list[PatternDetection]:
        """All patterns in the frame, largest first. With track=False, always a full search."""
        gray = _to_gray(image)
        self._luts.clear()
        p = self.params
        self.stats.frames += 1
        found: list[PatternDetection] = []
        lost = False
        if track and self._tracks:
            for tr in self._tracks:
                det = None
                if not (tr.from_inner or tr.border_cut):
                    det = self._refine(gray, tr, passes=4) or None
                if det is None:
                    det = self._track_one(gray, tr)
                if det is None:
                    lost = True
                elif not any(self._same(det, f) for f in found):
                    found.append(det)
        periodic = p.full_search_every > 0 and self.stats.frames % p.full_search_every == 0
        if not track or not self._tracks or lost or periodic:
            self.stats.full_searches += 1
            for det in self._full_search(gray):
                if not any(self._same(det, f) for f in found):
                    found.append(det)
        else:
            self.stats.tracked_frames += 1
        found.sort(key=lambda d: -d.semi_axes_px[0])
        found = found[: p.max_patterns]
        self._tracks = found if track else []
        return found

    def detect_full(self, image: NDArray) -> list[PatternDetection]:
        """A full search that ignores and keeps the tracking state."""
        gray = _to_gray(image)
        self._luts.clear()
        self.stats.full_searches += 1
        return sorted(self._full_search(gray), key=lambda d: -d.semi_axes_px[0])[: self.params.max_patterns]

    @staticmethod
    def _same(a: PatternDetection, b: PatternDetection) -> bool:
        r = max(min(a.semi_axes_px[0], b.semi_axes_px[0]), 1.0)
        return math.hypot(a.u_px - b.u_px, a.v_px - b.v_px) < r

    # --- search -------------------------------------------------------------------------------
    def _full_search(self, gray: NDArray[np.uint8]) -> list[PatternDetection]:
        p = self.params
        h, w = gray.shape
        dark_full = self._dark_mask(gray)
        # connected components only in the box of the dark structures 2 px thick (flat sky and floor leave
        # specks only, and labelling costs about 3 ns a pixel), widened by a margin that holds the thin
        # parts of a ring whose thick parts are inside (min_outer_diameter_px gives a band >= 2 px in the
        # dark mask). The pixels with a 2x2 dark support by two ANDs of shifted views (half the cost of
        # cv2.erode with a 2x2 kernel), each marked at its block's bottom-right pixel like that erosion
        if h < 2 or w < 2:
            return []
        pairs = cv2.bitwise_and(dark_full[:-1], dark_full[1:])
        bx, by, bw_, bh_ = cv2.boundingRect(cv2.bitwise_and(pairs[:, :-1], pairs[:, 1:]))
        if bw_ == 0:
            return []
        bx, by = bx + 1, by + 1
        m = CROP_MARGIN_PX
        ox, oy = max(bx - m, 0), max(by - m, 0)
        dark = dark_full[oy:min(by + bh_ + m, h), ox:min(bx + bw_ + m, w)]
        gray_c = gray[oy:oy + dark.shape[0], ox:ox + dark.shape[1]]
        n, labels, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(dark, 8, cv2.CV_32S,
                                                                             cv2.CCL_BBDT)
        if n <= 1:
            return []
        st = stats[1:]
        # the tests below on the components of 8 pixels or more only (noise specks are most of the
        # components: the threshold's noise on a flat floor)
        cand = np.flatnonzero(st[:, 4] >= 8)
        sc = st[cand]
        bw, bh, area = sc[:, 2].astype(float), sc[:, 3].astype(float), sc[:, 4].astype(float)
        dmin = p.min_outer_diameter_px * 0.6
        dmax = p.max_outer_diameter_frac * h
        big, small = np.maximum(bw, bh), np.maximum(np.minimum(bw, bh), 1.0)
        fill = area / (bw * bh)
        ok = ((big >= dmin) & (big <= dmax) & (big / small <= p.max_aspect * 1.3)
              & (fill >= 0.12) & (fill <= 0.9))
        # a ring has a hole: its bounding-box centre (always inside the image) is not dark
        centre_dark = dark[sc[:, 1] + sc[:, 3] // 2, sc[:, 0] + sc[:, 2] // 2] != 0
        solid = cand[~ok & centre_dark & (big >= 3.0 * dmin) & (area >= 40)]
        ok &= ~centre_dark
        idx = cand[ok]
        if len(idx) > p.max_candidates:
            idx = idx[np.argsort(-area[ok])[: p.max_candidates]]
        self.stats.candidates += len(idx)
        # (components cut by the crop's edge pass the enclosure pre-test, like those cut by the image's)
        keep = self._encloses(labels, idx, st[idx], dark.shape[1], dark.shape[0])
        if (~keep).any():
            self.stats.rejected["no_hole"] = self.stats.rejected.get("no_hole", 0) + int((~keep).sum())
        out: list[tuple[PatternDetection, _ResidualJob | None]] = []
        for i, (x, y, cw, ch) in zip(idx[keep].tolist(), st[idx[keep], :4].tolist(), strict=True):
            # a ring's hole centre is much lighter than its darkest pixel; noise specks are not
            if (int(gray_c[y + ch // 2, x + cw // 2])
                    - cv2.minMaxLoc(gray_c[y:y + ch, x:x + cw])[0] < p.min_contrast):
                self.stats.reject("contrast")
                continue
            self._candidate(gray, labels, i + 1, (x + ox, y + oy, cw, ch), (ox, oy), out)
        if len(solid):
            self._search_solid(gray, labels, solid, st, (ox, oy), out)
        return self._accept(gray, out)

    def _candidate(self, gray: NDArray[np.uint8], labels: NDArray, label: int, box: tuple[int, int, int, int],
                   origin: tuple[int, int], out: list[tuple[PatternDetection, _ResidualJob | None]]) -> None:
        """Verify one component (`label` in `labels`, whose pixel (0, 0) is image pixel `origin`; box in
        image pixels) in a window around it; if it passes, add it to `out` for _accept."""
        h, w = gray.shape
        x, y, cw, ch = box
        ox, oy = origin
        # the masks of _verify reach 3 px past the component's box (three dilations); only the test of a
        # ring cut by the border looks further, in the wider window given separately
        wide = (max(x - cw // 3 - 3, 0), max(y - ch // 3 - 3, 0), min(x + cw + cw // 3 + 3, w),
                min(y + ch + ch // 3 + 3, h))
        x0, y0 = max(x - 3, 0), max(y - 3, 0)
        x1, y1 = min(x + cw + 3, w), min(y + ch + 3, h)
        lh, lw = labels.shape
        if x0 >= ox and y0 >= oy and x1 - ox <= lw and y1 - oy <= lh:
            ring = np.equal(labels[y0 - oy:y1 - oy, x0 - ox:x1 - ox], label).view(np.uint8)
        else:  # a label image smaller than the window: the window's pixels outside it are background
            ring = np.zeros((y1 - y0, x1 - x0), np.uint8)
            sx0, sy0 = max(x0 - ox, 0), max(y0 - oy, 0)
            sx1, sy1 = min(x1 - ox, lw), min(y1 - oy, lh)
            ring[sy0 + oy - y0:sy1 + oy - y0, sx0 + ox - x0:sx1 + ox - x0] = np.equal(
                labels[sy0:sy1, sx0:sx1], label)
        self._verify(gray, ring, x0, y0, (x - x0, y - y0, cw, ch), pending=out, cut_window=wide)

    def _accept(self, gray: NDArray[np.uint8], pending: list[tuple[PatternDetection, _ResidualJob | None]]
                ) -> list[PatternDetection]:
        """The candidates that passed _verify, in order: the model-residual test (all at once), then for
        small rings one refinement pass and its shape test, and the first of duplicates."""
        p = self.params
        jobs = [j for _, j in pending if j is not None]
        res = iter(_model_residuals(jobs, math.sqrt(self._var_c)).tolist() if jobs else ())
        out: list[PatternDetection] = []
        for det, job in pending:
            tol = p.residual_tolerance + p.residual_tolerance_px / det.semi_axes_px[1]
            if job is not None and next(res) > tol:
                self.stats.reject("residual")
                continue
            if not det.from_inner and det.semi_axes_px[1] <= LARGE_RING_PX:
                # what tracking measures (one pass; tracking converges further), and its shape test
                refined = self._refine(gray, det, passes=1, check="shape")
                if refined is False:
                    self.stats.reject("shape")
                    continue
                det = refined or det  # None: the window leaves the image
            if not any(self._same(det, o) for o in out):
                out.append(det)
        return out

    def _search_solid(self, gray: NDArray[np.uint8], labels: NDArray, idx: NDArray, st: NDArray,
                      origin: tuple[int, int], out: list[tuple[PatternDetection, _ResidualJob | None]],
                      max_solid: int = 8) -> None:
        """Patterns inside solid dark components. A face in shadow, darker than its surroundings, falls
        below the local-mean threshold as a whole, with its ring and its hole (and often merged with a
        dark floor): such a component is segmented again halfway between its darkest pixel and the mean
        of its box, and the parts with a hole are verified as usual. Components whose darkest pixel is not
        far below the mean of their box (flat blobs, chequerboard squares, noise clumps) cost three cv2
        calls."""
        p = self.params
        if len(idx) > max_solid:
            idx = idx[np.argsort(-st[idx, 4])[:max_solid]]
        dmin = p.min_outer_diameter_px * 0.6
        ox, oy = origin  # of labels and st in the image
        for i, (xl, yl, cw, ch, _) in zip(idx.tolist(), st[idx].tolist(), strict=True):
            x, y = xl + ox, yl + oy
            roi = gray[y:y + ch, x:x + cw]
            mean = cv2.mean(roi)[0]  # of the box (a masked mean costs 10 times more): a little lighter
            # the darkest pixel of the box first: the component's is no darker, and its mask costs a pass
            # over the box (a dark floor's component can span the frame)
            if mean - cv2.minMaxLoc(roi)[0] < 3 * p.min_contrast:
                continue
            comp = np.equal(labels[yl:yl + ch, xl:xl + cw], i + 1).view(np.uint8)
            lo = cv2.minMaxLoc(roi, comp)[0]
            if mean - lo < 3 * p.min_contrast:
                continue
            _, core = cv2.threshold(roi, 0.5 * (lo + mean), 255, cv2.THRESH_BINARY_INV)
            core = cv2.bitwise_and(core, core, mask=comp)
            n2, lab2, st2, _ = cv2.connectedComponentsWithStats(core, connectivity=8)
            s2 = st2[1:]
            bw, bh, area = s2[:, 2].astype(float), s2[:, 3].astype(float), s2[:, 4].astype(float)
            big, small = np.maximum(bw, bh), np.maximum(np.minimum(bw, bh), 1.0)
            fill = area / (bw * bh)
            ok = ((big >= dmin) & (area >= 8) & (big / small <= p.max_aspect * 1.3) & (fill >= 0.12)
                  & (fill <= 0.9) & (core[s2[:, 1] + s2[:, 3] // 2, s2[:, 0] + s2[:, 2] // 2] == 0))
            sub = np.nonzero(ok)[0]
            if len(sub) > p.max_candidates:
                sub = sub[np.argsort(-area[sub])[: p.max_candidates]]
            sub = sub[self._encloses(lab2, sub, s2[sub], cw, ch)]
            self.stats.candidates += len(sub)
            for j, (sx, sy, sw, sh) in zip(sub.tolist(), s2[sub, :4].tolist(), strict=True):
                if int(roi[sy + sh // 2, sx + sw // 2]) - cv2.minMaxLoc(roi[sy:sy + sh, sx:sx + sw])[0] < (
                        p.min_contrast):
                    continue
                self._candidate(gray, lab2, j + 1, (x + sx, y + sy, sw, sh), (x, y), out)

    def _dark_mask(self, gray: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """Pixels darker than the local mean (a window of adaptive_block_frac of the image height) minus
        threshold_offset. The local mean is smooth, so it is computed on the image shrunk 8 times and
        enlarged again, which costs less than a box filter over the full frame."""
        p = self.params
        h, w = gray.shape
        block = max(3, int(p.adaptive_block_frac * h) | 1)
        if h < 64 or w < 64:
            dark = cv2.adaptiveThreshold(gray, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY_INV,
                                         block, p.threshold_offset)
            return np.asarray(dark, np.uint8)
        # three halvings (OpenCV's fast 2x path) instead of one 8x area resize, 4 times slower; the
        # first rounds to whole levels (+1/8 on average, taken off), the others are in float
        w8, h8 = w - w % 8, h - h % 8
        small: NDArray = cv2.resize(gray[:h8, :w8], (w8 // 2, h8 // 2), interpolation=cv2.INTER_AREA).astype(
            np.float32)
        for _ in range(2):
            small = cv2.resize(small, (small.shape[1] // 2, small.shape[0] // 2),
                               interpolation=cv2.INTER_AREA)
        k = max(1, int(round(block / 8.0)))
        # the offset is taken on the small image: bilinear enlargement commutes with it; one cv2 call
        # rounds (half to even, like np.rint) and saturates to 0..255 (a scalar operand, which the stubs
        # do not declare)
        mean = cv2.blur(small, (k, k), borderType=cv2.BORDER_REPLICATE)
        off = 0.125 + int(round(p.threshold_offset))
        thr = cv2.subtract(mean, off, dtype=cv2.CV_8U)  # type: ignore[call-overload]
        thr_full = cv2.resize(thr, (w, h), interpolation=cv2.INTER_LINEAR)
        return np.asarray(cv2.compare(gray, thr_full, cv2.CMP_LT), np.uint8)

    @staticmethod
    def _encloses(labels: NDArray, idx: NDArray, st: NDArray, w: int, h: int) -> NDArray[np.bool_]:
        """Cheap pre-test of a ring, all candidates at once: the component lies on both sides of its box
        centre along the centre row and column (a ring does; bars, blobs cut in L shapes and noise mostly
        do not). Components touching the image border pass (a cut ring may not)."""
        if len(idx) == 0:
            return np.zeros(0, bool)
        lab = (idx + 1)[:, None]
        x, y, cw, ch = st[:, 0], st[:, 1], st[:, 2], st[:, 3]
        cx, cy = x + cw // 2, y + ch // 2
        at_border = (x <= 0) | (y <= 0) | (x + cw >= w) | (y + ch >= h)

        def both_sides(start: NDArray, length: NDArray, centre: NDArray, fixed: NDArray, row: bool
                       ) -> NDArray[np.bool_]:
            k = np.arange(int(length.max()))[None, :]
            pos = np.minimum(start[:, None] + k, (w if row else h) - 1)
            hit = (labels[fixed[:, None], pos] if row else labels[pos, fixed[:, None]]) == lab
            hit &= k < length[:, None]
            before = k < (centre - start)[:, None]
            return (hit & before).any(axis=1) & (hit & ~before).any(axis=1)

        return at_border | (both_sides(x, cw, cx, cy, True) & both_sides(y, ch, cy, cx, False))

    def _track_one(self, gray: NDArray[np.uint8], tr: PatternDetection) -> PatternDetection | None:
        h, w = gray.shape
        half = self.params.track_window_scale * tr.semi_axes_px[0] + 6
        cu, cv = tr.outer_center_px
        x0, y0 = max(int(cu - half), 0), max(int(cv - half), 0)
        x1, y1 = min(int(cu + half) + 2, w), min(int(cv + half) + 2, h)
        if x1 - x0 < 4 or y1 - y0 < 4:
            return None
        roi = gray[y0:y1, x0:x1]
        thr = 0.5 * (tr.black_level + tr.white_level)
        dark = (roi < thr).astype(np.uint8)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(dark, connectivity=8)
        if n <= 1:
            return None
        # the component with the most area near the last centre
        st = stats[1:]
        lx, ly = cu - x0, cv - y0
        lim = 2.6 * tr.semi_axes_px[0] + 6
        x, y, cw, ch, a = st[:, 0], st[:, 1], st[:, 2], st[:, 3], st[:, 4]
        ok = ((a >= 6) & (cw <= lim) & (ch <= lim) & (x - 1 <= lx) & (lx <= x + cw + 1)
              & (y - 1 <= ly) & (ly <= y + ch + 1))
        if not ok.any():
            return None
        best = int(np.argmax(np.where(ok, a, -1)))
        bx, by, bw, bh = (int(v) for v in st[best, :4])
        mx, my = bw // 3 + 3, bh // 3 + 3
        cx0, cy0 = max(bx - mx, 0), max(by - my, 0)
        cx1, cy1 = min(bx + bw + mx, x1 - x0), min(by + bh + my, y1 - y0)
        ring = (labels[cy0:cy1, cx0:cx1] == best + 1).astype(np.uint8)
        det = self._verify(gray, ring, x0 + cx0, y0 + cy0, (bx - cx0, by - cy0, bw, bh), tracked=True)
        if det is None:
            return None
        return replace(det, tracked=True)

    @staticmethod
    def _disc_moments(roi, white, black, hole_d, inner_sel, out1, x0, y0, luts):
        """Moments of the outer disc (1 inside the dilated hole, normalized darkness elsewhere in the
        mask) and of the hole (normalized whiteness inside the ring). uint8 0/1 masks, hole_d inside
        out1; the weights come from lookup tables of the 256 gray levels."""
        lut, wlut = _weight_luts(white, black, luts)
        outer_w = cv2.multiply(cv2.LUT(roi, lut), cv2.subtract(out1, hole_d), dtype=cv2.CV_32F)
        outer_w = cv2.add(outer_w, hole_d, dtype=cv2.CV_32F)
        inner_w = cv2.multiply(cv2.LUT(roi, wlut), inner_sel, dtype=cv2.CV_32F)
        return _moments(outer_w, x0, y0), _moments(inner_w, x0, y0)

    def _cut_ring_ok(self, roi: NDArray[np.uint8], hole: NDArray[np.uint8], inner: tuple[float, float, Cov],
                     b_i: float, white: float, black: float, need: float) -> bool:
        """A cut pattern still shows an elliptic hole (squares and letters do not) inside a mostly dark
        annulus where the ring should be (thin drawn circles do not)."""
        edge = hole - cv2.erode(hole, _K3, iterations=1)
        ys, xs = np.nonzero(edge)
        e = _ellipse_coords(inner[0], inner[1], inner[2], xs, ys)
        if e is None or len(xs) < 8:
            return False
        dev = e[0] * b_i
        if _pct(dev, 95) - _pct(dev, 5) > 1.6 + 0.05 * b_i:
            return False
        hh, ww = roi.shape
        yy, xx = np.mgrid[0:hh, 0:ww]
        ea = _ellipse_coords(inner[0], inner[1], inner[2], xx.ravel(), yy.ravel())
        if ea is None:
            return False
        ann = (ea[0] > 1.25) & (ea[0] < 0.85 / RHO)
        if ann.sum() < 8:
            return False
        dark = roi.ravel()[ann] < 0.5 * (white + black)
        return float(dark.mean()) >= need

    # --- refinement on drawn masks -----------------------------------------------------------
    def _refine(self, gray: NDArray[np.uint8], seed: PatternDetection, passes: int = 3,
                check: bool | str = True) -> PatternDetection | None | Literal[False]:
        """Gray-level moments with masks drawn from an ellipse already known (the last detection, or the
        one the segmentation just verified) instead of a new segmentation: no connected components, a
        lookup table and a few cv2 calls on a window just larger than the ring. The masks' edges lie
        where the weights are flat (background, mid-ring), so the result hardly depends on the seed and
        tracking reproduces a full search. Iterates until the centre moves < 0.01 px.

        Levels: the means of the ring's and the hole's cores. Small rings have no clean core; they keep
        the seed's levels (fitted to the ring model at acquisition): refitting them to each new geometry
        feeds back (a larger ellipse wants a lighter black, which makes the ellipse larger).
        None when the window leaves the image or the moments degenerate; False when the new moments fail
        the ring tests (check=True) or only the inner/outer similarity test (check="shape")."""
        p = self.params
        h, w = gray.shape
        var_c = 1.0 / 12.0 + p.psf_sigma_px**2
        (sxx, sxy), (_, syy) = seed.outer_shape_px2
        ax_o = _axes3(sxx / 4.0, sxy / 4.0, syy / 4.0)  # of the outer disc, from its covariance
        cuo, cvo = seed.outer_center_px
        cui, cvi = seed.inner_center_px
        white, black = seed.white_level, seed.black_level
        if ax_o is None:
            return None
        mo = mi = None
        for _ in range(passes):
            a_o, b_o, ang = ax_o
            small = b_o <= SMALL_RING_PX
            t_out = 1.2 if small else min(1.5, 0.28 * b_o)  # mask reach past the edge, px (blur: 2 sigma)
            hx = a_o + 4.0
            x0, y0 = int(cuo - hx), int(cvo - hx)
            x1, y1 = int(cuo + hx) + 2, int(cvo + hx) + 2
            if x0 < 0 or y0 < 0 or x1 > w or y1 > h:
                return None
            roi = gray[y0:y1, x0:x1]
            shape = roi.shape
            # drawing arguments in 1/16 px
            oc = (int((cuo - x0) * _ONE + 0.5), int((cvo - y0) * _ONE + 0.5))
            ic = (int((cui - x0) * _ONE + 0.5), int((cvi - y0) * _ONE + 0.5))
            deg = math.degrees(ang)
            ao, bo = a_o * _ONE, b_o * _ONE
            t_hole = min(1.0, 0.5 * (1.0 - RHO) * b_o)  # hole mask: 1 px past its edge, at most mid-ring
            hole_ax = (int(RHO * ao + t_hole * _ONE + 0.5), max(int(RHO * bo + t_hole * _ONE + 0.5), 1))
            if not small:
                core = np.zeros(shape, np.uint8)
                for frac, val in ((0.82, 1), (0.66, 0)):  # the middle of the ring
                    cv2.ellipse(core, oc, (int(frac * ao), int(frac * bo)), deg, 0, 360, val, -1, cv2.LINE_8,
                                _SHIFT)
                hcore = np.zeros(shape, np.uint8)
                cv2.ellipse(hcore, ic, (int(0.6 * RHO * ao), int(0.6 * RHO * bo)), deg, 0, 360, 1, -1,
                            cv2.LINE_8, _SHIFT)
                if cv2.countNonZero(core) >= 4 and cv2.countNonZero(hcore) >= 4:
                    black, white = cv2.mean(roi, core)[0], cv2.mean(roi, hcore)[0]
            if white - black < 5.0:
                return None
            lut, wlut = _weight_luts(white, black, self._luts)
            # dark pixels off this ring (a neighbouring face's ring, the background past the face) and a
            # pixel of their blur leave the mask
            _, foreign = cv2.threshold(roi, white - 0.25 * (white - black), 1, cv2.THRESH_BINARY_INV)
            cv2.ellipse(foreign, oc, (int(ao + 0.7 * _ONE), int(bo + 0.7 * _ONE)), deg, 0, 360, 0, -1,
                        cv2.LINE_8, _SHIFT)
            out = np.zeros(shape, np.uint8)
            cv2.ellipse(out, oc, (int(ao + t_out * _ONE), int(bo + t_out * _ONE)), deg, 0, 360, 1, -1,
                        cv2.LINE_8, _SHIFT)
            outer_w = cv2.multiply(cv2.LUT(roi, lut), cv2.subtract(out, cv2.dilate(foreign, _K3)),
                                   dtype=cv2.CV_32F)
            cv2.ellipse(outer_w, ic, hole_ax, deg, 0, 360, 1.0, -1, cv2.LINE_8, _SHIFT)
            hole = np.zeros(shape, np.uint8)
            cv2.ellipse(hole, ic, hole_ax, deg, 0, 360, 1, -1, cv2.LINE_8, _SHIFT)
            inner_w = cv2.multiply(cv2.LUT(roi, wlut), hole, dtype=cv2.CV_32F)
            mo, mi = cv2.moments(outer_w), cv2.moments(inner_w)
            if mo["m00"] <= 1e-6 or mi["m00"] <= 1e-6:
                return None
            m0 = mo["m00"]
            ax_new = _axes3(mo["mu20"] / m0 - var_c, mo["mu11"] / m0, mo["mu02"] / m0 - var_c)
            if ax_new is None:
                return None
            nu, nv = mo["m10"] / m0 + x0, mo["m01"] / m0 + y0
            shift = math.hypot(nu - cuo, nv - cvo) + abs(ax_new[0] - a_o) + abs(ax_new[1] - b_o)
            cuo, cvo, ax_o = nu, nv, ax_new
            cui, cvi = mi["m10"] / mi["m00"] + x0, mi["m01"] / mi["m00"] + y0
            if shift < 0.01:
                break
        assert mo is not None and mi is not None
        m0, mi0 = mo["m00"], mi["m00"]
        sxx, sxy, syy = mo["mu20"] / m0 - var_c, mo["mu11"] / m0, mo["mu02"] / m0 - var_c
        ax_i = _axes3(mi["mu20"] / mi0 - var_c, mi["mu11"] / mi0, mi["mu02"] / mi0 - var_c)
        if ax_i is None:
            return None
        a_o, b_o, ang_o = ax_o
        a_i, b_i, _ = ax_i
        # concentric circles image as (nearly) similar ellipses: a letter 'o' of the right size and
        # thickness has a hole of another shape (its inner/outer axis ratios differ along the two axes)
        # (not when the hole's minor axis, 33/70 of the ring's, is below 2 px: blur then widens it)
        shape_tol = p.similarity_tolerance + p.similarity_tolerance_px / max(b_i, 0.5)
        if check and RHO * b_o >= 2.0 and abs(a_i / a_o - b_i / b_o) / RHO > shape_tol:
            return False
        if check is True:
            tol = p.ratio_tolerance + p.ratio_tolerance_px / max(b_i, 0.5)
            tol_neg = p.ratio_tolerance_thick + p.ratio_tolerance_thick_px / max(b_i, 0.5)
            ea, eb = a_i / (a_o * RHO) - 1, b_i / (b_o * RHO) - 1
            if (white - black < p.min_contrast
                    or not (b_i < 2.0 or (-tol_neg <= ea <= tol and -tol_neg <= eb <= tol))
                    or math.hypot(cuo - cui, cvo - cvi) > p.concentricity_tolerance * a_o + 0.6
                    or abs(m0 / (math.pi * a_o * b_o) - 1.0) > p.roundness_tolerance
                    or a_o / b_o > p.max_aspect
                    or not (p.min_outer_diameter_px <= 2 * a_o <= p.max_outer_diameter_frac * h)):
                return False
        k = 1.0 / (1.0 - RHO2)  # perspective shift: ellipse centres move ~ radius^2, extrapolate to 0
        cu, cv = cuo - (cuo - cui) * k, cvo - (cvo - cvi) * k
        if math.hypot(cu - cuo, cv - cvo) > 0.1 * a_o + 0.5:  # noise, not perspective
            cu, cv = cuo, cvo
        s = ((4.0 * sxx, 4.0 * sxy), (4.0 * sxy, 4.0 * syy))
        return PatternDetection(cu, cv, (cuo, cvo), s, (cui, cvi), (a_o, b_o), ang_o, float(black),
                                float(white), False, seed.border_cut, check is True, seed.pattern_id)

    # --- verification and measurement ---------------------------------------------------------
    def _verify(self, gray: NDArray[np.uint8], ring: NDArray[np.uint8], x0: int, y0: int,
                bbox: tuple[int, int, int, int], tracked: bool = False,
                pending: list[tuple[PatternDetection, _ResidualJob | None]] | None = None,
                cut_window: tuple[int, int, int, int] | None = None) -> PatternDetection | None:
        """Consistency tests on one dark component (mask `ring` at offset x0, y0; it holds the component's
        box and 3 px round it) and measurement; cut_window (x0, y0, x1, y1 in the image, holding the ring's
        window): where a ring cut by the border is tested (the ring's window when not given). A tracked
        pattern passed the model-residual test when it was acquired; tracking skips that costly test.
        Otherwise the detection and its residual test are appended to `pending` (given unless tracked),
        and None is returned: the residuals of all candidates are computed together (_accept)."""
        p = self.params
        h, w = gray.shape
        rh, rw = ring.shape
        roi = gray[y0:y0 + rh, x0:x0 + rw]
        bx, by, bw, bh = bbox
        ring_box = ring[by:by + bh, bx:bx + bw]
        ring_area = cv2.countNonZero(ring_box)
        # the hole: background pixels of the window not connected to the window border. They lie inside
        # the component's box without touching its edge (from there they would reach the margin round the
        # box, or the window's edge where the window is clipped), so labelling the box alone finds the
        # same holes, with fewer pixels
        nh, hl, hst, _ = cv2.connectedComponentsWithStats(1 - ring_box, connectivity=4)
        hole_i, hole_area = -1, 0
        for j, (x, y, cw, ch, a) in enumerate(hst.tolist()[1:], start=1):
            if x == 0 or y == 0 or x + cw == bw or y + ch == bh:
                continue
            if a > hole_area:
                hole_i, hole_area = j, int(a)
        if hole_i < 0:
            self.stats.reject("no_hole")
            return None
        hole = np.zeros((rh, rw), np.uint8)
        np.equal(hl, hole_i, out=hole[by:by + bh, bx:bx + bw].view(bool))
        frac = hole_area / float(hole_area + ring_area)
        lo, hi = p.area_ratio_range
        touches = x0 + bx <= 0 or y0 + by <= 0 or x0 + bx + bw >= w or y0 + by + bh >= h
        if not (lo <= frac <= hi) and not touches:
            self.stats.reject("area_ratio")
            return None
        # gray levels: black from the ring, white from the hole and the band just outside the ring
        filled = ring | hole
        out1 = cv2.dilate(filled, _K3, iterations=1)
        out2 = cv2.dilate(out1, _K3, iterations=1)
        band = cv2.dilate(out2, _K3, iterations=1) - out2
        ring_px = roi[ring.view(bool)]
        hole_px = roi[hole.view(bool)]
        band_px = roi[band.view(bool)]
        if len(band_px) < 4:
            band_px = hole_px
        black = _pct(ring_px, 10)
        white_in = _pct(hole_px, 75)
        # the paper: the brighter part of the band around the ring and of the hole (the band may
        # reach past the face into the background at long range or grazing angles)
        both = np.concatenate([band_px, hole_px])
        k60 = int(0.6 * (len(both) - 1))  # the median of the top 40 %: one partition
        k_white = k60 + int(round(0.5 * (len(both) - k60 - 1)))
        white = float(np.partition(both, k_white)[k_white])
        if white - black < p.min_contrast or white_in - black < p.min_contrast:
            self.stats.reject("contrast")
            return None
        hole_d = cv2.dilate(hole, _K3, iterations=1)
        inner_sel = cv2.bitwise_and(hole_d, filled)
        vc = self._var_c
        mask = out1
        for it in range(3):
            mo, mi = self._disc_moments(roi, white, black, hole_d, inner_sel, mask, x0, y0, self._luts)
            if mo is None or mi is None:
                self.stats.reject("moments")
                return None
            s_out = (mo[3][0] - vc, mo[3][1], mo[3][2] - vc)
            ax_o = _axes3(*s_out)
            # small rings: the levels decide the size, so refit them to the ellipse model (linear in W, B)
            if it == 1 or ax_o is None or ax_o[1] > SMALL_RING_PX:
                break
            levels = _fit_levels(roi, out2.view(bool), mo[1] - x0, mo[2] - y0, s_out, math.sqrt(vc),
                                 fit_scale=True)
            if levels is None:
                break
            white, black = levels
            mask = out2  # with fitted levels, a wider window keeps all of the blurred edge
        s_in = (mi[3][0] - vc, mi[3][1], mi[3][2] - vc)
        ax_i = _axes3(*s_in)
        if ax_i is None:
            ax_i = _axes3(*mi[3])
        if ax_i is None:
            self.stats.reject("inner_shape")
            return None
        a_i, b_i, ang_i = ax_i
        conc_o = math.inf
        consistent = False
        if ax_o is not None:
            a_o, b_o, ang_o = ax_o
            tol = p.ratio_tolerance + p.ratio_tolerance_px / max(b_i, 0.5)
            conc_o = math.hypot(mo[1] - mi[1], mo[2] - mi[2])
            round_o = abs(mo[0] / (math.pi * a_o * b_o) - 1.0)
            # blur and overexposure make the hole look larger, never much smaller: a ring thicker than
            # 33/70 (bold letters) is held to a tighter bound
            tol_neg = p.ratio_tolerance_thick + p.ratio_tolerance_thick_px / max(b_i, 0.5)
            ea, eb = a_i / (a_o * RHO) - 1, b_i / (b_o * RHO) - 1
            size_ok = b_i < 2.0 or (-tol_neg <= ea <= tol and -tol_neg <= eb <= tol)
            consistent = (size_ok and conc_o <= p.concentricity_tolerance * a_o + 0.6
                          and round_o <= p.roundness_tolerance and a_o / b_o <= p.max_aspect)
        from_inner = False
        job: _ResidualJob | None = None
        if consistent:
            a, b, ang = ax_o  # type: ignore[misc]  # consistent implies ax_o is not None
            c_out = (mo[1], mo[2])
            if not tracked:  # the model residual, for all candidates of the frame at once
                job = (roi, out2, (mo[1] - x0, mo[2] - y0, s_out), (mi[1] - x0, mi[2] - y0, s_in), white,
                       black)
            # large rings: the refinement's shape test on these moments (as precise here: a bold 'o'
            # measures 0.20 against at most 0.06 for rendered rings), and no refinement pass
            if b > LARGE_RING_PX and not tracked and (abs(a_i / a - b_i / b) / RHO > p.similarity_tolerance
                                                      + p.similarity_tolerance_px / max(b_i, 0.5)):
                self.stats.reject("shape")
                return None
        else:
            # outer ring cut by the image border: trust a large, round, intact hole in a dark annulus.
            # Inside the image the same test passes the holes of letters (a bold 'o', 'e', '6'), so a
            # pattern cut there by an occluder is dropped unless its outer ring still passes above.
            round_i = abs(mi[0] / (math.pi * a_i * b_i) - 1.0)
            if not (b_i >= 4.0 and round_i <= p.roundness_tolerance and a_i / b_i <= p.max_aspect
                    and touches):
                self.stats.reject("inconsistent")
                return None
            roi_c, hole_c, cx0, cy0 = roi, hole, x0, y0
            if cut_window is not None:  # the hole in the wider window
                cx0, cy0, cx1, cy1 = cut_window
                roi_c = gray[cy0:cy1, cx0:cx1]
                hole_c = np.zeros(roi_c.shape, np.uint8)
                hole_c[y0 - cy0:y0 - cy0 + rh, x0 - cx0:x0 - cx0 + rw] = hole
            if not self._cut_ring_ok(roi_c, hole_c, (mi[1] - cx0, mi[2] - cy0, s_in), b_i, white, black,
                                     p.annulus_dark_min):
                self.stats.reject("cut_ring")
                return None
            from_inner = True
            a, b, ang = a_i / RHO, b_i / RHO, ang_i
            c_out = (mi[1], mi[2])
            s_out = (s_in[0] / RHO2, s_in[1] / RHO2, s_in[2] / RHO2)
        if 2 * a < p.min_outer_diameter_px or 2 * a > p.max_outer_diameter_frac * h:
            self.stats.reject("size")
            return None
        # perspective shift: ellipse centres move ~ radius^2, so extrapolate to radius 0
        if from_inner:
            cu, cv = mi[1], mi[2]
        else:
            k = 1.0 / (1.0 - RHO2)
            cu = mo[1] - (mo[1] - mi[1]) * k
            cv = mo[2] - (mo[2] - mi[2]) * k
            if math.hypot(cu - mo[1], cv - mo[2]) > 0.1 * a + 0.5:  # noise, not perspective
                cu, cv = mo[1], mo[2]
        sxy4 = s_out[1] * 4
        s = ((s_out[0] * 4, sxy4), (sxy4, s_out[2] * 4))
        det = PatternDetection(cu, cv, c_out, s, (mi[1], mi[2]), (a, b), ang, black, white, from_inner,
                               bool(touches))
        if tracked:
            return det
        assert pending is not None  # internal: a full search always collects its candidates
        pending.append((det, job))
        return None
