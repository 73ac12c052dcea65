"""`swarmpilot eval table1`: the paper's Table I and Fig. 11 over seeded random scenarios (resumable)."""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from swarmpilot.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval", help="evaluations (the paper's Table I)")
    esub = p.add_subparsers(dest="eval_command", metavar="SUBCOMMAND", required=True)
    t = esub.add_parser(
        "table1",
        help="Table I and Fig. 11: random cluttered scenarios x turn penalty c1",
        description="Generate K seeded random cluttered scenarios (swarmpilot/evaluation/scenarios.py "
        "documents the recipe), simulate each with c1 in {0, 25, 50, 75, 150, 300, 1000} in parallel, "
        "and write DIR/table1.md, DIR/table1.json and DIR/fig11.png. Every finished run is appended to "
        "DIR/runs.jsonl; running again with the same DIR and seed resumes where it stopped.",
    )
    t.add_argument("--scenarios", type=int, required=True, metavar="K", help="number of scenarios")
    t.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the generator (default 0)")
    t.add_argument("--out", required=True, metavar="DIR", help="output directory (resumable)")
    t.add_argument("--jobs", type=int, metavar="J", help="worker processes (default: all cores)")
    t.add_argument("--c1", type=float, nargs="+", metavar="C", help="c1 values (default the paper's seven)")
    t.add_argument("--max-time", type=float, metavar="SEC",
                   help="simulated-time limit per run (default 30 s + 5 s per metre to the target)")
    t.add_argument("--replan-period", type=float, metavar="SEC",
                   help="time between replans in every run, s (default: the planner's 0.5 s)")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=run_table1)


def run_table1(args: argparse.Namespace) -> int:
    from swarmpilot.evaluation.table1 import C1_VALUES, run_study, write_outputs

    if args.scenarios < 1:
        raise InputError(f"--scenarios must be >= 1, got {args.scenarios}")
    if args.jobs is not None and args.jobs < 1:
        raise InputError(f"--jobs must be >= 1, got {args.jobs}")
    if args.c1 is not None and any(not (c >= 0.0) for c in args.c1):
        raise InputError("--c1 values must be >= 0")
    if args.replan_period is not None and not (args.replan_period > 0.0):
        raise InputError(f"--replan-period must be > 0, got {args.replan_period}")
    c1_values = tuple(args.c1) if args.c1 else C1_VALUES
    jobs = args.jobs or os.cpu_count() or 1
    out = Path(args.out)
    t0 = time.perf_counter()
    overrides = {"replan_period_s": args.replan_period} if args.replan_period is not None else {}
    records = run_study(out, args.scenarios, args.seed, jobs=jobs, c1_values=c1_values,
                        max_time_s=args.max_time, progress=not args.quiet, planner_overrides=overrides)
    meta = {"scenarios": args.scenarios, "seed": args.seed, "jobs": jobs, "c1": list(c1_values),
            "planner_overrides": overrides,
            "wall_time_min": round((time.perf_counter() - t0) / 60.0, 2),
            "runs_total": len(records),
            "runs_cpu_min": round(sum(float(r.get("cpu_s") or 0.0) for r in records) / 60.0, 2)}
    data = write_outputs(out, records, meta, c1_values)
    for r in data["rows"]:
        print(f"c1={r['c1']:>6g}: 2+/1/0 maneuvers {r['maneuvers_2plus']}/{r['maneuvers_1']}/"
              f"{r['maneuvers_0']}  min dist {r['mean_min_obstacle_distance_m']}  curvature "
              f"{r['mean_curvature_1_m']}  success {r['reached']}/{r['runs']}  collisions {r['collisions']}")
    print(f"-> {out / 'table1.md'}")
    return 0
