"""The vehicle daemon: lifecycle, commands, follower loop, state publication, sensed obstacles, logs.

Threads: Zenoh callbacks only store what arrived (trajectory, neighbour states, mission, commands);
the main loop (tick(), >= 20 Hz) owns the lifecycle and the follower; one worker thread runs the
bridge's blocking sequences (link, preflight, takeoff, land) one at a time and reports back as events.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
import queue
import threading
import time
from collections import Counter, deque
from collections.abc import Callable
from typing import Any, Literal, NamedTuple

import numpy as np

from swarmpilot.comms.messages import Command, CommandAck, LeaderTrajectory, Mission, Obstacle, VehicleState
from swarmpilot.daemon.follower import (
    Estimate,
    FollowerCore,
    FollowerOutput,
    ObstacleBoxes,
    Setpoint,
    ramp_toward,
)
from swarmpilot.daemon.lifecycle import AIRBORNE, WIRE_NAME, Event, Lifecycle, State, Transition
from swarmpilot.errors import InputError

log = logging.getLogger(__name__)

COUNTERS_EVERY_S = 5.0
EST_COV_M2 = 0.01  # LOCAL_POSITION_NED has no covariance: a nominal 0.1 m 1-sigma
AP_POS_SIGMA_M = 0.02  # autopilot_fix: the autopilot position's short-term noise, on top of the drift's
NEIGHBOUR_MAX_AGE_S = 0.5  # autopilot_fix: a neighbour's broadcast state older than this is not used
# Mission done: land once within this of the final slot (0.3 m landed two neighbours 0.31 m apart into
# each other, /tmp/srK8) ...
AT_SLOT_TOL_M = 0.08
# Landing spots at least this far apart horizontally: two radii 0.3 m + 0.15 m each for PX4's LAND
# drifting on its own estimate (0.07-0.09 m in a 2 s descent; 0.45 m left two neighbours 0.17 m apart,
# /tmp/srS2).
LAND_SPACING_M = 0.6
# In FORMATION a vehicle waits above its takeoff point while a neighbour still takes off, at most this (s);
# a neighbour state older than NEIGHBOUR_STALE_S does not hold it.
FORMATION_WAIT_S = 30.0
# `start` is refused in formation until the vehicle is this close to its slot (and no longer waiting
# above its takeoff point): a start while corridor-10's upper layer still waited ahead made each vehicle
# fly from there into the mission, one through another's slot (/tmp/s10b: vehicles 3 and 9), m
START_AT_SLOT_M = 0.25
NEIGHBOUR_STALE_S = 2.0
# Landing spots are not spread nearer a wall than this (m): r_a plus the 0.1-0.15 m PX4's flow-based
# LAND hold drifted in the corridor's 1.4 m descent (/tmp/srC6, vehicle 4: 0.11 m into s4-east).
LAND_WALL_CLEARANCE_M = 0.4
# The command moves from the final slot to the landing spot at this speed, through the safety filter: a
# 1.33 m step added after the filter was flown at 0.85 m/s and overshot by 0.3 m (/tmp/s12_2).
LAND_MOVE_M_S = 0.3
LAND_MOVE_TAU_S = 1.0
AT_SPOT_SPEED_M_S = 0.08  # ... and it lands only once it is slower than this at the spot
# LANDING first descends in offboard, drift-corrected, to LAND_HANDOVER_AGL_M above the floor at
# LAND_DESCENT_M_S, then hands over to the autopilot's LAND: PX4's LAND holds its own flow estimate, which
# drifted 0.3 m during a 1.2 m descent into corridor-10's end wall (/tmp/s12_2).
LAND_HANDOVER_AGL_M = 0.35
LAND_HANDOVER_TOL_M = 0.1
LAND_DESCENT_M_S = 0.4
PREFLIGHT_ATTEMPTS = 3  # a preflight whose parameter replies time out is tried this often
FIX_RATE_STALE_S = 1.0  # autopilot_fix: the drift rate is used only this long after the last fix
MAX_DRIFT_RATE_M_S = 0.5  # autopilot_fix: a larger drift rate is clamped (flow gone wrong, not drift)
AT_TARGET_WAIT_S = 60.0  # ... or this long after the settle time, wherever it is
MAV_STATE_EMERGENCY = 6  # HEARTBEAT.system_status of a crashed / terminated vehicle (PX4, sitl)
MAV_SEVERITY_CRITICAL = 2  # STATUSTEXT severities 0..2 that mention a crash count as one
_GROUND = frozenset({State.CONFIGURED, State.LINKING, State.PREFLIGHT, State.READY, State.LANDED,
                     State.FAILED})


class Worker:
    """One background thread for the bridge's blocking calls; synchronous=True runs jobs inline (tests)."""

    def __init__(self, synchronous: bool = False) -> None:
        self.synchronous = synchronous
        self._q: queue.Queue[tuple[str, Callable[[], None]] | None] = queue.Queue()
        self._thread: threading.Thread | None = None
        self.busy: str | None = None

    def start(self) -> None:
        if not self.synchronous and self._thread is None:
            self._thread = threading.Thread(target=self._run, name="bridge-worker", daemon=True)
            self._thread.start()

    def submit(self, name: str, job: Callable[[], None]) -> None:
        if self.synchronous:
            self._do(name, job)
        else:
            self._q.put((name, job))

    def _do(self, name: str, job: Callable[[], None]) -> None:
        self.busy = name
        try:
            job()
        except Exception:  # a job reports its own failures; this is a bug guard
            log.exception("worker job %s raised", name)
        finally:
            self.busy = None

    def _run(self) -> None:
        while True:
            item = self._q.get()
            if item is None:
                return
            self._do(*item)

    @property
    def idle(self) -> bool:
        return self.busy is None and self._q.empty()

    def stop(self, timeout_s: float = 2.0) -> None:
        if self._thread is not None:
            self._q.put(None)
            self._thread.join(timeout_s)
            self._thread = None


def _slot_of(mission: Mission, vid: int) -> tuple[Setpoint, float] | None:
    """This vehicle's start slot (DESIGN 4: straight history behind the leader's start pose)."""
    from swarmpilot.comms.convert import shape_from_msg
    from swarmpilot.formation import straight_slots_map_m

    shape = shape_from_msg(mission.shape, scaled=True)
    if vid not in shape.ids:
        return None
    slots = straight_slots_map_m(shape, np.array(mission.start_pos_map_m), mission.start_yaw_rad)
    slot = slots[shape.index_of(vid)]
    return Setpoint.hold(slot, mission.start_yaw_rad), float(slot[2])


def column_blocked(obstacles: list[Obstacle], pos_map_m, radius_m: float,
                   floor_z_m: float = 0.0) -> str | None:
    """The id of a mapped obstacle inside the vertical column a landing would descend through, or None.
    Conservative: obstacles are taken as their axis-aligned bounding boxes."""
    boxes = ObstacleBoxes.of(obstacles).column(float(pos_map_m[2]), floor_z_m)
    for oid, d in zip(boxes.ids, boxes.distances_m(np.asarray(pos_map_m, dtype=float)[:2]), strict=True):
        if d <= radius_m:
            return oid
    return None


class _Descent(NamedTuple):
    """LANDING's offboard descent: straight down from (x_m, y_m, z0_m) at t0_s to z_goal_m (map)."""

    x_m: float
    y_m: float
    z0_m: float
    t0_s: float
    z_goal_m: float
    yaw_rad: float


class VehicleDaemon:
    """swarmpilotd for one vehicle. Constructing does no I/O; start() opens, tick() runs one loop period.

    bridge: a firmware_bridge.Bridge (or a fake with the same calls); session: a comms SwarmSession
    (or a fake); clock: wall clock (the swarm's time base: trajectories, message stamps)."""

    def __init__(self, cfg: Any, *, bridge: Any, session: Any, clock: Callable[[], float] = time.time,
                 flightlog: Any = None, notifier: Any = None, worker: Worker | None = None,
                 map_store: Any = None) -> None:
        from swarmpilot.comms.mapstore import MapStore
        from swarmpilot.daemon.flightlog import FlightLog

        self.cfg = cfg
        self.vid: int = cfg.vehicle_id
        self.node_id: str = cfg.node_id
        self.bridge = bridge
        self.session = session
        self.clock = clock
        self.flightlog = flightlog or FlightLog(None, self.node_id)
        self.notifier = notifier
        self.worker = worker or Worker()
        self.map = map_store if map_store is not None else MapStore()
        fc = cfg.follower
        self.lifecycle = Lifecycle(clock, self._on_transition)
        self.follower = FollowerCore(self.vid, stale_after_s=fc.stale_after_s,
                                     min_separation_m=fc.min_separation_m,
                                     neighbour_timeout_s=fc.neighbour_timeout_s,
                                     max_speed_m_s=fc.max_speed_m_s, blend_rate_m_s=fc.blend_rate_m_s,
                                     max_lead_m=fc.max_lead_m, drag_ff_1_s=fc.drag_ff_1_s,
                                     acc_ff_gain=fc.acc_ff_gain or 1.0, lead_s=fc.lead_s, clock=clock)
        self.counters: Counter[str] = Counter()
        self._events: queue.SimpleQueue[tuple[Event, str]] = queue.SimpleQueue()
        self._commands: queue.SimpleQueue[Command] = queue.SimpleQueue()
        self._states: queue.SimpleQueue[VehicleState] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._new_traj: LeaderTrajectory | None = None
        self.mission: Mission | None = None
        self._slot: Setpoint | None = None
        self._above_takeoff: Setpoint | None = None  # FORMATION while a neighbour still climbs
        self._formation_since = -math.inf
        self._waited_for_climb = False
        self._slot_error_m: float | None = None  # distance to the slot at the last formation tick, m
        self._waiting_above_takeoff = False  # at the last formation tick
        self._slot_z: float | None = None
        self.gate: Any = None  # comms TrajectoryFollower, set in start()
        self._hold_cause: str | None = None  # "command" or "trajectory" while in HOLD
        self._held: Setpoint | None = None
        self._at_target_since: float | None = None
        self._stop_reason: str | None = None
        self._sigterm_action: str | None = None
        self.done = threading.Event()  # set when the daemon may exit
        self.wake = threading.Event()
        self.takeoff_retry_s = 2.0  # set by inputs that should not wait for the next period
        self.exit_code = 0
        self._last_state_t = -math.inf
        self._last_log_t = -math.inf
        self._last_counters_t = clock()
        self.last_output: FollowerOutput | None = None
        self._health: set[str] = set()
        self._link_up = False
        self.counter_sources: list[Callable[[], dict[str, int]]] = []  # e.g. the perception listener
        self.est_source: str = cfg.estimation.source
        self.kf: Any = None  # the onboard filter (daemon/estimator.py) with onboard_kf or estimation.log_kf
        if self.est_source == "onboard_kf" or cfg.estimation.log_kf:
            from swarmpilot.daemon.estimator import OnboardEstimator

            self.kf = OnboardEstimator(bridge.config.frame, clock=clock,
                                       init_sigma_m=cfg.estimation.init_sigma_m)
            self.counter_sources.append(self.kf.all_counters)
        self._kf_est: Any = None
        self._fixes: deque = deque(maxlen=16)  # global fixes from the perception thread, for the main loop
        self._frames: deque = deque(maxlen=8)  # camera frames from the perception thread, for the main loop
        self.drift: Any = None  # autopilot_fix: estimation.DriftFilter (autopilot minus map position)
        self._fix_t = -math.inf  # daemon clock of the last fused fix or neighbour detection
        self._nb_states: dict[int, VehicleState] = {}  # latest broadcast state per neighbour
        if self.est_source == "autopilot_fix":
            from swarmpilot.estimation.drift import DriftFilter, DriftParams

            ec = cfg.estimation
            if ec.relative_localization:
                # imported here, not in the loop: the first import of the vision stack (OpenCV, SciPy)
                # took longer than the stream watchdog and the autopilot left offboard (/tmp/srC4)
                import swarmpilot.vision.association
                import swarmpilot.vision.localization  # noqa: F401
            self.drift = DriftFilter(DriftParams(drift_walk_m2_s=ec.drift_walk_m2_s,
                                                 rate_walk_m2_s3=ec.drift_rate_walk_m2_s3,
                                                 vertical_walk_scale=ec.drift_vertical_scale,
                                                 init_lag_s=ec.lag_prior_s,
                                                 max_rate_m_s=MAX_DRIFT_RATE_M_S))
        self._land_offset: np.ndarray | None = None  # final slot -> landing spot, once at the target
        self._land_applied = np.zeros(3)  # the part of it in the command (it ramps at LAND_MOVE_M_S)
        self._land_ramp_t_s: float | None = None
        self._last_sp: Setpoint | None = None  # the last map setpoint sent
        self._descent: _Descent | None = None  # LANDING's offboard descent; None: LAND at once
        self._land_spot: tuple[int, np.ndarray] | None = None  # the worker's (generation, result)
        self._spot_gen = 0
        self._spot_pending = False  # the worker computes the landing spot
        self._stalls_seen = 0  # bridge.stall_events already answered by re-entering offboard
        self._ap_est: Estimate | None = None
        # Takeoff began (crash checks on), and the STATUSTEXT that was latest then: texts are stamped
        # with the bridge's monotonic clock, not ours, so "after takeoff" is "not that one".
        self._airborne_since: float | None = None
        self._text_at_takeoff: Any = None
        self.crash_reason: str | None = None

    # wiring --------------------------------------------------------------------------------------
    def start(self, gate: Any = None, serve_epoch: bool = True) -> VehicleDaemon:
        """Subscribe on the bus, then begin linking (on the worker). gate: a TrajectoryFollower-like
        object; by default one is made on the session."""
        from swarmpilot.comms.election_node import TrajectoryFollower

        s = self.session
        self.gate = gate or TrajectoryFollower(s, self._on_trajectory).start(serve_epoch=serve_epoch)
        s.subscribe_states(self._on_state)
        s.subscribe_mission(self._on_mission)
        s.serve_commands(self.vid, self._on_command)
        s.declare_vehicle_alive(self.vid)
        from swarmpilot.daemon.catchup import catch_up

        catch_up(s, self.map, self._on_mission)
        if self.kf is not None:
            self.kf.attach(self.bridge.telemetry)
        self.worker.start()
        self.flightlog.write("start", node_id=self.node_id, vehicle_id=self.vid,
                             config=str(self.cfg.path) if self.cfg.path else None,
                             pid=__import__("os").getpid(), candidate=self.cfg.planner.candidate,
                             priority=self.cfg.planner.priority,
                             origin_map_m=list(self.cfg.frame.origin_map_m))
        self.lifecycle.fire(Event.START)
        self.worker.submit("link", self._job_link)
        return self

    # Zenoh callbacks: store only ------------------------------------------------------------------
    def _on_trajectory(self, traj: LeaderTrajectory) -> None:
        with self._lock:
            self._new_traj = traj
        self.wake.set()  # the main loop ticks at once: the new plan reaches the autopilot without waiting

    def _on_state(self, st: VehicleState) -> None:
        if st.id != self.vid:
            self._states.put(st)

    def _on_mission(self, m: Mission) -> None:
        slot = _slot_of(m, self.vid)
        if slot is None:
            self.counters["mission_without_my_slot"] += 1
            log.warning("mission %s has no slot for vehicle %d: ignored", m.name, self.vid)
            return
        with self._lock:
            if self.mission is not None and self.mission.t_s >= m.t_s:
                return
            self.mission = m
            self._slot, self._slot_z = slot
        self.flightlog.write("mission", name=m.name, issuer=m.issuer, target_pos_map_m=m.target_pos_map_m,
                             slot_map_m=slot[0].pos_map_m)
        log.info("mission %s from %s: slot at %s", m.name, m.issuer,
                 tuple(round(v, 2) for v in slot[0].pos_map_m))

    _ACCEPTS = {"takeoff": Event.CMD_TAKEOFF, "start": Event.CMD_START, "hold": Event.CMD_HOLD,
                "land": Event.CMD_LAND, "abort": Event.CMD_ABORT}

    def _on_command(self, cmd: Command) -> CommandAck:
        """Answer at once (Zenoh thread); the main loop executes. Refusals name the reason."""
        state = self.lifecycle.state
        reason = ""
        ev = self._ACCEPTS[cmd.kind]
        if self._stop_reason is not None:
            reason = "the daemon is stopping"
        elif (state, ev) not in _accepted_pairs():
            reason = f"{cmd.kind} is not accepted in state {state.value}"
        elif cmd.kind == "takeoff" and self.mission is None:
            reason = "no mission yet (the slot height comes from it)"
        elif cmd.kind == "takeoff" and self.worker.busy is not None:
            reason = f"busy ({self.worker.busy})"
        elif cmd.kind == "start" and state is State.FORMATION:
            reason = self._not_at_slot()
        result: Literal["accepted", "rejected"] = "rejected" if reason else "accepted"
        if not reason:
            self._commands.put(cmd)
        self.flightlog.write("command", kind=cmd.kind, request_id=cmd.request_id, issuer=cmd.issuer,
                             result=result, reason=reason)
        log.info("command %s from %s: %s%s", cmd.kind, cmd.issuer, result, f" ({reason})" if reason else "")
        return CommandAck(request_id=cmd.request_id, vehicle_id=self.vid, result=result, reason=reason,
                          lifecycle=WIRE_NAME[state], t_s=self.clock())

    # worker jobs (blocking bridge calls) ----------------------------------------------------------
    def _post(self, ev: Event, note: str = "") -> None:
        self._events.put((ev, note))

    def _job_link(self) -> None:
        try:
            self.bridge.connect()
        except Exception as exc:
            log.error("link: %s (exiting with status 1 so that the service manager retries)", exc)
            self._health.add("link_failed")
            self.exit_code = 1
            self.done.set()
            return
        self._link_up = True
        self._post(Event.LINK_UP)
        for attempt in range(1, PREFLIGHT_ATTEMPTS + 1):
            try:
                done = self.bridge.preflight()
                break
            except Exception as exc:
                # a busy link or autopilot (13 processes starting on two cores: no PARAM_VALUE within
                # 3 s, /tmp/srY1) is worth another try; a refused or wrong value fails the same again
                if attempt < PREFLIGHT_ATTEMPTS and "no PARAM_VALUE" in str(exc):
                    log.warning("preflight attempt %d: %s; retrying", attempt, exc)
                    self.counters["preflight_retries"] += 1
                    continue
                log.error("preflight: %s", exc)
                self._health.add("preflight_failed")
                self._post(Event.PREFLIGHT_FAILED, str(exc))
                return
        self._read_acc_ff_gain()
        self._post(Event.PREFLIGHT_OK, ", ".join(f"{k}={v:g}" for k, v in dict(done or {}).items()))

    def _read_acc_ff_gain(self) -> None:
        """follower.acc_ff_gain null: 1 + PX4's MPC_XY_VEL_D_ACC (see follower.with_feed_forward)."""
        if self.cfg.follower.acc_ff_gain is not None:
            return
        from firmware_bridge.modes import Autopilot

        if getattr(self.bridge, "autopilot", None) is not Autopilot.PX4:
            return
        try:
            d = float(self.bridge.get_param("MPC_XY_VEL_D_ACC"))
        except Exception as exc:
            self.counters["acc_ff_gain_unread"] += 1
            log.warning("MPC_XY_VEL_D_ACC not read (%s): acceleration feed-forward gain stays 1", exc)
            return
        if not (math.isfinite(d) and 0.0 <= d <= 2.0):
            self.counters["acc_ff_gain_unread"] += 1
            log.warning("MPC_XY_VEL_D_ACC %r out of range: acceleration feed-forward gain stays 1", d)
            return
        self.follower.acc_ff_gain = 1.0 + d
        log.info("acceleration feed-forward gain %.2f (1 + MPC_XY_VEL_D_ACC)", 1.0 + d)

    def _job_takeoff(self) -> None:
        for attempt in (1, 2):
            est = self.estimate()
            try:
                if est is None or self._slot_z is None:
                    raise InputError("no position estimate or no slot height")
                alt = max(0.3, self._slot_z - est.pos_map_m[2])
                self.bridge.takeoff(alt, timeout_s=self.cfg.follower.takeoff_timeout_s)
            except Exception as exc:
                self.counters["takeoff_failed"] += 1
                on_ground = not self.bridge.armed and est is not None and self._slot_z is not None \
                    and self._slot_z - est.pos_map_m[2] > 0.25
                if attempt == 1 and on_ground and self._stop_reason is None:
                    # e.g. the arming confirmation came late on a starved link: still on the ground,
                    # disarmed, so one more try is safe
                    log.warning("takeoff failed on the ground (%s): retrying once", exc)
                    time.sleep(self.takeoff_retry_s)
                    continue
                log.error("takeoff failed: %s", exc)
                self._post(Event.CMD_LAND, f"takeoff failed: {exc}")
                return
            self._post(Event.AT_SLOT)
            return

    def _job_land(self) -> None:
        d = self._descent
        if d is not None:
            # the loop streams the descent; LAND from the handover height (or after a generous time)
            timeout_s = (d.z0_m - d.z_goal_m) / LAND_DESCENT_M_S + 10.0
            if not self.bridge.telemetry.wait_for(self._descent_done, timeout_s):
                self.counters["descent_timeout"] += 1
            if self.lifecycle.state is not State.LANDING:
                return  # left LANDING while descending (a crash, a hold): no LAND behind its back
        try:
            self._descent = None
            self.bridge.land()
        except Exception as exc:
            log.error("land refused: %s; holding instead", exc)
            self.counters["land_failed"] += 1
            self._job_hold_mode()
            self._post(Event.CMD_HOLD, f"land failed: {exc}")  # not accepted in landing: logged
            if self._stop_reason is not None:
                self.done.set()
            return
        try:
            self.bridge.wait_landed(self.cfg.follower.land_timeout_s)
        except Exception as exc:
            log.error("touchdown not confirmed: %s", exc)
            self.counters["touchdown_timeout"] += 1
            return
        self._post(Event.TOUCHDOWN)

    def _job_hold_mode(self) -> None:
        try:
            self.bridge.hold()
        except Exception as exc:
            log.error("autopilot hold mode refused: %s", exc)
            self.counters["hold_mode_failed"] += 1

    # lifecycle -----------------------------------------------------------------------------------
    def _on_transition(self, tr: Transition) -> None:
        log.info("lifecycle %s -(%s)-> %s", tr.source.value, tr.event.value, tr.target.value)
        self.flightlog.write("transition", **{"from": tr.source.value, "event": tr.event.value,
                                              "to": tr.target.value})
        if self.notifier is not None:
            self.notifier.status(f"{tr.target.value}")
            if tr.target is State.READY:
                self.notifier.ready(f"vehicle {self.vid} ready")
        if tr.target is State.LANDING:
            self._descent = self._plan_descent(self.clock())
            self.worker.submit("land", self._job_land)
        elif tr.source is State.LANDING:
            self._descent = None
        if tr.target is State.TAKEOFF:
            self.worker.submit("takeoff", self._job_takeoff)
        if tr.target is State.FORMATION:
            self._slot_error_m, self._waiting_above_takeoff = None, False  # until the first formation tick
            self._formation_since = self.clock()
            self._above_takeoff = None
            if self._slot is not None:
                # above the own takeoff point (the frame origin: where the vehicle stood) at the slot's
                # height, off every neighbour's climb. Not the estimate at this moment: just after the
                # climb it was 0.11 m off, towards a wall (/tmp/cc6_main2)
                ox, oy = (float(v) for v in self.cfg.frame.origin_map_m[:2])
                if math.hypot(ox - self._slot.pos_map_m[0], oy - self._slot.pos_map_m[1]) > 0.05:
                    self._above_takeoff = Setpoint.hold((ox, oy, self._slot.pos_map_m[2]), self._slot.yaw_rad)
            self.follower.reset_hold(self._formation_target(self.clock()) or self._here())
        if tr.target is State.HOLD:
            self._held = Setpoint.hold(*self._hold_point())
        if tr.target is State.TAKEOFF:
            from firmware_bridge.telemetry import StatusText

            self._airborne_since = self.clock()
            self._text_at_takeoff = self.bridge.telemetry.latest(StatusText)
        if tr.target is State.FAILED and tr.event is Event.CRASH:
            # Stop commanding (no more setpoints, the streamer stops) but keep running and publishing
            # the fault, so the ground station sees it; SIGTERM then exits (FAILED counts as ground).
            self._health.add("crashed")
            self.flightlog.write("fault", reason=self.crash_reason or "crash")
            stop = getattr(getattr(self.bridge, "streamer", None), "stop", None)
            if callable(stop):
                try:
                    stop()
                except Exception as exc:
                    log.error("stopping the setpoint stream failed: %s", exc)
        elif tr.target is State.FAILED:
            log.error("failed on the ground (%s): exiting with status 1", tr.event.value)
            self.exit_code = 1
            self.done.set()
        if tr.target in (State.LANDED, State.FAILED) and self._stop_reason is not None:
            # stopping (SIGTERM) and now on the ground, or crashed on the way down (landing onto a
            # crashed neighbour, /tmp/s10d): nothing is left to wait for
            self.done.set()

    def _formation_target(self, now: float) -> Setpoint | None:
        """The slot; but while a neighbour is still taking off (at most FORMATION_WAIT_S), the point above
        the own takeoff point at the slot's height. Takeoff points are spread apart; slots are not: on
        corridor-10 a vehicle flying to its slot met its stacked partner climbing through that height
        under it (/tmp/srT3: vehicles 1 and 2 at 0.29 m)."""
        if self._slot is None:
            return None
        if self._above_takeoff is None or now - self._formation_since > FORMATION_WAIT_S:
            return self._slot
        climbing = any(st.lifecycle == WIRE_NAME[State.TAKEOFF] and now - float(st.t_s) <= NEIGHBOUR_STALE_S
                       for st in self._nb_states.values())
        if not climbing:
            self._above_takeoff = None  # once all are up, to the slot for good
            return self._slot
        if not self._waited_for_climb:
            self._waited_for_climb = True
            self.counters["formation_waits"] += 1
        return self._above_takeoff

    def _not_at_slot(self) -> str:
        """Why `start` must wait in formation ("" when it need not): from the main loop's last tick."""
        if self._waiting_above_takeoff:
            return "not at its slot yet (waiting above its takeoff point while a neighbour climbs)"
        err = self._slot_error_m
        if err is None or err > START_AT_SLOT_M:
            where = "no estimate" if err is None else f"{err:.2f} m away"
            return f"not at its slot yet ({where}; start needs <= {START_AT_SLOT_M:g} m)"
        return ""

    def _here(self) -> Setpoint:
        est = self.estimate()
        if est is None:
            raise InputError("no position estimate")
        return Setpoint.hold(est.pos_map_m, est.yaw_rad)

    def _hold_point(self) -> tuple[tuple[float, float, float], float]:
        last = self.follower.last_cmd
        if last is not None:
            return last.pos_map_m, last.yaw_rad
        sp = self._here()
        return sp.pos_map_m, sp.yaw_rad

    def _fire(self, ev: Event, note: str = "") -> bool:
        ok = self.lifecycle.try_fire(ev)
        if not ok:
            self.counters[f"event_ignored_{ev.value}"] += 1
            if note:
                log.info("event %s in state %s ignored (%s)", ev.value, self.lifecycle.state.value, note)
        elif note:
            log.info("%s: %s", ev.value, note)
        return ok

    def in_critical_sequence(self) -> bool:
        """Linking, preflight, on the ground waiting to take off, taking off or landing: timing matters
        (arming confirmations, climb); CPU-heavy side work (a planner warm-up) should wait."""
        return self.worker.busy is not None or self.lifecycle.state in (
            State.CONFIGURED, State.LINKING, State.PREFLIGHT, State.READY, State.TAKEOFF, State.LANDING)

    def request_stop(self, reason: str = "sigterm") -> None:
        """SIGTERM/SIGINT (signal-handler safe: only sets a flag the next tick acts on)."""
        if self._stop_reason is None:
            self._stop_reason = reason

    def _handle_stop(self) -> None:
        if self._sigterm_action is not None:
            return
        state = self.lifecycle.state
        if state in _GROUND and self.worker.busy != "takeoff":
            self._sigterm_action = "exit"
            self.done.set()
            return
        est = self.estimate()
        blocked = None
        if est is not None:
            floor = 0.0 if self.mission is None else float(self.mission.bounds_min_m[2])
            blocked = column_blocked(self.map.obstacles(), est.pos_map_m,
                                     self.follower.safety.min_separation_m, floor)
        if state is State.LANDING:
            self._sigterm_action = "land"
        elif self.cfg.follower.on_sigterm == "hold" or blocked is not None:
            self._sigterm_action = "hold"
            log.warning("SIGTERM: holding instead of landing (%s)",
                        f"obstacle {blocked} below" if blocked else "follower.on_sigterm: hold")
            self._fire(Event.CMD_HOLD, "sigterm")
            self.worker.submit("hold", self._job_hold_mode)
            self.worker.submit("exit", self.done.set)
        else:
            self._sigterm_action = "land"
            self._fire(Event.SIGTERM, "landing before exit")
        self.flightlog.write("stopping", reason=self._stop_reason, action=self._sigterm_action,
                             lifecycle=self.lifecycle.state.value)

    # estimate ------------------------------------------------------------------------------------
    def autopilot_estimate(self) -> Estimate | None:
        """The autopilot's LOCAL_POSITION_NED in the map frame."""
        from firmware_bridge.telemetry import Attitude, LocalPosition

        tel = self.bridge.telemetry
        lp = tel.latest(LocalPosition)
        if lp is None:
            return None
        fr = self.bridge.config.frame
        att = tel.latest(Attitude)
        yaw = fr.yaw_ned_to_map(att.yaw_ned_rad) if att is not None else 0.0
        return Estimate(self.clock(), fr.ned_to_map(lp.pos_ned_m), fr.ned_vec_to_map(lp.vel_ned_m_s), yaw,
                        float(lp.time_boot_s))

    def estimate(self) -> Estimate | None:
        """The estimate the follower flies on: estimation.source (the onboard filter's after the last
        tick, else the autopilot's; onboard_kf falls back to the autopilot's while the filter has none)."""
        ap = self.autopilot_estimate()
        if self.est_source == "autopilot_fix":
            if ap is None or not self.drift.initialized:
                return ap
            cov = self.drift.drift_cov_m2(ap.vel_map_m_s) + np.eye(3) * AP_POS_SIGMA_M**2
            # the autopilot's sample is ~10-40 ms old: carried to now with its velocity (a follower
            # reading it as current trailed its slot by that much in every corner)
            now = np.add(ap.pos_map_m, np.multiply(ap.vel_map_m_s, min(self._ap_age_s(), 0.2)))
            return Estimate(ap.t_s, _t3(now - self.drift.drift_m(ap.vel_map_m_s)),
                            _t3(np.subtract(ap.vel_map_m_s, self._drift_rate_now())), ap.yaw_rad,
                            ap.autopilot_t_s, "autopilot_fix", tuple(_t3(r) for r in cov))
        if self.est_source != "onboard_kf":
            return ap
        k = self._kf_est
        if k is None:
            return ap
        return Estimate(self.clock(), k.pos_map_m, k.vel_map_m_s, ap.yaw_rad if ap is not None else 0.0,
                        k.t_boot_s, "onboard_kf", k.pos_cov_m2)

    def add_global_fix(self, reading: Any) -> None:
        """A global fix (perception.GlobalFixReading), any thread: queued for the main loop."""
        if self.kf is None and self.est_source != "autopilot_fix":
            self.counters["fix_unused"] += 1
            return
        self._fixes.append(reading)

    def add_detections(self, reading: Any) -> None:
        """A camera frame (perception.DetectionsReading), any thread: queued for the main loop."""
        if self.drift is None or not self.cfg.estimation.relative_localization:
            self.counters["frames_unused"] += 1
            return
        self._frames.append(reading)

    def _ap_at(self, ap: Estimate, t_s: float) -> np.ndarray:
        """The autopilot's position extrapolated by its velocity to a measurement that arrived at t_s
        (each on its own clock, as an age now), so that transport and stream phase do not bias it."""
        lead = min(max(self._ap_age_s() - max(self.clock() - float(t_s), 0.0), 0.0), 0.2)
        return np.add(ap.pos_map_m, np.multiply(ap.vel_map_m_s, lead))

    def _observe_drift(self) -> None:
        """autopilot_fix: the drift filter (estimation.drift) fed by global fixes and camera detections.

        Not the full onboard filter: O(1) per measurement, no replays (with four daemons and a planner on
        two cores the onboard filter fell behind its queue, replayed 640 times in a flight and stalled the
        setpoint stream, /tmp/srK2)."""
        if self.drift is None:
            return
        flt = self.drift
        while self._fixes:
            f = self._fixes.popleft()
            ap = self.autopilot_estimate()
            if ap is None or self.lifecycle.state in _GROUND:
                self.counters["fix_rejected_no_estimate"] += 1
                continue
            restarts = flt.stats.restarts
            ok = flt.update_fix(float(f.t_s), np.subtract(self._ap_at(ap, f.t_s), f.pos_map_m), f.sigma_m,
                                ap.vel_map_m_s)
            if ok:
                self._fix_t = float(f.t_s)
            self.counters["fix_fused" if ok else "fix_rejected_gate"] += 1
            if flt.stats.restarts > restarts:
                self.counters["fix_observer_restarts"] += 1
        if self._frames:  # the newest frame only: older ones add little and cost loop time
            frame = self._frames.pop()
            self.counters["frames_dropped"] += len(self._frames)
            self._frames.clear()
            self._fuse_frame(frame)

    def _fuse_frame(self, frame: Any) -> None:
        t0 = time.perf_counter()
        try:
            self._fuse_frame_timed(frame)
        finally:
            ms = int((time.perf_counter() - t0) * 1000.0)
            self.counters["frame_fusion_ms_max"] = max(self.counters["frame_fusion_ms_max"], ms)

    def _fuse_frame_timed(self, frame: Any) -> None:
        """Camera detections -> map-frame offsets (own attitude) -> neighbours by gating against their
        broadcast states (vision.association) -> drift measurements through those states."""
        from firmware_bridge.telemetry import Attitude
        from swarmpilot.daemon.estimator import q_map_flu_from_ned_euler
        from swarmpilot.estimation.types import NeighbourEstimate
        from swarmpilot.geometry.frames import rotation_matrix_from_quat_wxyz
        from swarmpilot.vision.association import associate
        from swarmpilot.vision.localization import relative_from_camera

        ap = self.autopilot_estimate()
        att = self.bridge.telemetry.latest(Attitude)
        if ap is None or att is None or self.lifecycle.state in _GROUND or not self.drift.initialized:
            self.counters["frames_skipped"] += 1
            return
        t = float(frame.t_s)
        fr = self.bridge.config.frame
        q = q_map_flu_from_ned_euler(att.roll_rad, att.pitch_rad, att.yaw_ned_rad,
                                     float(fr.local_yaw_in_map_rad))
        rot = rotation_matrix_from_quat_wxyz(np.asarray(q, dtype=float))
        cams = _ring_cameras()
        dets = []
        for m in frame.measurements:
            cam = cams.get(m.camera)
            if cam is None:
                self.counters["detections_unknown_camera"] += 1
                continue
            dets.append(relative_from_camera(cam, m.u_px, m.v_px, m.pos_cam_m, np.asarray(m.cov_cam_m2), rot))
        nbs = []
        for st in self._nb_states.values():
            if st.lifecycle not in _AIRBORNE_WIRE or t - float(st.t_s) > NEIGHBOUR_MAX_AGE_S:
                continue
            nbs.append(NeighbourEstimate(int(st.id), float(st.t_s), st.pos_map_m, st.vel_map_m_s,
                                         np.asarray(st.pos_cov_m2, dtype=float), float(st.yaw_rad)))
        if not dets or not nbs:
            return
        est = self.estimate()
        own_cov = np.asarray(est.pos_cov_m2 if est is not None and est.pos_cov_m2 is not None
                             else np.eye(3) * EST_COV_M2)
        own = np.asarray(est.pos_map_m if est is not None else ap.pos_map_m)
        res = associate(dets, t, own, own_cov, nbs)
        for reason, n in res.rejected.items():
            self.counters[f"detections_{reason}"] += n
        by_id = {nb.id: nb for nb in nbs}
        ap_t = self._ap_at(ap, t)
        for obs in res.observations:
            p_nb, c_nb = by_id[obs.neighbour_id].predicted(t)
            z = ap_t - (p_nb - np.asarray(obs.rel_pos_map_m))
            ok = self.drift.update_relative(t, z, c_nb + np.asarray(obs.rel_cov_map_m2), ap.vel_map_m_s)
            if ok:
                self._fix_t = max(self._fix_t, t)
            self.counters["neighbour_fused" if ok else "neighbour_rejected"] += 1

    def _drift_rate_now(self) -> np.ndarray:
        """The drift rate while measurements arrive (the drift itself is not extrapolated without them)."""
        if self.drift is None or not self.drift.initialized or self.clock() - self._fix_t > FIX_RATE_STALE_S:
            return np.zeros(3)
        return self.drift.rate_m_s

    def _ap_age_s(self) -> float:
        """How long ago the latest LOCAL_POSITION_NED arrived (the bridge's clock), s; 0 if unknown."""
        from firmware_bridge.telemetry import LocalPosition

        lp = self.bridge.telemetry.latest(LocalPosition)
        clock = getattr(self.bridge, "_clock", None)
        if lp is None or clock is None:
            return 0.0
        age = float(clock()) - float(lp.t_s)
        return age if math.isfinite(age) else 0.0

    def _run_kf(self) -> None:
        """Run the queued telemetry through the onboard filter (main loop only: the filter's one owner)."""
        if self.kf is None:
            return
        on_ground = self.lifecycle.state in _GROUND or not bool(self.bridge.armed)
        self._ap_est = self.autopilot_estimate()
        if not on_ground and not self.kf.filter.initialized and self._ap_est is not None:
            self.kf.start_from(self._ap_est.pos_map_m)  # e.g. the daemon restarted in the air
        self._kf_est = self.kf.process(on_ground)
        if on_ground:
            self._fixes.clear()  # the filter is held at rest on the ground
            return
        fused = False
        while self._fixes:
            f = self._fixes.popleft()
            ok = self.kf.add_global_fix(f.t_s, f.pos_map_m, f.sigma_m)
            self.counters["fixes_fused" if ok else "fixes_rejected"] += 1
            fused = fused or ok
        if fused:
            self._kf_est = self.kf.process(on_ground)

    def _kf_correction(self, count: bool = True) -> tuple[float, float, float] | None:
        """onboard_kf: autopilot minus filter position (map). The autopilot flies its own estimate, so a
        setpoint moved by this makes the vehicle reach the map setpoint as the filter sees it. Clamped to
        estimation.max_correction_m (counted)."""
        if self.est_source == "autopilot_fix":
            if not self.drift.initialized:
                return None
            ap = self.autopilot_estimate()
            d = self.drift.drift_m(ap.vel_map_m_s if ap is not None else (0.0, 0.0, 0.0))
        elif self.est_source != "onboard_kf" or self._kf_est is None or self._ap_est is None:
            return None
        else:
            d = np.subtract(self._ap_est.pos_map_m, self._kf_est.pos_map_m)
        n = float(np.linalg.norm(d))
        lim = self.cfg.estimation.max_correction_m
        if not math.isfinite(n):
            return None
        if n > lim:
            if count:
                self.counters["kf_correction_clamped"] += 1
            d = d * (lim / n) if n > 0 else d
        return _t3(d)

    # main loop -----------------------------------------------------------------------------------
    def tick(self) -> None:
        """One loop period. Never raises: an exception is counted and the stream goes on."""
        try:
            self._tick()
        except Exception:
            self.counters["tick_error"] += 1
            if self.counters["tick_error"] <= 5:
                log.exception("tick failed (counted; the last setpoint keeps streaming)")
        if self.notifier is not None:
            self.notifier.watchdog()

    def _tick(self) -> None:
        now = self.clock()
        self.counters["ticks"] += 1
        while True:
            try:
                ev, note = self._events.get_nowait()
            except queue.Empty:
                break
            self._fire(ev, note)
        while True:
            try:
                cmd = self._commands.get_nowait()
            except queue.Empty:
                break
            self._execute(cmd)
        with self._lock:
            traj, self._new_traj = self._new_traj, None
        if traj is not None:
            if self.follower.set_trajectory(traj):
                self.flightlog.write("trajectory", epoch=traj.epoch, seq=traj.seq, planner_id=traj.planner_id,
                                     t0_s=traj.t0_s, t_end_s=traj.t_end_s, segments=len(traj.segments),
                                     migrations=len(traj.migrations))
            else:
                log.warning("trajectory %d/%d from %s refused by the formation model", traj.epoch, traj.seq,
                            traj.planner_id)
        while True:
            try:
                st = self._states.get_nowait()
            except queue.Empty:
                break
            self.follower.update_neighbour(st)
            self._nb_states[st.id] = st
        if self._stop_reason is not None:
            self._handle_stop()
        self._check_link()
        self._check_crash()
        self._check_stream()
        try:
            self._run_kf()
            self._observe_drift()
        except Exception:  # the filter must never stop the setpoint stream: fall back to the autopilot's
            self.counters["kf_error"] += 1
            self._kf_est = None
        est = self.estimate()
        rev = self.map.revision  # read first: a change while the obstacles are read shows next tick
        if rev != self.follower.safety.map_revision:
            self.follower.safety.set_obstacles(self.map.obstacles(), rev)
        out = self._control(est, now)
        self.last_output = out
        if now - self._last_state_t >= 1.0 / self.cfg.follower.state_rate_hz:
            self._last_state_t = now
            self._publish_state(est, out)
        if now - self._last_log_t >= 1.0 / self.cfg.log.flight_rate_hz:
            self._last_log_t = now
            self._log_tick(est, out, now)
        if now - self._last_counters_t >= COUNTERS_EVERY_S:
            self._last_counters_t = now
            self.log_counters()

    def _execute(self, cmd: Command) -> None:
        ev = self._ACCEPTS[cmd.kind]
        if self._fire(ev, f"command {cmd.request_id} from {cmd.issuer}") and ev is Event.CMD_HOLD:
            self._hold_cause = "command"

    def _check_stream(self) -> None:
        """A loop stall longer than mavlink.watchdog_s made the bridge hold and ask for the autopilot's
        hold mode; the bridge leaves re-entering offboard to us. Once setpoints flow again (the stall is
        cleared) and the vehicle is flying the formation, resume offboard (counted offboard_resumed).
        Without this one slow tick on a loaded machine left the vehicle loitering for the rest of the
        mission."""
        events = getattr(self.bridge, "stall_events", None)
        if events is None or self._stop_reason is not None:
            return
        n = sum(1 for e in list(events) if e.startswith("hold mode "))
        if n <= self._stalls_seen:
            return
        try:
            stalled = bool(self.bridge.streamer.stalled)
        except AttributeError:
            stalled = False
        if stalled or not self.worker.idle or self.lifecycle.state not in (State.FORMATION, State.MISSION,
                                                                           State.HOLD):
            return
        self._stalls_seen = n
        self.counters["offboard_resumed"] += 1
        log.warning("setpoint stream stalled (autopilot in %s): re-entering offboard", self.bridge.mode)
        self.worker.submit("resume_offboard", self._job_resume_offboard)

    def _job_resume_offboard(self) -> None:
        try:
            self.bridge.start_offboard()
        except Exception as exc:
            log.error("re-entering offboard failed: %s", exc)
            self.counters["offboard_resume_failed"] += 1

    def _check_link(self) -> None:
        if not self._link_up:
            return
        age = self.bridge.health().heartbeat_age_s
        if age > self.cfg.mavlink.link_lost_s:
            if "link_lost" not in self._health:
                self._health.add("link_lost")
                log.error("autopilot silent for %.1f s", age)
                self._fire(Event.LINK_LOST, f"no HEARTBEAT for {age:.1f} s")
        else:
            self._health.discard("link_lost")

    def _check_crash(self) -> None:
        """The autopilot reports a crash (HEARTBEAT system_status EMERGENCY, or a critical STATUSTEXT
        naming a crash after takeoff): the flight is over. Without this a crashed vehicle stayed in
        'mission' for minutes and then had its landing and hold refused."""
        if self.lifecycle.state not in AIRBORNE and self.lifecycle.state is not State.LANDED:
            return
        if self._airborne_since is None:
            return
        from firmware_bridge.telemetry import ArmedMode, StatusText

        reason = None
        am = self.bridge.telemetry.latest(ArmedMode)
        # (an EMERGENCY vehicle does not arm, so a HEARTBEAT saying so in the air is about this flight)
        if am is not None and am.system_status == MAV_STATE_EMERGENCY:
            reason = "autopilot state EMERGENCY"
        st = self.bridge.telemetry.latest(StatusText)
        if (st is not None and st is not self._text_at_takeoff and st.severity <= MAV_SEVERITY_CRITICAL
                and "crash" in st.text.lower()):
            reason = f"autopilot: {st.text}"
        if reason is None:
            return
        self.crash_reason = reason
        log.error("vehicle crashed (%s): fault, no more setpoints", reason)
        self.counters["crashes"] += 1
        self._fire(Event.CRASH, reason)

    def _control(self, est: Estimate | None, now: float) -> FollowerOutput | None:
        state = self.lifecycle.state
        leader_lost = bool(self.gate.leader_lost) if self.gate is not None else False
        if state is State.FORMATION:
            out = self.follower.step(est, leader_lost=False, hold_at=self._slot)
            # waiting for start: hold the slot whatever the trajectory says
            target = self._formation_target(now)
            self._waiting_above_takeoff = target is not None and target is not self._slot
            hold = target or out.cmd
            if hold is not None:
                sp, rep = self.follower.safety.apply(hold, now, est.pos_map_m if est else None,
                                                        est.vel_map_m_s if est else None)
                self.follower.reset_hold(sp)  # what was really sent: a later start blends from it
                self._send(sp)
                out = FollowerOutput(sp, self._slot, "command", safety=rep,
                                     formation_error_m=_dist(est, self._slot))
            self._slot_error_m = _dist(est, self._slot)
            return out
        if state is State.MISSION or state is State.HOLD:
            out = self.follower.step(est, leader_lost=leader_lost, hold_at=self._slot)
            if state is State.MISSION:
                if out.hold in ("stale", "leader_lost", "no_trajectory", "not_in_shape"):
                    if self._fire(Event.TRAJECTORY_STALE, out.hold):
                        self._hold_cause = "trajectory"
                else:
                    self._check_done(out, now, est)
            elif self._hold_cause != "command" and out.hold in (None, "ended"):
                self._fire(Event.TRAJECTORY_FRESH)
                self._hold_cause = None
            if self.lifecycle.state is State.HOLD and self._hold_cause == "command":
                base = self._held or out.cmd
                if base is not None:
                    sp, rep = self.follower.safety.apply(base, now, est.pos_map_m if est else None,
                                                            est.vel_map_m_s if est else None)
                    self.follower.reset_hold(sp)
                    out = FollowerOutput(sp, out.desired, "command", out.leader_pos_map_m,
                                         out.leader_heading_rad, out.leader_v_h_m_s, rep,
                                         out.formation_error_m)
            if out.cmd is not None:
                cmd = out.cmd
                if state is State.MISSION:
                    cmd = self._toward_spot(cmd, now, est)
                    if cmd is not out.cmd:  # the flight log records what was sent
                        out = dataclasses.replace(out, cmd=cmd)
                self._send(cmd)
            return out
        if state is State.LANDING and self._descent is not None:
            return self._send_descent(now, est)
        return None

    def _toward_spot(self, cmd: Setpoint, now: float, est: Estimate | None) -> Setpoint:
        """cmd moved by the part of the landing offset reached so far (it ramps to the offset, or back to
        zero, at LAND_MOVE_M_S with that velocity fed forward), then through the safety filter again."""
        goal = np.zeros(3) if self._land_offset is None else np.asarray(self._land_offset, dtype=float)
        dt = 0.0 if self._land_ramp_t_s is None else min(max(now - self._land_ramp_t_s, 0.0), 0.5)
        self._land_ramp_t_s = now
        if not goal.any() and not self._land_applied.any():
            return cmd
        # full speed, then an exponential tail over its last LAND_MOVE_TAU_S: cut off at full speed, the
        # vehicle overshot its spot by 0.3 m and began to land still moving (/tmp/s13t_1)
        self._land_applied, vff = ramp_toward(self._land_applied, goal, LAND_MOVE_M_S, LAND_MOVE_TAU_S, dt,
                                              0.002)
        sp = Setpoint(_t3(np.add(cmd.pos_map_m, self._land_applied)), _t3(np.add(cmd.vel_map_m_s, vff)),
                      cmd.acc_map_m_s2, cmd.yaw_rad)
        sp, _rep = self.follower.safety.apply(sp, now, est.pos_map_m if est else None,
                                              est.vel_map_m_s if est else None)
        return sp

    def _plan_descent(self, now: float) -> _Descent | None:
        """LANDING's offboard descent from the last setpoint, or None (LAND at once): no estimate or
        setpoint, already low, or a mapped obstacle below (the autopilot's LAND senses the ground)."""
        est, sp = self.estimate(), self._last_sp
        if est is None or sp is None or not self._in_offboard():
            return None
        floor = 0.0 if self.mission is None else float(self.mission.bounds_min_m[2])
        z_goal = floor + LAND_HANDOVER_AGL_M
        if est.pos_map_m[2] <= z_goal + LAND_HANDOVER_TOL_M:
            return None
        if column_blocked(self.map.obstacles(), est.pos_map_m, self.follower.safety.min_separation_m,
                          floor) is not None:
            return None
        x, y, z = sp.pos_map_m
        return _Descent(x, y, max(z, z_goal), now, z_goal, sp.yaw_rad)

    def _in_offboard(self) -> bool:
        """The autopilot flies the setpoint stream (its offboard mode, the stream running)."""
        from firmware_bridge.modes import OFFBOARD_MODE

        try:
            offboard = OFFBOARD_MODE[self.bridge.autopilot]
            return bool(self.bridge.streamer.running) and self.bridge.mode == offboard
        except (AttributeError, KeyError, TypeError):
            return False

    def _send_descent(self, now: float, est: Estimate | None) -> FollowerOutput:
        d = self._descent
        z = max(d.z_goal_m, d.z0_m - LAND_DESCENT_M_S * max(now - d.t0_s, 0.0))
        vz = -LAND_DESCENT_M_S if z > d.z_goal_m else 0.0
        sp, rep = self.follower.safety.apply(Setpoint((d.x_m, d.y_m, z), (0.0, 0.0, vz), (0.0, 0.0, 0.0),
                                                      d.yaw_rad), now,
                                             est.pos_map_m if est else None, est.vel_map_m_s if est else None)
        self._send(sp)
        return FollowerOutput(sp, None, None, safety=rep)

    def _descent_done(self) -> bool:
        """Worker side: the descent is over (cleared, or the autopilot's height is at the handover)."""
        d = self._descent
        if d is None:
            return True
        ap = self.autopilot_estimate()
        return ap is not None and ap.pos_map_m[2] <= d.z_goal_m + LAND_HANDOVER_TOL_M

    def landing_offset(self) -> np.ndarray:
        """Horizontal move from the final slot to this vehicle's landing spot, as the worker computes it."""
        from swarmpilot.daemon.follower import landing_offset_of

        return landing_offset_of(*self._spot_inputs())

    def _spot_inputs(self) -> tuple:
        """landing_offset_of's arguments from this tick's shape, path, map and mission bounds."""
        m = self.mission
        return (self.vid, self.follower._shape, self.follower._path, LAND_SPACING_M, self.map.obstacles(),
                LAND_WALL_CLEARANCE_M, None if m is None else (m.bounds_min_m, m.bounds_max_m))

    def _spot_job(self) -> None:
        """Compute the landing spot on the worker thread from this tick's inputs, so the loop keeps
        streaming: ten daemons spreading ten spots in a 1.8 m corridor at once (0.1-1 s each on shared
        cores) stalled their streams into PX4's hold, and the vehicles met (/tmp/s10p)."""
        from swarmpilot.daemon.follower import landing_offset_of

        args = self._spot_inputs()
        self._spot_pending = True
        self._spot_gen += 1
        gen = self._spot_gen  # a result for an earlier arrival at the target is not taken

        def job() -> None:
            try:
                off = landing_offset_of(*args)
            except Exception as exc:  # no spread: land at the final slot
                log.error("landing spot: %s; landing at the final slot", exc)
                off = np.zeros(3)
            self._land_spot = (gen, off)

        self.worker.submit("landing_spot", job)

    def _check_done(self, out: FollowerOutput, now: float, est: Estimate | None = None) -> None:
        """Done when the virtual leader stands inside the target sphere (the trajectory ended there, or
        the planner keeps publishing a standing leader) for at_target_settle_s."""
        m = self.mission
        if m is None or out.leader_pos_map_m is None:
            self._at_target_since = None
            return
        to_target = float(np.linalg.norm(np.subtract(out.leader_pos_map_m, m.target_pos_map_m)))
        inside = to_target <= m.target_radius_m
        standing = out.hold == "ended" or (out.leader_v_h_m_s is not None and out.leader_v_h_m_s < 0.02)
        if not (inside and standing):
            self._at_target_since = None
            self._land_offset = None
            self._spot_pending = False
            return
        fc = self.cfg.follower
        if self._at_target_since is None:
            self._at_target_since = now
            log.info("mission %s: the leader is in the target", m.name)
            if fc.at_target == "land":
                self._spot_job()
        if fc.at_target == "land" and self._land_spot is not None and self._land_spot[0] == self._spot_gen:
            off, self._land_spot = self._land_spot[1], None
            self._spot_pending = False
            if float(np.linalg.norm(off)) > 0.005:
                self._land_offset = off
                self.counters["landing_spot_moved"] += 1
                log.info("landing spot %.2f m from the final slot (spacing %.2f m)",
                         float(np.linalg.norm(off)), LAND_SPACING_M)
        if self._spot_pending:
            return  # no landing before the spot is known
        if fc.at_target == "land" and now - self._at_target_since >= fc.at_target_settle_s:
            # A vehicle still far from its final slot (it lagged: a simulator behind real time, a wind
            # gust) first flies there, up to AT_TARGET_WAIT_S, instead of landing where it is.
            err = out.formation_error_m
            if self._land_offset is not None and out.desired is not None and est is not None:
                err = float(np.linalg.norm(np.subtract(est.pos_map_m,
                                                       np.add(out.desired.pos_map_m, self._land_offset))))
            moving = est is not None and float(np.linalg.norm(est.vel_map_m_s[:2])) > AT_SPOT_SPEED_M_S
            if (((err is not None and err > AT_SLOT_TOL_M) or moving)
                    and now - self._at_target_since < fc.at_target_settle_s + AT_TARGET_WAIT_S):
                return
            self._fire(Event.MISSION_DONE, "leader in the target, trajectory ended")

    def _send(self, sp: Setpoint) -> None:
        from firmware_bridge import MapSetpoint

        self._last_sp = sp
        pos, vel = sp.pos_map_m, sp.vel_map_m_s
        corr = self._kf_correction()
        if corr is not None:
            pos = (pos[0] + corr[0], pos[1] + corr[1], pos[2] + corr[2])
            if vel is not None and self.est_source == "autopilot_fix":
                vel = _t3(np.add(vel, self._drift_rate_now()))  # the setpoint moves with the drift too
        self.bridge.set_setpoint(MapSetpoint(pos, sp.yaw_rad, vel, sp.acc_map_m_s2))

    # outputs -------------------------------------------------------------------------------------
    def _publish_state(self, est: Estimate | None, out: FollowerOutput | None) -> None:
        from firmware_bridge.telemetry import Battery

        health = set(self._health)
        if est is None:
            health.add("no_estimate")
            pos, vel, yaw, cov = tuple(self.cfg.frame.origin_map_m), (0.0, 0.0, 0.0), 0.0, 1.0e4
        else:
            pos, vel, yaw, cov = est.pos_map_m, est.vel_map_m_s, est.yaw_rad, EST_COV_M2
        pos_cov = ((cov, 0.0, 0.0), (0.0, cov, 0.0), (0.0, 0.0, cov))
        if est is not None and est.pos_cov_m2 is not None:
            c = est.pos_cov_m2
            pos_cov = (_t3(c[0]), _t3(c[1]), _t3(c[2]))
        try:
            stalled = bool(self.bridge.streamer.stalled)
        except AttributeError:
            stalled = False
        if stalled:
            health.add("setpoint_stream_stalled")
        bat = self.bridge.telemetry.latest(Battery)
        bv = bat.voltage_v if bat is not None and math.isfinite(bat.voltage_v) else None
        bf = bat.remaining_frac if bat is not None and math.isfinite(bat.remaining_frac) else None
        ferr = out.formation_error_m if out is not None else None
        try:
            msg = VehicleState(
                id=self.vid, t_s=self.clock(), pos_map_m=_t3(pos), vel_map_m_s=_t3(vel), yaw_rad=float(yaw),
                pos_cov_m2=pos_cov,
                lifecycle=WIRE_NAME[self.lifecycle.state], mode=(self.bridge.mode or "")[:32],
                armed=bool(self.bridge.armed), battery_v=bv,
                battery_frac=min(max(bf, 0.0), 1.0) if bf is not None else None,
                health=tuple(sorted(health)), leader_id=self.gate.leader_id if self.gate else "",
                leader_epoch=self.gate.epoch if self.gate else 0,
                formation_error_m=ferr if self.lifecycle.state in AIRBORNE else None)
            self.session.publish_state(msg)
        except InputError as exc:
            self.counters["state_not_published"] += 1
            log.warning("vehicle state not published: %s", exc)

    def _log_tick(self, est: Estimate | None, out: FollowerOutput | None, now: float) -> None:
        tm = self.follower.traj_msg
        t_eval = out.t_s if out is not None and out.t_s is not None else now
        self.flightlog.write(
            "tick", t_s=t_eval, lifecycle=self.lifecycle.state.value,
            est=None if est is None else {"pos_map_m": est.pos_map_m, "vel_map_m_s": est.vel_map_m_s,
                                          "yaw_rad": est.yaw_rad, "autopilot_t_s": est.autopilot_t_s,
                                          "source": est.source, "pos_cov_m2": est.pos_cov_m2},
            kf=self._kf_est.as_dict() if self._kf_est is not None else None,
            ap=None if self.kf is None or self._ap_est is None else {
                "pos_map_m": self._ap_est.pos_map_m, "vel_map_m_s": self._ap_est.vel_map_m_s,
                "autopilot_t_s": self._ap_est.autopilot_t_s},
            kf_correction_m=self._kf_correction(count=False),
            desired=out.desired.as_dict() if out is not None and out.desired is not None else None,
            cmd=out.cmd.as_dict() if out is not None and out.cmd is not None else None,
            leader=None if out is None or out.leader_pos_map_m is None else {
                "pos_map_m": out.leader_pos_map_m, "heading_rad": out.leader_heading_rad,
                "v_h_m_s": out.leader_v_h_m_s},
            traj=None if tm is None else {"epoch": tm.epoch, "seq": tm.seq,
                                          "age_s": self.follower.trajectory_age_s},
            hold=out.hold if out is not None else None,
            safety={"active": out.safety.active, "nearest_id": out.safety.nearest_id,
                    "nearest_m": out.safety.nearest_m} if out is not None else None,
            formation_error_m=out.formation_error_m if out is not None else None)

    def all_counters(self) -> dict[str, int]:
        c = Counter(self.counters)
        c.update({k: v for k, v in self.follower.counters.items() if v})
        c["safety_interventions"] = self.follower.safety.interventions
        c["safety_wall_limited"] = self.follower.safety.wall_limited
        for src in self.counter_sources:
            c.update(src())
        return dict(c)

    def log_counters(self) -> None:
        drops = getattr(self.session, "counters", None)
        snap: dict[str, dict[str, int]] = {}
        if drops is not None and hasattr(drops, "dropped"):
            for (kind, reason), n in drops.dropped().items():
                snap.setdefault(kind, {})[reason] = n
        self.flightlog.write("counters", drops=snap, daemon=self.all_counters())


def _dist(est: Estimate | None, sp: Setpoint | None) -> float | None:
    if est is None or sp is None:
        return None
    return float(np.linalg.norm(np.subtract(est.pos_map_m, sp.pos_map_m)))


def _t3(v) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def _accepted_pairs() -> frozenset:
    from swarmpilot.daemon import lifecycle as lc

    return frozenset(lc._T)


_AIRBORNE_WIRE = frozenset(WIRE_NAME[st] for st in AIRBORNE)


@functools.cache
def _ring_cameras() -> dict[str, Any]:
    """The camera ring's mountings by name (vision.camera.ring_cameras: the simulator's, and the default
    for real vehicles until camera files are configured)."""
    from swarmpilot.vision.camera import ring_cameras

    return {c.name: c for c in ring_cameras()}
