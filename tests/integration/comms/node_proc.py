"""A swarm node in its own process for the Zenoh integration tests (and bench/comms_latency.py).

Usage: python node_proc.py ROLE JSON_ARGS. Prints one JSON object per line on stdout ({"ev": ...});
stops cleanly (closing its session) on SIGTERM or when stdin closes.
Roles: vehicle, candidate, mapper, late_joiner, junk, echo_pub, daemon_stub (a vehicle that follows the
daemon's lifecycle rules of docs/daemon.md without any autopilot, for the ground-station tests).
"""

from __future__ import annotations

import json
import signal
import struct
import sys
import threading
import time

import zenoh

from swarmpilot.comms.codec import encode
from swarmpilot.comms.election import Candidate, ElectionParams, ElectionView
from swarmpilot.comms.election_node import ElectionNode, TrajectoryFollower
from swarmpilot.comms.messages import (
    CommandAck,
    LeaderTrajectory,
    Obstacle,
    SegmentMsg,
    ShapeMsg,
    SlotMsg,
    VehicleState,
)
from swarmpilot.comms.session import CommsConfig, SwarmSession
from swarmpilot.comms.zconfig import loopback_overrides

_out_lock = threading.Lock()
STOP = threading.Event()


def emit(ev: str, **kw: object) -> None:
    with _out_lock:
        sys.stdout.write(json.dumps({"ev": ev, "t": time.time(), **kw}) + "\n")
        sys.stdout.flush()


def state(vid: int, leader_id: str = "", epoch: int = 0, t: float | None = None) -> VehicleState:
    return VehicleState(id=vid, t_s=time.time() if t is None else t, pos_map_m=(1.0 * vid, 2.0, 1.5),
                        vel_map_m_s=(0.0, 0.0, 0.0), yaw_rad=0.0,
                        pos_cov_m2=((0.01, 0, 0), (0, 0.01, 0), (0, 0, 0.01)), lifecycle="ready",
                        mode="POSCTL", armed=False, battery_v=15.0, leader_id=leader_id, leader_epoch=epoch)


def trajectory(n_segments: int = 30, t0: float | None = None) -> LeaderTrajectory:
    shape = ShapeMsg(followers=tuple(SlotMsg(i, 0.5, 0.4 * (-1) ** i, 0.0) for i in range(1, 5)))
    return LeaderTrajectory(epoch=1, seq=0, planner_id="placeholder", planner_priority=0,
                            t0_s=time.time() if t0 is None else t0, start_pos_map_m=(1.0, 5.0, 1.5),
                            start_heading_rad=0.0, start_v_h_m_s=0.5, dt_s=0.2,
                            segments=tuple(SegmentMsg(0.2, 0.5, 0.0, 0.05) for _ in range(n_segments)),
                            shape=shape)


def session(args: dict) -> SwarmSession:
    roster = frozenset(args["roster"]) if args.get("roster") else None
    conf = CommsConfig(swarm=args.get("swarm", "itest"),
                       zenoh_overrides=loopback_overrides(args["listen"], args.get("connect", [])),
                       roster=roster)
    return SwarmSession(conf, args["node"])


def run_vehicle(s: SwarmSession, args: dict) -> None:
    vid = int(args["node"])

    def on_command(cmd):  # accept everything except "start" (no mission in these tests)
        ok = cmd.kind != "start"
        emit("command", kind=cmd.kind, request_id=cmd.request_id)
        return CommandAck(request_id=cmd.request_id, vehicle_id=vid, result="accepted" if ok else "rejected",
                          reason="" if ok else "no mission", lifecycle="ready", t_s=time.time())

    def on_traj(tr: LeaderTrajectory) -> None:
        emit("traj", epoch=tr.epoch, seq=tr.seq, planner=tr.planner_id, t0=tr.t0_s)

    follower = TrajectoryFollower(s, on_traj)
    follower.start()
    s.serve_commands(vid, on_command)
    s.join_map(timeout_s=0.3)
    s.declare_vehicle_alive(vid)
    emit("ready")
    period = 1.0 / float(args.get("rate_hz", 20.0))
    while not STOP.wait(period):
        s.publish_state(state(vid, follower.leader_id, follower.epoch))


def run_daemon_stub(s: SwarmSession, args: dict) -> None:
    """Lifecycle as docs/daemon.md: preflight -> ready; takeoff needs the mission; formation after a
    short climb; start in formation/hold; hold; land/abort -> landing -> landed."""
    vid = int(args["node"])
    lock = threading.Lock()
    st = {"lc": "preflight", "mission": None, "since": time.time(), "armed": False}
    climb_s = float(args.get("climb_s", 0.4))
    reject = set(args.get("reject", []))

    def set_lc(lc: str) -> None:
        st["lc"], st["since"] = lc, time.time()
        emit("lifecycle", state=lc)

    def on_mission(m) -> None:
        with lock:
            st["mission"] = m.name
        emit("mission", name=m.name, obstacles=len(m.obstacles))

    accepts = {"takeoff": ("ready", "landed"), "start": ("formation", "hold"),
               "hold": ("takeoff", "formation", "mission"),
               "land": ("takeoff", "formation", "mission", "hold"),
               "abort": ("takeoff", "formation", "mission", "hold", "landing")}

    def on_command(cmd):
        with lock:
            lc = st["lc"]
            ok, why = lc in accepts[cmd.kind], f"{cmd.kind} is not accepted in state {lc}"
            if ok and cmd.kind == "takeoff" and st["mission"] is None:
                ok, why = False, "no mission"
            if cmd.kind in reject:
                ok, why = False, "refused by test"
            if ok:
                set_lc({"takeoff": "takeoff", "start": "mission", "hold": "hold", "land": "landing",
                        "abort": "landing"}[cmd.kind])
                st["armed"] = st["armed"] or cmd.kind == "takeoff"
        emit("command", kind=cmd.kind, request_id=cmd.request_id, ok=ok)
        return CommandAck(request_id=cmd.request_id, vehicle_id=vid, result="accepted" if ok else "rejected",
                          reason="" if ok else why, lifecycle=lc, t_s=time.time())

    s.subscribe_mission(on_mission)
    s.serve_commands(vid, on_command)
    s.join_map(timeout_s=0.3)
    s.declare_vehicle_alive(vid)
    m = s.fetch_mission(0.3)
    if m is not None:
        on_mission(m)
    emit("ready")
    while not STOP.wait(0.1):
        with lock:
            age = time.time() - st["since"]
            if st["lc"] == "preflight" and age > float(args.get("preflight_s", 0.5)):
                set_lc("ready")
            elif st["lc"] == "takeoff" and age > climb_s:
                set_lc("formation")
            elif st["lc"] == "landing" and age > climb_s:
                set_lc("landed")
                st["armed"] = False
            lc, armed = st["lc"], st["armed"]
        z = 0.0 if lc in ("preflight", "ready", "landed") else 1.2
        s.publish_state(VehicleState(id=vid, t_s=time.time(), pos_map_m=(1.0 * vid, 2.0, z),
                                     vel_map_m_s=(0.0, 0.0, 0.0), yaw_rad=0.0,
                                     pos_cov_m2=((0.01, 0, 0), (0, 0.01, 0), (0, 0, 0.01)), lifecycle=lc,
                                     mode="OFFBOARD" if armed else "POSCTL", armed=armed, battery_v=15.1,
                                     battery_frac=0.8, formation_error_m=0.02 if lc == "mission" else None))


def run_candidate(s: SwarmSession, args: dict) -> None:
    me = Candidate(int(args["priority"]), args["node"])
    period = 1.0 / float(args.get("rate_hz", 10.0))
    wake = threading.Event()

    def on_change(view: ElectionView) -> None:
        emit("view", leader=view.leader.id if view.leader else None, epoch=view.epoch, is_self=view.is_self)
        if view.is_self:
            wake.set()  # publish at once on taking the lead

    node = ElectionNode(s, me, ElectionParams(settle_s=float(args.get("settle_s", 0.3))), on_change)
    node.start()
    ready_for: set[str] = set()

    def on_mission(m) -> None:  # no solver to build: ready for every mission at once
        if m.name not in ready_for:
            ready_for.add(m.name)
            s.declare_planner_ready(me.id, m.name)

    s.subscribe_mission(on_mission)
    emit("ready")
    try:
        while not STOP.is_set():
            wake.wait(period)
            wake.clear()
            if node.is_leader:
                out = node.publish(trajectory(t0=time.time()))
                if out is not None and out.seq == 0:
                    emit("published_first", epoch=out.epoch)
    finally:
        node.stop()


def run_mapper(s: SwarmSession, args: dict) -> None:
    store = s.join_map(timeout_s=0.3)
    t = time.time()
    for i in range(int(args.get("count", 3))):
        ob = Obstacle(id=f"ob{i}", source="sensed", origin=args["node"], t_s=t + i * 1e-3,
                      box_min_m=(i, 0, 0), box_max_m=(i + 0.5, 1, 1))
        store.put(ob)
        s.put_obstacle(ob)
    rem = s.delete_obstacle("ob0", t_s=t + 1.0)
    store.remove(rem)
    emit("ready", obstacles=[o.id for o in store.obstacles()])
    STOP.wait()


def run_late_joiner(s: SwarmSession, args: dict) -> None:
    store = s.join_map(serve=False, timeout_s=1.0)
    emit("ready", obstacles=[o.id for o in store.obstacles()])
    STOP.wait()


def run_junk(s: SwarmSession, args: dict) -> None:
    """Bad samples on real keys: each is a different drop reason at the receiver."""
    import msgspec

    k = s.keys
    z = s.zenoh
    good = state(1)
    bad = [
        (k.vehicle_state(1), b"\xc1not msgpack"),  # malformed
        (k.vehicle_state(1), msgspec.msgpack.encode(("vs", 99, good))),  # version
        (k.vehicle_state(2), encode(good)),  # key says 2, body says 1: key_mismatch
        (k.vehicle_state(9), encode(state(9))),  # 9 is not in the receiver's roster: unknown_sender
        (k.vehicle_state(1), encode(good) + b"\x00" * 70000),  # oversized
        (k.vehicle_state(1), msgspec.msgpack.encode(("vs", 1, [1, "x"]))),  # invalid
    ]
    for key, payload in bad:
        z.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
    s.publish_state(good)  # and one good sample last
    emit("ready", sent=len(bad) + 1)
    STOP.wait()


def run_echo_pub(s: SwarmSession, args: dict) -> None:
    """Latency bench: publish `count` messages of `kind` at `rate_hz`; the receiver timestamps them."""
    kind, count, rate = args["kind"], int(args["count"]), float(args["rate_hz"])
    time.sleep(float(args.get("warmup_s", 0.5)))
    emit("ready")
    for i in range(count):
        if STOP.is_set():
            break
        if kind == "raw":  # baseline: the same Zenoh path without our codec
            s.zenoh.put(s.keys.root + "/bench/raw", struct.pack("<d", time.time()) + bytes(int(args["size"])))
        elif kind == "trajectory":
            tr = trajectory(t0=time.time())
            s.publish_trajectory(LeaderTrajectory(**{**{f: getattr(tr, f) for f in tr.__struct_fields__},
                                                     "epoch": 1, "seq": i, "planner_id": args["node"]}))
        else:
            s.publish_state(state(int(args["vid"]), t=time.time()))
        time.sleep(1.0 / rate)
    emit("done")
    STOP.wait()


ROLES = {"vehicle": run_vehicle, "candidate": run_candidate, "mapper": run_mapper,
         "late_joiner": run_late_joiner, "junk": run_junk, "echo_pub": run_echo_pub,
         "daemon_stub": run_daemon_stub}


def main() -> None:
    role, args = sys.argv[1], json.loads(sys.argv[2])
    signal.signal(signal.SIGTERM, lambda *_: STOP.set())
    threading.Thread(target=lambda: (sys.stdin.read(), STOP.set()), daemon=True).start()
    with session(args) as s:
        try:
            ROLES[role](s, args)
        finally:
            STOP.set()
    emit("closed")


if __name__ == "__main__":
    main()
