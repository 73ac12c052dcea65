# swarmpilotd on one vehicle (docs/daemon.md). Install as /etc/swarmpilot/<name>.yaml and run
# `systemctl enable --now swarmpilotd@<name>`.
version: 1
id: 1                       # vehicle id = its formation slot id (and the MAVLink system id usually)
swarm: default
mavlink:
  url: udpin:0.0.0.0:14540  # PX4 SITL/companion default; a serial autopilot: /dev/ttyAMA0:921600
  autopilot: px4
  offboard_loss_action: hold
frame:
  origin_map_m: [1.1, 1.4, 0.0]   # where the autopilot booted (its LOCAL_NED origin) in the map
  local_yaw_in_map_deg: 0.0
zenoh:
  config: peer              # shipped: peer (one Wi-Fi), router-client, tls
planner:
  candidate: true
  priority: 10
follower:
  rate_hz: 25
  stale_after_s: 1.0
perception:
  source: none
estimation:
  source: autopilot   # or onboard_kf: the daemon's Kalman filter (IMU, optical flow, range), docs/daemon.md
  log_kf: true        # run the filter alongside and log it for comparison
log:
  dir: /var/log/swarmpilot
