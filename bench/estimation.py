"""Estimation experiments on synthetic formation data: drift with flow + IMU + range only, and relative error
with neighbours (covariance intersection), hovering and flying the corridor; prints a table (NEES, NIS)."""

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from swarmpilot.estimation.synthetic import run_formation

CASES = [  # name, trajectory, neighbours, global fix
    ("flow+IMU+range", "hover", False, False),
    ("flow+IMU+range", "corridor", False, False),
    ("+ 3 neighbours (CI)", "hover", True, False),
    ("+ 3 neighbours (CI)", "corridor", True, False),
    ("+ neighbours + 1 Hz fix", "corridor", True, True),
]


def run_case(args: tuple) -> dict:
    name, kind, nb, fix, duration, seed = args
    t0 = time.perf_counter()
    r = run_formation(kind, duration, seed=seed, neighbours=nb, global_fix=fix, nis_log=100000)
    drift = r.horizontal_drift_m()
    nis = {}
    for k in ("flow", "range", "neighbour", "fix"):
        vals = [v for s in r.stats for v in s.nis.get(k, [])]
        nis[k] = float(np.mean(vals)) if vals else float("nan")
    return {"name": name, "kind": kind, "seed": seed, "wall_s": time.perf_counter() - t0,
            "drift_end_mean": float(drift[-1].mean()), "drift_end_max": float(drift[-1].max()),
            "abs_rms": float(np.sqrt(np.mean(r.abs_error_m() ** 2))),
            "rel_rms": r.relative_rms_m(), "nees": r.nees(), "nis": nis,
            "rejected": int(sum(sum(s.rejected.values()) for s in r.stats)),
            "replays": int(sum(s.replays for s in r.stats))}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds per run (default 60)")
    ap.add_argument("--seeds", type=int, default=1, help="seeds per case (default 1)")
    ap.add_argument("--jobs", type=int, default=1, help="parallel processes (default 1)")
    a = ap.parse_args()
    jobs = [(n, k, nb, fx, a.duration, s) for s in range(a.seeds) for (n, k, nb, fx) in CASES]
    with ProcessPoolExecutor(a.jobs) as ex:
        rows = list(ex.map(run_case, jobs))
    print(f"estimation on synthetic data, 4 MAVs, {a.duration:g} s, {a.seeds} seed(s); NEES of 3-D position "
          "(3 = consistent), NIS per kind (flow 2, range 1, neighbour 3, fix 3)")
    hdr = (f"{'case':<25}{'path':<10}{'seed':>4}{'drift@end m':>12}{'max':>7}{'abs RMS':>9}{'rel RMS':>9}"
           f"{'NEES':>7}{'NIS flow':>9}{'range':>7}{'nbr':>7}{'fix':>7}")
    print(hdr)
    for r in rows:
        n = r["nis"]
        print(f"{r['name']:<25}{r['kind']:<10}{r['seed']:>4}{r['drift_end_mean']:>12.3f}{r['drift_end_max']:>7.3f}"
              f"{r['abs_rms']:>9.3f}{r['rel_rms']:>9.3f}{r['nees']:>7.2f}{n['flow']:>9.2f}{n['range']:>7.2f}"
              f"{n['neighbour']:>7.2f}{n['fix']:>7.2f}")
    ok = all(r["rel_rms"] <= 0.10 for r in rows if "neighbour" in r["name"])
    print(f"target: relative RMS <= 0.10 m with neighbours: {'met' if ok else 'NOT met'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
