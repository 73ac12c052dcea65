"""`swarmpilot plan MISSION --json OUT`: one plan from the mission's start, written as JSON (DESIGN 8)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from swarmpilot.config import display_path, load_mission
from swarmpilot.errors import InputError

#: Sampling period of the trajectory written to the JSON, s.
SAMPLE_DT_S = 0.1


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plan",
        help="plan once from a mission's start and write the plan as JSON",
        description="Plan once from the mission's start (known obstacles only, formation straight "
        "behind the start pose) and write the plan as JSON: status, solve time, maneuvers, the "
        "sampled leader trajectory (t, x, y, z, yaw) and the minimum predicted clearance. "
        "Exits 0 when a plan was found, 1 when the planner holds (status says why), 2 on bad input.",
    )
    p.add_argument("mission", metavar="MISSION", help="mission YAML file")
    p.add_argument("--json", dest="json_out", metavar="OUT", required=True,
                   help="output file ('-' for standard output)")
    p.add_argument("--c1", type=float, default=None, help="override the turn penalty c1 (>= 0)")
    p.set_defaults(func=run)


def plan_mission(mission: Any, c1: float | None = None) -> dict[str, Any]:
    """Plan once from the mission's start; returns the JSON document (a plain dict)."""
    from swarmpilot.formation import migrate, straight_slots_map_m
    from swarmpilot.planning import LeaderState, Planner

    params = mission.planner
    if c1 is not None:
        if not (math.isfinite(c1) and c1 >= 0.0):
            raise InputError(f"--c1 must be a finite number >= 0, got {c1:g}")
        params = params.model_copy(update={"c1": float(c1)})
    world = mission.world
    shape0 = mission.formation
    # DESIGN 4: the file's slots are taken relative to the start pose, then the leader is re-placed
    # on the envelope sphere in the direction of motion before the first move.
    slots = straight_slots_map_m(shape0, mission.start_pos_m, mission.start_yaw_rad)
    leader_xy, shape = migrate(slots, shape0.ids, float(mission.start_pos_m[2]), mission.start_yaw_rad,
                               params.migration_eps_m, shape0.vehicle_radius_m, name=shape0.name,
                               min_separation_m=shape0.min_separation_m)
    leader_pos = np.asarray(leader_xy, float).reshape(3)
    planner = Planner(params, shape, world.bounds.min_m, world.bounds.max_m)
    known = [o.polytope for o in world.obstacles if not o.hidden]
    plan = planner.replan(0.0, LeaderState(leader_pos, mission.start_yaw_rad, 0.0), known,
                          mission.target_pos_m, mission.target_radius_m, follower_pos_map_m=slots)
    doc: dict[str, Any] = {
        "mission": mission.name,
        "status": plan.status.value,
        "message": plan.message,
        "solve_time_s": round(plan.solve_time_s, 6),
        "c1": params.c1,
        "maneuvers": plan.n_maneuvers,
        "turns": [{"t_s": round(t.t_s, 4), "alpha_deg": round(math.degrees(t.alpha_rad), 3),
                   "pos_before_m": [round(float(v), 4) for v in t.pos_before_map_m],
                   "pos_after_m": [round(float(v), 4) for v in t.pos_after_map_m]} for t in plan.turns],
        "lambda_lateral": plan.lambda_lateral,
        "min_clearance_m": plan.min_clearance_m if math.isfinite(plan.min_clearance_m) else None,
        "flight_time_s": (plan.t_end_s - plan.t0_s) if plan.ok else None,
        "cost": plan.cost if math.isfinite(plan.cost) else None,
        "iterations": plan.iterations,
        "candidates": plan.candidates,
        "trajectory": [],
    }
    if plan.ok:
        pieces = plan.pieces or (plan.trajectory,)
        rows: list[list[float]] = []
        for piece in pieces:
            t0, t1 = piece.knot_times_s[0], piece.knot_times_s[-1]
            ts = np.arange(t0, t1, SAMPLE_DT_S)
            ts = np.append(ts, t1)
            smp = piece.sample(ts)
            for t, pos, yaw in zip(ts, smp.pos_map_m, smp.heading_rad, strict=True):
                rows.append([round(float(t), 4), *(round(float(v), 4) for v in pos),
                             round(float(math.remainder(yaw, 2 * math.pi)), 5)])
        doc["trajectory"] = rows
        doc["trajectory_columns"] = ["t_s", "x_m", "y_m", "z_m", "yaw_rad"]
    return doc


def run(args: argparse.Namespace) -> int:
    mission = load_mission(args.mission)
    doc = plan_mission(mission, args.c1)
    text = json.dumps(doc, indent=1)
    if args.json_out == "-":
        sys.stdout.write(text + "\n")
    else:
        out = Path(args.json_out)
        if out.parent and not out.parent.exists():
            out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n")
        clear = doc["min_clearance_m"]
        clear_txt = "-" if clear is None else f"{clear:.3f}"
        print(f"{display_path(out)}: {doc['status']}, {doc['maneuvers']} maneuver(s), "
              f"solve {doc['solve_time_s']:.2f} s, min clearance {clear_txt} m", file=sys.stderr)
    return 0 if doc["status"] == "ok" else 1
