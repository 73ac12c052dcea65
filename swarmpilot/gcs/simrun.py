"""`sim run`: the whole system on loopback as separate processes, supervised, flown, summarised.

Processes: one `swarmpilot-sitl --mission` (all vehicles, PX4 ports, ground truth side channel), one
planner-only `swarmpilotd` per ground-station candidate, one `swarmpilotd` per vehicle (some of them
planner candidates). This process is the ground station: it joins the same Zenoh bus, starts the mission
with the same code as `swarmpilot mission start`, watches the flight, stops everything, and writes the
run directory with swarmpilot.evaluation (summary.json, trajectories.csv from the ground truth, plots).

Run directory: config/ (generated daemon configs), logs/<process>.log (stdout+stderr), flight/
(daemons' flight logs), ground_truth.jsonl, bus.jsonl (leader trajectories and leader changes seen by the
ground station), summary.json, trajectories.csv, slots.csv, events.json, plots.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from swarmpilot.errors import InputError

ROOT = Path(__file__).resolve().parents[2]


def mavlink_ports(instance: int) -> tuple[int, int]:
    """(port the vehicle sends to = the daemon's udpin, port the vehicle listens on), DESIGN 8."""
    if instance < 10:
        return 14540 + instance, 14580 + instance
    return 15540 + instance, 15580 + instance


PERCEPTION_PORT_BASE = 17540  # sitl sends sensed obstacles of instance i to 127.0.0.1:17540+i


# On loopback a silent autopilot means a starved simulator, not a lost radio: on a loaded machine the
# simulator ran at 0.2-0.4x real time and its heartbeats paused > 5 s (the daemon default), so every
# vehicle took a link-loss landing mid-mission (/tmp/srI2..4). Give it longer.
SIM_LINK_LOST_S = 15.0
# The bridge's stall watchdog (mavlink.watchdog_s, 0.5 s by default) holds the vehicle when the daemon's
# loop stops refreshing its setpoint. Ten daemons sharing two cores with the simulator and a planner
# paused together for > 0.5 s (three stalled at the same instant, /tmp/s10n), and one vehicle holding
# inside a formation at 0.4 m spacing was flown into (/tmp/s10m). On its own computer a daemon does not
# see such gaps; here 1 s.
SIM_WATCHDOG_S = 1.0


SIM_CAMERA_RATE_HZ = 15.0  # the camera rings' frame rate (DESIGN 6: WhyCon-class detectors run 15-30 Hz)


@dataclass(frozen=True)
class SimRunOptions:
    """first_instance: sitl instance of the first vehicle (ports per DESIGN 8); zenoh_port: first of the
    consecutive 127.0.0.1 TCP ports (this process, then each daemon); candidates: planner candidates as
    node ids (text = planner-only node, digits = a vehicle), best first; max_flight_s: wall-clock limit
    of the flight after start; kill_leader_after_s: SIGKILL the elected planner's process this long
    after the mission started (failover test)."""

    first_instance: int = 0
    zenoh_port: int = 17300
    swarm: str = "sim"
    candidates: tuple[str, ...] = ("gcs", "1")
    max_flight_s: float = 300.0
    startup_timeout_s: float = 90.0
    kill_leader_after_s: float | None = None
    camera_rate_hz: float = SIM_CAMERA_RATE_HZ  # the sitl's camera rings (0: off)
    daemon_cmd: tuple[str, ...] | None = None  # replaces `python -m swarmpilot.daemon.main` (tests)
    sitl_cmd: tuple[str, ...] | None = None
    sitl_args: tuple[str, ...] = ()
    plots: bool = True
    log_level: str = "info"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.camera_rate_hz) and 0.0 <= self.camera_rate_hz <= 60.0):
            raise InputError(f"--camera-rate: must be in [0, 60] Hz, got {self.camera_rate_hz}")
        if not 0 <= self.first_instance <= 200:
            raise InputError(f"--first-instance: must be in [0, 200], got {self.first_instance}")
        if not 1024 <= self.zenoh_port <= 65000:
            raise InputError(f"--zenoh-port: must be in [1024, 65000], got {self.zenoh_port}")
        if not 1.0 <= self.max_flight_s <= 36000.0:
            raise InputError(f"--max-time: must be in [1, 36000] s, got {self.max_flight_s:g}")
        if not self.candidates:
            raise InputError("--candidates: at least one planner candidate is needed")


# ---------------------------------------------------------------------------------------------
# CPU priority of the children (nice values). The simulator is the vehicles' physics and autopilots:
# when it starves, every vehicle lags its commands at once (in /tmp/srJ1 the planner's 2.3 s first solve
# and the daemons left it 0.33x real time for the first seconds of the mission, the slots ran 2 m ahead
# and the fleet overshot into a wall). A real autopilot has its own CPU; here it gets the priority.
# Negative values need CAP_SYS_NICE and fall back to 0. Planner nodes run at +5: a solve that waits
# costs a later plan (the followers fly the previous trajectory), a daemon that waits costs its setpoint
# stream (ten daemons beside a planner solving at equal priority stalled one into PX4's hold in flight,
# /tmp/s10m). Their solver is built before takeoff (the ground station waits for alive/ready), when
# the fleet needs little CPU (at +5 during takeoff the build took 20 s instead of 2 s, /tmp/srJ3).
SITL_NICE = -15
PLANNER_NICE = 5
PLANNER_READY_S = 240.0  # how long sim run waits for a planner whose solver is built (before takeoff), s
SIM_RUN_STALE_AFTER_S = 2.0  # follower.stale_after_s of the simulated vehicles (see VehicleConfigs)
SIM_RUN_LEAD_S = 0.06  # follower.lead_s of the simulated vehicles (see VehicleConfigs)


def _renice(pid: int, nice: int) -> int:
    """Set a child's nice value; returns the one it got (0 when lowering is not permitted)."""
    if nice == 0:
        return 0
    try:
        os.setpriority(os.PRIO_PROCESS, pid, nice)
        return nice
    except (OSError, AttributeError):
        return 0


class Supervised:
    """A child process with its log file; stopped by SIGTERM then SIGKILL.

    Each child gets a process group of its own (the terminal's Ctrl-C reaches only the ground station,
    which then stops the children in order), but not a session of its own: with the kernel's autogroup
    scheduling every new session is a separate CPU group of equal weight, so seven children had seven
    equal shares and nice values could not give the simulator priority."""

    def __init__(self, name: str, argv: Sequence[str], log_path: Path, env: dict[str, str],
                 nice: int = 0) -> None:
        self.name = name
        self.argv = list(argv)
        self.log_path = log_path
        self._log = log_path.open("w")
        self.popen = subprocess.Popen(
            self.argv,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
            cwd=str(ROOT),
            process_group=0,
        )
        self.nice = _renice(self.popen.pid, nice)
        self.expected_exit = False
        self.killed_by_test = False
        self.terminated = False  # SIGTERM sent once: a second one could hit the child's interpreter
        # shutdown, where Python has restored the default action, and kill it mid-cleanup

    @property
    def pid(self) -> int:
        return self.popen.pid

    def poll(self) -> int | None:
        return self.popen.poll()

    def signal(self, sig: int) -> None:
        if self.popen.poll() is None:
            try:
                self.popen.send_signal(sig)
            except ProcessLookupError:
                pass

    def terminate(self) -> None:
        self.expected_exit = True
        if not self.terminated:
            self.terminated = True
            self.signal(signal.SIGTERM)

    def stop(self, timeout_s: float) -> int | None:
        self.terminate()
        try:
            self.popen.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.signal(signal.SIGKILL)
            try:
                self.popen.wait(5.0)
            except subprocess.TimeoutExpired:
                pass
        self._log.close()
        return self.popen.returncode

    def tail(self, n: int = 5) -> str:
        try:
            lines = self.log_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return " | ".join(lines[-n:])


class GroundTruthTail:
    """Reads the simulator's ground-truth file as it grows; stamps each line with the read time."""

    def __init__(self, path: Path, clock: Callable[[], float] = time.time) -> None:
        self.path = path
        self.clock = clock
        self.lines: list[Any] = []
        self.bad = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="gt-tail", daemon=True)
        self._lock = threading.Lock()

    def start(self) -> GroundTruthTail:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.ident is not None:  # started (a run that failed before it never was)
            self._thread.join(timeout=3.0)
        self._read_available(final=True)

    def latest(self) -> Any | None:
        with self._lock:
            return self.lines[-1] if self.lines else None

    def recent_rtf(self, window_s: float = 5.0) -> float | None:
        """Simulated seconds per wall second over the last window (read stamps), None if too few lines."""
        with self._lock:
            if len(self.lines) < 2 or self.lines[-1].wall_s - self.lines[0].wall_s < window_s:
                return None
            last = self.lines[-1]
            k = len(self.lines) - 1
            while k > 0 and last.wall_s - self.lines[k].wall_s < window_s:
                k -= 1
            first = self.lines[k]
        span = last.wall_s - first.wall_s
        return (last.t_sim_s - first.t_sim_s) / span if span > 0 else None

    _f: Any = None
    _buf: str = ""

    def _read_available(self, final: bool = False) -> None:
        from swarmpilot.gcs.runtables import parse_ground_truth

        if self._f is None:
            try:
                self._f = self.path.open("r")
            except OSError:
                return
        chunk = self._f.read()
        if not chunk:
            return
        now = self.clock()
        self._buf += chunk
        *complete, self._buf = self._buf.split("\n")
        if final and self._buf:
            complete.append(self._buf)
            self._buf = ""
        out = []
        for text in complete:
            try:
                ln = parse_ground_truth(json.loads(text), now)
            except ValueError:
                ln = None
            if ln is None:
                self.bad += 1
            else:
                out.append(ln)
        with self._lock:
            self.lines.extend(out)

    def _run(self) -> None:
        while not self._stop.wait(0.01):
            try:
                self._read_available()
            except Exception:  # noqa: BLE001 - a torn read is retried at the next poll
                self.bad += 1


# ---------------------------------------------------------------------------------------------
@dataclass
class RunResult:
    out: Path
    summary: dict[str, Any]
    exit_codes: dict[str, int | None] = field(default_factory=dict)


class SimRun:
    def __init__(
        self,
        mission_path: str,
        out: Path,
        options: SimRunOptions | None = None,
        say: Callable[[str], None] | None = None,
        progress: Callable[[str], None] | None = None,
    ) -> None:
        from swarmpilot.config import load_mission

        self.mission_path = mission_path
        self.mission = load_mission(mission_path)
        self.out = out
        self.opt = options or SimRunOptions()
        self.say = say or (lambda m: print(f"sim run: {m}", file=sys.stderr))
        self.progress = progress
        self.ids = [f.id for f in self.mission.formation.followers]
        self.instance_of = {vid: self.opt.first_instance + k for k, vid in enumerate(self.ids)}
        vehicle_cands = [c for c in self.opt.candidates if c.isdigit()]
        for c in vehicle_cands:
            if int(c) not in self.ids:
                raise InputError(f"--candidates: vehicle {c} is not in the formation {self.ids}")
        # A vehicle candidate N is a planner-only node "vN" beside vehicle N's daemon (on a drone: a second
        # swarmpilotd unit on its companion computer), not a planner inside the vehicle daemon: there its
        # solver build (8-26 s of CPU under load) and solves starved the 25 Hz follower loop of the GIL
        # until PX4 left offboard (/tmp/srJ6).
        self.planner_nodes = [f"v{c}" if c.isdigit() else c for c in self.opt.candidates]
        self.gcs_candidates = self.planner_nodes
        self.priority = {c: 10 * k for k, c in enumerate(self.planner_nodes)}
        self.procs: dict[str, Supervised] = {}
        self.received: list[tuple[float, Any]] = []
        self.leader_changes: list[dict[str, Any]] = []
        self._rec_lock = threading.Lock()
        self.end_status: str | None = None
        self.notes: dict[str, Any] = {}
        self.flying = False  # every vehicle was started
        self.tail: GroundTruthTail | None = None
        self._rtf_warned = False
        self.landing_wall_s: float | None = None  # first vehicle to land after the start
        self.start_wall_s: float | None = None  # every vehicle flying the mission

    # configuration ---------------------------------------------------------------------------
    def _ports(self) -> dict[str, int]:
        names = ["gcs-station", *self.gcs_candidates, *[str(v) for v in self.ids]]
        return {n: self.opt.zenoh_port + k for k, n in enumerate(names)}

    def _zenoh_section(self, name: str, ports: dict[str, int]) -> dict[str, Any]:
        # Everyone listens on its own port and connects to every port before it (a full mesh that does
        # not depend on gossip), with multicast off and a 1 s lease (hung peers noticed in ~1 s).
        mine = ports[name]
        return {
            "listen": [f"tcp/127.0.0.1:{mine}"],
            "connect": [f"tcp/127.0.0.1:{p}" for n, p in ports.items() if p < mine],
            "multicast": False,
            "lease_ms": 1000,
        }

    def write_configs(self) -> dict[str, Path]:
        cfg_dir = self.out / "config"
        cfg_dir.mkdir(parents=True, exist_ok=True)
        flight = (self.out / "flight").resolve()
        ports = self._ports()
        spawn = self.mission.spawn_positions_map_m()
        paths: dict[str, Path] = {}
        for c in self.gcs_candidates:
            data = {
                "version": 1,
                "id": c,
                "swarm": self.opt.swarm,
                "zenoh": self._zenoh_section(c, ports),
                "planner": {"candidate": True, "priority": self.priority[c]},
                "log": {"dir": str(flight), "level": self.opt.log_level},
            }
            paths[c] = cfg_dir / f"planner-{c}.yaml"
            paths[c].write_text(yaml.safe_dump(data, sort_keys=False))
        for k, vid in enumerate(self.ids):
            inst = self.instance_of[vid]
            udpin, _ = mavlink_ports(inst)
            name = str(vid)
            data = {
                "version": 1,
                "id": vid,
                "swarm": self.opt.swarm,
                "mavlink": {"url": f"udpin:127.0.0.1:{udpin}", "autopilot": "px4",
                            "link_lost_s": SIM_LINK_LOST_S, "watchdog_s": SIM_WATCHDOG_S},
                "frame": {"origin_map_m": [float(x) for x in spawn[k]]},
                "zenoh": self._zenoh_section(name, ports),
                "planner": {
                    "candidate": False,
                },
                "perception": {"source": "sitl_udp", "port": PERCEPTION_PORT_BASE + inst},
                "log": {"dir": str(flight), "level": self.opt.log_level},
            }
            # lead_s: on straights at 0.7 m/s the vehicles trailed their commands by 0.10 m (0.14 s;
            # truth against the command at the same wall time, /tmp/srX1) while a bare bridge tracks
            # a 0.7 m/s ramp on the sitl to 0.01 m; commanding the slot 0.12 s ahead put the truth on
            # the slot along track (srX2: formation error mean 0.0995 -> 0.080 m). Since the acceleration
            # feed-forward gain (1 + MPC_XY_VEL_D_ACC) they track their commands within 0.01-0.04 m, and
            # 0.12 s put them 0.02-0.14 m (median) ahead of their slots (/tmp/s34c_1, s35t_1): 0.06 s.
            # stale_after_s: the planner runs at nice PLANNER_NICE beside ten daemons on two cores; a
            # 1.2 s gap in its publications stopped corridor-10 dead at 0.5 m/s in a corner, and the
            # re-blend 0.15 s later pushed a rear follower to 0.16 m from the wall (/tmp/s36t_1). Every
            # plan runs seconds past its publication (to the target), and leader loss holds at once.
            data["follower"] = {"drag_ff_1_s": self._drag_ff_1_s(), "lead_s": SIM_RUN_LEAD_S,
                                "stale_after_s": SIM_RUN_STALE_AFTER_S}
            if self.mission.global_fix is not None:
                # The autopilot's flow estimate drifts (0.2-0.5 m in a flight at the sitl's defaults): the
                # daemons fly it corrected by the drift observed against the mission's global fixes (the
                # simulator sends them). Not onboard_kf: four filters and a planner starve two cores.
                # max_correction_m: the sitl's flow estimate drifts ~0.9 m (1 sigma) in 40 s of flight
                # and ~2.5 m in 80 s (bias walk 0.006 m/s/sqrt(s), 2 % scale); the 1 m default clamp let
                # a vehicle fly 0.4 m off its slot into a wall (/tmp/srK7), a 3 m clamp let one holding
                # for 75 s drift 1.9 m into the door wall (srU1), and a 10 m clamp was reached after 2.5
                # minutes of hovering while corridor-10's planner warmed up on a loaded machine: the
                # clamped part of the drift became motion, into a neighbour (/tmp/s10g). ~T^1.5 growth:
                # 50 m covers ~8 minutes. The fix gate rejects outliers.
                # The simulator's camera rings (--cameras) feed the same drift filter through the
                # neighbours' broadcast states (relative_localization, on by default).
                # lag_prior_s: the sitl vehicle's estimate lag, as a real vehicle's would come from its logs
                data["estimation"] = {"source": "autopilot_fix", "max_correction_m": 50.0,
                                      "lag_prior_s": self._sim_vehicle_value("est_lag_s")}
            paths[name] = cfg_dir / f"vehicle-{vid}.yaml"
            paths[name].write_text(yaml.safe_dump(data, sort_keys=False))
        return paths

    def _sim_vehicle(self) -> Any:
        """The sitl's --vehicle if given, else its default vehicle file."""
        from sitl.vehicle_config import load_vehicle

        args = list(self.opt.sitl_args)
        name = args[args.index("--vehicle") + 1] if "--vehicle" in args[:-1] else "sih-quadx"
        return load_vehicle(name)

    def _drag_ff_1_s(self) -> float:
        """The simulated vehicle's drag per mass (the daemon feeds it forward; a real drone's comes from
        its flight logs)."""
        v = self._sim_vehicle()
        return round(float(v.drag_n_per_m_s) / float(v.mass_kg), 4)

    def _sim_vehicle_value(self, name: str) -> float:
        return round(float(getattr(self._sim_vehicle(), name)), 4)

    # processes -------------------------------------------------------------------------------
    def _env(self) -> dict[str, str]:
        env = dict(os.environ, PYTHONUNBUFFERED="1", MAVLINK20="1")
        env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        return env

    def _spawn(self, name: str, argv: Sequence[str], nice: int = 0) -> Supervised:
        logs = self.out / "logs"
        logs.mkdir(parents=True, exist_ok=True)
        p = Supervised(name, argv, logs / f"{name}.log", self._env(), nice)
        self.procs[name] = p
        return p

    def start_processes(self, cfgs: dict[str, Path]) -> None:
        sitl = list(self.opt.sitl_cmd or (sys.executable, "-m", "sitl.cli"))
        gt = (self.out / "ground_truth.jsonl").resolve()
        self._spawn(
            "sitl",
            [
                *sitl,
                "--mission",
                str(Path(self.mission_path).resolve()),
                "--first-instance",
                str(self.opt.first_instance),
                "--ground-truth",
                str(gt),
                "--no-gcs-link",
                "--cameras",
                str(self.opt.camera_rate_hz),
                *self.opt.sitl_args,
            ],
            SITL_NICE,
        )
        daemon = list(self.opt.daemon_cmd or (sys.executable, "-m", "swarmpilot.daemon.main"))
        for c in self.gcs_candidates:
            self._spawn(f"planner-{c}", [*daemon, "--config", str(cfgs[c].resolve())], PLANNER_NICE)
        for vid in self.ids:
            self._spawn(f"vehicle-{vid}", [*daemon, "--config", str(cfgs[str(vid)].resolve())])
        self.say(
            f"started {len(self.procs)} processes: "
            + ", ".join(f"{n} (pid {p.pid}{f', nice {p.nice:+d}' if p.nice else ''})"
                        for n, p in self.procs.items())
        )

    def check_processes(self) -> None:
        for p in self.procs.values():
            rc = p.poll()
            if rc is not None and not p.expected_exit and not p.killed_by_test:
                raise InputError(f"process {p.name} exited with status {rc}: {p.tail(3)}")

    def stop_processes(self) -> dict[str, int | None]:
        """Daemons and planners first, all at once (SIGTERM: airborne vehicles land or hold, then the
        daemon exits), then the simulator, so no vehicle loses its autopilot while landing."""
        codes: dict[str, int | None] = {}
        nodes = [n for n in self.procs if n != "sitl"]
        for n in nodes:
            self.procs[n].terminate()
        for n in nodes:
            codes[n] = self.procs[n].stop(timeout_s=30.0)
        if "sitl" in self.procs:
            codes["sitl"] = self.procs["sitl"].stop(timeout_s=10.0)
        return codes

    # recording -------------------------------------------------------------------------------
    def _on_bus(self, kind: str, msg: Any) -> None:
        if kind == "state":
            if self.flying and self.landing_wall_s is None and msg.lifecycle in ("landing", "landed"):
                self.landing_wall_s = time.time()
                self.say(f"vehicle {msg.id} is landing: end of the evaluated flight")
            return
        if kind != "trajectory":
            return
        now = time.time()
        with self._rec_lock:
            prev = self.received[-1][1] if self.received else None
            self.received.append((now, msg))
            if prev is None or (prev.planner_id, prev.epoch) != (msg.planner_id, msg.epoch):
                self.leader_changes.append({"wall_s": now, "planner_id": msg.planner_id, "epoch": msg.epoch})
                self.say(f"leader {msg.planner_id} epoch {msg.epoch}")

    def _leader_process(self, board: Any) -> Supervised | None:
        lead = board.snapshot()["leader"]
        if lead is None:
            return None
        pid = lead["planner_id"]
        return self.procs.get(f"planner-{pid}") or self.procs.get(f"vehicle-{pid}")

    # the run ---------------------------------------------------------------------------------
    def run(self) -> RunResult:
        from swarmpilot.comms.session import CommsConfig, SwarmSession
        from swarmpilot.comms.zconfig import loopback_overrides
        from swarmpilot.gcs.board import StatusBoard
        from swarmpilot.gcs.missionctl import MissionStarter, MissionStartError, StartTimeouts

        self.out.mkdir(parents=True, exist_ok=True)
        cfgs = self.write_configs()
        ports = self._ports()
        conf = CommsConfig(swarm=self.opt.swarm, zenoh_overrides=loopback_overrides(ports["gcs-station"]))
        session = SwarmSession(conf, "gcs-station")
        tail = GroundTruthTail(self.out / "ground_truth.jsonl")
        self.tail = tail
        codes: dict[str, int | None] = {}
        t_start = time.monotonic()
        try:
            try:
                session.open()
            except Exception as exc:  # e.g. the port is taken by another run: one line, not a traceback
                first = str(exc).split(" at /")[0].splitlines()[0] if str(exc) else type(exc).__name__
                raise InputError(f"the ground station's Zenoh session did not open ({first}); "
                                 f"--zenoh-port picks other ports") from None
            board = StatusBoard().attach(session)
            board.listen(self._on_bus)
            self.start_processes(cfgs)
            tail.start()
            t = self.opt.startup_timeout_s
            starter = MissionStarter(
                session,
                board,
                self.mission,
                # the planner's solver build shares the two cores with the fleet: 24-101 s for
                # corridor-10 (/tmp/s10o, s10s); the vehicles wait on the ground meanwhile
                StartTimeouts(vehicles_s=t, planner_s=max(t, PLANNER_READY_S), ready_s=t, takeoff_s=t,
                              start_s=30.0),
                say=self.say,
            )
            try:
                self._guarded(lambda: starter.run(), board)
            except MissionStartError as exc:
                self.say(f"mission start failed: {exc}")
                self.end_status = "aborted"
                self.notes["start_failure"] = str(exc)
            if self.end_status is None:
                self.flying = True
                self.start_wall_s = time.time()
                self._fly(board, starter, session)
        except KeyboardInterrupt:
            self.say("interrupted: landing every vehicle")
            self.end_status = "aborted"
            self.notes["interrupted"] = True
            self._land_all(session)
        except InputError as exc:
            self.say(f"aborted: {exc}")
            self.end_status = "aborted"
            self.notes["failure"] = str(exc)
            self._land_all(session)
        finally:
            codes = self.stop_processes()
            tail.stop()
            session.close()
        self.notes["wall_s"] = round(time.monotonic() - t_start, 2)
        self.notes["exit_codes"] = codes
        self.notes["leader_changes"] = self.leader_changes
        self.notes["ground_truth_bad_lines"] = tail.bad
        self.notes["drops"] = session.counters.by_reason()
        self._write_bus_log()
        summary = self.write_results(tail.lines)
        return RunResult(self.out, summary, codes)

    def _guarded(self, fn: Callable[[], None], board: Any) -> None:
        """Run fn in a thread while checking that every process stays alive."""
        err: list[BaseException] = []

        def target() -> None:
            try:
                fn()
            except BaseException as exc:  # noqa: BLE001 - re-raised in the caller's thread
                err.append(exc)

        th = threading.Thread(target=target, daemon=True)
        th.start()
        while th.is_alive():
            th.join(0.25)
            self.check_processes()
            self._show(board, "starting")
        if err:
            raise err[0]

    def _land_all(self, session: Any) -> None:
        try:
            session.send_command("land", "all", timeout_s=2.0)
        except Exception:  # noqa: BLE001 - best effort while shutting down
            pass

    def _fly(self, board: Any, starter: Any, session: Any) -> None:
        t0 = time.monotonic()
        killed = False
        landed_at: float | None = None
        while True:
            time.sleep(0.2)
            self.check_processes()
            starter._republish()
            el = time.monotonic() - t0
            lc = board.lifecycles()
            if self.opt.kill_leader_after_s is not None and not killed and el >= self.opt.kill_leader_after_s:
                p = self._leader_process(board)
                if p is not None:
                    p.killed_by_test = True
                    p.signal(signal.SIGKILL)
                    killed = True
                    self.notes["killed_leader"] = {
                        "process": p.name,
                        "after_s": round(el, 2),
                        "wall_s": time.time(),
                    }
                    self.say(f"killed the elected planner {p.name} (SIGKILL) at {el:.1f} s")
            self._show(board, f"flight {el:5.1f} s")
            faulted = sorted(v for v in self.ids if lc.get(v) == "fault")
            if faulted and not all(lc.get(v) in ("landed", "fault") for v in self.ids):
                # a vehicle crashed (its daemon reports fault): the mission cannot complete; land the
                # rest now instead of flying on for max_flight_s
                self.say(f"vehicle(s) {faulted} in fault (crashed?): landing the others")
                self.end_status = "aborted"
                self._land_and_wait(session, starter)
                return
            if all(lc.get(v) in ("landed", "fault") for v in self.ids):
                landed_at = landed_at or time.monotonic()
                if time.monotonic() - landed_at > 1.0:
                    self.say("every vehicle has landed")
                    return
            if el > self.opt.max_flight_s:
                self.say(f"flight time limit {self.opt.max_flight_s:g} s: landing")
                self.end_status = "timeout"
                self._land_and_wait(session, starter)
                return

    def _land_and_wait(self, session: Any, starter: Any) -> None:
        """Command every vehicle to land and wait (60 s) until each has landed or is in fault."""
        self._land_all(session)
        try:
            starter.wait_lifecycle({"landed", "fault"}, 60.0, "landed")
        except InputError as exc:
            self.say(str(exc))

    def _show(self, board: Any, phase: str) -> None:
        rtf = self.tail.recent_rtf() if self.tail is not None else None
        if rtf is not None and rtf < 0.8 and not self._rtf_warned:
            self._rtf_warned = True
            self.say(f"warning: the simulator runs at {rtf:.2f} x real time (CPU starved?): heartbeats and "
                     "physics lag the daemons; expect link-loss landings")
        if self.progress is None:
            return
        snap = board.snapshot()
        lead = snap["leader"]
        who = f"{lead['planner_id']}@{lead['epoch']}" if lead else "-"
        lc = " ".join(f"{r['id']}:{(r['lifecycle'] or '?')[:4]}" for r in snap["vehicles"])
        errs = [r["formation_error_m"] for r in snap["vehicles"] if r["formation_error_m"] is not None]
        fe = f" err<= {max(errs):.2f} m" if errs else ""
        dist = ""
        tr = board.last_trajectory
        if tr is not None:
            import numpy as np

            p = tr.to_formation().state_at(time.time()).pos_map_m
            dist = f" to target {float(np.linalg.norm(p - self.mission.target_pos_m)):.1f} m"
        self.progress(f"{self.mission.name}: {phase}  leader {who}{dist}{fe}  {lc}")

    def _write_bus_log(self) -> None:
        with (self.out / "bus.jsonl").open("w") as f:
            for wall, tr in self.received:
                f.write(
                    json.dumps(
                        {
                            "type": "trajectory",
                            "recv_s": wall,
                            "epoch": tr.epoch,
                            "seq": tr.seq,
                            "planner_id": tr.planner_id,
                            "t0_s": tr.t0_s,
                            "t_end_s": tr.t_end_s,
                            "segments": len(tr.segments),
                            "migrations": [[m.segment, m.t_s, m.alpha_rad] for m in tr.migrations],
                        }
                    )
                    + "\n"
                )

    def write_results(self, gt_lines: list[Any]) -> dict[str, Any]:
        import numpy as np

        from swarmpilot.evaluation.rundir import write_run_dir
        from swarmpilot.evaluation.summary import EvalScene
        from swarmpilot.gcs.flightlog import flight_logs_in, iter_plan_records, tick_series
        from swarmpilot.gcs.runtables import build_tables

        desired: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        plans: list[dict[str, Any]] = []
        flight = self.out / "flight"
        if flight.is_dir() and any(flight.glob("*.jsonl")):
            logs = [lg.last_run() for lg in flight_logs_in(flight)]
            for lg in logs:
                if lg.vehicle_id is not None:
                    ts = tick_series(lg)
                    desired[lg.vehicle_id] = (ts.t_s, ts.desired_pos_map_m)
            plans = list(iter_plan_records(logs))
        crashed = sorted({self._vehicle_of(i) for ln in gt_lines for i, c in ln.crashed.items() if c})
        if crashed:
            self.notes["crashed_vehicles"] = crashed
        traj, slots, events = build_tables(
            self.mission,
            self.instance_of,
            gt_lines,
            self.received,
            desired,
            plans,
            self.end_status,
            self.notes,
            t_end_wall_s=self.landing_wall_s,
            t_start_wall_s=self.start_wall_s,
        )
        rtf = None
        if len(gt_lines) >= 2:
            span_wall = gt_lines[-1].wall_s - gt_lines[0].wall_s
            span_sim = gt_lines[-1].t_sim_s - gt_lines[0].t_sim_s
            rtf = round(span_sim / span_wall, 3) if span_wall > 0 else None
        if rtf is not None and rtf < 0.9:
            self.say(f"warning: the simulator ran at {rtf:.2f} x real time (CPU starved?): the autopilots' "
                     "heartbeats and the physics lagged the daemons")
        extra = {
            "runner": "sim run",
            "leader_changes": len(self.leader_changes),
            "epochs": sorted({c["epoch"] for c in self.leader_changes}),
            "killed_leader": self.notes.get("killed_leader"),
            "crashed_vehicles": crashed,
            "trajectories_received": len(self.received),
            "sim_real_time_factor": rtf,
            "leader_max_step_m": events.notes.get("leader_max_step_m"),
        }
        summary = write_run_dir(
            self.out,
            EvalScene.from_mission(self.mission),
            traj,
            slots,
            events,
            hidden_ids=[o.id for o in self.mission.world.hidden_obstacles],
            plots=self.opt.plots,
            extra=extra,
        )
        if crashed and not summary["collided"]:
            summary["collided"] = True
            summary["exit_status"] = "collision"
            summary["reached_target"] = False
            from swarmpilot.evaluation.summary import write_summary

            write_summary(self.out / "summary.json", summary)
        return summary

    def _vehicle_of(self, instance: int) -> int:
        for vid, inst in self.instance_of.items():
            if inst == instance:
                return vid
        return -1
