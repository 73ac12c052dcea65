"""`swarmpilot status`: live table of the vehicles and the leading planner, from Zenoh only."""

from __future__ import annotations

import argparse
import json
import sys
import time

from swarmpilot.gcs.bus import add_bus_arguments, open_session


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "status",
        help="live table of vehicles and the leading planner",
        description="Show every vehicle seen on the bus (liveliness and VehicleState): id, lifecycle state, "
        "autopilot mode, armed, battery, position (map frame), formation error, which planner and epoch it "
        "follows; and who leads (the planner whose trajectories the current epoch accepts). Refreshes until "
        "Ctrl-C; --once prints one table after --wait seconds, --json prints it as JSON.",
    )
    p.add_argument("--once", action="store_true", help="print once after --wait seconds and exit")
    p.add_argument("--json", action="store_true", help="print one JSON object (implies --once)")
    p.add_argument(
        "--wait",
        type=float,
        default=1.5,
        metavar="SEC",
        help="listen this long before printing with --once/--json (default 1.5)",
    )
    p.add_argument("--period", type=float, default=0.5, metavar="SEC", help="refresh period (default 0.5)")
    p.add_argument(
        "--expect", type=int, default=None, metavar="N", help="with --once: exit 1 unless N vehicles are seen"
    )
    add_bus_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from swarmpilot.errors import InputError
    from swarmpilot.gcs.board import StatusBoard, render_table

    if not 0.0 <= args.wait <= 600.0:
        raise InputError(f"--wait: must be in [0, 600] s, got {args.wait:g}")
    if not 0.05 <= args.period <= 60.0:
        raise InputError(f"--period: must be in [0.05, 60] s, got {args.period:g}")
    once = args.once or args.json
    with open_session(args, settle_s=0.0) as s:
        board = StatusBoard().attach(s)
        if once:
            time.sleep(args.wait)
            snap = board.snapshot()
            snap["dropped"] = s.counters.by_reason()
            print(json.dumps(snap, indent=1) if args.json else render_table(snap))
            return 0 if args.expect is None or len(snap["vehicles"]) >= args.expect else 1
        tty = sys.stdout.isatty()
        try:
            while True:
                text = render_table(board.snapshot())
                if tty:
                    sys.stdout.write("\x1b[H\x1b[2J" + text + "\n")
                else:
                    sys.stdout.write(text + "\n\n")
                sys.stdout.flush()
                time.sleep(args.period)
        except KeyboardInterrupt:
            return 0
