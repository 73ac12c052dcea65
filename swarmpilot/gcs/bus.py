"""The ground station's Zenoh options (swarm, config, endpoints) shared by every networked command."""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

from swarmpilot.errors import InputError

ENV_SWARM = "SWARMPILOT_SWARM"
ENV_CONNECT = "SWARMPILOT_CONNECT"  # comma-separated endpoints, e.g. tcp/127.0.0.1:17447
GCS_NODE_ID = "gcs"


def add_bus_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("swarm bus (Zenoh)")
    g.add_argument(
        "--swarm",
        default=None,
        metavar="NAME",
        help=f"swarm name, the key prefix swarmpilot/NAME/ (default ${ENV_SWARM} or 'default')",
    )
    g.add_argument(
        "--zenoh",
        default=None,
        metavar="FILE",
        help="Zenoh config: a json5 file or a shipped name (peer, router-client, tls); default peer",
    )
    g.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help=f"also connect to this endpoint, e.g. tcp/127.0.0.1:17447 (repeatable; default "
        f"${ENV_CONNECT}); turns multicast scouting off unless --multicast",
    )
    g.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="listen on this endpoint instead of the config's (repeatable)",
    )
    g.add_argument("--multicast", action="store_true", help="keep multicast scouting on with --connect")
    g.add_argument(
        "--node-id",
        default=GCS_NODE_ID,
        metavar="ID",
        help=f"this ground station's node id on the bus (default {GCS_NODE_ID})",
    )


def _endpoints(values: list[str]) -> list[str]:
    out = []
    for v in values:
        for e in str(v).split(","):
            e = e.strip()
            if not e:
                continue
            if "/" not in e:
                raise InputError(f"endpoint {e!r}: expected PROTO/HOST:PORT, e.g. tcp/127.0.0.1:17447")
            out.append(e)
    return out


def comms_config_from_args(args: argparse.Namespace, query_timeout_s: float = 2.0) -> Any:
    from swarmpilot.comms.session import CommsConfig

    connect = _endpoints(args.connect or [os.environ.get(ENV_CONNECT, "")])
    listen = _endpoints(args.listen)
    overrides: dict[str, Any] = {}
    if connect:
        overrides["connect/endpoints"] = connect
        if not args.multicast:
            overrides["scouting/multicast/enabled"] = False
        if not listen:
            listen = ["tcp/127.0.0.1:0"]  # reachable by the peers we connect to, on this host only
    if listen:
        overrides["listen/endpoints"] = listen
    swarm = args.swarm or os.environ.get(ENV_SWARM) or "default"
    return CommsConfig(
        swarm=swarm, zenoh_config=args.zenoh, zenoh_overrides=overrides, query_timeout_s=query_timeout_s
    )


def open_session(args: argparse.Namespace, settle_s: float = 0.3, query_timeout_s: float = 2.0) -> Any:
    """An open SwarmSession for this command. settle_s: time for the peers' declarations to reach us
    (a query sent at once may miss queryables we have not heard of yet)."""
    from swarmpilot.comms.session import SwarmSession

    try:
        s = SwarmSession(comms_config_from_args(args, query_timeout_s), args.node_id).open()
    except InputError:
        raise
    except Exception as exc:  # zenoh.ZError: bad endpoint, port in use, ...
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"cannot open the Zenoh session: {text}") from None
    if settle_s > 0:
        time.sleep(settle_s)
    return s


def parse_vehicle(text: str | None) -> str:
    """--vehicle ID as a command target ('all' when absent)."""
    from swarmpilot.comms.keys import ALL_TARGET, check_vehicle_id

    if text is None or text == ALL_TARGET:
        return ALL_TARGET
    if not str(text).isdigit():
        raise InputError(f"--vehicle: expected a vehicle id (1..65535) or 'all', got {text!r}")
    return str(check_vehicle_id(int(text)))
