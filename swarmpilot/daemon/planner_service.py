"""The leader-planner service: on the elected node, step MissionPlannerLoop and publish its trajectory.

Runs next to a vehicle daemon (a vehicle that is a candidate) or alone (a ground-station candidate).
Inputs come only from Zenoh: the mission, the shared map, the followers' states. A new leader resumes
from the last accepted trajectory (evaluated when the previous leader vanished) with the slots where
the followers are holding, so that nobody jumps.
"""

from __future__ import annotations

import gc
import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from swarmpilot.comms.messages import LeaderTrajectory, Mission, Obstacle, VehicleState
from swarmpilot.errors import InputError

log = logging.getLogger(__name__)

FLYING_STATES = frozenset({"mission", "hold"})  # the followers' lifecycle once `start` was accepted
REPUBLISH_S = 0.3  # publish at least this often while leading (the followers' freshness)
REST_SPEED_M_S = 0.05  # a leader slower than this counts as standing (a late plan may then start late)
PUBLISH_MARGIN_S = 0.05  # a late first plan starts this long after its publication (delivery)
IN_FLIGHT_SOLVE_BUDGET_S = 2.0  # PlannerParams.max_solve_s unless the mission sets it
FULL_GC_S = 10.0  # the planner thread's full garbage collection period (see _CasadiThreadGC)


class _CasadiThreadGC:
    """While a planner thread runs, Python's cyclic garbage collector runs only there.

    CasADi releases the GIL inside its C++ calls and its reference counts are not atomic, so its
    objects must be made, used and freed by one thread. A collection triggered by any other thread
    (a Zenoh callback allocating) could free planner objects in the middle of a solve: the planner
    process died with "pure virtual method called" during a solver build (/tmp/sr2, /tmp/srJ2). So
    every CasADi object lives in the planner thread (warm-up included), automatic collection is off
    while one runs, and that thread collects between its steps. Counted, for several services in one
    process (tests)."""

    _lock = threading.Lock()
    _users = 0
    _was_enabled = True

    @classmethod
    def acquire(cls) -> None:
        with cls._lock:
            if cls._users == 0:
                cls._was_enabled = gc.isenabled()
                gc.disable()
            cls._users += 1

    @classmethod
    def release(cls) -> None:
        with cls._lock:
            cls._users -= 1
            if cls._users == 0 and cls._was_enabled:
                gc.enable()


def planner_params_from_msg(mission: Mission) -> Any:
    """PlannerParams from the mission's numeric overrides (integers arrive as floats; a key this
    version does not know is skipped, as comms.convert.mission_from_msg does)."""
    from swarmpilot.planning.params import PlannerParams

    fields = PlannerParams.model_fields
    # In flight a replan must not take a minute: after IN_FLIGHT_SOLVE_BUDGET_S the best safe plan
    # found so far is flown (a cold replan around a late panel tried 4 patterns in 11-77 s, srU1).
    data: dict[str, Any] = {"max_solve_s": IN_FLIGHT_SOLVE_BUDGET_S}
    for k, v in mission.planner.items():
        if k in fields:
            data[k] = int(v) if fields[k].annotation is int and float(v).is_integer() else float(v)
    try:
        return PlannerParams(**data)
    except ValueError as exc:
        raise InputError(f"mission {mission.name}: planner: {str(exc).splitlines()[0]}") from None


def polytope_of(ob: Obstacle) -> Any:
    from swarmpilot.geometry import ConvexPolytope

    if ob.box_min_m is not None and ob.box_max_m is not None:
        return ConvexPolytope.from_box(ob.box_min_m, ob.box_max_m)
    return ConvexPolytope.from_vertices(np.asarray(ob.vertices_map_m(), dtype=float))


def default_loop_factory(mission: Mission, shape: Any, obstacles: dict[str, Any], start_pos_map_m: Any,
                         start_heading_rad: float, planner: Any = None) -> Any:
    from swarmpilot.planning import MissionPlannerLoop

    return MissionPlannerLoop(planner_params_from_msg(mission), shape, np.array(mission.bounds_min_m),
                              np.array(mission.bounds_max_m), obstacles, np.array(mission.target_pos_map_m),
                              mission.target_radius_m, np.asarray(start_pos_map_m, dtype=float),
                              float(start_heading_rad), planner=planner)


def warm_planner(mission: Mission) -> Any:
    """A Planner whose NLPs are built (the first solve builds them: a minute on a loaded machine), by
    stepping a throwaway loop once from the mission start. Every candidate warms one when the mission
    arrives, so that taking over the lead costs one replan, not a solver build."""
    from swarmpilot.comms.convert import shape_from_msg
    from swarmpilot.formation import straight_slots_map_m
    from swarmpilot.planning.planner import Planner

    params = planner_params_from_msg(mission)
    shape = shape_from_msg(mission.shape)
    planner = Planner(params, shape, mission.bounds_min_m, mission.bounds_max_m)
    obstacles = {o.id: polytope_of(o) for o in mission.obstacles}
    loop = default_loop_factory(mission, shape, obstacles, mission.start_pos_map_m, mission.start_yaw_rad,
                                planner=planner)
    slots = straight_slots_map_m(shape, np.array(mission.start_pos_map_m), mission.start_yaw_rad)
    loop.step(mission.t_s, slots, np.zeros_like(slots))
    return planner


def resume_pose(traj: LeaderTrajectory, t_s: float) -> tuple[np.ndarray, float, Any]:
    """Leader pose of `traj` at t_s and the shape that keeps every follower where `traj` put it then
    (they hold there on leader loss): a straight history behind the leader (reframe_shape)."""
    from swarmpilot.formation import LeaderPath, advance_path, follower_desired_states, reframe_shape

    ft = traj.to_formation()
    shape = traj.formation_shape()
    path = LeaderPath()
    shape, _ = advance_path(shape, path, ft, t_s)
    st = ft.state_at(t_s)
    pos = follower_desired_states(shape, path).pos_map_m
    try:
        shape = reframe_shape(pos, shape.ids, st.pos_map_m, st.heading_rad, shape.vehicle_radius_m,
                              name=shape.name, min_separation_m=shape.min_separation_m)
    except InputError as exc:  # the followers would be ahead of the leader: keep the curved shape
        log.warning("resume: keeping the trajectory's shape (%s)", exc)
    return np.asarray(st.pos_map_m, dtype=float), float(st.heading_rad), shape


class PlannerService:
    """Election candidate + mission loop. start() wires it to the session and starts its thread;
    step_once(now) is one iteration (tests call it directly)."""

    def __init__(self, session: Any, candidate: Any, *, clock: Callable[[], float] = time.time,
                 flightlog: Any = None, replan_rate_hz: float = 10.0,
                 loop_factory: Callable[..., Any] = default_loop_factory,
                 election_params: Any = None, map_store: Any = None, join_map: bool = True,
                 node: Any = None, warm: bool = True, busy: Callable[[], bool] | None = None,
                 max_lookahead_s: float = 3.0) -> None:
        from swarmpilot.comms.mapstore import MapStore
        from swarmpilot.daemon.flightlog import FlightLog

        self.session = session
        self.candidate = candidate
        self.clock = clock
        self.flightlog = flightlog or FlightLog(None, candidate.id)
        self.period_s = 1.0 / replan_rate_hz
        self.loop_factory = loop_factory
        self.election_params = election_params
        self.map = map_store if map_store is not None else MapStore()
        self._join_map = join_map
        self.node = node
        self._lock = threading.Lock()
        self.mission: Mission | None = None
        self._states: dict[int, VehicleState] = {}
        self._loop: Any = None
        self._loop_mission: Mission | None = None
        self._known: set[str] = set()
        self._lost_at: dict[str, float] = {}  # planner id -> when its token vanished
        self._last_pub_s = -math.inf
        self._last_traj_obj: Any = None
        self.published = 0
        self.counters: dict[str, int] = {"step_error": 0, "bad_obstacle": 0, "publish_refused": 0}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._beat: threading.Thread | None = None
        self._last_msg: LeaderTrajectory | None = None
        self._pub_lock = threading.Lock()
        self.warm = warm
        self._busy = busy  # while it returns True the warm-up waits (a vehicle taking off, landing)
        self._warm: dict[int, Any] = {}  # id(mission) -> warmed Planner
        self._warming: dict[int, threading.Event] = {}  # id(mission) -> set when the warm-up ended
        self._to_warm: Mission | None = None  # the mission whose solver the planner thread builds next
        self._ready_token: Any = None  # alive/ready/<id>/<mission>: this node can plan that mission now
        self._term_ended = False
        self.republished = 0
        self._standing: tuple[np.ndarray, float, Any] = (np.zeros(3), 0.0, None)
        self.max_lookahead_s = max_lookahead_s
        self._lookahead_s = max_lookahead_s  # until solves were measured: the first plan starts later
        self._solve_s: list[float] = []
        self._t_loop = -math.inf
        self._t_shift = 0.0  # wall clock minus the loop's clock (see step_once)
        self._last_wall_traj: Any = None  # the last published leader trajectory (wall clock) this term

    def start(self) -> PlannerService:
        from swarmpilot.comms.election_node import ElectionNode

        s = self.session
        if self.node is None:
            self.node = ElectionNode(s, self.candidate, self.election_params, on_change=self._on_change)
        s.subscribe_mission(self._on_mission)
        s.subscribe_states(self._on_state)
        s.watch_planners(self._on_planner)
        s.serve_mission(lambda: self.mission)
        from swarmpilot.daemon.catchup import catch_up

        catch_up(s, self.map if self._join_map else None, self._on_mission)
        self.node.start()
        self._thread = threading.Thread(target=self._run, name="planner", daemon=True)
        self._thread.start()
        self._beat = threading.Thread(target=self._heartbeat, name="planner-republish", daemon=True)
        self._beat.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._drop_ready()
        for th, wait_s in ((self._thread, 30.0), (self._beat, 5.0)):  # a solver build is not interruptible
            if th is not None:
                th.join(timeout=wait_s)
        self._thread = self._beat = None
        if self.node is not None:
            self.node.stop()

    # callbacks -----------------------------------------------------------------------------------
    def _on_mission(self, m: Mission) -> None:
        with self._lock:
            if self.mission is not None and self.mission.t_s >= m.t_s:
                return
            self.mission = m
        for ob in m.obstacles:
            self.map.put(ob)
        log.info("planner: mission %s from %s", m.name, m.issuer)
        if self.warm and self.loop_factory is default_loop_factory:
            self._drop_ready()  # ready again once this mission's solver is built
            self._warming[id(m)] = threading.Event()
            self._to_warm = m  # built by the planner thread, see _CasadiThreadGC
        else:
            self._declare_ready(m)  # nothing to build ahead

    def _declare_ready(self, m: Mission) -> None:
        """Tell the ground station this node can plan m now: it takes off only then (a planner building
        its solver while ten vehicles took off on two cores starved their setpoint streams, /tmp/s10l)."""
        self._drop_ready()
        declare = getattr(self.session, "declare_planner_ready", None)
        if callable(declare):
            try:
                self._ready_token = declare(self.candidate.id, m.name)
            except Exception as exc:  # a missing token only delays starts; never the planner
                log.warning("planner: ready token for %s not declared: %s", m.name, exc)

    def _drop_ready(self) -> None:
        tok, self._ready_token = self._ready_token, None
        if tok is not None:
            tok.close()

    def _warm_pending(self) -> None:
        # Building a solver takes seconds of CPU: not during the host vehicle's link, preflight,
        # takeoff or landing sequences (the planner thread tries again at its next step).
        m = self._to_warm
        if m is None or (self._busy is not None and self._busy()):
            return
        self._to_warm = None
        self._warm_up(m)

    def _warm_up(self, m: Mission) -> None:
        t = time.monotonic()
        try:
            self._warm[id(m)] = warm_planner(m)
        except Exception as exc:
            log.warning("planner warm-up for %s failed: %s", m.name, exc)
            return
        finally:
            self._warming[id(m)].set()
        log.info("planner: solver for mission %s ready in %.1f s", m.name, time.monotonic() - t)
        with self._lock:
            current = self.mission is m
        if current:
            self._declare_ready(m)

    def _on_state(self, st: VehicleState) -> None:
        with self._lock:
            self._states[st.id] = st

    def _on_planner(self, cand: Any, alive: bool) -> None:
        if not alive:
            self._lost_at[cand.id] = self.clock()

    def _on_change(self, view: Any) -> None:
        self.flightlog.write("election", leader=view.leader.id if view.leader else None, epoch=view.epoch,
                             is_self=view.is_self)
        if not view.is_self:
            self._term_ended = True  # a later term starts from the then last trajectory (step_once)
            self._last_msg = None

    # loop ----------------------------------------------------------------------------------------
    def _run(self) -> None:
        _CasadiThreadGC.acquire()
        try:
            self._run_steps()
        finally:
            self._loop = None
            self._warm.clear()
            gc.collect()
            _CasadiThreadGC.release()

    def _run_steps(self) -> None:
        next_t = time.monotonic()
        next_full_gc = next_t + FULL_GC_S
        while not self._stop.is_set():
            try:
                self._warm_pending()
                self.step_once(self.clock())
            except Exception:
                self.counters["step_error"] += 1
                if self.counters["step_error"] <= 5:
                    log.exception("planner step failed (counted)")
            if time.monotonic() >= next_full_gc:
                gc.collect()
                next_full_gc = time.monotonic() + FULL_GC_S
            else:
                gc.collect(0)
            next_t += self.period_s
            delay = next_t - time.monotonic()
            if delay < 0:
                next_t = time.monotonic()
                delay = 0.0
            self._stop.wait(delay)

    def _heartbeat(self) -> None:
        """While leading, republish the last trajectory (a newer seq) whenever the loop is busy longer
        than REPUBLISH_S (a slow replan), so that followers do not take a live planner for stale."""
        while not self._stop.wait(REPUBLISH_S / 2):
            try:
                self.republish_if_quiet(self.clock())
            except Exception:
                self.counters["step_error"] += 1
                log.exception("republish failed (counted)")

    def republish_if_quiet(self, now: float) -> LeaderTrajectory | None:
        node = self.node
        with self._pub_lock:
            last = self._last_msg
            if (node is None or last is None or self._loop is None or not node.is_leader
                    or now - self._last_pub_s < REPUBLISH_S):
                return None
            out = node.publish(last)
            if out is not None:
                self._last_pub_s = now
                self.republished += 1
            return out

    def followers_flying(self, mission: Mission) -> bool:
        ids = [f.id for f in mission.shape.followers]
        with self._lock:
            return all(i in self._states and self._states[i].lifecycle in FLYING_STATES for i in ids)

    def _build(self, mission: Mission, now: float) -> Any:
        from swarmpilot.comms.convert import shape_from_msg

        obstacles: dict[str, Any] = {}
        for ob in self.map.obstacles():
            try:
                obstacles[ob.id] = polytope_of(ob)
            except (InputError, ValueError):
                self.counters["bad_obstacle"] += 1
        self._known = set(obstacles)
        last = self.node.last_trajectory if self.node is not None else None
        if last is not None and last.t0_s >= mission.t_s:
            t_eval = min(now, self._lost_at.get(last.planner_id, now))
            pos, heading, shape = resume_pose(last, t_eval)
            log.info("planner: resuming from %s epoch %d seq %d at t=%.2f", last.planner_id, last.epoch,
                     last.seq, t_eval - last.t0_s)
        else:
            pos, heading = np.array(mission.start_pos_map_m), mission.start_yaw_rad
            shape = shape_from_msg(mission.shape)
        self._standing = (np.asarray(pos, dtype=float), float(heading), shape)
        warmed = self._warm.pop(id(mission), None)
        if warmed is not None:
            return self.loop_factory(mission, shape, obstacles, pos, heading, planner=warmed)
        return self.loop_factory(mission, shape, obstacles, pos, heading)

    def step_once(self, now: float) -> LeaderTrajectory | None:
        node = self.node
        if self._term_ended:
            self._term_ended = False
            self._loop = None
        if node is None or not node.is_leader:
            self._loop = None
            self._last_msg = None
            return None
        mission = self.mission
        if mission is None:
            return None
        if self._loop is None or self._loop_mission is not mission:
            if not self.followers_flying(mission):
                return None  # the leader moves only once every follower took off and was started
            warming = self._warming.get(id(mission))
            if warming is not None and not warming.is_set():
                return None  # a solver is being built for this mission: building a second is slower
            self._loop = self._build(mission, now)
            self._loop_mission = mission
            self._last_traj_obj = None
            self._t_loop = -math.inf
            self._t_shift = 0.0
            self._last_wall_traj = None
            self._lookahead_s = max(self._lookahead_s, min(self.max_lookahead_s, 1.0))
            # The first solve of a term can take seconds: first tell the followers, under the new
            # epoch, to stand where they are (the leader at the resume pose), so failover is one message.
            pos0, head0, shape0 = self._standing
            from swarmpilot.formation import LeaderSegment
            from swarmpilot.formation import LeaderTrajectory as FormationTrajectory

            stand = FormationTrajectory(now, tuple(pos0), head0, (LeaderSegment(2.0, 0.0, 0.0, 0.0),))
            self._publish(LeaderTrajectory.from_formation(stand, shape0, epoch=max(1, node.view.epoch), seq=0,
                                                          planner_id=self.candidate.id,
                                                          planner_priority=self.candidate.priority, dt_s=0.1),
                          now)
        loop = self._loop
        for ob in self.map.obstacles():
            if ob.id not in self._known:
                try:
                    loop.add_obstacle(ob.id, polytope_of(ob))
                    log.info("planner: obstacle %s (%s from %s) added", ob.id, ob.source, ob.origin)
                except (InputError, ValueError):
                    self.counters["bad_obstacle"] += 1
                self._known.add(ob.id)
        ids = [f.id for f in mission.shape.followers]
        shape_now = getattr(loop, "shape_now", None)
        order = list(shape_now().ids) if callable(shape_now) else ids
        pos, vel = self._follower_arrays(order)
        # Latency compensation: the loop plans for the time its plan will be out (now + the expected
        # solve time), so a seconds-long solve does not leave the published leader seconds ahead of
        # where the followers are (measured: a 2.4 s first solve put the slots 2.2 m ahead). Until
        # then the followers keep flying the previous trajectory (or stand).
        t_loop = max(now - self._t_shift + self._lookahead_s, self._t_loop)
        self._t_loop = t_loop
        wall0 = time.monotonic()
        step = loop.step(t_loop, pos, vel)
        if step.plan is not None:
            self._solve_s.append(time.monotonic() - wall0)
            del self._solve_s[:-5]
            self._lookahead_s = min(self.max_lookahead_s, max(0.05, 1.2 * max(self._solve_s)))
        fresh = (step.plan is not None or step.migration is not None
                 or step.trajectory is not self._last_traj_obj
                 or now - self._last_pub_s >= REPUBLISH_S)
        if not fresh:
            return None
        traj = step.trajectory
        from swarmpilot.formation import LeaderSegment
        from swarmpilot.formation import LeaderTrajectory as FormationTrajectory

        if traj.segments and step.plan is not None and self._from_rest(t_loop):
            # A move that starts from rest (a term's first, or after a hold: an infeasible start, a
            # failed solve) may start late: when the solve outlasted the lookahead (2-3 s solves on a
            # starved CPU), the loop's clock is delayed by the lateness instead of publishing a leader
            # already under way (slots 0.7-1.2 m ahead of followers that stood, /tmp/srJ5, srK4).
            # Later plans keep the offset (one consistent time line).
            # lateness of the new plan's own start (t_loop), not of the trajectory's t0: after a
            # migration or a hold the loop's trajectory carries its executed history from long before
            late = self.clock() - self._t_shift - t_loop + PUBLISH_MARGIN_S
            if late > 0.0:
                self._t_shift += late
                self.counters["late_start_ms"] = self.counters.get("late_start_ms", 0) + int(1000 * late)
        if self._t_shift:
            traj = FormationTrajectory(traj.t0_s + self._t_shift, traj.start_pos_map_m,
                                       traj.start_heading_rad,
                                       traj.segments, traj.migration_radius_m)
        if not traj.segments:  # the leader stands (no plan yet, or holding): say so explicitly

            traj = FormationTrajectory(min(now, traj.t0_s), traj.start_pos_map_m, traj.start_heading_rad,
                                       (LeaderSegment(2.0, 0.0, 0.0, 0.0),), traj.migration_radius_m)
            if traj.t0_s < now - 1.0:  # restamp: a standing leader's history is the straight line anyway
                traj = FormationTrajectory(now, traj.start_pos_map_m, traj.start_heading_rad, traj.segments,
                                           traj.migration_radius_m)
        msg = LeaderTrajectory.from_formation(traj, step.shape, epoch=max(1, node.view.epoch), seq=0,
                                              planner_id=self.candidate.id,
                                              planner_priority=self.candidate.priority, dt_s=0.1)
        out = self._publish(msg, now)
        if out is None:
            return None
        self._last_traj_obj = step.trajectory
        self._last_wall_traj = traj
        self.published += 1
        if step.plan is not None or step.migration is not None:
            plan = step.plan
            self.flightlog.write(
                "plan", status=str(getattr(step.status, "value", step.status)), epoch=out.epoch, seq=out.seq,
                leader_pos_map_m=list(np.asarray(step.leader.pos_map_m, dtype=float)),
                heading_rad=float(step.leader.heading_rad),
                solve_ms=1000.0 * float(plan.solve_time_s) if plan is not None else None,
                migration=None if step.migration is None else {"alpha_rad": float(step.migration.alpha_rad)},
                message=step.message)
        return out

    def _from_rest(self, t_loop: float) -> bool:
        """True if the leader stands at loop time t_loop (a new plan's start), by the last published one:
        nothing published yet in this term, a standing one, or one that stopped (or ended) by then. A
        stop followed by a 2 s solve jumped the slots 1.9 m when only ended trajectories counted (srK9)."""
        last = self._last_wall_traj
        if last is None:
            return True
        st = last.state_at(t_loop + self._t_shift)  # holds at its end; stopping plans end in v = 0
        return abs(st.v_h_m_s) < REST_SPEED_M_S and abs(st.v_v_m_s) < REST_SPEED_M_S

    def _publish(self, msg: LeaderTrajectory, now: float) -> LeaderTrajectory | None:
        with self._pub_lock:
            out = self.node.publish(msg)
            if out is None:
                self.counters["publish_refused"] += 1
                return None
            self._last_pub_s = now
            self._last_msg = msg
        return out

    def _follower_arrays(self, ids: list[int]) -> tuple[np.ndarray, np.ndarray]:
        """Followers' positions/velocities in `ids` order; a missing one at its last trajectory slot."""
        pos = np.zeros((len(ids), 3))
        vel = np.zeros((len(ids), 3))
        with self._lock:
            for k, i in enumerate(ids):
                st = self._states.get(i)
                if st is not None:
                    pos[k], vel[k] = st.pos_map_m, st.vel_map_m_s
                else:
                    pos[k] = np.nan
        if np.isnan(pos).any():  # unknown: put it where the formation says (the loop needs a number)
            m = self.mission
            if m is not None:
                from swarmpilot.comms.convert import shape_from_msg
                from swarmpilot.formation import straight_slots_map_m

                shape = shape_from_msg(m.shape)
                slots = straight_slots_map_m(shape, np.array(m.start_pos_map_m), m.start_yaw_rad)
                for k, i in enumerate(ids):
                    if np.isnan(pos[k]).any() and i in shape.ids:
                        pos[k] = slots[shape.index_of(i)]
            pos = np.nan_to_num(pos)
        return pos, vel
