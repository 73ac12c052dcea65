"""`swarmpilot sim run MISSION`: SITL vehicles, daemons and planners as processes on loopback, flown."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim", help="the whole system on loopback SITL")
    ssub = p.add_subparsers(dest="sim_command", metavar="SUBCOMMAND", required=True)
    run = ssub.add_parser(
        "run",
        help="fly MISSION with simulated vehicles, one daemon per vehicle and the planner candidates",
        description="Start swarmpilot-sitl with one vehicle per formation slot (PX4 ports: instance i on "
        "14540+i/14580+i, from i = 10 on 15540+i/15580+i), one swarmpilotd per vehicle and per "
        "ground-station planner candidate, all as separate processes joined by Zenoh on 127.0.0.1; start the "
        "mission as "
        "`swarmpilot mission start` does; watch it to the end; stop everything cleanly; write "
        "DIR/summary.json and DIR/trajectories.csv (the simulator's ground truth, vehicle 0 = the virtual "
        "leader as executed), slots.csv, events.json, plots, logs/ (one per process), flight/ (flight logs), "
        "config/ (the generated daemon configs). Exit 0 if the target was reached, 1 otherwise, 2 on bad "
        "input.",
    )
    run.add_argument("mission", metavar="MISSION", help="mission file (config/missions/*.yaml)")
    run.add_argument("--out", metavar="DIR", help="output directory (default runs/<mission>-<UTC time>/)")
    run.add_argument(
        "--vehicles-from-mission",
        action="store_true",
        default=True,
        help="one simulated vehicle per formation slot, spawned landed under its slot (the default "
        "and, for now, the only fleet source)",
    )
    run.add_argument(
        "--candidates",
        default="gcs,1",
        metavar="LIST",
        help="planner candidates, best first: text = a ground-station planner node, a number N = a "
        "planner node vN beside vehicle N's daemon (its own process; default gcs,1; priorities 0, 10, ...)",
    )
    run.add_argument(
        "--first-instance",
        type=int,
        default=0,
        metavar="I",
        help="simulator instance of the first vehicle (default 0 = PX4's ports; use another to run "
        "beside a real PX4 SITL)",
    )
    run.add_argument(
        "--zenoh-port",
        type=int,
        default=17300,
        metavar="PORT",
        help="first of the consecutive 127.0.0.1 TCP ports for Zenoh (default 17300: this process; "
        "then the planner nodes and the vehicles)",
    )
    run.add_argument("--swarm", default="sim", metavar="NAME", help="swarm name on the bus (default sim)")
    run.add_argument(
        "--max-time",
        type=float,
        default=300.0,
        metavar="SEC",
        help="wall-clock limit of the flight after start; then every vehicle lands (default 300)",
    )
    run.add_argument(
        "--startup-timeout",
        type=float,
        default=90.0,
        metavar="SEC",
        help="deadline of each start step (vehicles up, takeoff, formation; default 90)",
    )
    run.add_argument(
        "--kill-leader-after",
        type=float,
        default=None,
        metavar="SEC",
        help="failover drill: SIGKILL the elected planner's process SEC seconds after the start",
    )
    run.add_argument(
        "--camera-rate",
        type=float,
        default=None,
        metavar="HZ",
        help="frame rate of the simulated camera rings whose detections the daemons fuse (default 15; "
        "0: no cameras, e.g. for the -uwb missions, whose 10 Hz fix stands in for them: ten daemons "
        "fusing frames starve two cores)",
    )
    run.add_argument(
        "--sitl-arg",
        action="append",
        default=[],
        metavar="ARG",
        help="extra argument for swarmpilot-sitl (repeatable), e.g. --sitl-arg=--seed=3",
    )
    run.add_argument("--daemon-cmd", default=None, help=argparse.SUPPRESS)  # tests: a stand-in daemon
    run.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    run.add_argument("--quiet", action="store_true", help="no progress line")
    run.add_argument(
        "--log-level",
        default="info",
        choices=("debug", "info", "warning", "error"),
        help="daemons' process log level",
    )
    run.set_defaults(func=run_sim)


def run_sim(args: argparse.Namespace) -> int:
    import shlex

    from swarmpilot.config import load_mission
    from swarmpilot.evaluation.rundir import default_out_dir, prepare_out_dir
    from swarmpilot.gcs.simrun import SimRun, SimRunOptions

    mission = load_mission(args.mission)  # one-line ConfigError before anything starts
    cands = tuple(c.strip() for c in args.candidates.split(",") if c.strip())
    opt = SimRunOptions(
        first_instance=args.first_instance,
        zenoh_port=args.zenoh_port,
        swarm=args.swarm,
        candidates=cands,
        max_flight_s=args.max_time,
        startup_timeout_s=args.startup_timeout,
        kill_leader_after_s=args.kill_leader_after,
        **({} if args.camera_rate is None else {"camera_rate_hz": args.camera_rate}),
        daemon_cmd=tuple(shlex.split(args.daemon_cmd)) if args.daemon_cmd else None,
        sitl_args=tuple(args.sitl_arg),
        plots=not args.no_plots,
        log_level=args.log_level,
    )
    out = Path(args.out) if args.out else default_out_dir(mission.name)
    tty = sys.stderr.isatty()

    def progress(line: str) -> None:
        if tty:
            print(f"\r\x1b[K{line[:200]}", end="", file=sys.stderr, flush=True)

    def say(msg: str) -> None:
        print(("\r\x1b[K" if tty else "") + f"sim run: {msg}", file=sys.stderr, flush=True)

    run = SimRun(args.mission, out, opt, say=say, progress=None if args.quiet else progress)  # validates
    prepare_out_dir(out)
    res = run.run()
    if tty:
        print(file=sys.stderr)
    s = res.summary
    fe = s["formation_error_m"]
    print(
        f"{mission.name}: {s['exit_status']}  flight {s['flight_time_s']} s  maneuvers {s['maneuvers']}  "
        f"min obstacle {s['min_obstacle_distance_m']} m  "
        f"min inter-vehicle {s['min_inter_vehicle_distance_m']} m  "
        f"formation error mean/max {fe['mean']}/{fe['max']} m  "
        f"leader changes {s.get('leader_changes')}  -> {out}"
    )
    return 0 if s["reached_target"] else 1
