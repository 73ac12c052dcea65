"""Simulated multirotors that speak MAVLink like PX4 SITL.

In-process API::

    from sitl import Simulator, SimWorld, SimVehicleConfig, SpawnPose
    from swarmpilot.config import load_mission
    m = load_mission("config/missions/corridor.yaml")
    spawns = [SpawnPose(tuple(p), m.start_yaw_rad) for p in m.spawn_positions_map_m()]
    with Simulator(world=SimWorld(m.world, m.sensing_range_m), vehicles=spawns,
                   vehicle_config=SimVehicleConfig(), speed_factor=1.0) as sim:   # start() / stop()
        ...                      # fly it over MAVLink (MAVSDK, pymavlink, firmware_bridge)
        sim.ground_truth(0)      # tests/summaries only: the true state, map frame (ENU)

Ports (DESIGN 8): instance i (system id i+1, component 1) listens on UDP 127.0.0.1:14580+i and sends to
127.0.0.1:14540+i; for i >= 10: 15580+i / 15540+i. A ground-station link listens on 18570+i and sends to
14550. Replies also go to any other address that sent to a port.

Frames: each vehicle's LOCAL_NED origin is its spawn point (the EKF origin), axes north/east/down, so
LOCAL_NED (x, y, z) = (y_map - y0, x_map - x0, -(z_map - z0)). LOCAL_POSITION_NED, ATTITUDE etc. come
from an emulated flow + range estimate that drifts from the truth; it is never the ground truth.

Side channels, never for flight logic (formats in docs/sitl.md):
  * Ground truth: `Simulator.ground_truth(i)` and `Simulator.collisions` in process, or
    `ground_truth_path=FILE` (CLI `--ground-truth FILE`): JSON lines at 20 Hz with every vehicle's true
    pose, armed/crashed/landed, and the collisions since the previous line.
  * Obstacle perception (DESIGN 6): a hidden obstacle is reported to vehicle i only, once, when within
    sensing_range_m and in line of sight, as a UDP datagram to 127.0.0.1:17540+instance holding JSON
    {"schema": 1, "type": "obstacle", "instance", "t_s", "id", "vertices_m": [[x, y, z], ...]} (map
    frame). In process: `Simulator.perception_callbacks.append(fn(i, msg))`. Never on the ground-truth channel.
  * Cameras: `camera_factory(i) -> CameraSource` (sitl.camera_hook): the simulator calls
    `update(i, WorldSnapshot)` at the source's rate_hz with ground-truth poses of all vehicles and
    the world; the renderer lives in sitl/cameras.py.

Flight-stack personality seam: sitl.flightstack.FlightStack (PX4 = sitl.px4.Px4FlightStack); another
personality is a module sitl/NAME.py defining FLIGHT_STACK, selected by Simulator(personality="NAME").
CLI: `swarmpilot-sitl --world W --vehicles N` or `swarmpilot-sitl --mission M` (see --help).
"""

from sitl.camera_hook import CameraSource, WorldSnapshot
from sitl.link import ports_for_instance
from sitl.simulator import PERCEPTION_PORT_BASE, GroundTruth, Simulator, SpawnPose
from sitl.vehicle_config import SimVehicleConfig, Wind, load_vehicle
from sitl.world import Collision, SimWorld

__all__ = [
    "PERCEPTION_PORT_BASE", "CameraSource", "Collision", "GroundTruth", "SimVehicleConfig", "SimWorld",
    "Simulator", "SpawnPose", "Wind", "WorldSnapshot", "load_vehicle", "ports_for_instance",
]
