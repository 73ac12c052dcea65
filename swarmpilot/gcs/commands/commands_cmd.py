"""`swarmpilot hold|land|abort [--vehicle ID]`: acknowledged commands over Zenoh (query/reply)."""

from __future__ import annotations

import argparse
import time

from swarmpilot.gcs.bus import add_bus_arguments, open_session, parse_vehicle

_HELP = {
    "hold": "command vehicles to hold position",
    "land": "command vehicles to land where they are",
    "abort": "abort the mission: land at once, from any airborne state",
}


def register(sub: argparse._SubParsersAction) -> None:
    for kind, text in _HELP.items():
        if kind in sub.choices:  # cli.py already put a placeholder for a command listed before the chosen one
            continue
        p = sub.add_parser(
            kind,
            help=text,
            description=f"{text[0].upper()}{text[1:]}. Sent as a Zenoh query on "
            "cmd/<ID or all>; each vehicle answers an acknowledgement (accepted, or rejected "
            "with the reason). Exit 0 when every targeted vehicle accepted, 1 when one rejected "
            "or did not answer, 2 on bad input.",
        )
        p.add_argument("--vehicle", default=None, metavar="ID", help="one vehicle (default: all)")
        p.add_argument("--timeout", type=float, default=2.0, metavar="SEC", help="wait for acks (default 2)")
        add_bus_arguments(p)
        p.set_defaults(func=run, kind=kind)


def run(args: argparse.Namespace) -> int:
    from swarmpilot.errors import InputError

    target = parse_vehicle(args.vehicle)
    if not 0.05 <= args.timeout <= 60.0:
        raise InputError(f"--timeout: must be in [0.05, 60] s, got {args.timeout:g}")
    with open_session(args) as s:
        acks, missing = send_and_report(s, args.kind, target, args.timeout)
    return 0 if acks and not missing and all(a.accepted for a in acks) else 1


def send_and_report(session, kind: str, target: str, timeout_s: float, quiet: bool = False):
    """Send one command; print one line per ack and per alive vehicle that did not answer.
    Returns (acks, ids of alive targeted vehicles without an ack)."""
    from swarmpilot.comms.session import Membership

    members = Membership().attach(session)
    time.sleep(0.1)  # liveliness history arrives at once; just let the callbacks run
    acks = session.send_command(kind, target, timeout_s=timeout_s)
    answered = {a.vehicle_id for a in acks}
    expected = set(members.vehicles()) if target == "all" else {int(target)}
    missing = sorted(expected - answered)
    if not quiet:
        for a in acks:
            why = f": {a.reason}" if a.reason else ""
            print(f"vehicle {a.vehicle_id}: {kind} {a.result}{why} (state {a.lifecycle})")
        for vid in missing:
            alive = vid in members.vehicles()
            print(
                f"vehicle {vid}: {kind} not acknowledged within {timeout_s:g} s"
                f"{'' if alive else ' (not on the bus)'}"
            )
        if not acks and not missing:
            print(f"{kind}: no vehicle on the bus answered")
    return acks, missing
