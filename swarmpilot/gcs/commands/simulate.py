"""`swarmpilot simulate MISSION`: in-process closed-loop simulation; summary.json, trajectories, plots."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simulate",
        help="fast in-process closed-loop simulation of a mission",
        description="Fly MISSION in simulated time without MAVLink: the planner loop replans at its "
        "replan period, followers track their curvilinear setpoints through second-order dynamics "
        "with limits and seeded noise, hidden obstacles appear when sensed. Writes DIR/summary.json, "
        "DIR/trajectories.csv (and slots.csv, events.json) and plots. Exit 0 if the target was "
        "reached, 1 otherwise, 2 on bad input.",
    )
    p.add_argument("mission", metavar="MISSION", help="mission file (config/missions/*.yaml)")
    p.add_argument("--out", metavar="DIR", help="output directory (default runs/<mission>-<UTC time>/)")
    p.add_argument("--c1", type=float, metavar="C", help="turn penalty weight (overrides the mission's)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the plant noise (default 0)")
    p.add_argument("--no-migration", action="store_true",
                   help="classic leader-follower baseline: no turning maneuvers (max_turns = 0, R_min)")
    p.add_argument("--max-time", type=float, metavar="SEC", help="simulated-time limit, s")
    p.add_argument("--replan-period", type=float, metavar="SEC",
                   help="time between replans, s (overrides the mission's planner.replan_period_s)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from swarmpilot.config import load_mission
    from swarmpilot.evaluation.rundir import default_out_dir, prepare_out_dir, write_run_dir
    from swarmpilot.simulation.closed_loop import SimOptions, simulate_mission

    mission = load_mission(args.mission)
    overrides = {}
    if args.replan_period is not None:
        overrides["replan_period_s"] = args.replan_period
    options = SimOptions(c1=args.c1, seed=args.seed, no_migration=args.no_migration,
                         max_time_s=args.max_time, planner_overrides=overrides)
    out = prepare_out_dir(Path(args.out) if args.out else default_out_dir(mission.name))

    def progress(t: float, status: str) -> None:
        if not args.quiet:
            print(f"\rsimulate {mission.name}: t = {t:6.1f} s  {status:<20}", end="", file=sys.stderr)

    res = simulate_mission(mission, options, progress=progress)
    if not args.quiet:
        print(file=sys.stderr)
    summary = write_run_dir(out, res.scene, res.traj, res.slots, res.events, hidden_ids=res.hidden_ids,
                            plots=not args.no_plots, extra=res.extras)
    fe = summary["formation_error_m"]
    ps = summary["planner_solve_ms"]
    print(f"{mission.name}: {summary['exit_status']}  flight {summary['flight_time_s']} s  "
          f"maneuvers {summary['maneuvers']}  min obstacle {summary['min_obstacle_distance_m']} m  "
          f"formation error mean/max {fe['mean']}/{fe['max']} m  solve p50/p95 {ps['p50']}/{ps['p95']} ms  "
          f"-> {out}")
    return 0 if summary["reached_target"] else 1

