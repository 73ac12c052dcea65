# expect: mission-start-outside-bounds.yaml: start: the leader point (1.60, 1.00, 3.00) is outside the world bounds
version: 1
name: too-high
world: ../../../config/worlds/corridor.yaml
formation: ../../../config/formations/paper-4.yaml
start: {position_m: [1.6, 1.0, 3.0], yaw_deg: 0}
target: {position_m: [2.75, 8.8, 1.2], radius_m: 0.4}
