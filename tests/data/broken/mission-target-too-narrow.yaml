# expect: mission-target-too-narrow.yaml: target.position_m: the formation fits around (2.75, 8.80, 0.10) at no heading
# (the target point is free, but 0.1 m above the floor no heading leaves room for the vehicles)
version: 1
name: cramped-target
world: ../../../config/worlds/corridor.yaml
formation: ../../../config/formations/paper-4.yaml
start: {position_m: [1.6, 1.0, 1.2], yaw_deg: 0}
target: {position_m: [2.75, 8.8, 0.1], radius_m: 0.4}
