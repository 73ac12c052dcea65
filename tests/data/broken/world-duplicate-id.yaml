# expect: world-duplicate-id.yaml: obstacles[2].id: duplicate id 'wall' (also obstacles[0])
version: 1
bounds: {min_m: [0, 0, 0], max_m: [10, 10, 2.5]}
obstacles:
  - {id: wall, box: {min_m: [2, 0, 0], max_m: [2.2, 6, 2.5]}}
  - {id: rock, box: {min_m: [5, 5, 0], max_m: [6, 6, 1]}}
  - {id: wall, box: {min_m: [8, 4, 0], max_m: [8.2, 6, 2.5]}}
