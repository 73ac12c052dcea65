"""Planner replan times: cold (global path + turn patterns) and warm (receding horizon) per mission.

    taskset -c 0 nice .venv/bin/python bench/planner.py [--missions corridor office corridor-10]
        [--cold 3] [--warm 20] [--solver ipopt]

Cold: a fresh Planner from the mission start (the CasADi NLPs are built once per process and reported
separately as "build"). Warm: open-loop receding horizon, replanning every replan_period_s from the
previous plan's state at that time, warm-started from it, until its first turn or the target, three
ways: "reuse" (default parameters: the rest of the previous plan is kept when nothing changed),
"re-solve" (reuse_tol_m = 0: every replan solves, restarting IPOPT at the previous solution shifted
exactly on its own step grid, with its multipliers) and "baseline" (reuse_tol_m = 0, warm_shift off:
the previous plan re-gridded on its knots, IPOPT started cold there; the method before the shift).
Wall time (what a 0.5 s replan loop sees) and CPU time of this process are both printed: on a
shared machine the wall time includes waiting for the CPU, the CPU time does not.
--warm-ipopt '{"ipopt.mu_init": 1e-4}' overrides options of the warm IPOPT solver (A/B runs).
--pairs inline map runs every mission with each clearance formulation (nlp.PAIR_MODE) in turn.

Where a re-solve's time goes (corridor, 2026-12-18): 82 % inside IPOPT, about 16 ms fixed per replan
(IPOPT start ~7 ms; Python ~9 ms, of it the exact GJK clearance check 4 ms) plus ~6.3 ms per
iteration (exact Hessian 2.85 ms, constraint Jacobian 0.8, gradients 0.7, f and g 0.4, MUMPS and
IPOPT ~2). Measured and not kept (recorded warm solves replayed): IPOPT limited-memory Hessian
(iterations x2.8, CPU x2.2); a Gauss-Newton Hessian for the pair terms (132k instead of 330k
instructions, but iterations +52 %, CPU +16 %); sqpmethod + qrqp (65 s for one warm solve); gcc
-O1 on CasADi's generated code (1.6x faster evaluation, 10 s of CPU for the 0.9 MB gradient, the
8.7 MB Hessian far more); cse (-2.5 % instructions). Pre-selecting pairs near the warm start cannot
shrink the corridor's NLP: 115-126 of its 138 pairs are within r_s + 0.2 m there.

Clearance pairs mapped (nlp.PAIR_MODE "map", 2026-12-18): one small function per kind of sample
(its K pairs), its value, gradient and Hessian mapped over the samples and compiled by cc -O1 (4.7 s
of compiler CPU once, cached by the code's hash); IPOPT gets the derivatives assembled from them
and the rest's SX ones. Same sparsity, values within 1e-13 (tests/unit/planning/test_nlp_pairs.py).
`taskset -c 1 ... --missions corridor --cold 3 --warm 16 --pairs inline map`, CPU ms p50/p95/max:
build 5.4 -> 0.7 s (cache hit), cold 314 -> 153, re-solve 47/152/165 -> 27/67/71 (same 4 iterations
median), baseline 222/277/314 -> 103/131/142. Per call (IPOPT stats over 18 warm solves, 120
iterations): Hessian 2.90 -> 0.44 ms, constraint Jacobian 0.82 -> 0.15, gradient 0.35 -> 0.12, g 0.21
-> 0.15, f 0.19 -> 0.07. -O2 instead of -O1: no faster; compiling the rest's derivatives too (10k
instructions, 3 s of cc): no measurable change; per pair instead of per sample: the same; the
whole derivative functions (MX assembly included) compiled: 22 s of cc, no faster. Office and
corridor-10 in one run: re-solve 138/241/283 -> 66/116/140 and 110/199/312 -> 83/144/236, cold
409 -> 235 and 5423 -> 1412. The closed loop (swarmpilot simulate, corridor, office, corridor-10,
tight-corner) reaches the target with the same migrations at the same times either way.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from swarmpilot.config import load_mission  # noqa: E402
from swarmpilot.formation import (  # noqa: E402
    LeaderPath,
    follower_desired_states,
    migrate,
    straight_slots_map_m,
)
from swarmpilot.planning import LeaderState, Planner  # noqa: E402
from swarmpilot.planning import nlp as nlp_mod  # noqa: E402
from swarmpilot.planning import planner as planner_mod  # noqa: E402

VERBOSE = False


def _pct(v: list[float]) -> tuple[float, float, float]:
    if not v:
        return (math.nan, math.nan, math.nan)
    a = np.asarray(v) * 1e3
    return float(np.percentile(a, 50)), float(np.percentile(a, 95)), float(a.max())


def bench_mission(name: str, n_cold: int, n_warm: int, solver: str | None) -> dict:
    m = load_mission(ROOT / "config" / "missions" / f"{name}.yaml")
    prm = m.planner if solver is None else m.planner.model_copy(update={"solver": solver})
    slots = straight_slots_map_m(m.formation, m.start_pos_m, m.start_yaw_rad)
    lead, shape = migrate(slots, m.formation.ids, float(m.start_pos_m[2]), m.start_yaw_rad,
                          prm.migration_eps_m, m.formation.vehicle_radius_m, name=m.formation.name,
                          min_separation_m=m.formation.min_separation_m)
    obs = [o.polytope for o in m.world.obstacles if not o.hidden]
    leader = LeaderState(np.asarray(lead, float).reshape(3), m.start_yaw_rad)
    planner_mod.clear_nlp_cache()
    t = time.perf_counter()
    first = Planner(prm, shape, m.world.bounds.min_m, m.world.bounds.max_m)
    plan = first.replan(0.0, leader, obs, m.target_pos_m, m.target_radius_m, follower_pos_map_m=slots)
    first_s = time.perf_counter() - t
    build_s = sum(n.build_time_s for n in planner_mod.cached_nlps())
    cold_w, cold_c = [], []
    for _ in range(n_cold):
        pl = Planner(prm, shape, m.world.bounds.min_m, m.world.bounds.max_m)
        t, c = time.perf_counter(), time.process_time()
        plan = pl.replan(0.0, leader, obs, m.target_pos_m, m.target_radius_m, follower_pos_map_m=slots)
        cold_w.append(time.perf_counter() - t)
        cold_c.append(time.process_time() - c)
    row = {"mission": name, "n": shape.n, "status": plan.status.value, "build_s": build_s, "first_s": first_s,
           "cold_wall": _pct(cold_w), "cold_cpu": _pct(cold_c), "maneuvers": plan.n_maneuvers,
           "candidates": plan.candidates, "horizon_s": plan.diagnostics.get("horizon_s", math.nan),
           "N_dt_s": prm.n_steps * prm.dt_s, "M": prm.m_steps}
    for tag in ("warm", "solve", "base"):
        row.update({f"{tag}_wall": _pct([]), f"{tag}_cpu": _pct([]), f"{tag}_iter": math.nan,
                    f"{tag}_fail": 0,
                    f"{tag}_n": 0})
    if not plan.ok:
        return row
    first_plan = plan
    for tag, p_w in (("warm", prm), ("solve", prm.model_copy(update={"reuse_tol_m": 0.0})),
                     ("base", prm.model_copy(update={"reuse_tol_m": 0.0, "warm_shift": False}))):
        row.update(_warm_loop(tag, first_plan, p_w, shape, m, obs, n_warm))
    return row


def _warm_loop(tag, plan, prm, shape, m, obs, n_warm) -> dict:
    """Receding horizon along the plan: replan every period from its state, warm-started."""
    warm_w, warm_c, its, fails = [], [], [], 0
    pl = Planner(prm, shape, m.world.bounds.min_m, m.world.bounds.max_m)
    shp = shape.scaled_lateral(plan.lambda_lateral) if plan.lambda_lateral != 1.0 else shape
    path = LeaderPath()
    path.reset(plan.trajectory.start_pos_map_m, plan.trajectory.start_heading_rad, plan.trajectory.t0_s)
    t_now = 0.0
    for _ in range(n_warm):
        t_now += prm.replan_period_s
        turns = [tr.t_s for tr in plan.turns]
        if (turns and turns[0] <= t_now) or t_now >= plan.t_end_s:
            break
        st = plan.trajectory.state_at(t_now)
        ls = LeaderState.of(st)
        path.append_trajectory(plan.trajectory, t_now)  # the followers fly the formation model
        fol = follower_desired_states(shp, path).pos_map_m
        t, c = time.perf_counter(), time.process_time()
        nxt = pl.replan(t_now, ls, obs, m.target_pos_m, m.target_radius_m, warm=plan, follower_pos_map_m=fol)
        warm_w.append(time.perf_counter() - t)
        warm_c.append(time.process_time() - c)
        if nxt.ok:
            its.append(nxt.iterations)
            plan = nxt
        else:
            fails += 1
        if VERBOSE:
            print(f"  {m.name} {tag} t={t_now:.2f} s: {nxt.status.value} it {nxt.iterations} cpu "
                  f"{warm_c[-1] * 1e3:.0f} ms {nxt.diagnostics.get('outcomes') or ''}")
    return {f"{tag}_wall": _pct(warm_w), f"{tag}_cpu": _pct(warm_c), f"{tag}_n": len(warm_w),
            f"{tag}_iter": float(np.median(its)) if its else math.nan, f"{tag}_fail": fails}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--missions", nargs="+", default=["corridor", "office", "corridor-10"])
    ap.add_argument("--cold", type=int, default=3, help="cold replans per mission")
    ap.add_argument("--warm", type=int, default=20, help="most warm replans per mission")
    ap.add_argument("--solver", default=None, help="override the NLP plugin (ipopt, sqpmethod, ...)")
    ap.add_argument("--verbose", action="store_true", help="print every warm replan")
    ap.add_argument("--warm-ipopt", default=None, help="JSON options for the warm IPOPT solver")
    ap.add_argument("--pairs", nargs="+", default=[nlp_mod.PAIR_MODE], choices=["map", "inline"],
                    help="clearance pair formulation(s) to run, each in turn (nlp.PAIR_MODE)")
    args = ap.parse_args()
    if args.warm_ipopt:
        nlp_mod.WARM_IPOPT.update(json.loads(args.warm_ipopt))
    global VERBOSE
    VERBOSE = args.verbose
    rows = []
    for mode in args.pairs:
        nlp_mod.PAIR_MODE = mode
        for n in args.missions:
            rows.append(bench_mission(n, args.cold, args.warm, args.solver))
            rows[-1]["pairs"] = mode
    print("planner replan times, ms (p50 / p95 / max); wall = elapsed, cpu = this process")
    hdr = (f"{'mission':<12} {'pairs':<6} {'n':>2} {'status':<7} {'build s':>7} {'horizon':>7} {'turns':>5} "
           f"{'cand':>4} "
           f"{'cold cpu':>14} {'reuse cpu':>12} {'re-solve wall':>14} {'re-solve cpu':>14} {'it':>3} "
           f"{'baseline cpu':>14} {'it':>3} {'nw':>3} {'fail':>4}")
    print(hdr)
    print("-" * len(hdr))

    def f1(x: float) -> str:
        if not math.isfinite(x):
            return "-"
        return f"{x:.1f}" if x < 10 else f"{x:.0f}"

    def f3(v):
        return "/".join(f1(x) for x in v)

    for r in rows:
        hz = f"{r['horizon_s']:.1f}s" if math.isfinite(r["horizon_s"]) else "-"
        print(f"{r['mission']:<12} {r['pairs']:<6} {r['n']:>2} {r['status']:<7} {r['build_s']:>7.1f} {hz:>7} "
              f"{r['maneuvers']:>5} {r['candidates']:>4} {f3(r['cold_cpu']):>14} {f3(r['warm_cpu']):>12} "
              f"{f3(r['solve_wall']):>14} {f3(r['solve_cpu']):>14} {r['solve_iter']:>3.0f} "
              f"{f3(r['base_cpu']):>14} {r['base_iter']:>3.0f} {r['solve_n']:>3} "
              f"{r['warm_fail'] + r['solve_fail'] + r['base_fail']:>4}")
    print(f"horizon: N*dt = {rows[0]['N_dt_s']:.2f} s fixed steps + M = {rows[0]['M']} variable steps "
          "(the 'horizon' column is the planned time to the target)")
    print("reuse: default (the rest of the previous plan is kept, re-checked, when nothing changed); "
          "re-solve: reuse_tol_m = 0, every replan solves, IPOPT restarted at the exactly shifted solution "
          "and multipliers; baseline: the same with warm_shift off (re-gridded plan, IPOPT cold options); "
          "it = IPOPT iterations per replan, median; nw = warm replans per mode")
    return 0


if __name__ == "__main__":
    sys.exit(main())
