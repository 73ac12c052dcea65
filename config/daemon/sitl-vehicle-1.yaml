# Vehicle 1 of the corridor mission on loopback: sitl instance 0, Zenoh on fixed 127.0.0.1 ports.
version: 1
id: 1
swarm: default
mavlink:
  url: udpin:127.0.0.1:14540
  autopilot: px4
frame:
  origin_map_m: [1.1, 1.4, 0.0]
zenoh:
  listen: ["tcp/127.0.0.1:7501"]
  connect: ["tcp/127.0.0.1:7500"]
  multicast: false
  lease_ms: 1000
planner:
  candidate: true
  priority: 10
perception:
  source: sitl_udp
  port: 17540
log:
  dir: runs/daemon-logs
