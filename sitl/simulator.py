"""The simulator: many vehicles in one process sharing one world, one clock and one loop thread."""

from __future__ import annotations

import dataclasses
import importlib
import json
import math
import os
import select
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sitl.camera_hook import CameraSource, CameraSourceFactory, WorldSnapshot
from sitl.control import FleetController
from sitl.dynamics import FleetDynamics, quat_to_euler
from sitl.flightstack import FlightStack
from sitl.link import HOST, Link, LoopbackLink, UdpLink, ports_for_instance
from sitl.px4 import Px4FlightStack
from sitl.sensors import FleetSensors
from sitl.vehicle_config import SimVehicleConfig, Wind
from sitl.world import Collision, SimWorld
from swarmpilot.errors import InputError
from swarmpilot.geometry import (
    enu_to_ned,
    ned_to_enu,
    quat_enu_flu_from_ned_frd,
    yaw_enu_to_ned,
    yaw_ned_to_enu,
)

PERCEPTION_PORT_BASE = 17540  # obstacle reports for instance i go to UDP 127.0.0.1:17540+i


# Flight-stack personalities by name. Another one (e.g. sitl/ardupilot.py) is found without editing
# this table: personality "NAME" imports sitl.NAME and uses its FLIGHT_STACK class.
PERSONALITIES: dict[str, type[FlightStack]] = {"px4": Px4FlightStack}


def personality_class(name: str) -> type[FlightStack]:
    """The FlightStack class for a personality name ('px4', or a module sitl.NAME with FLIGHT_STACK)."""
    if name in PERSONALITIES:
        return PERSONALITIES[name]
    if not name.isidentifier():
        raise InputError(f"unknown autopilot personality {name!r} (available: px4)")
    try:
        mod = importlib.import_module(f"sitl.{name}")
    except ModuleNotFoundError:
        raise InputError(f"unknown autopilot personality {name!r} (available: {', '.join(PERSONALITIES)})") from None
    cls = getattr(mod, "FLIGHT_STACK", None)
    if not (isinstance(cls, type) and issubclass(cls, FlightStack)):
        raise InputError(f"sitl.{name} defines no FLIGHT_STACK (a sitl.flightstack.FlightStack subclass)")
    PERSONALITIES[name] = cls
    return cls


@dataclass(frozen=True)
class SpawnPose:
    """Where a vehicle boots, landed: map frame (ENU) position and yaw (CCW from +x)."""

    pos_map_m: tuple[float, float, float]
    yaw_rad: float = 0.0


@dataclass(frozen=True)
class GroundTruth:
    """The true state of one vehicle (tests and summaries only; never for flight logic)."""

    t_s: float
    instance: int
    pos_map_m: np.ndarray
    vel_map_m_s: np.ndarray
    q_wxyz: np.ndarray  # body FLU -> map ENU
    yaw_rad: float
    roll_rad: float
    pitch_rad: float
    armed: bool
    crashed: bool
    landed: bool


class Plant:
    """The shared batched state the personalities read and write."""

    def __init__(self, configs: list[SimVehicleConfig], dyn: FleetDynamics, sens: FleetSensors,
                 ctrl: FleetController) -> None:
        self.configs = configs
        self.dyn = dyn
        self.sens = sens
        self.ctrl = ctrl


def _as_spawn(v: Any) -> SpawnPose:
    if isinstance(v, SpawnPose):
        return v
    arr = list(v)
    if len(arr) == 3:
        return SpawnPose((float(arr[0]), float(arr[1]), float(arr[2])), 0.0)
    if len(arr) == 4:
        return SpawnPose((float(arr[0]), float(arr[1]), float(arr[2])), float(arr[3]))
    raise InputError(f"spawn pose must be (x, y, z[, yaw]) in the map frame, got {v!r}")


class Simulator:
    """N simulated PX4 vehicles. Instance i is system id first_instance+i+1 on PX4's ports.

    transport="udp" opens the real sockets on start(); "loopback" uses in-memory links (tests drive
    them with link(i).inject(msg) and read link(i).outbox). Without start(), advance time with step().
    """

    def __init__(self, world: SimWorld | None = None, vehicles: Sequence[Any] = ((0.0, 0.0, 0.0),),
                 vehicle_config: SimVehicleConfig | Sequence[SimVehicleConfig] | None = None,
                 clock: Callable[[], float] = time.monotonic, speed_factor: float = 1.0,
                 transport: str = "udp", first_instance: int = 0, physics_hz: float = 250.0,
                 seed: int = 0, wind: Wind | None = None, gcs_link: bool = True,
                 param_overrides: dict[str, float] | None = None, ground_truth_path: str | None = None,
                 ground_truth_hz: float = 20.0, perception_udp: bool = True,
                 camera_factory: CameraSourceFactory | None = None,
                 personality: str = "px4", global_fix: tuple[float, float] | None = None) -> None:
        if not (speed_factor > 0 and math.isfinite(speed_factor)):
            raise InputError(f"speed_factor must be a positive number, got {speed_factor!r}")
        if physics_hz < 250:
            raise InputError(f"physics_hz must be >= 250, got {physics_hz}")
        if transport not in ("udp", "loopback"):
            raise InputError(f"transport must be 'udp' or 'loopback', got {transport!r}")
        stack_cls = personality_class(personality)
        spawns = [_as_spawn(v) for v in vehicles]
        if not spawns:
            raise InputError("at least one vehicle is needed")
        n = len(spawns)
        if vehicle_config is None:
            configs = [SimVehicleConfig()] * n
        elif isinstance(vehicle_config, SimVehicleConfig):
            configs = [vehicle_config] * n
        else:
            configs = list(vehicle_config)
            if len(configs) != n:
                raise InputError(f"{len(configs)} vehicle configs for {n} vehicles")
        if global_fix is not None:
            rate, sigma = (float(x) for x in global_fix)
            if not (math.isfinite(rate) and 0 < rate <= 50 and math.isfinite(sigma) and sigma >= 0):
                raise InputError(f"global_fix: rate in (0, 50] Hz and sigma >= 0 m needed, got {global_fix!r}")
        self.n = n
        self.world = world or SimWorld(None)
        self.clock = clock
        self.speed_factor = float(speed_factor)
        self.transport = transport
        self.first_instance = int(first_instance)
        self.dt = 1.0 / physics_hz
        self.wind = wind or Wind()
        self.spawns = spawns
        self.configs = configs
        self.radii = np.array([c.radius_m for c in configs])
        spawn_map = np.array([s.pos_map_m for s in spawns], dtype=float)
        spawn_ned = enu_to_ned(spawn_map)
        yaw_ned = np.array([float(yaw_enu_to_ned(s.yaw_rad)) for s in spawns])
        dyn = FleetDynamics(configs, spawn_ned, yaw_ned)
        dyn.floor_z[:] = -(self.world.world.bounds.min_m[2] if self.world.world is not None else 0.0)
        dyn.pos[:, 2] = np.minimum(dyn.pos[:, 2], dyn.floor_z)
        sens = FleetSensors(configs, dyn.pos.copy(), seed=seed)
        ctrl = FleetController(n, np.array([c.hover_thrust for c in configs]))
        self.plant = Plant(configs, dyn, sens, ctrl)
        self.rng = np.random.default_rng(seed + 7919)
        self.gust = np.zeros((n, 3))
        self._wind_mean_ned: np.ndarray | None = None
        self.t = 0.0
        self.steps = 0
        self.stacks: list[FlightStack] = []
        self.links: list[dict[str, Link]] = []
        self._gcs = gcs_link
        for i in range(n):
            st = stack_cls(i, self.plant, stack_cls.make_params(param_overrides))
            st.set_system_id(self.first_instance + i + 1)  # sysid follows the instance number
            self.stacks.append(st)
            self.links.append(self._make_links(i, st))
        self.collisions: list[Collision] = []
        self.perceived: list[set[str]] = [set() for _ in range(n)]
        self.perception_log: list[dict] = []
        self.detection_log: deque[dict] = deque(maxlen=256)  # the cameras' datagrams (recent only)
        self.perception_callbacks: list[Callable[[int, dict], None]] = []
        self._perception_udp = perception_udp and transport == "udp"
        self._perc_sock: socket.socket | None = None
        self._gt_path = ground_truth_path
        self._gt_period = 1.0 / ground_truth_hz
        self._gt_next = 0.0
        self._gt_file: Any = None
        self._gt_collisions_written = 0
        self._camera_factory = camera_factory
        self.cameras: list[CameraSource] = []
        self._cam_next: list[float] = []
        self._thread: threading.Thread | None = None
        self._running = False
        self._lock = threading.RLock()
        self.stats = {"wall_s": 0.0, "sim_s": 0.0, "late_steps": 0}
        self._ctrl_every = max(1, int(round(physics_hz / 50.0)))  # flight-stack logic at 50 Hz
        self._coll_every = max(1, int(round(physics_hz / 50.0)))
        self._sense_every = max(1, int(round(physics_hz / 10.0)))
        # The mission's occasional imprecise absolute fix (UWB, total station, beacons): truth + noise
        # per airborne vehicle, on the perception channel. Staggered so that the fleet's fixes spread.
        self._fix = global_fix
        self._fix_next = (np.arange(n) / n / global_fix[0]) if global_fix is not None else None
        self._fix_due = 0.0  # the earliest of _fix_next: the physics loop checks one float per step
        self.fix_log: list[dict] = []
        self._flush_every = max(1, int(round(physics_hz / 125.0)))  # UDP datagrams at <= 125 Hz per link

    # ---------- construction helpers ----------
    def _make_links(self, i: int, st: FlightStack) -> dict[str, Link]:
        inst = self.first_instance + i
        pp = ports_for_instance(inst)
        links: dict[str, Link] = {}
        if self.transport == "udp":
            links["companion"] = UdpLink(f"vehicle {inst} companion", st.sysid, pp.companion_listen,
                                         pp.companion_send)
            if self._gcs:
                links["gcs"] = UdpLink(f"vehicle {inst} gcs", st.sysid, pp.gcs_listen, pp.gcs_send)
        else:
            links["companion"] = LoopbackLink(f"vehicle {inst} companion", st.sysid)
            if self._gcs:
                links["gcs"] = LoopbackLink(f"vehicle {inst} gcs", st.sysid)
        for kind, link in links.items():
            st.add_link(link, kind, 0.0)
        return links

    def link(self, i: int, kind: str = "companion") -> Link:
        return self.links[i][kind]

    # ---------- lifecycle ----------
    def open(self) -> None:
        """Open sockets, files and cameras (no thread)."""
        if self.transport == "udp":
            opened: list[Link] = []
            try:
                for d in self.links:
                    for link in d.values():
                        link.open()  # type: ignore[attr-defined]
                        opened.append(link)
            except OSError:
                for link in opened:
                    link.close()
                raise
            if self._perception_udp:
                self._perc_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if self._gt_path:
            os.makedirs(os.path.dirname(os.path.abspath(self._gt_path)), exist_ok=True)
            self._gt_file = open(self._gt_path, "w", buffering=1)  # noqa: SIM115
        if self._camera_factory is not None:
            self.cameras = [self._camera_factory(i) for i in range(self.n)]
            self._cam_next = [0.0] * self.n

    def start(self) -> None:
        """Open everything and run the loop in a background thread at speed_factor x real time."""
        if self._thread is not None:
            return
        self.open()
        self._running = True
        self._thread = threading.Thread(target=self._run, name="sitl", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self.close()

    def close(self) -> None:
        for d in self.links:
            for link in d.values():
                link.close()
        if self._perc_sock is not None:
            self._perc_sock.close()
            self._perc_sock = None
        if self._gt_file is not None:
            self._gt_file.close()
            self._gt_file = None
        for c in self.cameras:
            c.close()
        self.cameras = []

    def __enter__(self) -> Simulator:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def wait(self, sim_seconds: float, timeout_s: float | None = None) -> None:
        """Block until the running simulation has advanced sim_seconds."""
        t_end = self.t + sim_seconds
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while self.t < t_end and self._running:
            if deadline is not None and time.monotonic() > deadline:
                break
            time.sleep(0.002)

    # ---------- the loop ----------
    def _run(self) -> None:
        wall0 = self.clock()
        sim0 = self.t
        fds = [link.fileno() for d in self.links for link in d.values() if link.fileno() >= 0]
        while self._running:
            now = self.clock()
            target = sim0 + (now - wall0) * self.speed_factor
            with self._lock:
                self._poll()
                k = 0
                while self.t + self.dt <= target + 1e-12 and k < 50 and self._running:
                    self._step()
                    k += 1
                if k == 50:
                    self.stats["late_steps"] += 1
            self.stats["wall_s"] = self.clock() - wall0
            self.stats["sim_s"] = self.t - sim0
            wait = (self.t + self.dt - target) / self.speed_factor
            if wait <= 0:
                time.sleep(0)  # behind: still let in-process users (ground_truth(), pilots) take the lock
            else:
                if fds:
                    try:
                        select.select(fds, [], [], min(wait, 0.05))
                    except (OSError, ValueError):
                        time.sleep(min(wait, 0.05))
                else:
                    time.sleep(min(wait, 0.05))

    def _poll(self) -> None:
        for st, d in zip(self.stacks, self.links, strict=True):
            for link in d.values():
                for msg in link.poll():
                    try:
                        st.handle(msg, link, self.t)
                    except Exception:  # a malformed message never stops the simulator
                        link.dropped += 1

    def step(self, n: int = 1) -> None:
        """Advance n physics steps (manual mode; also polls loopback links)."""
        with self._lock:
            for _ in range(n):
                self._poll()
                self._step()

    def run_for(self, seconds: float) -> None:
        self.step(int(round(seconds / self.dt)))

    def _step(self) -> None:
        dt = self.dt
        p = self.plant
        dyn, sens, ctrl = p.dyn, p.sens, p.ctrl
        slow = self.steps % self._ctrl_every == 0
        if slow:
            dt_slow = dt * self._ctrl_every
            sens.step_slow(dt_slow, dyn)
            for st in self.stacks:
                st.update(self.t, dt_slow)
            ctrl.outer(dt_slow, sens.pos_est, sens.vel_est, sens.acc_est)
        u = ctrl.inner(dt, sens.q_est, sens.rate_est)
        dyn.step(dt, u, self._wind_ned(dt))
        sens.step_fast(dyn)
        self.t += dt
        self.steps += 1
        if dyn.touchdowns:
            for i, spd in dyn.touchdowns:
                if spd > self.world.floor_crash_speed_m_s and not self.stacks[i].crashed:
                    self._crash(Collision(self.t, i, "floor", "floor", tuple(self._pos_map(i))))
            dyn.touchdowns = []
        if self.steps % self._coll_every == 0:
            self._collisions()
        if self.steps % self._sense_every == 0:
            self._perception()
        if self._fix is not None and self.t >= self._fix_due:
            self._global_fixes()
        for st in self.stacks:
            st.emit(self.t)
        if self.steps % self._flush_every == 0 and self.transport == "udp":
            for d in self.links:
                for link in d.values():
                    link.flush()
        if self._gt_file is not None and self.t >= self._gt_next:
            self._gt_next += self._gt_period
            self._write_ground_truth()
        if self.cameras:
            self._update_cameras()

    def _wind_ned(self, dt: float) -> np.ndarray:
        w = self.wind
        if self._wind_mean_ned is None:
            self._wind_mean_ned = np.tile(enu_to_ned(np.asarray(w.mean_map_m_s, dtype=float)), (self.n, 1))
        if w.gust_sigma_m_s <= 0:
            return self._wind_mean_ned
        a = dt / w.gust_tau_s
        self.gust += -a * self.gust + w.gust_sigma_m_s * math.sqrt(2 * a) * self.rng.normal(size=self.gust.shape)
        return self._wind_mean_ned + self.gust

    def _pos_map(self, i: int) -> np.ndarray:
        return ned_to_enu(self.plant.dyn.pos[i])

    def _collisions(self) -> None:
        pos_map = ned_to_enu(self.plant.dyn.pos)
        alive = np.array([not s.crashed for s in self.stacks])
        for c in self.world.check_collisions(self.t, pos_map, self.radii, alive):
            if c.kind == "vehicle":  # name the other vehicle by its instance number
                c = dataclasses.replace(c, other=str(self.first_instance + int(c.other)))
            if not self.stacks[c.vehicle].crashed:
                self._crash(c)

    def _crash(self, c: Collision) -> None:
        self.collisions.append(c)
        i = c.vehicle
        if c.kind != "floor":
            # The impact stops the vehicle where it hit (no bounce, no passing through); with the
            # motors off it then drops to the floor.
            self.plant.dyn.vel[i, :2] = 0.0
            self.plant.dyn.w[i] = 0.0
        label = c.other if c.kind in ("floor", "bounds") else f"{c.kind} {c.other}"
        self.stacks[i].mark_crashed(label)

    def _perception(self) -> None:
        if not self.world.world or not self.world._hidden.any():
            return
        pos_map = ned_to_enu(self.plant.dyn.pos)
        for i, ks in enumerate(self.world.sense(pos_map)):
            for k in ks:
                oid = self.world._ids[k]
                if oid in self.perceived[i]:
                    continue
                self.perceived[i].add(oid)
                msg = {"schema": 1, "type": "obstacle", "instance": self.first_instance + i,
                       "t_s": round(self.t, 4), **self.world.obstacle_message(k)}
                self._report(i, msg, self.perception_log)

    def _global_fixes(self) -> None:
        due = np.nonzero(self.t >= self._fix_next)[0]
        rate, sigma = self._fix
        self._fix_next[due] += 1.0 / rate
        self._fix_due = float(self._fix_next.min())
        dyn = self.plant.dyn
        for i in due:
            if dyn.grounded[i] or self.stacks[i].crashed:
                continue
            pos = ned_to_enu(dyn.pos[i]) + self.rng.normal(size=3) * sigma
            msg = {"schema": 1, "type": "global_fix", "instance": self.first_instance + int(i),
                   "t_s": round(self.t, 4), "pos_map_m": [round(float(x), 4) for x in pos], "sigma_m": sigma}
            self._report(int(i), msg, self.fix_log)

    def _report(self, i: int, msg: dict, log: list[dict]) -> None:
        """One perception-channel message to vehicle i: logged, to in-process callbacks, over UDP."""
        log.append(msg)
        for cb in self.perception_callbacks:
            cb(i, msg)
        if self._perc_sock is not None:
            try:
                port = PERCEPTION_PORT_BASE + self.first_instance + i
                self._perc_sock.sendto(json.dumps(msg).encode(), (HOST, port))
            except OSError:
                pass

    def snapshot(self) -> WorldSnapshot:
        dyn = self.plant.dyn
        q = quat_enu_flu_from_ned_frd(dyn.q)
        _, _, yaw_ned = quat_to_euler(dyn.q)
        return WorldSnapshot(self.t, ned_to_enu(dyn.pos), q, np.asarray(yaw_ned_to_enu(yaw_ned)), self.radii.copy(),
                             np.array([s.crashed for s in self.stacks]), self.world)

    def _update_cameras(self) -> None:
        snap: WorldSnapshot | None = None
        for i, cam in enumerate(self.cameras):
            if self.t >= self._cam_next[i]:
                snap = snap or self.snapshot()
                self._cam_next[i] = self.t + 1.0 / max(cam.rate_hz, 1e-3)
                cam.update(i, snap)
                msg_of = getattr(cam, "message", None)
                msg = msg_of(self.first_instance + i) if msg_of is not None else None
                if msg is not None and not self.stacks[i].crashed:
                    self._report(i, msg, self.detection_log)

    # ---------- ground truth (side channel for tests and summaries) ----------
    def ground_truth(self, i: int) -> GroundTruth:
        with self._lock:
            dyn = self.plant.dyn
            r, pch, y = quat_to_euler(dyn.q[i])
            st = self.stacks[i]
            return GroundTruth(self.t, self.first_instance + i, ned_to_enu(dyn.pos[i]), ned_to_enu(dyn.vel[i]),
                               quat_enu_flu_from_ned_frd(dyn.q[i]), float(yaw_ned_to_enu(float(y))),
                               float(r), float(-pch), st.armed, st.crashed, bool(dyn.grounded[i]))

    def local_truth_ned(self, i: int) -> np.ndarray:
        """True position in vehicle i's LOCAL_NED frame (origin = its spawn point)."""
        return self.plant.dyn.pos[i] - self.plant.sens.origin[i]

    def _write_ground_truth(self) -> None:
        dyn = self.plant.dyn
        pos = ned_to_enu(dyn.pos)
        vel = ned_to_enu(dyn.vel)
        _, _, yaw = quat_to_euler(dyn.q)
        yaw_map = yaw_ned_to_enu(yaw)
        t = round(self.t, 4)
        rows = []
        for i, st in enumerate(self.stacks):
            rows.append({"t_s": t, "instance": self.first_instance + i,
                         "pos_map_m": [round(float(x), 4) for x in pos[i]],
                         "vel_map_m_s": [round(float(x), 4) for x in vel[i]],
                         "yaw_rad": round(float(yaw_map[i]), 4), "armed": st.armed, "crashed": st.crashed,
                         "landed": bool(dyn.grounded[i])})
        new = self.collisions[self._gt_collisions_written:]
        self._gt_collisions_written = len(self.collisions)
        line = {"schema": 1, "t_s": t, "wall_s": round(time.time(), 4), "vehicles": rows,
                "collisions": [{"t_s": round(c.t_s, 4), "instance": self.first_instance + c.vehicle,
                                "kind": c.kind, "other": c.other,
                                "pos_map_m": [round(x, 4) for x in c.pos_map_m]} for c in new]}
        self._gt_file.write(json.dumps(line) + "\n")

    def real_time_factor(self) -> float:
        w = self.stats["wall_s"]
        return self.stats["sim_s"] / w if w > 0 else float("nan")
