"""`swarmpilot map list|add|remove`: the swarm's shared obstacle map over Zenoh (map/obstacle/<id>)."""

from __future__ import annotations

import argparse
import json
import math
import time

from swarmpilot.gcs.bus import add_bus_arguments, open_session


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "map",
        help="list, add or remove obstacles of the shared map",
        description="The shared map: every planner and daemon keeps a replica (puts and "
        "deletes on map/obstacle/<id>) and answers map/** queries, so these commands work "
        "with any node alive.",
    )
    msub = p.add_subparsers(dest="map_command", metavar="SUBCOMMAND", required=True)
    ls = msub.add_parser("list", help="the map as the swarm's nodes serve it (merged snapshot)")
    ls.add_argument("--json", action="store_true", help="print JSON")
    ls.add_argument("--timeout", type=float, default=2.0, metavar="SEC", help="query timeout (default 2)")
    add_bus_arguments(ls)
    ls.set_defaults(func=run_list)
    add = msub.add_parser(
        "add",
        help="add (or replace) an obstacle",
        description="Add or replace obstacle ID: an axis-aligned box (--box) or the convex "
        "hull of vertices (--vertices), map frame, metres. Exit 0 once a node serving the "
        "map has it, 1 if none confirmed within --timeout.",
    )
    add.add_argument("id", metavar="ID", help="obstacle id ([A-Za-z0-9_.+-], up to 64)")
    shape = add.add_mutually_exclusive_group(required=True)
    shape.add_argument("--box", nargs=2, metavar=("MIN", "MAX"), help="corners X,Y,Z X,Y,Z")
    shape.add_argument("--vertices", metavar="X,Y,Z;X,Y,Z;...", help="at least 4 vertices")
    add.add_argument("--timeout", type=float, default=2.0, metavar="SEC", help="confirmation timeout")
    add_bus_arguments(add)
    add.set_defaults(func=run_add)
    rm = msub.add_parser("remove", help="remove an obstacle (a tombstone: later re-adds win)")
    rm.add_argument("id", metavar="ID")
    rm.add_argument("--timeout", type=float, default=2.0, metavar="SEC", help="confirmation timeout")
    add_bus_arguments(rm)
    rm.set_defaults(func=run_remove)


def _vec3(text: str, what: str) -> tuple[float, float, float]:
    from swarmpilot.errors import InputError

    try:
        v = tuple(float(x) for x in text.split(","))
    except ValueError:
        raise InputError(f"{what}: expected X,Y,Z numbers, got {text!r}") from None
    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise InputError(f"{what}: expected 3 finite numbers X,Y,Z, got {text!r}")
    return v  # type: ignore[return-value]


def obstacle_from_args(args: argparse.Namespace, origin: str, t_s: float):
    """The Obstacle message of `map add` (validated: one-line InputError)."""
    from swarmpilot.comms.messages import Obstacle

    if args.box:
        return Obstacle(
            id=args.id,
            source="operator",
            origin=origin,
            t_s=t_s,
            box_min_m=_vec3(args.box[0], "--box MIN"),
            box_max_m=_vec3(args.box[1], "--box MAX"),
        )
    verts = tuple(_vec3(v, "--vertices") for v in args.vertices.split(";") if v.strip())
    return Obstacle(id=args.id, source="operator", origin=origin, t_s=t_s, vertices_m=verts)


def _describe(ob) -> str:
    if ob.box_min_m is not None:
        lo = ", ".join(f"{x:g}" for x in ob.box_min_m)
        hi = ", ".join(f"{x:g}" for x in ob.box_max_m)
        return f"box [{lo}] .. [{hi}]"
    return f"polyhedron, {len(ob.vertices_m)} vertices"


def run_list(args: argparse.Namespace) -> int:
    with open_session(args, query_timeout_s=args.timeout) as s:
        store = s.fetch_map(args.timeout)
    obstacles = store.obstacles()
    if args.json:
        print(
            json.dumps(
                [
                    {
                        "id": o.id,
                        "source": o.source,
                        "origin": o.origin,
                        "t_s": o.t_s,
                        "box_min_m": o.box_min_m,
                        "box_max_m": o.box_max_m,
                        "vertices_m": o.vertices_m,
                    }
                    for o in obstacles
                ],
                indent=1,
            )
        )
        return 0
    if not obstacles:
        print("map: no obstacles (or no node serving the map)")
    for o in obstacles:
        print(f"{o.id:<20} {o.source:<9} from {o.origin:<8} {_describe(o)}")
    return 0


def _confirm(s, pred, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return False
        if pred(s.fetch_map(min(left, 0.5) + 0.05)):
            return True
        time.sleep(0.1)


def run_add(args: argparse.Namespace) -> int:
    with open_session(args) as s:
        ob = obstacle_from_args(args, s.node_id, s.clock())
        s.put_obstacle(ob)
        ok = _confirm(
            s, lambda m: any(o.id == ob.id and o.t_s >= ob.t_s for o in m.obstacles()), args.timeout
        )
    print(
        f"map add {ob.id}: {_describe(ob)}: "
        + (
            "stored by the swarm"
            if ok
            else f"not confirmed by any node serving the map within {args.timeout:g} s"
        )
    )
    return 0 if ok else 1


def run_remove(args: argparse.Namespace) -> int:
    from swarmpilot.comms.keys import check_chunk

    check_chunk(args.id, "obstacle id")
    with open_session(args) as s:
        before = s.fetch_map(args.timeout)
        if args.id not in {o.id for o in before.obstacles()}:
            print(f"map remove {args.id}: no such obstacle on the map")
            return 1
        rem = s.delete_obstacle(args.id)
        ok = _confirm(
            s,
            lambda m: (
                args.id not in {o.id for o in m.obstacles()}
                and any(r.id == args.id and r.t_s >= rem.t_s for r in m.snapshot()[1])
            ),
            args.timeout,
        )
    print(f"map remove {args.id}: " + ("removed" if ok else f"not confirmed within {args.timeout:g} s"))
    return 0 if ok else 1
