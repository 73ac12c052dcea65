# expect: mission-bad-planner.yaml: planner.dt_s: must be > 0.0, got -0.1
version: 1
name: bad-planner
world: ../../../config/worlds/corridor.yaml
formation: ../../../config/formations/paper-4.yaml
start: {position_m: [1.6, 1.0, 1.2], yaw_deg: 0}
target: {position_m: [2.75, 8.8, 1.2], radius_m: 0.4}
planner: {c1: 50, dt_s: -0.1}
