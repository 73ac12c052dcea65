"""What the ground station knows of the swarm, from Zenoh only: vehicles, leader, epoch (status, sim run)."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from swarmpilot.comms.election import Candidate, TrajectoryGate
from swarmpilot.comms.messages import LeaderTrajectory, VehicleState
from swarmpilot.comms.session import Membership

STALE_STATE_S = 2.0  # a vehicle whose last state is older is shown as stale


@dataclass(frozen=True)
class LeaderInfo:
    planner_id: str
    epoch: int
    seq: int
    received_s: float  # wall clock at reception
    t_end_s: float


class StatusBoard:
    """Thread-safe latest picture, fed by Zenoh callbacks; attach() subscribes to a SwarmSession.

    The leader is whoever the trajectory gate accepts (the current epoch's planner), exactly as the
    vehicles decide; the alive planner candidates come from liveliness."""

    def __init__(self, clock: Callable[[], float] = time.time) -> None:
        self.clock = clock
        self._lock = threading.Lock()
        self.states: dict[int, VehicleState] = {}
        self.received_s: dict[int, float] = {}
        self.members = Membership()  # liveliness: vehicles and planner candidates
        self.gate = TrajectoryGate(time.monotonic)
        self.leader: LeaderInfo | None = None
        self.last_trajectory: LeaderTrajectory | None = None
        self.trajectories = 0
        self._listeners: list[Callable[[str, Any], None]] = []

    def attach(self, session: Any) -> StatusBoard:
        session.subscribe_states(self.on_state)
        session.subscribe_trajectory(self.on_trajectory)
        session.watch_vehicles(self.on_vehicle)
        session.watch_planners(self.on_planner)
        session.watch_ready(self.members.on_ready)
        return self

    def listen(self, cb: Callable[[str, Any], None]) -> None:
        """cb(kind, msg) for every accepted 'state' / 'trajectory' (recording in sim run)."""
        self._listeners.append(cb)

    # feeds ---------------------------------------------------------------------------------------
    def on_state(self, st: VehicleState) -> None:
        with self._lock:
            old = self.states.get(st.id)
            if old is not None and st.t_s < old.t_s:
                return  # reordered: keep the newest
            self.states[st.id] = st
            self.received_s[st.id] = self.clock()
        for cb in self._listeners:
            cb("state", st)

    def on_trajectory(self, tr: LeaderTrajectory) -> None:
        with self._lock:
            verdict = self.gate.offer(tr.epoch, tr.seq, tr.planner_id, tr.planner_priority)
            if not verdict.accepted:
                return
            self.leader = LeaderInfo(tr.planner_id, tr.epoch, tr.seq, self.clock(), tr.t_end_s)
            self.last_trajectory = tr
            self.trajectories += 1
        for cb in self._listeners:
            cb("trajectory", tr)

    def on_vehicle(self, vid: int, alive: bool) -> None:
        self.members.on_vehicle(vid, alive)

    def on_planner(self, cand: Candidate, alive: bool) -> None:
        self.members.on_planner(cand, alive)
        if not alive:
            with self._lock:
                self.gate.planner_lost(cand.id)

    # views ---------------------------------------------------------------------------------------
    def vehicle_ids(self) -> list[int]:
        with self._lock:
            return sorted(set(self.states) | set(self.members.vehicles()))

    def ready_planners(self, mission: str) -> list[str]:
        """Alive planner candidates that can plan this mission now (alive/ready tokens)."""
        return self.members.ready_planners(mission)

    def lifecycles(self) -> dict[int, str]:
        with self._lock:
            return {vid: st.lifecycle for vid, st in self.states.items()}

    def snapshot(self) -> dict[str, Any]:
        """Everything `status --json` prints (and `status` renders)."""
        now = self.clock()
        alive = set(self.members.vehicles())
        cands = self.members.planners()
        with self._lock:
            vehicles = []
            for vid in sorted(set(self.states) | alive):
                st = self.states.get(vid)
                row: dict[str, Any] = {"id": vid, "alive": vid in alive}
                if st is None:
                    row.update(
                        lifecycle=None,
                        mode=None,
                        armed=None,
                        battery_v=None,
                        battery_frac=None,
                        pos_map_m=None,
                        formation_error_m=None,
                        leader_id=None,
                        leader_epoch=None,
                        health=[],
                        age_s=None,
                    )
                else:
                    row.update(
                        lifecycle=st.lifecycle,
                        mode=st.mode,
                        armed=st.armed,
                        battery_v=st.battery_v,
                        battery_frac=st.battery_frac,
                        pos_map_m=[round(x, 3) for x in st.pos_map_m],
                        formation_error_m=st.formation_error_m,
                        leader_id=st.leader_id or None,
                        leader_epoch=st.leader_epoch or None,
                        health=list(st.health),
                        age_s=round(now - self.received_s[vid], 3),
                    )
                vehicles.append(row)
            lead = self.leader
            leader = None
            if lead is not None:
                leader = {
                    "planner_id": lead.planner_id,
                    "epoch": lead.epoch,
                    "seq": lead.seq,
                    "age_s": round(now - lead.received_s, 3),
                    "lost": self.gate.leader_lost,
                }
            planners = [{"id": c.id, "priority": c.priority} for c in cands]
        return {"t_s": now, "vehicles": vehicles, "leader": leader, "planners": planners}


def _fmt(v: Any, spec: str = "", none: str = "-") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return none
    return format(v, spec)


def render_table(snap: dict[str, Any]) -> str:
    """The live table of `swarmpilot status`."""
    lead = snap["leader"]
    if lead is None:
        head = "leader: none (no trajectory accepted yet)"
    else:
        lost = "  LOST (followers hold)" if lead["lost"] else ""
        head = (
            f"leader: {lead['planner_id']}  epoch {lead['epoch']}  seq {lead['seq']}  "
            f"last trajectory {lead['age_s']:.1f} s ago{lost}"
        )
    cands = ", ".join(f"{p['id']}({p['priority']})" for p in snap["planners"]) or "none"
    lines = [
        head,
        f"planner candidates alive: {cands}",
        f"{'id':>4} {'state':<11}{'mode':<12}{'armed':<6}{'battery':>9}  {'position (x, y, z) m':<22}"
        f"{'form.err':>9}  {'follows':<12}{'age':>6}",
    ]
    for r in snap["vehicles"]:
        if r["lifecycle"] is None:
            lines.append(f"{r['id']:>4} {'(alive, no state yet)':<40}")
            continue
        bat = _fmt(r["battery_frac"] * 100 if r["battery_frac"] is not None else None, ".0f")
        bat = f"{bat}%" if bat != "-" else _fmt(r["battery_v"], ".1f") + ("V" if r["battery_v"] else "")
        pos = "({:6.2f},{:6.2f},{:5.2f})".format(*r["pos_map_m"])
        follows = f"{r['leader_id']}@{r['leader_epoch']}" if r["leader_id"] else "-"
        stale = "" if r["alive"] and r["age_s"] < STALE_STATE_S else " stale" if r["alive"] else " gone"
        lines.append(
            f"{r['id']:>4} {r['lifecycle']:<11}{r['mode'][:11]:<12}{('yes' if r['armed'] else 'no'):<6}"
            f"{bat:>9}  {pos:<22}{_fmt(r['formation_error_m'], '.3f'):>9}  {follows:<12}"
            f"{r['age_s']:>5.1f}s{stale}"
        )
        if r["health"]:
            lines.append(f"{'':>5}health: {', '.join(r['health'])}")
    if not snap["vehicles"]:
        lines.append("  (no vehicles seen)")
    return "\n".join(lines)
