"""Identity association of one camera frame (vision.association): the batched associate() against the
one-at-a-time associate_reference() in the same run, for 3 neighbours (paper-4) and 9 (paper-10);
prints a table of medians (ms per frame, one core)."""

import argparse
import math
import time

import numpy as np

from swarmpilot.estimation.types import NeighbourEstimate
from swarmpilot.vision.association import associate, associate_reference, centre_offset
from swarmpilot.vision.localization import RelativePosition

OWN = np.array([0.0, 0.0, 1.2])


def frame(n_nb: int, seed: int) -> tuple[list, list]:
    """n_nb neighbours around the observer, each seen on one or two faces (2 cm noise)."""
    rng = np.random.default_rng(seed)
    nbs, dets = [], []
    for i in range(n_nb):
        a = 2 * math.pi * i / n_nb + rng.normal(0, 0.1)
        pos = OWN + [0.6 * math.cos(a), 0.6 * math.sin(a), rng.choice([-0.2, 0.2])]
        yaw = float(rng.normal(0, 0.1))
        nbs.append(NeighbourEstimate(i + 1, 0.0, tuple(pos), (0.3, 0, 0), np.eye(3) * 0.05**2, yaw))
        rel = pos - OWN
        for _ in range(int(rng.integers(1, 3))):
            off, _n = centre_offset(rel, yaw + rng.normal(0, 0.3), 0.1)
            cov = np.eye(3) * 0.02**2
            dets.append(RelativePosition("front", 0.0, 0.0, (0, 0, 1), cov, (1, 0, 0), cov,
                                         tuple(rel - off + rng.normal(0, 0.02, 3)), cov))
    return dets, nbs


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=200, help="frames timed per case (default 200)")
    args = ap.parse_args()
    print("| neighbours | detections | reference ms (p50) | batched ms (p50) | speed-up | same result |")
    print("|---|---|---|---|---|---|")
    for n_nb in (3, 9):
        dets, nbs = frame(n_nb, seed=n_nb)
        times = {}
        out = {}
        for fn in (associate_reference, associate):
            ts = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                out[fn.__name__] = fn(dets, 0.0, OWN, np.eye(3) * 0.04**2, nbs)
                ts.append(time.perf_counter() - t0)
            times[fn.__name__] = 1e3 * float(np.median(ts))
        a, b = out["associate"], out["associate_reference"]
        same = (a.rejected == b.rejected and [o.neighbour_id for o in a.observations]
                == [o.neighbour_id for o in b.observations])
        print(f"| {n_nb} | {len(dets)} | {times['associate_reference']:.2f} | {times['associate']:.2f} | "
              f"{times['associate_reference'] / times['associate']:.1f}x | {same} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
