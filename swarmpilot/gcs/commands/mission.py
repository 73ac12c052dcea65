"""`swarmpilot mission start MISSION`: publish the mission, take off, start; over Zenoh only."""

from __future__ import annotations

import argparse
import sys
import time

from swarmpilot.gcs.bus import add_bus_arguments, open_session


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("mission", help="start a mission over Zenoh")
    msub = p.add_subparsers(dest="mission_command", metavar="SUBCOMMAND", required=True)
    st = msub.add_parser(
        "start",
        help="publish MISSION, take off every vehicle to its slot, start",
        description="Validate MISSION, publish it on the bus (and serve it to late joiners while this runs), "
        "wait for every formation slot's vehicle and a planner candidate, send takeoff (retried while "
        "vehicles finish preflight), wait until all hover at their slots, then send start. With --follow, "
        "keep showing progress until every vehicle has landed. Exit 0 on success, 1 if a step failed "
        "(the reason names the step and the vehicles), 2 on bad input.",
    )
    st.add_argument("mission", metavar="MISSION", help="mission file (config/missions/*.yaml)")
    st.add_argument(
        "--no-takeoff", action="store_true", help="vehicles already hover in formation: only start"
    )
    st.add_argument("--follow", action="store_true", help="stay until every vehicle has landed")
    st.add_argument(
        "--timeout",
        type=float,
        default=60.0,
        metavar="SEC",
        help="deadline of each waiting step (default 60; takeoff gets 1.5x)",
    )
    add_bus_arguments(st)
    st.set_defaults(func=run_start)


def run_start(args: argparse.Namespace) -> int:
    from swarmpilot.config import load_mission
    from swarmpilot.errors import InputError
    from swarmpilot.gcs.board import StatusBoard
    from swarmpilot.gcs.missionctl import MissionStarter, MissionStartError, StartTimeouts

    if not 1.0 <= args.timeout <= 3600.0:
        raise InputError(f"--timeout: must be in [1, 3600] s, got {args.timeout:g}")
    mission = load_mission(args.mission)
    t = args.timeout
    timeouts = StartTimeouts(vehicles_s=t, planner_s=t, ready_s=t, takeoff_s=1.5 * t, start_s=min(t, 20.0))
    with open_session(args) as s:
        board = StatusBoard().attach(s)
        starter = MissionStarter(s, board, mission, timeouts, say=lambda m: print(f"mission start: {m}"))
        try:
            starter.run(takeoff=not args.no_takeoff)
        except MissionStartError as exc:
            print(f"swarmpilot mission start: {exc}", file=sys.stderr)
            return 1
        print(f"mission start: {mission.name} started")
        if args.follow:
            return _follow(board, starter)
    return 0


def _follow(board, starter) -> int:
    from swarmpilot.gcs.board import render_table

    try:
        while True:
            lc = board.lifecycles()
            if all(lc.get(v) in ("landed", "fault") for v in starter.ids):
                print(render_table(board.snapshot()))
                return 0 if all(lc.get(v) == "landed" for v in starter.ids) else 1
            starter._republish()
            snap = board.snapshot()
            lead = snap["leader"]
            states = " ".join(f"{r['id']}:{r['lifecycle']}" for r in snap["vehicles"])
            who = f"{lead['planner_id']}@{lead['epoch']}" if lead else "-"
            print(f"\rleader {who}  {states}   ", end="", file=sys.stderr)
            time.sleep(0.5)
    except KeyboardInterrupt:
        print(file=sys.stderr)
        return 130
