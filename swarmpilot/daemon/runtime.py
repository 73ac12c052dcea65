"""swarmpilotd's process: open Zenoh and the autopilot link, run the loops, stop cleanly on SIGTERM."""

from __future__ import annotations

import logging
import os
import signal
import threading
import time
from typing import Any

from swarmpilot.daemon.config import DaemonConfig

log = logging.getLogger(__name__)


def _install_signals(on_signal: Any) -> None:
    def handler(signum: int, _frame: Any) -> None:
        on_signal("sigterm" if signum == signal.SIGTERM else "sigint")

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)


def run_daemon(cfg: DaemonConfig) -> int:
    """Run until stopped; returns the exit status (docs/daemon.md)."""
    from swarmpilot.comms.election import Candidate
    from swarmpilot.comms.session import SwarmSession
    from swarmpilot.daemon.flightlog import FlightLog
    from swarmpilot.daemon.sdnotify import SystemdNotifier

    os.environ.setdefault("MAVLINK20", "1")
    flightlog = FlightLog(cfg.log.dir, cfg.node_id).open()
    notifier = SystemdNotifier().open()
    stop_reason: list[str] = []
    stopped = threading.Event()
    session = SwarmSession(cfg.comms_config(), cfg.node_id)
    daemon = None
    planner = None
    perception = None
    code = 0

    def on_signal(reason: str) -> None:
        if stop_reason and daemon is not None:
            log.warning("second %s: exiting now", reason)
            stopped.set()
        stop_reason.append(reason)
        if daemon is not None:
            daemon.request_stop(reason)
        else:
            stopped.set()

    _install_signals(on_signal)
    try:
        try:
            session.open()
        except Exception as exc:
            log.error("zenoh: %s", exc)
            flightlog.write("stop", reason="fatal", exit_code=1, lifecycle=None)
            return 1
        from swarmpilot.comms.mapstore import MapStore

        store = MapStore()
        if cfg.is_vehicle:
            from firmware_bridge import Bridge
            from swarmpilot.daemon.vehicle import VehicleDaemon

            bridge = Bridge(cfg.bridge_config(), log=lambda s: log.info("bridge: %s", s))
            daemon = VehicleDaemon(cfg, bridge=bridge, session=session, flightlog=flightlog,
                                   notifier=notifier,
                                   map_store=store)
            if stop_reason:
                daemon.request_stop(stop_reason[0])
            daemon.start(serve_epoch=not cfg.planner.candidate)
            if cfg.perception.source == "sitl_udp" and cfg.perception.port is not None:
                from swarmpilot.daemon.perception import UdpPerception

                def on_obstacle(ob: Any) -> None:
                    if store.get(ob.id) is None:
                        store.put(ob)
                        session.put_obstacle(ob)
                        flightlog.write("obstacle", id=ob.id,
                                        vertices_m=[list(v) for v in ob.vertices_map_m()])
                        log.info("sensed obstacle %s published", ob.id)

                perception = UdpPerception(cfg.perception.port, cfg.node_id, on_obstacle, time.time,
                                           on_fix=daemon.add_global_fix,
                                           on_detections=daemon.add_detections).open()
                pc = perception
                daemon.counter_sources.append(
                    lambda: {"bad_perception": pc.bad, "sensed_obstacles": pc.received,
                             "global_fixes": pc.fixes, "camera_frames": pc.frames})
        if cfg.planner.candidate:
            from swarmpilot.daemon.planner_service import PlannerService

            host = daemon
            planner = PlannerService(session, Candidate(cfg.planner.priority, cfg.node_id),
                                     flightlog=flightlog,
                                     busy=host.in_critical_sequence if host is not None else None,
                                     replan_rate_hz=cfg.planner.replan_rate_hz, map_store=store,
                                     join_map=daemon is None).start()
        if daemon is None:
            notifier.ready(f"planner {cfg.node_id}")
            while not stopped.wait(0.5):
                notifier.watchdog()
        else:
            period = 1.0 / cfg.follower.rate_hz
            next_t = time.monotonic()
            while not stopped.is_set() and not daemon.done.is_set():
                daemon.tick()
                next_t += period
                delay = next_t - time.monotonic()
                if delay < 0:  # overran (CPU starved): resynchronise, do not burst
                    next_t = time.monotonic()
                    delay = 0.0
                # a new trajectory wakes the loop early (an extra tick; the period grid stays)
                if daemon.wake.wait(delay):
                    daemon.wake.clear()
            code = daemon.exit_code
            daemon.log_counters()
            drops = {f"{k}/{r}": n for (k, r), n in session.counters.dropped().items()}
            log.info("stopping: daemon counters %s; dropped samples %s", daemon.all_counters(),
                     drops or "none")
            if daemon.lifecycle.state.value == "failed" and not stop_reason:
                code = 1
    finally:
        notifier.stopping()
        if planner is not None:
            planner.stop()
        if perception is not None:
            perception.close()
        if daemon is not None:
            daemon.worker.stop(timeout_s=1.0)
            try:
                daemon.bridge.close()
            except Exception as exc:
                log.warning("bridge close: %s", exc)
        session.close()
        flightlog.write("stop", reason=stop_reason[0] if stop_reason else "fatal", exit_code=code,
                        lifecycle=daemon.lifecycle.state.value if daemon is not None else None)
        flightlog.close()
        notifier.close()
    return code
