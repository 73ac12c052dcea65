# expect: mission-target-in-obstacle.yaml: target.position_m: the target (6.40, 3.00, 1.20) is inside obstacle 's2-west'
version: 1
name: bad-target
world: ../../../config/worlds/corridor.yaml
formation: ../../../config/formations/paper-4.yaml
start: {position_m: [1.6, 1.0, 1.2], yaw_deg: 0}
target: {position_m: [6.4, 3.0, 1.2], radius_m: 0.4}
