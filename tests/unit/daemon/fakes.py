"""Fakes for daemon unit tests: an autopilot bridge, a Zenoh session and a trajectory gate."""

from __future__ import annotations

from dataclasses import dataclass

from firmware_bridge import MapLocalFrame
from firmware_bridge.modes import Autopilot
from firmware_bridge.telemetry import Attitude, LocalPosition, TelemetryStore
from swarmpilot.comms.codec import DropCounters
from swarmpilot.comms.convert import shape_to_msg
from swarmpilot.comms.messages import Mission
from swarmpilot.daemon.config import daemon_config_from_mapping
from swarmpilot.formation import FollowerSlot, FormationShape

T0 = 1.8e9
SHAPE = FormationShape("t", 0.15, (FollowerSlot(1, 0.5, 0.4, 0.0), FollowerSlot(2, 0.5, -0.4, 0.2)))
ORIGIN = (1.5, 1.4, 0.0)  # vehicle 1's slot for a leader at (2, 1, 1.2) heading +x


class Clock:
    def __init__(self, t: float = T0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


@dataclass
class Health:
    heartbeat_age_s: float = 0.1


class FakeStreamer:
    stalled = False


class FakeBridge:
    """Flies perfectly: the position jumps to every setpoint; takeoff and land succeed at once."""

    autopilot = Autopilot.PX4

    def __init__(self, clock: Clock, origin=ORIGIN) -> None:
        self.clock = clock
        self.config = type("C", (), {"frame": MapLocalFrame(origin)})()
        self.telemetry = TelemetryStore()
        self.streamer = FakeStreamer()
        self.setpoints: list = []
        self.calls: list[str] = []
        self.armed = False
        self.mode = "POSCTL"
        self.hb = Health()
        self.fail: set[str] = set()
        self.fail_once: set[str] = set()
        self.follow = True
        self.stall_events: list[str] = []
        self._put((0.0, 0.0, 0.0))

    def _put(self, ned, vel_ned=(0.0, 0.0, 0.0)) -> None:
        self.telemetry.put(LocalPosition(self.clock(), 0.0, tuple(ned), tuple(vel_ned)))
        self.telemetry.put(Attitude(self.clock(), 0.0, 0.0, 0.0, 1.5707963267948966, (0.0, 0.0, 0.0)))

    def move_to_map(self, pos_map_m, vel_map_m_s=(0.0, 0.0, 0.0)) -> None:
        fr = self.config.frame
        self._put(fr.map_to_ned(pos_map_m), fr.map_vec_to_ned(vel_map_m_s))

    def _maybe_fail(self, name: str) -> None:
        self.calls.append(name)
        if name in self.fail_once:
            self.fail_once.discard(name)
            raise RuntimeError(f"{name} refused (once)")
        if name in self.fail:
            raise RuntimeError(f"{name} refused")

    def connect(self, timeout_s=None):
        self._maybe_fail("connect")
        return self

    def preflight(self):
        self._maybe_fail("preflight")
        return {"COM_OBL_RC_ACT": 5.0}

    def takeoff(self, alt_m, timeout_s=30.0):
        self._maybe_fail(f"takeoff {alt_m:.2f}")
        self.armed, self.mode = True, "OFFBOARD"
        lp = self.telemetry.latest(LocalPosition)
        self._put((lp.pos_ned_m[0], lp.pos_ned_m[1], lp.pos_ned_m[2] - alt_m))

    def land(self):
        self._maybe_fail("land")
        self.mode = "AUTO.LAND"

    def wait_landed(self, timeout_s=30.0):
        self._maybe_fail("wait_landed")
        lp = self.telemetry.latest(LocalPosition)
        self._put((lp.pos_ned_m[0], lp.pos_ned_m[1], 0.0))
        self.armed = False

    def start_offboard(self, initial=None):
        self._maybe_fail("start_offboard")
        self.mode = "OFFBOARD"

    def hold(self):
        self._maybe_fail("hold")
        self.mode = "AUTO.LOITER"

    def set_setpoint(self, sp):
        if "set_setpoint" in self.fail:
            raise RuntimeError("link down")
        self.setpoints.append(sp)
        if self.follow:
            self.move_to_map(sp.pos_map_m)

    def health(self):
        return self.hb

    def close(self):
        self.calls.append("close")


class FakeSession:
    def __init__(self) -> None:
        self.counters = DropCounters()
        self.states: list = []
        self.obstacles: list = []
        self.cb: dict[str, object] = {}

    def subscribe_states(self, cb):
        self.cb["states"] = cb

    def subscribe_mission(self, cb):
        self.cb["mission"] = cb

    def serve_commands(self, vid, handler):
        self.cb["command"] = handler

    def declare_vehicle_alive(self, vid):
        pass

    def join_map(self, store, serve=True, timeout_s=None):
        return store

    def fetch_mission(self, timeout_s=None):
        return None

    def publish_state(self, st):
        self.states.append(st)

    def put_obstacle(self, ob):
        self.obstacles.append(ob)


class FakeGate:
    leader_lost = False
    leader_id = "p"
    epoch = 1


def vehicle_config(origin=ORIGIN, **follower):
    return daemon_config_from_mapping({
        "version": 1, "id": 1, "mavlink": {"url": "udpin:127.0.0.1:15560"},
        "frame": {"origin_map_m": list(origin)},
        "follower": {"stale_after_s": 1.0, "at_target_settle_s": 1.0, **follower},
        "log": {"flight_rate_hz": 100.0}}, "test.yaml")


def mission_msg(t_s=T0 - 10.0, target=(6.0, 1.0, 1.2), obstacles=()):
    return Mission(name="m", issuer="gcs", t_s=t_s, start_pos_map_m=(2.0, 1.0, 1.2), start_yaw_rad=0.0,
                   target_pos_map_m=target, target_radius_m=0.4, shape=shape_to_msg(SHAPE),
                   world_ref="w.yaml", bounds_min_m=(0.0, 0.0, 0.0), bounds_max_m=(20.0, 10.0, 3.0),
                   obstacles=tuple(obstacles))
