# expect: mission-start-in-obstacle.yaml: start: the leader point (4.00, 1.85, 1.20) is inside obstacle 's1-north'
version: 1
name: bad-start
world: ../../../config/worlds/corridor.yaml
formation: ../../../config/formations/paper-4.yaml
start: {position_m: [4.0, 1.85, 1.2], yaw_deg: 0}
target: {position_m: [2.75, 8.8, 1.2], radius_m: 0.4}
