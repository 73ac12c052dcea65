"""swarmpilotd's configuration file (docs/daemon.md): validated at start into a frozen DaemonConfig."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationError, model_validator

from swarmpilot.comms.keys import MAX_PRIORITY, MAX_VEHICLE_ID, check_chunk
from swarmpilot.config.world import check_version
from swarmpilot.config.yamlio import display_path, load_yaml_mapping
from swarmpilot.errors import ConfigError, InputError
from swarmpilot.schema import Bool, Float, Int, Str, StrictModel, Vec3, first_error_line


class MavlinkSection(StrictModel):
    """The autopilot link. Without this section the node is a planner candidate only (ground station)."""

    url: Str = Field(description="pymavlink grammar: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
                                 "/dev/ttyX:BAUD")
    autopilot: Literal["px4", "ardupilot"] = Field("px4", description="expected autopilot; checked "
                                                                      "against its HEARTBEAT")
    target_system: Int | None = Field(None, ge=1, le=255,
                                      description="autopilot system id; null: first heard")
    source_system: Int | None = Field(None, ge=1, le=255, description="our system id; null: adopt the "
                                                                      "autopilot's")
    heartbeat_timeout_s: Float = Field(30.0, gt=0.0, le=600.0, description="wait for the first HEARTBEAT, s")
    link_lost_s: Float = Field(5.0, ge=1.0, le=120.0, description="autopilot HEARTBEAT silence that counts "
                                                                   "as a lost link (airborne: land), s")
    stream_rate_hz: Float = Field(30.0, ge=20.0, le=200.0, description="offboard setpoint rate, Hz")
    watchdog_s: Float = Field(0.5, ge=0.05, le=10.0, description="setpoint age after which the bridge's "
                                                                  "streamer holds, s")
    offboard_loss_action: Literal["hold", "land"] = Field("hold", description="what the autopilot does "
                                                                              "when the daemon goes silent")
    signing_key_hex: Str | None = Field(None, description="MAVLink 2 signing key, 64 hex characters")
    climb_speed_m_s: Float = Field(0.7, ge=0.1, le=3.0, description="takeoff climb speed, m/s")


class FrameSection(StrictModel):
    """Where the autopilot's LOCAL_NED origin (its boot/spawn point) sits in the map (DESIGN 3)."""

    origin_map_m: Vec3 = Field(description="LOCAL_NED origin in the map frame (ENU), m")
    local_yaw_in_map_deg: Float = Field(0.0, ge=-360.0, le=360.0,
                                        description="rotation of the local east axis from map +x, CCW, deg")


class ZenohSection(StrictModel):
    """The swarm bus. `config` is a shipped name (peer, router-client, tls) or a json5 file; the
    other keys override it (endpoints like tcp/127.0.0.1:17500)."""

    config: Str | None = Field(None, description="shipped name or json5 file; null = peer")
    mode: Literal["peer", "client"] | None = None
    listen: list[Str] | None = Field(None, description="listen endpoints, e.g. tcp/127.0.0.1:17500")
    connect: list[Str] | None = Field(None, description="connect endpoints")
    multicast: Bool | None = Field(None, description="multicast scouting (off for tests)")
    lease_ms: Int | None = Field(None, ge=100, le=60000, description="transport lease, ms")
    roster: list[Str] | None = Field(None, description="node ids allowed to send; null = anyone")


class PlannerSection(StrictModel):
    candidate: Bool = Field(False, description="stand for leader-planner election")
    priority: Int = Field(100, ge=0, le=MAX_PRIORITY, description="smaller leads first (ties: id order)")
    replan_rate_hz: Float = Field(10.0, gt=0.0, le=100.0, description="how often the loop is stepped, Hz")


class FollowerSection(StrictModel):
    rate_hz: Float = Field(25.0, ge=20.0, le=200.0, description="follower loop rate, Hz (>= 20)")
    state_rate_hz: Float = Field(20.0, ge=1.0, le=100.0, description="VehicleState publication rate, Hz")
    stale_after_s: Float = Field(1.0, gt=0.0, le=60.0, description="no trajectory update for this long "
                                                                    "-> hold, s")
    min_separation_m: Float | None = Field(None, gt=0.0, le=100.0,
                                           description="safety filter distance to neighbours, m; null: "
                                                       "the formation's (2 * vehicle radius)")
    neighbour_timeout_s: Float = Field(1.0, gt=0.0, le=60.0, description="ignore neighbour states older "
                                                                          "than this, s")
    max_speed_m_s: Float = Field(2.0, gt=0.0, le=20.0, description="velocity feed-forward clamp, m/s")
    blend_rate_m_s: Float = Field(0.5, ge=0.0, le=5.0, description="a jump of the command (replan, "
                                  "leaving a hold) is blended out at this speed, m/s; 0: off")
    max_lead_m: Float = Field(0.0, ge=0.0, le=20.0, description="the command is kept within this "
                              "distance of the own estimate (a lagging vehicle, or a simulator behind "
                              "real time, must not be sent a setpoint metres away past its "
                              "neighbours), m; 0: off")
    lead_s: Float = Field(0.0, ge=0.0, le=1.0, description="the command is the slot this far ahead of "
                          "now (latency compensation of the loop, stream and autopilot), s")
    drag_ff_1_s: Float = Field(0.0, ge=0.0, le=5.0, description="acceleration feed-forward of the "
                               "vehicle's linear drag per mass at the commanded velocity, 1/s (e.g. SIH: "
                               "1 N/(m/s) / 1 kg = 1.0); identify it from a flight log; 0: off")
    acc_ff_gain: Float | None = Field(None, ge=0.5, le=3.0, description="the path's horizontal "
                                      "acceleration feed-forward is multiplied by this; PX4's velocity "
                                      "loop subtracts MPC_XY_VEL_D_ACC x the measured acceleration, so "
                                      "a turn gets 1 / (1 + D) of it; null: 1 + MPC_XY_VEL_D_ACC read "
                                      "from a PX4 at link-up (1.0 on ArduPilot or if unread)")
    at_target: Literal["land", "hold"] = Field("land", description="when the mission is done")
    at_target_settle_s: Float = Field(3.0, ge=0.0, le=600.0, description="hover at the slot before "
                                                                           "landing at the target, s")
    on_sigterm: Literal["land", "hold"] = Field("land", description="what SIGTERM does in the air "
                                                                    "(land is refused where unsafe)")
    takeoff_timeout_s: Float = Field(40.0, gt=0.0, le=600.0)
    land_timeout_s: Float = Field(60.0, gt=0.0, le=600.0)


class PerceptionSection(StrictModel):
    source: Literal["none", "sitl_udp"] = Field("none", description="where sensed obstacles come from")
    port: Int | None = Field(None, ge=1, le=65535, description="sitl_udp: UDP port on 127.0.0.1 "
                                                               "(sitl: 17540 + instance)")


class EstimationSection(StrictModel):
    """Which estimate the follower loop, the VehicleState and the flight log use (docs/daemon.md)."""

    source: Literal["autopilot", "autopilot_fix", "onboard_kf"] = Field(
        "autopilot", description="autopilot: LOCAL_POSITION_NED; autopilot_fix: that minus its drift "
                                 "(a Kalman filter over the drift and its rate, fed by the mission's global "
                                 "fixes and camera detections of neighbours, O(1) per measurement); "
                                 "onboard_kf: the daemon's Kalman filter (IMU, optical flow, range, fixes; "
                                 "swarmpilot.estimation)")
    drift_walk_m2_s: Float = Field(1.0e-4, ge=0.0, le=10.0, description="autopilot_fix: white noise on "
                                   "the drift of the autopilot's estimate, m^2/s")
    drift_rate_walk_m2_s3: Float = Field(
        1.0e-3, ge=0.0, le=100.0,
        description="autopilot_fix: white noise on the drift's rate (the autopilot's velocity error from flow "
                    "bias and scale, and its lag in turns), m^2/s^3; larger follows faster, smooths less")
    drift_vertical_scale: Float = Field(
        0.01, ge=0.0, le=1.0,
        description="autopilot_fix: both drift walks times this on z: a rangefinder height does not drift "
                    "like integrated flow, and at 1 the 5 cm fixes and the detections moved the height "
                    "correction by +-0.06 m (est z 0.035 m rms, no better than the autopilot's own, /tmp/srD8)")
    lag_prior_s: Float = Field(0.0, ge=0.0, le=0.5, description="autopilot_fix: the drift filter's first "
                               "guess of how far the autopilot's position estimate lags its velocity, s "
                               "(+-0.15 s). Identify it from a flight log; the filter learns it only where "
                               "the velocity changes, and unlearned it is lag x speed of error "
                               "(0.12-0.18 m at 0.7 m/s into the first corner, /tmp/cc6_main3)")
    relative_localization: Bool = Field(True, description="autopilot_fix: fuse the cameras' detections of "
                                        "neighbours (perception channel) with their broadcast states")
    log_kf: Bool = Field(False, description="with source autopilot: run the onboard filter alongside and "
                                            "log it (comparison); always on with onboard_kf")
    max_correction_m: Float = Field(1.0, ge=0.0, le=100.0, description="onboard_kf, autopilot_fix: largest "
                                    "offset between our and the autopilot's position applied to setpoints, m")
    init_sigma_m: Float = Field(0.05, gt=0.0, le=10.0, description="position 1-sigma of the filter at "
                                                                    "rest before takeoff, m")


class LogSection(StrictModel):
    dir: Str | None = Field(None, description="flight log directory (JSON lines); null: no flight log")
    level: Literal["debug", "info", "warning", "error"] = "info"
    flight_rate_hz: Float = Field(10.0, gt=0.0, le=200.0, description="rate of 'tick' records, Hz")


class _DaemonFile(StrictModel):
    version: int
    id: Int | Str = Field(description="vehicle id (1..65535) with a mavlink section, else a node id")
    swarm: Str = "default"
    mavlink: MavlinkSection | None = None
    frame: FrameSection | None = None
    zenoh: ZenohSection = Field(default_factory=ZenohSection)
    planner: PlannerSection = Field(default_factory=PlannerSection)
    follower: FollowerSection = Field(default_factory=FollowerSection)
    perception: PerceptionSection = Field(default_factory=PerceptionSection)
    estimation: EstimationSection = Field(default_factory=EstimationSection)
    log: LogSection = Field(default_factory=LogSection)

    @model_validator(mode="after")
    def _consistent(self) -> _DaemonFile:
        if self.mavlink is not None:
            if type(self.id) is not int or not 1 <= self.id <= MAX_VEHICLE_ID:
                raise ValueError(f"id: a vehicle (with a mavlink section) needs an integer id in "
                                 f"[1, {MAX_VEHICLE_ID}], got {self.id!r}")
            if self.frame is None:
                raise ValueError("frame: required with a mavlink section (the local origin in the map)")
        else:
            if not self.planner.candidate:
                raise ValueError("planner.candidate: a node without a mavlink section must be a planner "
                                 "candidate (there is nothing else for it to do)")
            if self.frame is not None:
                raise ValueError("frame: only meaningful with a mavlink section")
            if type(self.id) is int:
                raise ValueError(f"id: a planner-only node needs a text id (e.g. gcs), got {self.id!r}")
        if self.mavlink is None and "estimation" in self.model_fields_set:
            raise ValueError("estimation: only meaningful with a mavlink section")
        if self.perception.source == "sitl_udp" and self.perception.port is None:
            raise ValueError("perception.port: required with source sitl_udp")
        return self


class DaemonConfig:
    """The validated file plus derived values (node id, comms and bridge configs). Frozen by convention:
    every section is a frozen pydantic model."""

    def __init__(self, model: _DaemonFile, path: Path | None) -> None:
        self.model = model
        self.path = path
        self.swarm = model.swarm
        self.mavlink = model.mavlink
        self.frame = model.frame
        self.zenoh = model.zenoh
        self.planner = model.planner
        self.follower = model.follower
        self.perception = model.perception
        self.estimation = model.estimation
        self.log = model.log
        self.zenoh_config_file = model.zenoh.config  # a relative file resolved against the config's dir

    @property
    def is_vehicle(self) -> bool:
        return self.mavlink is not None

    @property
    def vehicle_id(self) -> int | None:
        return int(self.model.id) if self.is_vehicle else None

    @property
    def node_id(self) -> str:
        """Sender name on the bus: the vehicle id as text, or the planner-only node's id."""
        return str(self.model.id)

    def zenoh_overrides(self) -> dict[str, Any]:
        z = self.zenoh
        out: dict[str, Any] = {}
        if z.mode is not None:
            out["mode"] = z.mode
        if z.listen is not None:
            out["listen/endpoints"] = list(z.listen)
        if z.connect is not None:
            out["connect/endpoints"] = list(z.connect)
        if z.multicast is not None:
            out["scouting/multicast/enabled"] = z.multicast
        if z.lease_ms is not None:
            out["transport/link/tx/lease"] = z.lease_ms
        return out

    def comms_config(self) -> Any:
        from swarmpilot.comms.session import CommsConfig

        roster = frozenset(self.zenoh.roster) if self.zenoh.roster is not None else None
        return CommsConfig(swarm=self.swarm, zenoh_config=self.zenoh_config_file,
                           zenoh_overrides=self.zenoh_overrides(), roster=roster)

    def telemetry_rates_hz(self) -> tuple[tuple[str, float], ...]:
        """The bridge's SET_MESSAGE_INTERVAL requests: its defaults, but the IMU and flow streams (and
        a slower rangefinder) only for the onboard filter that reads them. With the autopilot's estimate
        they were ~80 of ~190 messages a second that each daemon parsed and the simulator packed: ten
        daemons on two cores ran their 25 Hz loop at 7-10 Hz (/tmp/s10c)."""
        from firmware_bridge.config import DEFAULT_RATES_HZ

        if self.estimation.source == "onboard_kf":
            return DEFAULT_RATES_HZ
        unused = {"HIGHRES_IMU": 0.0, "RAW_IMU": 0.0, "OPTICAL_FLOW_RAD": 0.0, "DISTANCE_SENSOR": 5.0}
        return tuple((name, unused.get(name, hz)) for name, hz in DEFAULT_RATES_HZ)

    def bridge_config(self) -> Any:
        from firmware_bridge import BridgeConfig, MapLocalFrame

        m, f = self.mavlink, self.frame
        if m is None or f is None:
            raise ConfigError("no mavlink section: this node has no autopilot")
        o = f.origin_map_m
        frame = MapLocalFrame((o[0], o[1], o[2]), math.radians(f.local_yaw_in_map_deg))
        return BridgeConfig(url=m.url, source_system=m.source_system, target_system=m.target_system,
                            heartbeat_timeout_s=m.heartbeat_timeout_s, stream_rate_hz=m.stream_rate_hz,
                            watchdog_s=m.watchdog_s, offboard_loss_action=m.offboard_loss_action,
                            climb_speed_m_s=m.climb_speed_m_s, signing_key_hex=m.signing_key_hex,
                            frame=frame, rates_hz=self.telemetry_rates_hz())


def daemon_config_from_mapping(data: dict[str, Any], name: str, path: Path | None = None) -> DaemonConfig:
    check_version(data, name)
    try:
        model = _DaemonFile.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{name}: {first_error_line(exc)}") from None
    cfg = DaemonConfig(model, path)
    # Cross-checks with the comms and bridge validators, reported as one line naming the field.
    try:
        check_chunk(cfg.swarm, "swarm")
        check_chunk(cfg.node_id, "id")
        cfg.comms_config()
    except InputError as exc:
        raise ConfigError(f"{name}: {exc}") from None
    if cfg.is_vehicle:
        try:
            cfg.bridge_config()
        except InputError as exc:
            raise ConfigError(f"{name}: mavlink: {exc}") from None
    if cfg.zenoh.config is not None and cfg.zenoh.config not in ("peer", "router-client", "zenohd", "tls"):
        zpath = Path(cfg.zenoh.config)
        if not zpath.is_absolute() and path is not None:
            zpath = path.parent / zpath
        if not zpath.is_file():
            raise ConfigError(f"{name}: zenoh.config: file {cfg.zenoh.config!r} not found")
        cfg.zenoh_config_file = str(zpath)
    return cfg


def load_daemon_config(path: str | os.PathLike[str]) -> DaemonConfig:
    """Load and validate a daemon configuration; raises ConfigError with one line on bad input."""
    resolved, data = load_yaml_mapping(path)
    return daemon_config_from_mapping(data, display_path(Path(path)), resolved)
