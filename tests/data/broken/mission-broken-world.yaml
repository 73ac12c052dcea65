# expect: world-duplicate-id.yaml: obstacles[2].id: duplicate id 'wall'
# (an error inside a referenced file names that file)
version: 1
name: inherits
world: world-duplicate-id.yaml
formation: ../../../config/formations/paper-4.yaml
start: {position_m: [1.0, 8.0, 1.2], yaw_deg: 0}
target: {position_m: [1.0, 9.0, 1.2], radius_m: 0.4}
