"""The swarm's Zenoh session: typed publishers/subscribers, map replica and snapshot, commands, liveliness.

Quality of service per stream (Zenoh 1.x):
- VehicleState: CongestionControl.DROP, express, priority DATA_HIGH (a newer state replaces a
  late one; never block the daemon's loop on a slow peer).
- LeaderTrajectory: BLOCK, express, INTERACTIVE_HIGH (every replan must arrive, at once).
- Map, mission: BLOCK, DATA (reliable, not latency critical).
- Commands: a query with QueryTarget.ALL and no consolidation, priority REAL_TIME; each vehicle
  replies one CommandAck (query/reply: the ack is correlated by Zenoh, the caller sees who
  answered and who timed out). A repeated request_id returns the first ack without re-executing.
Callbacks run on Zenoh's threads: keep them short. Exceptions in them are counted (handler_error)
and logged, never propagated. Always close() (or use `with`): a process with callback subscribers
on an unclosed session hangs at exit.
"""

from __future__ import annotations

import logging
import threading
import time
import uuid
from collections import OrderedDict
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from swarmpilot.comms.codec import (
    DEFAULT_MAX_BYTES,
    HANDLER_ERROR,
    KEY_MISMATCH,
    Decoder,
    DropCounters,
    encode,
)
from swarmpilot.comms.election import Candidate
from swarmpilot.comms.keys import ALL_TARGET, Keys, ParsedKey, check_chunk
from swarmpilot.comms.mapstore import MapStore
from swarmpilot.comms.messages import (
    Command,
    CommandAck,
    EpochReport,
    LeaderTrajectory,
    Mission,
    Obstacle,
    ObstacleRemoval,
    VehicleState,
    _Msg,
)
from swarmpilot.comms.zconfig import load_zenoh_config
from swarmpilot.errors import InputError

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CommsConfig:
    """swarm: the <swarm> key chunk; zenoh_config: a file or shipped name (peer, router-client,
    zenohd, tls), None = peer; zenoh_overrides: Zenoh config path -> value; roster: node ids
    allowed to send (vehicle ids as text, planner and ground-station ids), None = anyone;
    max_bytes: payload limit for states and trajectories; query_timeout_s: commands and snapshots."""

    swarm: str = "default"
    zenoh_config: str | None = None
    zenoh_overrides: Mapping[str, Any] = field(default_factory=dict)
    roster: frozenset[str] | None = None
    max_bytes: int = DEFAULT_MAX_BYTES
    query_timeout_s: float = 1.0

    def __post_init__(self) -> None:
        check_chunk(self.swarm, "swarm name")
        if self.roster is not None:
            object.__setattr__(self, "roster", frozenset(self.roster))
            for nid in self.roster:
                check_chunk(nid, "roster entry")
        if not 256 <= self.max_bytes <= 64 * 1024 * 1024:
            raise InputError(f"max_bytes: must be in [256, 67108864], got {self.max_bytes!r}")
        if not 0.01 <= self.query_timeout_s <= 60.0:
            raise InputError(f"query_timeout_s: must be in [0.01, 60], got {self.query_timeout_s!r}")


class Subscription:
    """A declared subscriber/queryable/token; undeclared by close() or by the session's close()."""

    def __init__(self, session: SwarmSession, entity: Any) -> None:
        self._session = session
        self._entity = entity

    def close(self) -> None:
        self._session._undeclare(self._entity)


class SwarmSession:
    """One node's connection to the swarm. The constructor does no I/O; open()/close() or `with`."""

    def __init__(self, config: CommsConfig, node_id: str,
                 clock: Callable[[], float] = time.time) -> None:
        self.config = config
        self.node_id = check_chunk(node_id, "node id")
        self.keys = Keys(config.swarm)
        self.clock = clock  # wall clock: the time base of every t_s we stamp
        self.counters = DropCounters()
        self._z: Any = None
        self._lock = threading.Lock()
        self._entities: list[Any] = []
        self._publishers: dict[str, Any] = {}
        self._acks: OrderedDict[str, CommandAck] = OrderedDict()

    # lifecycle ------------------------------------------------------------------------------------
    def open(self) -> SwarmSession:
        import zenoh

        if self._z is not None:
            return self
        conf = load_zenoh_config(self.config.zenoh_config, self.config.zenoh_overrides)
        self._z = zenoh.open(conf)
        return self

    def close(self) -> None:
        """Undeclare everything (tokens first, so peers see us leave), then close the session."""
        z, self._z = self._z, None
        if z is None:
            return
        with self._lock:
            entities, self._entities = self._entities[::-1], []
            pubs, self._publishers = list(self._publishers.values()), {}
        for e in entities + pubs:
            try:
                e.undeclare()
            except Exception:  # already undeclared or session closing: nothing left to release
                pass
        try:
            z.close()
        except Exception as exc:
            log.warning("zenoh session close failed: %s", exc)

    def __enter__(self) -> SwarmSession:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def is_open(self) -> bool:
        return self._z is not None

    @property
    def zenoh(self) -> Any:
        if self._z is None:
            raise InputError("swarm session is not open (call open() first)")
        return self._z

    def _keep(self, entity: Any) -> Subscription:
        with self._lock:
            self._entities.append(entity)
        return Subscription(self, entity)

    def _undeclare(self, entity: Any) -> None:
        with self._lock:
            if entity not in self._entities:
                return
            self._entities.remove(entity)
        try:
            entity.undeclare()
        except Exception:
            pass

    def decoder(self, cls: type[_Msg], roster: bool = True) -> Decoder:
        max_bytes = None if cls in (Mission, Obstacle) else self.config.max_bytes
        return Decoder(cls, self.counters, max_bytes=max_bytes,
                       roster=self.config.roster if roster else None)

    def hlc_now(self) -> Any:
        """A Zenoh HLC timestamp (for ordering/logging; control uses wall-clock t_s)."""
        return self.zenoh.new_timestamp()

    # publishing -----------------------------------------------------------------------------------
    def _publisher(self, key: str, kind: str) -> Any:
        import zenoh

        pub = self._publishers.get(key)
        if pub is None:
            cc, prio, express = {
                "state": (zenoh.CongestionControl.DROP, zenoh.Priority.DATA_HIGH, True),
                "trajectory": (zenoh.CongestionControl.BLOCK, zenoh.Priority.INTERACTIVE_HIGH, True),
                "data": (zenoh.CongestionControl.BLOCK, zenoh.Priority.DATA, False),
            }[kind]
            pub = self.zenoh.declare_publisher(key, congestion_control=cc, priority=prio, express=express)
            with self._lock:
                self._publishers[key] = pub
        return pub

    def publish_state(self, state: VehicleState) -> None:
        self._publisher(self.keys.vehicle_state(state.id), "state").put(encode(state))

    def publish_trajectory(self, traj: LeaderTrajectory) -> None:
        self._publisher(self.keys.leader_trajectory(), "trajectory").put(encode(traj))

    def publish_mission(self, mission: Mission) -> None:
        self._publisher(self.keys.mission(), "data").put(encode(mission))

    def put_obstacle(self, ob: Obstacle) -> None:
        self._publisher(self.keys.obstacle(ob.id), "data").put(encode(ob))

    def delete_obstacle(self, oid: str, t_s: float | None = None) -> ObstacleRemoval:
        import zenoh

        rem = ObstacleRemoval(id=oid, origin=self.node_id, t_s=self.clock() if t_s is None else t_s)
        self.zenoh.delete(self.keys.obstacle(oid), attachment=encode(rem),
                          congestion_control=zenoh.CongestionControl.BLOCK)
        return rem

    # subscribing ----------------------------------------------------------------------------------
    def _guarded(self, kind: str, cb: Callable[..., object], *args: Any) -> None:
        try:
            cb(*args)
        except Exception:
            self.counters.drop(kind, HANDLER_ERROR)
            log.exception("handler for %s raised", kind)

    def _subscribe(self, key: str, cls: type[_Msg], cb: Callable[[Any], None],
                   check: Callable[[str, Any], bool] | None = None) -> Subscription:
        dec = self.decoder(cls)

        def on_sample(sample: Any) -> None:
            k = str(sample.key_expr)
            msg = dec.decode(sample.payload.to_bytes(),
                             None if check is None else (lambda m: check(k, m)))
            if msg is not None:
                self._guarded(cls.KIND, cb, msg)

        return self._keep(self.zenoh.declare_subscriber(key, on_sample))

    def subscribe_states(self, cb: Callable[[VehicleState], None]) -> Subscription:
        def same_vehicle(key: str, m: VehicleState) -> bool:
            p = self.keys.parse(key)
            return p is not None and p.vehicle_id == m.id

        return self._subscribe(self.keys.vehicle_states(), VehicleState, cb, same_vehicle)

    def subscribe_trajectory(self, cb: Callable[[LeaderTrajectory], None]) -> Subscription:
        return self._subscribe(self.keys.leader_trajectory(), LeaderTrajectory, cb)

    def subscribe_mission(self, cb: Callable[[Mission], None]) -> Subscription:
        return self._subscribe(self.keys.mission(), Mission, cb)

    def subscribe_map(self, on_put: Callable[[Obstacle], object],
                      on_remove: Callable[[ObstacleRemoval], object]) -> Subscription:

        put_dec, rem_dec = self.decoder(Obstacle), self.decoder(ObstacleRemoval)

        def on_sample(sample: Any) -> None:
            item = self._decode_map_sample(sample, put_dec, rem_dec)
            if isinstance(item, Obstacle):
                self._guarded(Obstacle.KIND, on_put, item)
            elif isinstance(item, ObstacleRemoval):
                self._guarded(ObstacleRemoval.KIND, on_remove, item)

        return self._keep(self.zenoh.declare_subscriber(self.keys.obstacles(), on_sample))

    def _decode_map_sample(self, sample: Any, put_dec: Decoder,
                           rem_dec: Decoder) -> Obstacle | ObstacleRemoval | None:
        """A map PUT carries an Obstacle; a DELETE an ObstacleRemoval attachment; key and body agree."""
        import zenoh

        p = self.keys.parse(str(sample.key_expr))
        oid = p.obstacle_id if p is not None and p.kind == "obstacle" else None
        if oid is None:
            self.counters.drop(Obstacle.KIND, KEY_MISMATCH)
            return None
        if sample.kind == zenoh.SampleKind.DELETE:
            att = sample.attachment
            return rem_dec.decode(att.to_bytes() if att is not None else b"", lambda m: m.id == oid)
        return put_dec.decode(sample.payload.to_bytes(), lambda m: m.id == oid)

    # map replica and snapshot ---------------------------------------------------------------------
    def serve_map(self, store: MapStore) -> Subscription:
        """Answer map/** queries from `store` (obstacles as puts, removals as deletes)."""
        import zenoh

        def on_query(query: Any) -> None:
            try:
                asked = zenoh.KeyExpr(str(query.key_expr))
                obstacles, tombstones = store.snapshot()
                for ob in obstacles:
                    k = self.keys.obstacle(ob.id)
                    if asked.intersects(zenoh.KeyExpr(k)):
                        query.reply(k, encode(ob))
                for rem in tombstones:
                    k = self.keys.obstacle(rem.id)
                    if asked.intersects(zenoh.KeyExpr(k)):
                        query.reply_del(k, attachment=encode(rem))
            except Exception:
                self.counters.drop(Obstacle.KIND, HANDLER_ERROR)
                log.exception("map query failed")
            finally:
                query.drop()

        return self._keep(self.zenoh.declare_queryable(self.keys.map_all(), on_query))

    def fetch_map(self, timeout_s: float | None = None) -> MapStore:
        """A snapshot of the map from every node serving it, merged (newest t_s wins)."""
        import zenoh

        out = MapStore()
        put_dec, rem_dec = self.decoder(Obstacle), self.decoder(ObstacleRemoval)
        replies = self.zenoh.get(self.keys.map_all(), target=zenoh.QueryTarget.ALL,
                                 consolidation=zenoh.QueryConsolidation(zenoh.ConsolidationMode.NONE),
                                 timeout=timeout_s or self.config.query_timeout_s)
        for reply in replies:
            if reply.ok is None:
                continue
            item = self._decode_map_sample(reply.ok, put_dec, rem_dec)
            if isinstance(item, Obstacle):
                out.put(item)
            elif isinstance(item, ObstacleRemoval):
                out.remove(item)
        return out

    def join_map(self, store: MapStore | None = None, serve: bool = True,
                 timeout_s: float | None = None) -> MapStore:
        """Keep `store` in sync: subscribe first, then merge a snapshot (late joiner), then serve it."""
        store = store if store is not None else MapStore()
        self.subscribe_map(store.put, store.remove)
        store.merge(self.fetch_map(timeout_s))
        if serve:
            self.serve_map(store)
        return store

    # mission snapshot -----------------------------------------------------------------------------
    def serve_mission(self, get: Callable[[], Mission | None]) -> Subscription:
        """Answer `mission` queries with get() (the ground station and the planner hold it)."""

        def on_query(query: Any) -> None:
            try:
                m = get()
                if m is not None:
                    query.reply(self.keys.mission(), encode(m))
            except Exception:
                self.counters.drop(Mission.KIND, HANDLER_ERROR)
                log.exception("mission query failed")
            finally:
                query.drop()

        return self._keep(self.zenoh.declare_queryable(self.keys.mission(), on_query))

    def fetch_mission(self, timeout_s: float | None = None) -> Mission | None:
        """The newest mission any node serves, or None."""
        import zenoh

        dec = self.decoder(Mission)
        best: Mission | None = None
        for reply in self.zenoh.get(self.keys.mission(), target=zenoh.QueryTarget.ALL,
                                    consolidation=zenoh.QueryConsolidation(zenoh.ConsolidationMode.NONE),
                                    timeout=timeout_s or self.config.query_timeout_s):
            if reply.ok is not None:
                m = dec.decode(reply.ok.payload.to_bytes())
                if m is not None and (best is None or m.t_s > best.t_s):
                    best = m
        return best

    # commands -------------------------------------------------------------------------------------
    def send_command(self, kind: str, target: int | str = ALL_TARGET,
                     timeout_s: float | None = None, request_id: str | None = None) -> list[CommandAck]:
        """Send a command and collect the acks that arrive before the timeout (one per vehicle)."""
        import zenoh

        cmd = Command(kind=kind, target=str(target), request_id=request_id or uuid.uuid4().hex,  # type: ignore[arg-type]
                      issuer=self.node_id, t_s=self.clock())
        dec = self.decoder(CommandAck)
        acks: dict[int, CommandAck] = {}
        for reply in self.zenoh.get(self.keys.cmd(cmd.target), payload=encode(cmd),
                                    target=zenoh.QueryTarget.ALL,
                                    consolidation=zenoh.QueryConsolidation(zenoh.ConsolidationMode.NONE),
                                    priority=zenoh.Priority.REAL_TIME,
                                    congestion_control=zenoh.CongestionControl.BLOCK,
                                    timeout=timeout_s or self.config.query_timeout_s):
            if reply.ok is None:
                continue
            ack = dec.decode(reply.ok.payload.to_bytes(), lambda a: a.request_id == cmd.request_id)
            if ack is not None:
                acks[ack.vehicle_id] = ack
        return [acks[v] for v in sorted(acks)]

    def serve_commands(self, vehicle_id: int, handler: Callable[[Command], CommandAck]) -> list[Subscription]:
        """Answer commands for this vehicle and for all. handler must not block for long (it runs on
        a Zenoh thread): accept/reject at once and execute in the daemon's own loop."""
        dec = self.decoder(Command)
        mine = str(vehicle_id)

        def on_query(query: Any) -> None:
            try:
                payload = query.payload
                cmd = dec.decode(payload.to_bytes() if payload is not None else b"",
                                 lambda c: c.target in (mine, ALL_TARGET))
                if cmd is None:
                    return
                with self._lock:
                    ack = self._acks.get(cmd.request_id)
                if ack is None:
                    try:
                        ack = handler(cmd)
                    except Exception as exc:
                        self.counters.drop(Command.KIND, HANDLER_ERROR)
                        log.exception("command handler raised")
                        ack = CommandAck(request_id=cmd.request_id, vehicle_id=vehicle_id, result="error",
                                         reason=f"handler raised {type(exc).__name__}"[:200],
                                         lifecycle="fault", t_s=self.clock())
                    with self._lock:
                        self._acks[cmd.request_id] = ack
                        while len(self._acks) > 256:
                            self._acks.popitem(last=False)
                query.reply(str(query.key_expr), encode(ack))
            except Exception:
                self.counters.drop(Command.KIND, HANDLER_ERROR)
                log.exception("command query failed")
            finally:
                query.drop()

        return [self._keep(self.zenoh.declare_queryable(self.keys.cmd(vehicle_id), on_query)),
                self._keep(self.zenoh.declare_queryable(self.keys.cmd(ALL_TARGET), on_query))]

    # election epochs ------------------------------------------------------------------------------
    def serve_epoch(self, get: Callable[[], EpochReport]) -> Subscription:
        """Answer election/epoch/<node> queries with get() (what this node knows of the terms)."""
        key = self.keys.election_epoch(self.node_id)

        def on_query(query: Any) -> None:
            try:
                query.reply(key, encode(get()))
            except Exception:
                self.counters.drop(EpochReport.KIND, HANDLER_ERROR)
                log.exception("epoch query failed")
            finally:
                query.drop()

        return self._keep(self.zenoh.declare_queryable(key, on_query))

    def fetch_epochs(self, timeout_s: float = 0.3) -> list[EpochReport]:
        """Every reachable node's EpochReport (ours included); returns when all replied or on timeout."""
        import zenoh

        dec = self.decoder(EpochReport)
        out = []
        for reply in self.zenoh.get(self.keys.election_epochs(), target=zenoh.QueryTarget.ALL,
                                    consolidation=zenoh.QueryConsolidation(zenoh.ConsolidationMode.NONE),
                                    priority=zenoh.Priority.REAL_TIME, timeout=timeout_s):
            if reply.ok is None:
                continue
            k = str(reply.ok.key_expr)
            def same_node(m: Any, k: str = k) -> bool:
                return self.keys.election_epoch(m.node) == k

            rep = dec.decode(reply.ok.payload.to_bytes(), same_node)
            if rep is not None:
                out.append(rep)
        return out

    # liveliness -----------------------------------------------------------------------------------
    def declare_vehicle_alive(self, vehicle_id: int) -> Subscription:
        """Membership token; the session keeps the reference (a collected token is undeclared)."""
        return self._keep(self.zenoh.liveliness().declare_token(self.keys.alive_vehicle(vehicle_id)))

    def declare_planner_alive(self, cand: Candidate) -> Subscription:
        return self._keep(self.zenoh.liveliness().declare_token(
            self.keys.alive_planner(cand.id, cand.priority)))

    def declare_planner_ready(self, node_id: str, mission: str) -> Subscription:
        """This planner can plan `mission` now (its solver is built): close() when it no longer can."""
        return self._keep(self.zenoh.liveliness().declare_token(self.keys.alive_ready(node_id, mission)))

    def watch_ready(self, cb: Callable[[str, str, bool], None]) -> Subscription:
        """cb(planner id, mission key chunk, ready) for alive/ready tokens, now and on every change."""
        return self._watch_tokens(self.keys.alive_readies(), lambda p: (p.node_id, p.mission)
                                  if p.kind == "alive_ready" and p.node_id and p.mission else None, cb)

    def watch_vehicles(self, cb: Callable[[int, bool], None]) -> Subscription:
        """cb(vehicle_id, alive) for every token present now (history) and every change."""
        return self._watch_tokens(self.keys.alive_vehicles(), lambda p: (p.vehicle_id,)
                                  if p.kind == "alive_vehicle" and p.vehicle_id is not None else None, cb)

    def watch_planners(self, cb: Callable[[Candidate, bool], None]) -> Subscription:
        """cb(candidate, alive) for planner tokens (alive/planner/<id>/<priority>)."""
        return self._watch_tokens(self.keys.alive_planners(), lambda p: (Candidate(p.priority, p.node_id),)
                                  if p.kind == "alive_planner" and p.node_id is not None
                                  and p.priority is not None else None, cb)

    def _watch_tokens(self, key_expr: str, args_of: Callable[[ParsedKey], tuple | None],
                      cb: Callable[..., None]) -> Subscription:
        """A liveliness subscriber (with history): cb(*args_of(parsed key), present); a token whose key
        does not parse into args is dropped and counted."""
        import zenoh

        def on_sample(sample: Any) -> None:
            p = self.keys.parse(str(sample.key_expr))
            args = None if p is None else args_of(p)
            if args is None:
                self.counters.drop("alive", KEY_MISMATCH)
                return
            self._guarded("alive", cb, *args, sample.kind == zenoh.SampleKind.PUT)

        return self._keep(self.zenoh.liveliness().declare_subscriber(key_expr, on_sample, history=True))


class Membership:
    """Who is alive, from liveliness: vehicles and planner candidates (thread-safe)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._vehicles: set[int] = set()
        self._planners: dict[str, Candidate] = {}
        self._ready: set[tuple[str, str]] = set()  # (planner id, mission key chunk)

    def attach(self, session: SwarmSession) -> Membership:
        session.watch_vehicles(self.on_vehicle)
        session.watch_planners(self.on_planner)
        session.watch_ready(self.on_ready)
        return self

    def on_ready(self, node_id: str, mission: str, ready: bool) -> None:
        with self._lock:
            (self._ready.add if ready else self._ready.discard)((node_id, mission))

    def ready_planners(self, mission: str) -> list[str]:
        """Alive planner candidates whose solver for this mission (its name) is built."""
        from swarmpilot.comms.keys import mission_chunk

        chunk = mission_chunk(mission)
        with self._lock:
            return sorted(n for n, m in self._ready if m == chunk and n in self._planners)

    def on_vehicle(self, vid: int, alive: bool) -> None:
        with self._lock:
            (self._vehicles.add if alive else self._vehicles.discard)(vid)

    def on_planner(self, cand: Candidate, alive: bool) -> None:
        with self._lock:
            if alive:
                self._planners[cand.id] = cand
            else:
                self._planners.pop(cand.id, None)

    def vehicles(self) -> list[int]:
        with self._lock:
            return sorted(self._vehicles)

    def planners(self) -> list[Candidate]:
        with self._lock:
            return sorted(self._planners.values())
