# A planner-only node (ground station): no mavlink section, so it only stands for election.
version: 1
id: gcs
swarm: default
zenoh:
  listen: ["tcp/127.0.0.1:7500"]
  multicast: false
  lease_ms: 1000
planner:
  candidate: true
  priority: 50
log:
  dir: runs/daemon-logs
