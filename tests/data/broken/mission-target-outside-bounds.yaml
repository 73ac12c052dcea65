# expect: mission-target-outside-bounds.yaml: target.position_m: the target (12.00, 8.80, 1.20) is outside the world bounds
version: 1
name: far-target
world: ../../../config/worlds/corridor.yaml
formation: ../../../config/formations/paper-4.yaml
start: {position_m: [1.6, 1.0, 1.2], yaw_deg: 0}
target: {position_m: [12.0, 8.8, 1.2], radius_m: 0.4}
