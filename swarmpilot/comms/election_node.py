"""Election and trajectory gate wired to a SwarmSession (liveliness, trajectories, vehicle states)."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import msgspec

from swarmpilot.comms.election import Candidate, Election, ElectionParams, ElectionView, TrajectoryGate
from swarmpilot.comms.messages import EpochReport, LeaderTrajectory, VehicleState
from swarmpilot.comms.session import SwarmSession

log = logging.getLogger(__name__)


class ElectionNode:
    """A planner candidate (or, with me=None, an observer of the election).

    start() declares the token alive/planner/<id>/<priority>, watches the other candidates, listens
    to trajectories (claims; the last accepted one is kept so a new leader resumes from it) and to
    vehicle states (epochs they follow), and re-evaluates every `tick_s`. on_change(view) is called
    from the node's thread whenever leader, epoch or is_self changes; as leader, call publish().
    On taking the lead, and whenever a candidate (re)appears while leading, it queries every node's
    EpochReport (election/epoch/*, at most `sync_timeout_s`) and starts its term above all of them.
    """

    def __init__(self, session: SwarmSession, me: Candidate | None,
                 params: ElectionParams | None = None,
                 on_change: Callable[[ElectionView], None] | None = None,
                 tick_s: float = 0.05, clock: Callable[[], float] = time.monotonic,
                 sync_timeout_s: float = 0.3) -> None:
        self.session = session
        self.sync_timeout_s = sync_timeout_s
        self._resync = False
        self.me = me
        self.election = Election(me, params, clock)
        self.gate = TrajectoryGate(clock)
        self.on_change = on_change
        self.tick_s = tick_s
        self._lock = threading.RLock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._view = self.election.view()
        self._seq = 0
        self.last_trajectory: LeaderTrajectory | None = None  # last accepted by the gate

    def start(self) -> ElectionNode:
        s = self.session
        s.subscribe_trajectory(self._on_trajectory)
        s.subscribe_states(self._on_state)
        s.watch_planners(self._on_planner)
        s.serve_epoch(self.report)
        if self.me is not None:
            s.declare_planner_alive(self.me)
        self._thread = threading.Thread(target=self._run, name="election", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def __enter__(self) -> ElectionNode:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # events (Zenoh threads) ---------------------------------------------------------------------
    def _on_planner(self, cand: Candidate, alive: bool) -> None:
        with self._lock:
            if alive:
                self.election.candidate_up(cand)
                self._resync = True
            else:
                self.election.candidate_down(cand.id)
                self.gate.planner_lost(cand.id)
        self._wake.set()

    def _on_trajectory(self, traj: LeaderTrajectory) -> None:
        with self._lock:
            self.election.observe_claim(traj.epoch, traj.planner_id, traj.planner_priority)
            if self.gate.offer(traj.epoch, traj.seq, traj.planner_id, traj.planner_priority).accepted:
                self.last_trajectory = traj
        self._wake.set()

    def _on_state(self, state: VehicleState) -> None:
        if state.leader_epoch:
            with self._lock:
                self.election.observe_epoch(state.leader_epoch)

    # loop ---------------------------------------------------------------------------------------
    def _run(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(self.tick_s)
            self._wake.clear()
            self.poll()

    def report(self) -> EpochReport:
        with self._lock:
            lead = self.gate.leader
            return EpochReport(node=self.session.node_id, max_epoch=self.election.max_seen_epoch,
                               leader_id=lead.id if lead else "", leader_epoch=self.gate.epoch)

    def _sync_epoch(self, new_term: bool) -> None:
        """Read every reachable node's newest epoch and start my term above it (no lock held while
        querying: our own queryable and callbacks need the lock)."""
        me = self.session.node_id
        reports = [r for r in self.session.fetch_epochs(self.sync_timeout_s) if r.node != me]
        newest = max((max(r.max_epoch, r.leader_epoch) for r in reports), default=0)
        with self._lock:
            if self.election.start_term_above(newest, new_term):
                log.info("election: epoch raised to %d above reported %d", self.election.epoch, newest)

    def poll(self) -> ElectionView:
        """Re-evaluate now; calls on_change if the view changed."""
        with self._lock:
            view = self.election.update()
            new_term = view.is_self and not self._view.is_self
            sync = new_term or (view.is_self and self._resync)
            self._resync = False
        if sync:
            self._sync_epoch(new_term)
        with self._lock:
            view = self.election.view()
            changed = view != self._view
            if changed:
                if view.is_self and not self._view.is_self:
                    self._seq = 0
                self._view = view
        if changed:
            log.info("election: leader=%s epoch=%d self=%s",
                     view.leader.id if view.leader else None, view.epoch, view.is_self)
            if self.on_change is not None:
                try:
                    self.on_change(view)
                except Exception:
                    log.exception("election on_change raised")
        return view

    # leader side --------------------------------------------------------------------------------
    @property
    def view(self) -> ElectionView:
        with self._lock:
            return self._view

    @property
    def is_leader(self) -> bool:
        return self.view.is_self

    def publish(self, traj: LeaderTrajectory) -> LeaderTrajectory | None:
        """Stamp `traj` with this term's epoch, next seq and our id, and publish it.

        Returns the published message, or None (and publishes nothing) if we do not lead."""
        if self.me is None:
            return None
        with self._lock:
            # Only once poll() has synced the epoch of a new term (self._view), and while still leading.
            if not (self._view.is_self and self.election.is_leader):
                return None
            out = msgspec.structs.replace(traj, epoch=self.election.epoch, seq=self._seq,
                                          planner_id=self.me.id, planner_priority=self.me.priority)
            self._seq += 1
        self.session.publish_trajectory(out)
        return out


class TrajectoryFollower:
    """A vehicle's side: deliver only the current epoch's leader's trajectories; know when it is lost.

    leader_lost (the term's planner token vanished) means hold until a newer trajectory arrives.
    """

    def __init__(self, session: SwarmSession, on_trajectory: Callable[[LeaderTrajectory], None],
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.session = session
        self.gate = TrajectoryGate(clock)
        self._cb = on_trajectory
        self._lock = threading.Lock()
        self.latest: LeaderTrajectory | None = None

    def start(self, serve_epoch: bool = True) -> TrajectoryFollower:
        """serve_epoch: answer election/epoch queries (a new leader starts above what we follow);
        pass False if this session also runs an ElectionNode, which answers them."""
        self.session.subscribe_trajectory(self._on_trajectory)
        self.session.watch_planners(self._on_planner)
        if serve_epoch:
            self.session.serve_epoch(self.report)
        return self

    def report(self) -> EpochReport:
        with self._lock:
            lead = self.gate.leader
            return EpochReport(node=self.session.node_id, max_epoch=self.gate.epoch,
                               leader_id=lead.id if lead else "", leader_epoch=self.gate.epoch)

    def _on_trajectory(self, traj: LeaderTrajectory) -> None:
        with self._lock:
            verdict = self.gate.offer(traj.epoch, traj.seq, traj.planner_id, traj.planner_priority)
            if verdict.accepted:
                self.latest = traj
        if verdict.accepted:
            self._cb(traj)

    def _on_planner(self, cand: Candidate, alive: bool) -> None:
        if not alive:
            with self._lock:
                self.gate.planner_lost(cand.id)

    @property
    def leader_lost(self) -> bool:
        with self._lock:
            return self.gate.leader_lost

    @property
    def epoch(self) -> int:
        with self._lock:
            return self.gate.epoch

    @property
    def leader_id(self) -> str:
        with self._lock:
            return self.gate.leader.id if self.gate.leader else ""
