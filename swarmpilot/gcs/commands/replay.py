"""`swarmpilot replay LOG --plot OUT`: a flight log's trajectories and errors, drawn and summarised."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay",
        help="plot a flight log",
        description="Read swarmpilotd flight logs (JSON lines, docs/daemon.md): one file, a folder of "
        "flight-*.jsonl, or a sim run directory (its flight/ folder). Prints a summary per node (duration, "
        "lifecycle transitions, holds, formation error, commands, planner steps, drops) and with --plot "
        "draws the vehicles' estimated paths against their commanded slots (top view), the leader's path, "
        "and the "
        "formation error over time. Unknown record types and fields are ignored; malformed lines are "
        "counted.",
    )
    p.add_argument("log", metavar="LOG", help="flight-log file, folder of them, or a sim run directory")
    p.add_argument("--plot", metavar="OUT", help="write the figure: OUT.png, or OUT/replay.png for a folder")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from swarmpilot.gcs.flightlog import flight_logs_in
    from swarmpilot.gcs.replaytools import plot_replay, summarize_logs

    src = Path(args.log)
    if src.is_dir() and (src / "flight").is_dir():
        src = src / "flight"
    logs = [lg.last_run() for lg in flight_logs_in(src)]
    summary = summarize_logs(logs)
    if args.json:
        print(json.dumps(summary, indent=1))
    else:
        for n in summary["nodes"]:
            fe = n["formation_error_m"]
            fe_txt = (
                f"  formation error mean/max {fe['mean']}/{fe['max']} m" if fe["mean"] is not None else ""
            )
            print(
                f"{n['node_id']:<8} {n['records']:>6} records  {n['duration_s']:>7} s  "
                f"states {' > '.join(n['states']) or '-'}{fe_txt}  holds {n['holds']}  "
                f"commands {n['commands']}  plan steps {n['plan_steps']}  bad lines {n['bad_lines']}"
            )
    if args.plot:
        out = Path(args.plot)
        if out.suffix.lower() != ".png":
            out = out / "replay.png"
        plot_replay(logs, out)
        print(f"plot: {out}")
    return 0
