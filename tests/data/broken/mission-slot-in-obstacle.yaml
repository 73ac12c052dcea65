# expect: mission-slot-in-obstacle.yaml: start: follower 1's slot at
# (the leader is free but follower 1's slot, 0.4 m to its left, is in the north wall)
version: 1
name: bad-slot
world: ../../../config/worlds/corridor.yaml
formation: ../../../config/formations/paper-4.yaml
start: {position_m: [4.0, 1.45, 1.2], yaw_deg: 0}
target: {position_m: [2.75, 8.8, 1.2], radius_m: 0.4}
