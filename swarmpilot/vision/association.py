"""Identity of detections: the four-camera ring to body to map, and gating of each detected pattern against
the neighbours' broadcast positions (Mahalanobis), with ambiguous and duplicate matches rejected.

A detection gives a pattern centre; the patterns sit on the faces of a 0.2 m cube, so the neighbour's centre
is 0.1 m behind the pattern along the normal of the face that looks at the observer (taken from the
neighbour's broadcast yaw). The result is the filter's NeighbourObservation (swarmpilot.estimation.types).
"""

from __future__ import annotations

import functools
import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import chi2

from swarmpilot.errors import InputError
from swarmpilot.estimation.types import NeighbourEstimate, NeighbourObservation
from swarmpilot.vision.camera import PATTERN_CUBE_SIZE_M, CameraModel
from swarmpilot.vision.detector import DetectorParams, PatternDetector
from swarmpilot.vision.localization import RelativePosition, relative_position

F64 = NDArray[np.float64]


class CameraRing:
    """One detector per camera (each tracks on its own); detections come out relative to the vehicle
    centre in body axes and, given the attitude, in map axes."""

    def __init__(self, cameras: Sequence[CameraModel], params: DetectorParams | None = None) -> None:
        if not cameras:
            raise InputError("CameraRing: needs at least one camera")
        self.cameras = {c.name: c for c in cameras}
        if len(self.cameras) != len(cameras):
            raise InputError("CameraRing: camera names must be unique")
        self.detectors = {c.name: PatternDetector(params) for c in cameras}

    def observe(self, images: Mapping[str, NDArray], rot_map_from_body: ArrayLike) -> list[RelativePosition]:
        out: list[RelativePosition] = []
        for name, img in images.items():
            cam = self.cameras.get(name)
            if cam is None:
                raise InputError(f"CameraRing.observe: no camera named {name!r}")
            for det in self.detectors[name].detect(img):
                out.append(relative_position(det, cam, rot_map_from_body))
        return out


@dataclass(frozen=True)
class AssociationParams:
    gate_probability: float = 0.997  # chi-square (3 dof) gate on detection vs predicted neighbour
    ambiguity_margin: float = 4.0  # the second-best neighbour must be this much farther (Mahalanobis^2)
    face_offset_m: float = PATTERN_CUBE_SIZE_M / 2
    yaw_sigma_rad: float = 0.1  # of the neighbour's broadcast yaw (moves the centre offset sideways)
    consistency_m: float = 0.04  # faces of one cube in one frame agree on its centre within this, m

    def __post_init__(self) -> None:
        if not self.consistency_m > 0:
            raise InputError("AssociationParams: consistency_m > 0")
        if not 0.5 < self.gate_probability < 1 or not self.ambiguity_margin >= 0:
            raise InputError("AssociationParams: gate_probability in (0.5, 1), ambiguity_margin >= 0")


@dataclass
class Association:
    observations: list[NeighbourObservation]
    rejected: Counter = field(default_factory=Counter)  # unassociated, ambiguous, duplicate, no_map_frame


def centre_offset(rel_pattern_map_m: F64, yaw_rad: float, offset_m: float) -> tuple[F64, F64]:
    """Pattern centre -> vehicle centre: along the inward normal of the cube face most turned towards the
    observer. Returns the offset vector and the unit outward normal."""
    return face_offsets(rel_pattern_map_m, yaw_rad, offset_m)[0]


def face_offsets(rel_pattern_map_m: F64, yaw_rad: float, offset_m: float) -> list[tuple[F64, F64]]:
    """(offset to the vehicle centre, unit outward normal) for every cube face the observer can see (its
    normal turned towards the observer), the most turned first. From an oblique view two faces are
    visible; which one a detection is cannot be told from its position, so the caller gates each."""
    look = -rel_pattern_map_m[:2]  # from the pattern towards the observer
    faces = []
    for k in range(4):
        a = yaw_rad + k * math.pi / 2
        n = np.array([math.cos(a), math.sin(a), 0.0])
        faces.append((float(n[:2] @ look), n))
    faces.sort(key=lambda f: -f[0])
    return [(-offset_m * n, n) for s, n in faces if s > 0 or s == faces[0][0]]


def _centre(dets: list[list[tuple[float, F64, F64]]], tol_m: float) -> tuple[F64, F64, int]:
    """One neighbour's centre from the detections matched to it, each with a centre per visible face.

    Which face a detection shows is ambiguous from its position (0.14 m between the two hypotheses of an
    oblique view: more than the prediction error tells apart), but the faces of one cube seen in the
    same frame agree on its centre only under the right assignment. The hypothesis with the most
    detections within tol_m wins (ties: the best prior fit); its supporters (each detection's option
    nearest the hypothesis) are averaged."""
    if len(dets) == 1:  # one detection: its best-fitting face (what the general rule comes to)
        d2_1, c_1, r_1 = min(dets[0], key=lambda o: o[0])
        return np.asarray(c_1, float), r_1, 1
    opts = [o for d in dets for o in d]
    owner = np.repeat(np.arange(len(dets)), [len(d) for d in dets])
    c = np.array([o[1] for o in opts], float).reshape(-1, 3)
    dist = np.linalg.norm(c[:, None] - c[None, :], axis=-1)  # (m, m) between all options
    d2 = np.array([o[0] for o in opts], float)
    count = np.zeros(len(opts), int)
    picks = []  # per detection: for each hypothesis, its option nearest to it (-1: none within tol_m)
    for j in range(len(dets)):
        idx = np.flatnonzero(owner == j)
        sub = np.where(dist[:, idx] <= tol_m, dist[:, idx], np.inf)
        near = np.isfinite(sub).any(axis=1)
        count += near
        picks.append(np.where(near, idx[np.argmin(sub, axis=1)], -1))
    # the most supporters, then the best prior fit, then the first (as a strict > over the options)
    a = int(np.lexsort((np.arange(len(opts)), d2, -count))[0])
    best_sup = [int(pk[a]) for pk in picks if pk[a] >= 0]
    rel_c = np.mean(c[best_sup], axis=0)
    # averaged views of one pattern share most of their error: the covariance is not divided by n
    r_obs = min((opts[i][2] for i in best_sup), key=lambda r: float(np.trace(r)))
    return rel_c, r_obs, len(best_sup)


def _centre_reference(dets: list[list[tuple[float, F64, F64]]], tol_m: float) -> tuple[F64, F64, int]:
    """_centre one option at a time (associate_reference's)."""
    best: tuple[tuple[int, float], list] = ((0, 0.0), [])
    for opts in dets:
        for d2, c, _r in opts:
            sup = []
            for other in dets:
                near = [(float(np.linalg.norm(oc - c)), oc, orr) for _d, oc, orr in other]
                near = [x for x in near if x[0] <= tol_m]
                if near:
                    sup.append(min(near, key=lambda x: x[0]))
            key = (len(sup), -d2)
            if not best[1] or key > best[0]:
                best = (key, sup)
    sup = best[1]
    rel_c = np.mean([x[1] for x in sup], axis=0)
    r_obs = min((x[2] for x in sup), key=lambda r: float(np.trace(r)))
    return rel_c, r_obs, len(sup)


@functools.lru_cache(maxsize=8)
def _gate(probability: float) -> float:
    return float(chi2.ppf(probability, 3))


def associate(detections: Sequence[RelativePosition], t_s: float, own_pos_map_m: ArrayLike,
              own_pos_cov_m2: ArrayLike, neighbours: Sequence[NeighbourEstimate],
              params: AssociationParams | None = None) -> Association:
    """Match detections (with rel_pos_map_m set) to neighbours; one observation per neighbour at most.

    Every neighbour and cube face of a detection is gated in one batch (the rules are
    associate_reference's): on corridor-10, nine neighbours x ~20 detections a frame one at a time cost
    a daemon 30 % of a core with three neighbours and starved ten daemons on two cores."""
    p = params or AssociationParams()
    gate = _gate(p.gate_probability)
    own = np.asarray(own_pos_map_m, float).reshape(3)
    own_cov = np.asarray(own_pos_cov_m2, float).reshape(3, 3)
    res = Association([])
    per_nb: dict[int, list[list[tuple[float, F64, F64]]]] = {}
    if not neighbours:
        for det in detections:
            res.rejected["no_map_frame" if det.rel_pos_map_m is None or det.rel_cov_map_m2 is None
                         else "unassociated"] += 1
        return res
    preds = [nb.predicted(t_s) for nb in neighbours]
    rel_nb = np.array([pp for pp, _c in preds]) - own  # (K, 3) predicted centres relative to own
    cov_nb = np.array([c for _pp, c in preds]) + own_cov  # (K, 3, 3)
    k = np.arange(4) * (math.pi / 2)
    ang = np.array([nb.yaw_rad for nb in neighbours], float)[:, None] + k  # (K, 4) face normals' angles
    nx, ny = np.cos(ang), np.sin(ang)
    normal = np.stack([nx, ny, np.zeros_like(nx)], axis=-1)  # (K, 4, 3)
    side = np.stack([-ny, nx, np.zeros_like(nx)], axis=-1)  # z x normal
    c_off = (p.face_offset_m * p.yaw_sigma_rad) ** 2 * side[..., :, None] * side[..., None, :]
    base = c_off + cov_nb[:, None]  # (K, 4, 3, 3) everything of S but the detection's covariance
    off = -p.face_offset_m * normal
    mapped = [i for i, det in enumerate(detections)
              if det.rel_pos_map_m is not None and det.rel_cov_map_m2 is not None]
    if len(mapped) < len(detections):
        res.rejected["no_map_frame"] += len(detections) - len(mapped)
    if not mapped:
        return res
    rel = np.array([detections[i].rel_pos_map_m for i in mapped], float)  # (D, 3)
    r_det = np.array([detections[i].rel_cov_map_m2 for i in mapped], float)  # (D, 3, 3)
    turn = nx * -rel[:, None, None, 0] + ny * -rel[:, None, None, 1]  # (D, K, 4) faces turned to us
    order = np.argsort(-turn, axis=2, kind="stable")  # most turned first, as face_offsets
    turn_s = np.take_along_axis(turn, order, axis=2)
    visible = (turn_s > 0) | (turn_s == turn_s[..., :1])
    kk = np.arange(len(neighbours))[None, :, None]
    rel_c = rel[:, None, None] + off[kk, order]  # (D, K, 4, 3)
    r_obs = r_det[:, None, None] + c_off[kk, order]
    y = rel_c - rel_nb[None, :, None]
    d2 = np.einsum("dkfi,dkfi->dkf", y, np.linalg.solve(r_det[:, None, None] + base[kk, order],
                                                          y[..., None])[..., 0])
    d2 = np.where(visible, d2, np.inf)
    best = d2.min(axis=2)  # (D, K)
    rank = np.argsort(best, axis=1, kind="stable")
    for di in range(len(mapped)):
        b0 = best[di, rank[di, 0]]
        if b0 > gate:
            res.rejected["unassociated"] += 1
            continue
        if rank.shape[1] > 1:
            b1 = best[di, rank[di, 1]]
            if b1 <= gate and b1 - b0 < p.ambiguity_margin:
                res.rejected["ambiguous"] += 1
                continue
        ni = int(rank[di, 0])
        per_nb.setdefault(ni, []).append([(float(d2[di, ni, f]), rel_c[di, ni, f], r_obs[di, ni, f])
                                          for f in range(4) if visible[di, ni, f] and d2[di, ni, f] <= gate])
    for ni, dets in per_nb.items():
        rel_c, r_obs, n_used = _centre(dets, p.consistency_m)
        res.rejected["duplicate"] += len(dets) - n_used  # faces that did not agree, or extra views
        res.observations.append(NeighbourObservation(t_s, neighbours[ni].id, tuple(rel_c), r_obs))
    return res


def associate_reference(detections: Sequence[RelativePosition], t_s: float, own_pos_map_m: ArrayLike,
              own_pos_cov_m2: ArrayLike, neighbours: Sequence[NeighbourEstimate],
              params: AssociationParams | None = None) -> Association:
    """associate() one detection, neighbour and face at a time: the plain statement of the rules, kept to
    test the vectorised version against."""
    p = params or AssociationParams()
    gate = _gate(p.gate_probability)
    own = np.asarray(own_pos_map_m, float).reshape(3)
    own_cov = np.asarray(own_pos_cov_m2, float).reshape(3, 3)
    res = Association([])
    per_nb: dict[int, list[list[tuple[float, F64, F64]]]] = {}  # neighbour -> per detection: face options
    preds = [nb.predicted(t_s) for nb in neighbours]
    for det in detections:
        if det.rel_pos_map_m is None or det.rel_cov_map_m2 is None:
            res.rejected["no_map_frame"] += 1
            continue
        rel = np.asarray(det.rel_pos_map_m, float)
        scored = []
        for ni, nb in enumerate(neighbours):
            faces = []  # (d2, rel centre, covariance) per visible face
            for off, normal in face_offsets(rel, nb.yaw_rad, p.face_offset_m):
                rel_c = rel + off
                side = np.cross([0.0, 0.0, 1.0], normal)
                c_off = (p.face_offset_m * p.yaw_sigma_rad) ** 2 * np.outer(side, side)
                r_obs = np.asarray(det.rel_cov_map_m2) + c_off
                y = rel_c - (preds[ni][0] - own)
                s = r_obs + preds[ni][1] + own_cov
                faces.append((float(y @ np.linalg.solve(s, y)), rel_c, r_obs))
            if faces:
                scored.append((min(f[0] for f in faces), ni, faces))
        scored.sort(key=lambda x: x[0])
        if not scored or scored[0][0] > gate:
            res.rejected["unassociated"] += 1
            continue
        if len(scored) > 1 and scored[1][0] <= gate and scored[1][0] - scored[0][0] < p.ambiguity_margin:
            res.rejected["ambiguous"] += 1
            continue
        _d2, ni, faces = scored[0]
        per_nb.setdefault(ni, []).append([f for f in faces if f[0] <= gate])
    for ni, dets in per_nb.items():
        rel_c, r_obs, n_used = _centre_reference(dets, p.consistency_m)
        res.rejected["duplicate"] += len(dets) - n_used  # faces that did not agree, or extra views
        res.observations.append(NeighbourObservation(t_s, neighbours[ni].id, tuple(rel_c), r_obs))
    return res
